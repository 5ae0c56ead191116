# The CPU protocol: what `train` runs without --config (`make train`). P2P-SAC on the MuJoCo Go2,
# 8 envs, 300k env steps; maturity schedule T_p = 80k, T_d = 20k with the paper's
# beta_0 = beta_f = 10, so beta_t stays 10 and the annealing phase acts as 20k more plateau
# (M_t = 0: behaviour substitution, transitions to D_P, the anchor ungated); maturity from 100k
# (M_t = 1: the policy acts, transitions to D_O, the advantage gate on). About 5 min on the
# 2-core development CPU.
#
# A protocol file, like every run's config.json: RunConfig fields (pripg_learner_node/config.py)
# at the top, the planner's ReapConfig (pripg_planner_node/config.py) under reap:, the task's
# TaskConfig (pripg_core/task.py; its Arena under task.arena:) under task:. What a file leaves
# out keeps the dataclass default, the paper's value. Precedence: this file < train's flags <
# `--set KEY=VALUE` (e.g. --set sac.batch_size=128 --set task.arena.goal_radius=0.25).
total_steps: 300000
num_envs: 8
eval_every: 25000
eval_episodes: 16
torch_threads: 1          # the sim and planner nodes need the other core
sac:
  learning_starts: 2000
p2p:
  schedule:
    plateau_steps: 80000  # T_p
    anneal_steps: 20000   # T_d
accel:                    # Accelerated SAC on the same plateau, T_d / T_p = 0.5 as in the paper
  schedule:
    plateau_steps: 80000
    anneal_steps: 40000
reap: {}
task: {}

# scripts/reproduce_results.py --protocol cpu: Table I of this protocol as it stands (300k env
# steps per run). The CPU Table I committed in results/cpu150k/ is config/cpu150k.yaml's.
# `train` ignores this section.
reproduce:
  seeds: [0, 1, 2]
  table_episodes: 32
