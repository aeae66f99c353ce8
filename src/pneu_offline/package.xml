<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_offline</name>
  <version>0.3.0</version>
  <description>The offline uses of the plant model: the batch closed loop (the node graph's numerical twin) and calibration of the plant to recordings.</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them. -->
  <exec_depend>pneu_runtime</exec_depend>
  <exec_depend>pneu_contract</exec_depend>
  <exec_depend>pneu_plant</exec_depend>
  <exec_depend>pneu_fuzzy_controller</exec_depend>
  <exec_depend>pneu_analysis</exec_depend>
  <exec_depend>pneu_recording</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-dask-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-salib-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
