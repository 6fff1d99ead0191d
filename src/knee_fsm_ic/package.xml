<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>knee_fsm_ic</name>
  <version>0.1.0</version>
  <description>kneesim: FSM impedance controller with Dempster-Shafer gait-event detection.</description>
  <maintainer email="dev@kneesim.invalid">kneesim developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>kneesim_core</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
