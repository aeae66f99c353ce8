<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneu_fuzzy_controller</name>
  <version>0.1.0</version>
  <description>Zero-order Sugeno fuzzy PD position controller (Saravanakumar et al. 2014, Sect. 2.3, Table 1) with MATLAB .fis import/export, and its node publishing the valve voltage.</description>
  <maintainer email="pneu-rig@example.org">pneu-rig team</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a Jazzy package or a rosdep key resolving on noble (docker/upstream_keys.yaml)
       or ours (rosdep/pneu_rig.yaml); tests/test_packaging.py checks the imports against them. -->
  <exec_depend>pneu_contract</exec_depend>
  <exec_depend>pneu_runtime</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- the membership functions' independent reference -->
  <test_depend>python3-scikit-fuzzy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
