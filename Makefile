# The two commands of the README, and the steps they share. Every target sets up first
# (scripts/setup.sh is idempotent: seconds when nothing changed).
.PHONY: setup train test bench

setup:
	bash scripts/setup.sh

# The main job: P2P-SAC on the MuJoCo Go2 arena through the ROS 2 node graph. ARGS="..." passes flags.
train: setup
	.venv/bin/ros2 run pripg_learner_node train $(ARGS)

# The whole test suite (unit, node-graph and bag-replay tests).
test: setup
	.venv/bin/python -m pytest $(ARGS)
