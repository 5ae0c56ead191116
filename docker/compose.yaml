# The training graph with one node per container, on the host network (DDS discovery needs
# multicast; keep the containers on one machine or set up a CycloneDDS peer list).
#   docker compose -f docker/compose.yaml up --build
# The learner finds the running sim and planner and starts none of its own.
x-pripg: &pripg
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: pripg-rl
  network_mode: host
  ipc: host
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    RMW_IMPLEMENTATION: rmw_cyclonedds_cpp

services:
  sim:
    <<: *pripg
    command: ["ros2", "run", "pripg_sim_node", "sim", "--backend", "mujoco", "--num-envs", "8"]
  planner:
    <<: *pripg
    command: ["ros2", "run", "pripg_planner_node", "reap"]
  learner:
    <<: *pripg
    depends_on: [sim, planner]
    volumes: ["../runs:/pripg/runs"]
    command: ["ros2", "run", "pripg_learner_node", "train", "--discovery-timeout", "30"]
