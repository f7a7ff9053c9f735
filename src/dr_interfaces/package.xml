<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dr_interfaces</name>
  <version>0.1.0</version>
  <description>Messages and services of the adaptive delayed-resonator vibration absorber, and the Python package dr_common: the topic table, wire format and parameter files every node and tool shares (ROS-free), with its rclpy adapters (dr_common.ros).</description>
  <maintainer email="maintainers@adaptive-dr.invalid">adaptive-dr maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <buildtool_depend>ament_cmake_python</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>
  <!-- dr_common: pydantic and PyYAML in the core, rclpy in dr_common.ros. -->
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
