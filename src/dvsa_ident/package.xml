<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dvsa_ident</name>
  <version>0.1.0</version>
  <description>Identification of the DVSA's inertias and dampings from clamped ringdowns (paper Section 3): the pure log-decrement and sine-fit estimators, the experiment plan and report, and the identifier node.</description>
  <maintainer email="dvsa@example.com">dvsa developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>dvsa_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>dvsa_interfaces</exec_depend>
  <exec_depend>dvsa_sim</exec_depend>
  <exec_depend>dvsa_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
