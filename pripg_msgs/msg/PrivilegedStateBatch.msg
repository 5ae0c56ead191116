# Privileged planner state z_t of every environment (paper eq. zObs, Definition PrivInfo).
# Privileged topic (default /pripg/privileged/state): only the planner subscribes to it,
# never the learner.

std_msgs/Header header  # stamp: when the sim produced it; frame_id: "world"
uint64 step             # the sim step this state belongs to (same counter as ObservationBatch.step)
uint32 num_envs         # B
float32[] position      # B * 2: world x, y of the robot centre in metres (z_t)
float32[] yaw           # B: heading in rad (maps world velocities to the body frame)
bool[] episode_start    # B: true where this state is the first of an episode (planner drops its warm start)
uint32 state_dim        # n: dimension of full_state per env (0 when not published)
float32[] full_state    # B * state_dim: backend-specific full state (e.g. MuJoCo qpos, qvel)
