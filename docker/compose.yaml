# The rig's node graph in three containers: the plant (lockstep clock), the controller, and the
# experiment that runs the paper's 27 trials into ../results (a bind mount) and then exits.
#   mkdir -p results    # else docker creates it for root, and the experiment (uid 1000) cannot write
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit \
#       --exit-code-from experiment
# The same nodes, parameters and files as src/pneu_bringup/launch/rig.launch.xml with
# composed:=false (a node a container, so a valve driver's container can take the plant's place);
# the launch file itself runs in one container (the image's default command), with plant and
# controller composed in one process by default. Compose cannot read the launch file, so
# tests/test_launch.py proves that the two agree. The experiment starts once the plant is
# healthy, i.e. active (docker/healthcheck.sh).
#
# Real-time scheduling of the plant (clock_mode:=realtime), the container side: add to the
# plant service
#     ulimits: {rtprio: 90, memlock: -1}   # SCHED_FIFO up to 90 and mlockall for the non-root
#                                           # user the image runs as (uid 1000, `rig`)
#     cpuset: "1"                           # a core of its own, ideally isolated on the host
#                                           # (isolcpus/nohz_full) and not shared with the others
#     cap_add: [SYS_NICE]                   # only if the process runs as root
# (the plant and the controller below already get rtprio and realtime_priority:=10: SCHED_FIFO 10,
# skipped with one log line where the container does not permit it). With cgroup v1 and RT group scheduling the
# daemon also needs --cpu-rt-runtime; a kernel with PREEMPT_RT on the host makes the 1 kHz loop's
# deadlines hold (the container cannot change the kernel).
x-rig: &rig
  image: pneu-rig
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment:
    ROS_DOMAIN_ID: "21"
    RMW_IMPLEMENTATION: rmw_fastrtps_cpp
    # The containers talk over the compose network: discovery on the subnet, and UDP only (they
    # share no /dev/shm, so Fast DDS's shared-memory transport cannot work between them).
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    FASTDDS_BUILTIN_TRANSPORTS: UDPv4
    # `ros2 run` waits for the node as a child without passing signals on: an init process
    # sends docker's SIGTERM to the whole process group, so the node stops cleanly.
    TINI_KILL_PROCESS_GROUP: "1"
  init: true
  networks: [rig]

services:
  plant:
    <<: *rig
    command: ["ros2", "run", "pneu_plant", "plant", "--ros-args",
              "--params-file", "/ws/install/pneu_plant/share/pneu_plant/config/default.yaml",
              "-p", "clock_mode:=lockstep", "-p", "autostart:=true",
              "-p", "realtime_priority:=10"]
    ulimits: {rtprio: 90}
    healthcheck:
      test: ["CMD", "/usr/local/bin/healthcheck.sh", "/plant"]
      interval: 2s
      timeout: 15s
      retries: 30
      start_period: 60s
  controller:
    <<: *rig
    command: ["ros2", "run", "pneu_fuzzy_controller", "controller", "--ros-args",
              "-p", "fis_file:=/ws/install/pneu_fuzzy_controller/share/pneu_fuzzy_controller/config/fuzzy_pd.fis",
              "-p", "realtime_priority:=10"]
    ulimits: {rtprio: 90}
  experiment:
    <<: *rig
    depends_on:
      plant:
        condition: service_healthy
      controller:
        condition: service_started
    # The launch file's defaults, written out (compose cannot read it); duration is
    # pneu_analysis.design.DEFAULT_DURATION. tests/test_launch.py keeps them equal.
    command: ["ros2", "run", "pneu_experiment", "experiment", "--ros-args",
              "-p", "rig:=emulator", "-p", "design:=full_factorial",
              "-p", "results_dir:=/results", "-p", "duration:=8.0", "-p", "confirm:=false"]
    volumes:
      - ../results:/results

networks:
  rig: {}
