# `ros2 run pripg_planner_node reap --ros-args --params-file config/reap.yaml`: every parameter of
# the REAP planner node with its default (`ros2 param describe /pripg_reap <name>` explains each
# one). The node key matches a planner in any namespace. A parameter overrides the flag of the same
# name (max_iterations is --iterations). Read-only but for the budget (max_iterations, t_cpu) and
# state_timeout, which `ros2 param set` changes while the node runs.
/**/pripg_reap:
  ros__parameters:
    # the node (its flags)
    state_timeout: 0.05      # s a plan request waits for its step's state before h = 0
    stats_period: 10.0       # s between compute-time log lines, 0: off
    viz_rate: 5.0            # Hz of the live markers, 0: off
    executor: events         # events | single (rclpy executor)
    # ReapConfig (pripg_planner_node/config.py; paper Sections II-C, II-D, III)
    # model and cost
    dt: 0.02
    horizon: 15
    q_weight: 1.0
    r_weight: 0.5
    terminal_weight: dare    # dare | q
    # tightened sets
    u_max: 0.5
    obstacle_margin: 0.15
    # obstacle_inflation: 0.30   # not set: obstacle radius + robot radius + obstacle_margin
    # wall_margin: 0.35          # not set: robot radius + obstacle_margin
    tie_break_angle: 0.35
    tie_break_cone: 0.35
    tie_break_blocked_cone: 1.5707963267948966
    tie_break_blocked_angle: 1.0
    # barrier and flow
    beta: 100.0
    omega: 100000.0
    zeta: 1.0
    zeta_dual: 1.0
    dual_predictor: true
    dual_growth_max: 3.0
    lambda_init: 0.01
    lambda_min: 1.0e-06
    lambda_max: 1000000.0
    fraction_to_boundary: 0.99
    armijo: 0.0001
    backtrack: 0.5
    max_backtracks: 12
    warm_start_duals: true
    # budget
    max_iterations: 10
    # t_cpu: 0.005               # not set: iterations only
    tol: 1.0e-10
    # kernel: auto               # left out: $PRIPG_REAP_KERNEL where set, else auto
    # recovery and lag compensation
    recovery: relax_push     # relax_push | push_out | relax | none
    recovery_slack: 0.001
    recovery_gain: 6.0
    lag_lookahead: 0.2
    lag_smoothing: 0.3
    lag_jump: 0.1
    unsafe_action: push_out  # push_out | zero
