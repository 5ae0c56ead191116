rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    reap_args: '["--state-timeout", "5.0", "--stats-period", "0"]'
    sim_args: '["--backend", "kinematic", "--num-envs", "4", "--seed", "3"]'
  duration:
    nanoseconds: 4622817038
  files:
  - duration:
      nanoseconds: 4622817038
    message_count: 165
    path: rollout_bag.mcap
    starting_time:
      nanoseconds_since_epoch: 1797376362485528208
  message_count: 165
  relative_file_paths:
  - rollout_bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1797376362485528208
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 41
    topic_metadata:
      name: /pripg/action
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
      type: pripg_msgs/msg/ActionBatch
      type_description_hash: 
        RIHS01_22d7f659b72f7d4389fd9138abf4e2a98b7b2010787d5f9d909ce8551c729c9b
  - message_count: 41
    topic_metadata:
      name: /pripg/observation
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
      type: pripg_msgs/msg/ObservationBatch
      type_description_hash: 
        RIHS01_5163949defb9c85ae37216b6b2bea6ecbb70b81bd0c8a89df913213a997f3f00
  - message_count: 2
    topic_metadata:
      name: /pripg/privileged/arena
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 0
        durability: transient_local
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
      type: pripg_msgs/msg/ArenaGeometry
      type_description_hash: 
        RIHS01_a12433ce976fcf6c635f2ccaf9c12ca6ae524b7e4c72dede82117cd7e9af0a24
  - message_count: 41
    topic_metadata:
      name: /pripg/privileged/state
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
      type: pripg_msgs/msg/PrivilegedStateBatch
      type_description_hash: 
        RIHS01_ba5128d84aa1c7d9ad3fe67926917d48dd689f3b5f016120b922c832431e19e3
  - message_count: 40
    topic_metadata:
      name: /pripg/recorded/plan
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
      type: pripg_msgs/srv/Plan_Response
      type_description_hash: 
        RIHS01_4f89c8a62031d7856b0e5ce7ca78a10e18b70360a38c76031ddd720dad5a9134
  version: 9
