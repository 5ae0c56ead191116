# `ros2 run pripg_sim_node go2_standin --ros-args --params-file config/go2_standin.yaml`: the
# simulated Go2 behind the sport interface, with an OptiTrack-like pose stream (for deployment
# tests without the robot); every parameter with its default (`ros2 param describe /go2_standin
# <name>`). A parameter overrides the flag of the same name; all are read at start-up.
/**/go2_standin:
  ros__parameters:
    backend: mujoco               # mujoco | kinematic
    x: 0.0
    y: -1.2
    yaw: 1.5707963267948966
    empty_arena: false            # true: no cylinders or walls
    arena: ""                     # arena file; empty: the paper's
    pose_source: pose_stamped     # pose_stamped | mocap4r2 (RigidBodies on rigid_bodies, frame map)
    rigid_body: "1"               # mocap4r2: the robot's rigid_body_name
    mocap_frame: [0.0, 0.0, 0.0]  # ROT_DEG X Y of the mocap frame in the arena
    pose_topic: /vrpn_mocap/go2/pose
    pose_rate: 120.0
    frame_id: world
    up_axis: z                    # z | y (Motive's default)
    noise: 0.0
    dropout: 0.0
    move_timeout: 1.0             # the last Move is held this long (s)
    seed: 0
    standing: false               # true: start balanced (mode 1); false: lying damp (mode 7)
    state_topic: /sportmodestate
    state_rate: 100.0
    damp_after: 0.0               # go limp this long after the first Move (s), 0: never
