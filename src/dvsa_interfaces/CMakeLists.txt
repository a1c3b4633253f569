cmake_minimum_required(VERSION 3.8)
project(dvsa_interfaces)

# Building against the ROS 2 Jazzy wheels from PyPI (pip / scikit-build-core, or colcon
# inside such a venv) needs two workarounds, kept in cmake/pip_wheel_fixups.cmake.
# A normal ROS 2 install never includes that file: it is included only when scikit-build-core
# drives the build, when no ROS environment is sourced (AMENT_PREFIX_PATH unset), or when
# std_msgs' exported target names the wheels' nonexistent manylinux include dirs (below).
if(DEFINED SKBUILD OR NOT DEFINED ENV{AMENT_PREFIX_PATH})
  include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/pip_wheel_fixups.cmake")
  dvsa_pip_wheel_prefix_paths()
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorState.msg"
  "msg/ClutchState.msg"
  "msg/IdentificationResult.msg"
  "srv/Clamp.srv"
  "srv/ResetState.srv"
  "srv/ScheduleStiffness.srv"
  "srv/SetStiffness.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

if(NOT COMMAND dvsa_pip_wheel_fix_include_dirs AND TARGET std_msgs::std_msgs__rosidl_generator_py)
  get_target_property(_std_msgs_py_inc std_msgs::std_msgs__rosidl_generator_py INTERFACE_INCLUDE_DIRECTORIES)
  if("${_std_msgs_py_inc}" MATCHES "/opt/python/cp[0-9]+-cp[0-9]+")
    include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/pip_wheel_fixups.cmake")
  endif()
endif()
if(COMMAND dvsa_pip_wheel_fix_include_dirs)
  dvsa_pip_wheel_fix_include_dirs()
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
