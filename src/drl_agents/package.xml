<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>drl_agents</name>
  <version>0.1.0</version>
  <description>kneesim: deep-RL agents walking with a transfemoral prosthesis.</description>
  <maintainer email="dev@kneesim.invalid">kneesim developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>kneesim_core</exec_depend>
  <exec_depend>gait_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
