"""pripg_planner_node: see README.md."""
