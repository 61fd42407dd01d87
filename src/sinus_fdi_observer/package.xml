<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sinus_fdi_observer</name>
  <version>0.1.0</version>
  <description>Identification (ARX, ARX-Laguerre, fuzzy ARX-Laguerre), fault observers (FLO, RFLO, T-S fuzzy RFLO, generalized momentum), residuals, thresholds, detection and identification, and the diagnosis node.</description>
  <maintainer email="maintainers@sinus-teleop.org">Sinus teleoperation maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>sinus_common</exec_depend>
  <exec_depend>sinus_robot_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the identify command reads bags; installed from PyPI (requirements.txt) -->
  <exec_depend>python3-rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- reference engine of test_fuzzy.py; installed from PyPI (requirements.txt) -->
  <test_depend>python3-scikit-fuzzy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
