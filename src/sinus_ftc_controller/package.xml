<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sinus_ftc_controller</name>
  <version>0.1.0</version>
  <description>Control laws of the slave manipulator (FLC, eq. 33) and the controller node.</description>
  <maintainer email="maintainers@sinus-teleop.org">Sinus teleoperation maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sinus_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>sinus_robot_sim</exec_depend>
  <exec_depend>sinus_fdi_observer</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>
  <!-- test_params: recover_velocity's default is the console's velocity limit -->
  <test_depend>sinus_master_input</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
