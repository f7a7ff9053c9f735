cmake_minimum_required(VERSION 3.22)
project(dr_interfaces)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/DisplacementSample.msg"
  "msg/ActuationCommand.msg"
  "msg/AdaptationStatus.msg"
  "msg/SafetyStopPending.msg"
  "srv/EvaluatePair.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

# The ROS 2 Jazzy wheels on PyPI export CMake targets whose
# INTERFACE_INCLUDE_DIRECTORIES name the Python headers and numpy's include
# directory of the machine they were built on (/opt/python/cp311-cp311/...).
# CMake refuses to link against an imported target naming a directory that
# does not exist, so point those entries at this interpreter's directories.
# On a normal Jazzy install no target names such a directory and nothing
# changes.
set(_dr_wheel_python_prefix "/opt/python/")
get_directory_property(_dr_imported_targets IMPORTED_TARGETS)
set(_dr_targets_to_fix "")
foreach(_dr_target IN LISTS _dr_imported_targets)
  get_target_property(_dr_dirs ${_dr_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dr_dirs)
    foreach(_dr_dir IN LISTS _dr_dirs)
      string(FIND "${_dr_dir}" "${_dr_wheel_python_prefix}" _dr_pos)
      if(_dr_pos EQUAL 0 AND NOT EXISTS "${_dr_dir}")
        list(APPEND _dr_targets_to_fix ${_dr_target})
        break()
      endif()
    endforeach()
  endif()
endforeach()
if(_dr_targets_to_fix)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  foreach(_dr_target IN LISTS _dr_targets_to_fix)
    get_target_property(_dr_dirs ${_dr_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_dr_new_dirs "")
    foreach(_dr_dir IN LISTS _dr_dirs)
      string(FIND "${_dr_dir}" "${_dr_wheel_python_prefix}" _dr_pos)
      if(_dr_pos EQUAL 0 AND NOT EXISTS "${_dr_dir}")
        if(_dr_dir MATCHES "/numpy/")
          list(APPEND _dr_new_dirs ${Python3_NumPy_INCLUDE_DIRS})
        elseif(_dr_dir MATCHES "/include/python[0-9.]+$")
          list(APPEND _dr_new_dirs ${Python3_INCLUDE_DIRS})
        else()
          message(STATUS "dr_interfaces: dropping non-existent include directory "
            "'${_dr_dir}' of imported target ${_dr_target}")
        endif()
      else()
        list(APPEND _dr_new_dirs "${_dr_dir}")
      endif()
    endforeach()
    list(REMOVE_DUPLICATES _dr_new_dirs)
    set_target_properties(${_dr_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${_dr_new_dirs}")
  endforeach()
  list(LENGTH _dr_targets_to_fix _dr_count)
  message(STATUS "dr_interfaces: pointed ${_dr_count} imported targets of the PyPI "
    "wheels at ${Python3_INCLUDE_DIRS} and ${Python3_NumPy_INCLUDE_DIRS}")
endif()

# dr_common: the ROS-free definitions every node and tool shares (topic table, wire
# format, message constants, stamps, parameter files) and their rclpy adapters
# (dr_common.ros). Its own name: rosidl owns the Python package dr_interfaces.
# scripts/setup.sh turns this off and puts python/ on the venv's path instead, so that
# an edit needs no rebuild (like the editable installs of the other packages).
option(DR_COMMON_INSTALL "install the dr_common Python package" ON)
if(DR_COMMON_INSTALL)
  ament_python_install_package(dr_common PACKAGE_DIR python/dr_common)
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
