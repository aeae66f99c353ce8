<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_recording</name>
  <version>0.3.0</version>
  <description>A ROS-free, rosbag2-compatible MCAP writer and reader for the rig's recordings (serialized CDR in, arrays out).</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them. -->
  <exec_depend>pneu_contract</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>rclpy</test_depend>
  <test_depend>sensor_msgs</test_depend>
  <test_depend>std_msgs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
