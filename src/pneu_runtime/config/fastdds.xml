<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant settings of every rig node (tools/env.sh and the container set
  FASTRTPS_DEFAULT_PROFILES_FILE to this file).

  A node killed without a goodbye (SIGKILL, the OOM killer, a power cut) stays in the other nodes'
  graph until its participant's lease ends: by default 20 s, in which a restarted rig sees two
  plants and the experiment refuses to run (one rig per graph). A 5 s lease, announced every
  second, removes it within about 5 s (measured here: 1.7 s for a 2 s lease, 19.6 s for the
  default). Longer than any pause a loaded machine gives a normal-priority process, so a live
  node is never dropped.

  A reliable reader gets its samples in order: a datagram lost on the way (a receive buffer
  that overflowed while its process waited for a core) holds back every later sample until the
  writer's next heartbeat asks what is missing. Fast DDS heartbeats every 3 s by default, so a
  lockstep recorder saw the state stream stop for seconds on a loaded machine (the plant then
  went on without it, and the trial failed). Every 20 ms, a lost sample costs at most about
  that; the heartbeats themselves are a few hundred small messages a second.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="pneu_rig_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="pneu_rig_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
