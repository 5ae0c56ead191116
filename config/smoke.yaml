# The smoke protocol: minutes, checks the whole pipeline (train, evaluate, tables, plots), not
# the learning. Layout and precedence: see cpu.yaml.
total_steps: 6000
num_envs: 8
eval_every: 3000
eval_episodes: 16
torch_threads: 1
sac:
  learning_starts: 2000
p2p:
  schedule:
    plateau_steps: 3000
    anneal_steps: 1000
accel:
  schedule:
    plateau_steps: 3000
    anneal_steps: 1500
reap: {}
task: {}

# scripts/reproduce_results.py --protocol smoke: one seed, 8 evaluation episodes per policy.
reproduce:
  seeds: [0]
  table_episodes: 8
