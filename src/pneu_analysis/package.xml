<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_analysis</name>
  <version>0.3.0</version>
  <description>ROS-free analysis of the rig's experiments: designs, response metrics, the trials table, RSM/ANOVA, the comparison with the paper, the desirability optimum and its confirmation, the report, and the analyze command.</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them. -->
  <exec_depend>pneu_runtime</exec_depend>
  <exec_depend>pneu_recording</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-statsmodels-pip</exec_depend>
  <exec_depend>python3-pydoe3-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pneu_plant</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
