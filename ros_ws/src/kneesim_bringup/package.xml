<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kneesim_bringup</name>
  <version>0.1.0</version>
  <description>kneesim: ros2 launch file of the knee-prosthesis node graph.</description>
  <maintainer email="dev@kneesim.invalid">kneesim developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>gait_sim</exec_depend>
  <exec_depend>knee_fsm_ic</exec_depend>
  <exec_depend>pice_tuner</exec_depend>
  <exec_depend>kneesim</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
