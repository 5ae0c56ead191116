"""pripg_bag: rosbag2 MCAP recording, replay and reading (rosbags)."""
