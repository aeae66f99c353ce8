<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_bringup</name>
  <version>0.3.0</version>
  <description>The rig's node graph: the launch file that starts the plant, the controller and the experiment, the one definition of the graph and its defaults; the plant and the controller composed in one process (emulated_rig).</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them. -->
  <exec_depend>pneu_plant</exec_depend>
  <exec_depend>pneu_fuzzy_controller</exec_depend>
  <exec_depend>pneu_experiment</exec_depend>
  <exec_depend>pneu_runtime</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <test_depend>pneu_contract</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>std_srvs</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
