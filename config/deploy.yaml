# `ros2 run pripg_deploy_node go2 --ros-args --params-file config/deploy.yaml`: every parameter of
# the deploy node with its default (pripg_deploy_node/config.py: NodeConfig, PoseConfig,
# SafetyConfig, CommandConfig; tests/test_deploy_config.py keeps this file equal to them);
# `ros2 param describe /pripg_go2_deploy <name>` explains each one. Set `policy` (a
# pripg-policy-v1 file, e.g. runs/<run>/checkpoints/policy_best.pt) before use. A parameter
# overrides the flag of the same name; all are read at start-up (read-only).
/**/pripg_go2_deploy:
  ros__parameters:
    # the node
    policy: ""                    # required
    arena: ""                     # arena file; empty: the one the policy was trained in
    # goal: [0.0, 2.8]            # unset: the arena's goal
    # geofence: [-2.2, 2.0, -2.0, 3.5]   # unset: the arena's walls
    goal_radius: 0.0              # 0: the arena's goal radius
    strict_arena: false           # an arena/goal/geofence other than the policy's: error, not warning
    pose_source: pose_stamped     # pose_stamped | mocap4r2 (RigidBodies on rigid_bodies)
    rigid_body: ""                # mocap4r2: the robot's rigid_body_name (OptiTrack id, e.g. "1")
    calibration: ""               # file of `calibrate`; replaces origin and yaw_offset
    pose_topic: /vrpn_mocap/go2/pose
    rate: 50.0
    trigger: auto                 # auto | timer | pose
    output: sport                 # sport | twist
    command_topic: ""             # empty: /api/sport/request (sport) or cmd_vel (twist)
    state_topic: /sportmodestate  # empty: no robot state (Move then wants an answer)
    dry_run: false
    autostart: true               # false: wait for `ros2 lifecycle set /pripg_go2_deploy ...`
    stand_up: false               # true: StandUp, BalanceStand on activation
    allow_other_publishers: false
    request_timeout: 5.0
    state_timeout: 0.2
    refusal_timeout: 0.2
    status_period: 1.0
    stop_ack_timeout: 3.5
    stop_guard: true
    hang_timeout: 0.3
    executor: single              # single | events
    realtime_priority: 0          # applied before the node exists: give it on the command line
    viz_rate: 5.0                 # Hz of the live markers on /pripg/viz, 0: off
    trace: false
    # the mocap pose
    up_axis: z                    # z | y (Motive's default)
    origin: [0.0, 0.0]
    yaw_offset: 0.0
    # safety
    pose_timeout: 0.1
    max_jump: 0.25
    max_speed: 1.0
    max_gap: 0.5
    pose_frame: ""                # accept only this header.frame_id (empty: any)
    # command shaping (the Go2's sport ranges: |vx| <= 2.5, |vy| <= 1.0, |wz| <= 4.0)
    max_vx: 0.7
    max_vy: 0.7
    max_wz: 0.6
    smoothing_tau: 0.2
    yaw_hold_gain: 1.5
    yaw_ref: 1.5707963267948966   # at this value: the arena's spawn yaw
    heading_compensation: true
