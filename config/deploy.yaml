# `ros2 run pripg_deploy_node go2 --ros-args --params-file config/deploy.yaml`: every parameter of
# the deploy node (pripg_deploy_node/go2_node.py, PARAMS) with its default; `ros2 param describe
# /pripg_go2_deploy <name>` explains each one. Set `policy` (a pripg-policy-v1 file, e.g.
# runs/<run>/checkpoints/policy_best.pt) before use. A parameter overrides the flag of the same
# name; all are read at start-up (read-only).
/**/pripg_go2_deploy:
  ros__parameters:
    policy: ""                    # required
    arena: ""                     # arena file; empty: the one the policy was trained in
    # goal: [0.0, 2.8]            # unset: the arena's goal
    strict_arena: false           # an arena/goal/geofence other than the policy's: error, not warning
    pose_source: pose_stamped     # pose_stamped | mocap4r2 (RigidBodies on rigid_bodies)
    rigid_body: ""                # mocap4r2: the robot's rigid_body_name (OptiTrack id, e.g. "1")
    pose_topic: /vrpn_mocap/go2/pose
    pose_frame: ""                # accept only this header.frame_id (empty: any)
    up_axis: z                    # z | y (Motive's default)
    calibration: ""               # file of `calibrate`; replaces origin and yaw_offset
    origin: [0.0, 0.0]
    yaw_offset: 0.0
    rate: 50.0
    trigger: auto                 # auto | timer | pose
    output: sport                 # sport | twist
    command_topic: ""             # empty: /api/sport/request (sport) or cmd_vel (twist)
    dry_run: false
    # safety
    pose_timeout: 0.1
    max_jump: 0.25
    # geofence: [-2.2, 2.0, -2.0, 3.5]   # unset: the arena's walls
    goal_radius: 0.0              # 0: the arena's goal radius
    stop_ack_timeout: 3.5
    stop_guard: true
    hang_timeout: 0.3
    # command shaping
    max_vx: 0.7
    max_vy: 0.7
    max_wz: 0.6
    smoothing_tau: 0.2
    yaw_hold_gain: 1.5
    yaw_ref: 1.5707963267948966   # at this value: the arena's spawn yaw
    # the node
    status_period: 1.0
    viz_rate: 5.0                 # Hz of the live markers on /pripg/viz, 0: off
    executor: single              # single | events
    trace: false
    # realtime_priority is applied before the node exists: give it on the command line
    # (--realtime-priority N)
