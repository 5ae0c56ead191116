"""pripg_core: the arena, frames, task, privileged-state record, topic contract and C build helper
shared by every PriPG-RL package. Imports no rclpy."""
