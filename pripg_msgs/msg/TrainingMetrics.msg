# Training metrics of the learner, published once per logging interval (default
# /pripg/metrics). Names and values are parallel arrays so that new metrics need no new type.

std_msgs/Header header  # stamp: when the metrics were computed
string run_id           # the run folder name
uint64 env_step         # total environment steps so far (schedule time t of Definition Schedule)
uint64 update_step      # gradient updates so far
string[] names          # metric names, e.g. "train/success", "p2p/beta_t", "p2p/maturity", "p2p/gate_mean"
float64[] values        # one value per name
