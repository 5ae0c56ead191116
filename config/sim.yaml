# `ros2 run pripg_sim_node sim --ros-args --params-file config/sim.yaml`: every parameter of the
# sim node with its default (`ros2 param describe /pripg_sim <name>` explains each one). The node
# key matches a sim in any namespace. A parameter overrides the flag of the same name; all are
# read-only (the envs are built at start-up).
/**/pripg_sim:
  ros__parameters:
    # the node (its flags)
    backend: mujoco          # mujoco | kinematic
    num_envs: 8
    seed: 0
    tick: auto               # auto | compiled | python (MuJoCo control tick)
    viz_rate: 5.0            # Hz of the live markers, 0: off
    executor: events         # events | single (rclpy executor)
    arena_file: ""           # arena file (config/arena_paper.yaml's layout), read before the arena.* below
    # the task, TaskConfig (pripg_core/task.py; paper Section VI-B)
    control_dt: 0.02
    step_cost: 1.0
    magnitude_cost: 0.02
    goal_reward: 100.0
    crash_reward: -200.0
    t_max: 8000
    fall_height: 0.1
    randomize_obstacles: false
    obstacle_jitter: 0.15
    yaw_hold_gain: 1.5
    yaw_rate_limit: 0.6
    # the arena, TaskConfig.arena (pripg_core/arena.py); obstacles: x0, y0, x1, y1, ...
    arena:
      x_min: -2.2
      x_max: 2.0
      y_min: -2.0
      y_max: 3.5
      obstacles: [0.0, 0.15, 0.0, 1.45, 1.3, 0.75, -1.3, 0.75, 1.3, -0.45, -1.3, -0.45]
      obstacle_radius: 0.23
      goal: [0.0, 2.8]
      goal_radius: 0.3
      robot_radius: 0.32
      spawn_y_max: 0.0
      spawn_clearance: 0.15
      spawn_yaw: 1.5707963267948966
      # not set unless given: cylinder_radii (one per cylinder; unset: obstacle_radius for all),
      # spawn_x_min, spawn_x_max, spawn_y_min (the spawn rectangle; unset: the walls)
