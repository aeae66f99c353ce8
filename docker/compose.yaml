# The rig's node graph: plant (lockstep clock), controller, and the experiment that runs the
# paper's 27 trials and writes results/ (a volume). Build the image first (see README).
#   docker compose -f docker/compose.yaml up --abort-on-container-exit experiment
x-rig: &rig
  image: pneu-rig
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment:
    ROS_DOMAIN_ID: "21"
    RMW_IMPLEMENTATION: rmw_fastrtps_cpp
  networks: [rig]

services:
  plant:
    <<: *rig
    command: ["ros2", "run", "pneu_plant", "plant", "--ros-args", "-p", "clock_mode:=lockstep"]
  controller:
    <<: *rig
    command: ["ros2", "run", "pneu_fuzzy_controller", "controller"]
  experiment:
    <<: *rig
    depends_on: [plant, controller]
    command: ["ros2", "run", "pneu_experiment", "experiment", "--ros-args",
              "-p", "results_dir:=/results"]
    volumes:
      - ../results:/results

networks:
  rig: {}
