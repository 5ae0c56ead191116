"""pripg_sim_node: see README.md."""
