<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sinus_robot_sim</name>
  <version>0.1.0</version>
  <description>Simulated slave plant of the continuum sinus robot: dynamics (eq. 3), D-H kinematics (Table 2), the plant node and the fault-injecting bridge, each with its parameter struct and pure core, and the fault scenario catalogue.</description>
  <maintainer email="maintainers@sinus-teleop.org">Sinus teleoperation maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sinus_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
