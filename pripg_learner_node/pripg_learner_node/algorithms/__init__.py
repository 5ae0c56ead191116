"""The algorithms, without ROS: SAC (the readable update), P2P-SAC, Accelerated SAC, PPO, the
maturity schedule, and fast/ (the same update, faster). No rclpy, no sim or planner package."""
