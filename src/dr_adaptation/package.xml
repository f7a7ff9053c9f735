<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dr_adaptation</name>
  <version>0.1.0</version>
  <description>Tuning, spectrum estimation, correction and the supervisor state machine of the adaptive delayed resonator; the adaptation_supervisor node and the dr-simulate and dr-design tools.</description>
  <maintainer email="maintainers@adaptive-dr.invalid">adaptive-dr maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>dr_interfaces</exec_depend>
  <exec_depend>dr_plant_sim</exec_depend>
  <exec_depend>dr_controller</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags (bag reading/writing) has no rosdep key: it is a pip dependency,
       pinned in the repository's requirements.txt (pip install rosbags). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
