"""pripg_ros: the rclpy glue every PriPG-RL node shares (QoS profiles, batch codecs, the run helper, parameter descriptors)."""
