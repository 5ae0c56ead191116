# Learner observation batch: what every environment of one sim node shows the learner after
# one lockstep step. Public topic (default /pripg/observation). Nothing privileged is in here:
# s_t = [x, y, x_goal, y_goal] (paper eq. sObs) and the reward signal only.
#
# All arrays are flat, row-major over environments: element (i, j) of observation is at
# i * obs_dim + j.

std_msgs/Header header      # stamp: when the sim produced the batch; frame_id: "world"
uint64 step                 # lockstep counter of this sim node; equals the step of the action batch it answers (0 after a reset)
uint32 num_envs             # B, number of environments in the batch
uint32 obs_dim              # dimension of s_t (4 for the navigation task)
float32[] observation       # B * obs_dim: s_t for the next decision (after autoreset for envs that ended)
float32[] final_observation # B * obs_dim: s_{t+1} reached by the last action (equals observation where the episode did not end)
float32[] reward            # B: r_t of the last action (0 after a reset)
bool[] terminated           # B: episode ended by success, collision or fall
bool[] truncated            # B: episode ended by the time limit T_max
uint8[] outcome             # B: 0 running, 1 success, 2 collision, 3 fall, 4 timeout
float32[] episode_return    # B: return of the episode that just ended (0 where none ended)
uint32[] episode_length     # B: steps of the episode that just ended (0 where none ended)
float32[] path_length       # B: path length in metres of the episode that just ended (0 where none ended)
float32[] spawn_distance    # B: straight-line spawn-to-goal distance of the episode that just ended (0 where none ended)
