<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_experiment</name>
  <version>0.1.0</version>
  <description>Experiment sequencing (designs, trials, MCAP recording), response metrics, and the RSM/ANOVA analysis of the servo-pneumatic rig.</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them.
       pneu_plant: the emulator rig reads the plant's parameter table (PlantParams) to set
       each trial's factors; a run on the physical rig (rig:=physical) never imports it.
       pneu_fuzzy_controller: the FIS file's digest, for the experiment's definition. -->
  <exec_depend>pneu_contract</exec_depend>
  <exec_depend>pneu_plant</exec_depend>
  <exec_depend>pneu_fuzzy_controller</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pneu_runtime</exec_depend>
  <exec_depend>pneu_recording</exec_depend>
  <exec_depend>pneu_analysis</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
