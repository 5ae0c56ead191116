# The CPU Table I protocol (results/cpu150k/): the CPU protocol (cpu.yaml) at half its length, so
# that its 15 runs fit in about 40 min on 2 cores. P2P-SAC on the MuJoCo Go2, 8 envs, 150k env
# steps; maturity schedule T_p = 40k, T_d = 20k (beta_0 = beta_f = 10), maturity from 60k;
# Accelerated SAC T_p = 40k, T_d = 20k. `train --config cpu150k` trains one of its runs, and
# `scripts/reproduce_results.py --protocol cpu150k` all of them: the same steps to both.
# Layout and precedence: see cpu.yaml.
total_steps: 150000
num_envs: 8
eval_every: 25000
eval_episodes: 16
torch_threads: 1          # the sim and planner nodes need the other core
sac:
  learning_starts: 2000
p2p:
  schedule:
    plateau_steps: 40000  # T_p
    anneal_steps: 20000   # T_d
accel:                    # Accelerated SAC on the same plateau, T_d / T_p = 0.5 as in the paper
  schedule:
    plateau_steps: 40000
    anneal_steps: 20000
reap: {}
task: {}

# scripts/reproduce_results.py --protocol cpu150k: these seeds, each Table I policy evaluated on
# table_episodes fresh spawns. `train` ignores this section.
reproduce:
  seeds: [0, 1, 2]
  table_episodes: 32
