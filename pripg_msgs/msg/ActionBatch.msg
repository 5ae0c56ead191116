# Action batch: the executed inputs u_t of every environment of one sim node (paper eq.
# BehaviorSubstitution gives u_t). Public topic (default /pripg/action).

std_msgs/Header header  # stamp: when the learner sent it
uint64 step             # step the actions answer: the step of the observation batch they were computed from
uint32 num_envs         # B, must match the sim node's number of environments
uint32 action_dim       # dimension of u_t (2: body-frame v_x, v_y in m/s)
float32[] action        # B * action_dim, row-major; must be finite and inside the action bounds
bool reset              # true: ignore action, reset every environment (seeded by seed) and answer with step 0
int64 seed              # seed for reset; negative keeps the sim node's own random stream
