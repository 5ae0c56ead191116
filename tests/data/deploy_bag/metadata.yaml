rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    deploy_args: '["--trigger", "pose", "--rate", "100", "--smoothing-tau", "0", "--pose-timeout",
      "1.0", "--trace"]'
    policy: pripg_deploy_node.demo_policy.write_demo_policy()
    standin_args: '["--backend", "kinematic", "--standing", "--x", "0.0", "--y", "1.6",
      "--pose-rate", "50"]'
  duration:
    nanoseconds: 9099338828
  files:
  - duration:
      nanoseconds: 9099338828
    message_count: 723
    path: deploy_bag.mcap
    starting_time:
      nanoseconds_since_epoch: 1797952775630976213
  message_count: 723
  relative_file_paths:
  - deploy_bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797952775630976213
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 441
    topic_metadata:
      name: /vrpn_mocap/go2/pose
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: best_effort
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 141
    topic_metadata:
      name: /api/sport/request
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 100000000
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: unitree_api/msg/Request
      type_description_hash: 
        RIHS01_60dda80d19538b06c8f79b77222b1b7642dd753b8439a6bd535ff0cba08c5378
  - message_count: 141
    topic_metadata:
      name: /pripg/deploy/trace
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  version: 9
