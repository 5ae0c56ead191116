# The paper's protocol (Section VI-B/C): 5M env steps, the length of Fig. 2's curves (its text
# reads the 1M point, Table I is the best checkpoint); P2P-SAC with T_p = 1e5, T_d = 0,
# beta_0 = beta_f = 10; Accelerated SAC with T_p = 1e5, T_d = 5e4; 8 envs. One gradient step per
# vector step of the 8 envs (sac.gradient_steps = 1): 5M env steps are 625k updates.
# `train --paper` is `train --config paper.yaml`. Layout and precedence: see cpu.yaml.
total_steps: 5000000
num_envs: 8
eval_every: 50000
eval_episodes: 10
torch_threads: 1          # the sim and planner nodes need the other core
sac:
  learning_starts: 5000
p2p:
  schedule:
    plateau_steps: 100000  # T_p
    anneal_steps: 0        # T_d
    beta_0: 10.0
    beta_f: 10.0
accel:
  schedule:
    plateau_steps: 100000
    anneal_steps: 50000
    beta_0: 10.0
    beta_f: 0.0
reap: {}
task: {}

# scripts/reproduce_results.py --protocol paper: 5 seeds, 100 evaluation episodes per policy;
# Table I also reports the periodic evaluation at 1M (the text's "100 % after 1M steps") and the
# last one. A run finished at fewer steps (the 1M protocol before) is continued to total_steps.
reproduce:
  seeds: [0, 1, 2, 3, 4]
  table_episodes: 100
  report_steps: [1000000]
