<?xml version="1.0"?>
<!--
  The rig's node graph: the plant emulator, the fuzzy PD controller and the experiment that runs
  a design on them. The experiment's exit ends the launch (and so the plant and the controller).

    ros2 launch pneu_bringup rig.launch.xml results_dir:=results
    ros2 launch pneu_bringup rig.launch.xml design:=box_behnken clock_mode:=realtime
    ros2 launch pneu_bringup rig.launch.xml rig:=physical    (no plant: a valve driver is there)

  The emulator's plant and controller run composed in one process (pneu_bringup emulated_rig)
  unless composed:=false; a physical rig's controller runs alone.

  The plant is a managed (lifecycle) node that configures and activates itself when its
  read-only parameter autostart is true (the default), so a plain <node> starts it: in Jazzy,
  launch_ros offers autostart only on the Python LifecycleNode action (launch_ros 0.26.7) and has
  no <lifecycle_node> XML tag (exposed later, on rolling: ros2/launch_ros#482). Pass
  autostart:=false to leave the transitions to a lifecycle manager.

  This file is the one definition of the graph and its defaults. Only the container has ros2
  launch (it is not on PyPI): on the host, tools/launch_graph.py reads this file
  (pneu_bringup.graph) and starts the commands it defines; docker/compose.yaml cannot read it
  and starts the same nodes with the same parameters in containers, which
  tests/test_launch.py proves, as it checks this file against the packages.
-->
<launch>
  <arg name="clock_mode" default="lockstep"
       description="Plant clock: lockstep (one tick per answered state, deterministic) or realtime (1 kHz wall clock)"/>
  <arg name="design" default="full_factorial"
       description="Design kind (full_factorial, box_behnken, ...) or a CSV file of runs in actual units (trial, m [kg], Ps [MPa], d [m])"/>
  <arg name="results_dir" default="results"
       description="Folder for trials.csv, mcap/ and the analysis (relative to the working directory)"/>
  <!-- The same as pneu_analysis.design.DEFAULT_DURATION, the one home of the trial duration: a
       launch file holds no Python, so the value is written here too and tests/test_launch.py
       proves the two equal. -->
  <arg name="duration" default="8.0" description="Time recorded per trial [s]"/>
  <arg name="rig" default="emulator"
       description="emulator: start the plant emulator; physical: a valve driver serves the rig's topics"/>
  <arg name="composed" default="true"
       description="true: the emulator's plant and controller in one process (emulated_rig); false: two processes (the physical rig's topology)">
    <choice value="true"/>
    <choice value="false"/>
  </arg>
  <arg name="autostart" default="true"
       description="The plant configures and activates itself (false: wait for a lifecycle manager)"/>
  <arg name="plant_params" default="$(find-pkg-share pneu_plant)/config/default.yaml"
       description="Parameters file of the plant (the rig's constants; the experiment sets the factors)"/>
  <arg name="fis_file" default="$(find-pkg-share pneu_fuzzy_controller)/config/fuzzy_pd.fis"
       description="MATLAB .fis file of the controller's fuzzy system"/>
  <arg name="confirm" default="false"
       description="After the analysis, run the desirability optimum as one more trial and compare it with its prediction"/>
  <arg name="realtime_priority" default="10"
       description="SCHED_FIFO priority of plant and controller where permitted (0: off; the container needs rtprio, see the README)"/>

  <!-- The emulator's plant and controller: composed in one process (the default: a third
       less CPU per tick, bench/README.md), or as two processes with composed:=false. The
       composed process names its two nodes plant and controller itself (no name attribute:
       a __node remap would rename both), and each takes the parameters it declares. -->
  <node pkg="pneu_bringup" exec="emulated_rig" output="screen"
        if="$(eval '\'$(var rig)\' == \'emulator\' and \'$(var composed)\' == \'true\'')">
    <param from="$(var plant_params)"/>
    <param name="clock_mode" value="$(var clock_mode)"/>
    <param name="autostart" value="$(var autostart)"/>
    <param name="fis_file" value="$(var fis_file)"/>
    <param name="realtime_priority" value="$(var realtime_priority)"/>
  </node>

  <node pkg="pneu_plant" exec="plant" name="plant" output="screen"
        if="$(eval '\'$(var rig)\' == \'emulator\' and \'$(var composed)\' != \'true\'')">
    <param from="$(var plant_params)"/>
    <param name="clock_mode" value="$(var clock_mode)"/>
    <param name="autostart" value="$(var autostart)"/>
    <param name="realtime_priority" value="$(var realtime_priority)"/>
  </node>

  <node pkg="pneu_fuzzy_controller" exec="controller" name="controller" output="screen"
        if="$(eval '\'$(var rig)\' == \'physical\' or \'$(var composed)\' != \'true\'')">
    <param name="fis_file" value="$(var fis_file)"/>
    <param name="realtime_priority" value="$(var realtime_priority)"/>
  </node>

  <node pkg="pneu_experiment" exec="experiment" name="experiment" output="screen"
        on_exit="shutdown">
    <param name="rig" value="$(var rig)"/>
    <param name="design" value="$(var design)"/>
    <param name="results_dir" value="$(var results_dir)"/>
    <param name="duration" value="$(var duration)"/>
    <param name="confirm" value="$(var confirm)"/>
  </node>
</launch>
