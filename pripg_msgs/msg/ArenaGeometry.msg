# Arena geometry I_t (paper Section VI-A: obstacles (o_i, r_i), boundaries b_i, goal).
# Privileged topic (default /pripg/privileged/arena), transient-local ("latched"): only the
# planner subscribes to it. Republished when obstacles are randomized.

std_msgs/Header header        # stamp: when the geometry took effect; frame_id: "world"
uint64 version                # increases every time the geometry changes
uint32 num_envs               # 1: one geometry for all environments; B: one per environment
uint32 num_obstacles          # K, cylinders per environment
float32[] obstacle_xy         # num_envs * K * 2: cylinder centres in metres
float32[] obstacle_radius     # num_envs * K: physical radii in metres
float32[4] bounds             # walls: x_min, x_max, y_min, y_max in metres
float32[2] goal               # goal x, y in metres
float32 goal_radius           # success radius in metres
float32 robot_radius          # footprint radius the arena's collision rule uses, in metres
