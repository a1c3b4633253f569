<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dvsa_bringup</name>
  <version>0.1.0</version>
  <description>Orchestration (the dvsa command), rosbag2 recorder, offline analysis and the paper reproduction.</description>
  <maintainer email="dvsa@example.com">dvsa developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>dvsa_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>dvsa_sim</exec_depend>
  <!-- not imported: runner starts its lqr_controller / ctc_controller executables -->
  <exec_depend>dvsa_control</exec_depend>
  <exec_depend>dvsa_ident</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>dvsa_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- from PyPI (setup.py install_requires, requirements.txt): rosbags, mcap, zstandard, rich -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
