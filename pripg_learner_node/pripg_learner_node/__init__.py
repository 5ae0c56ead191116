"""pripg_learner_node: see README.md."""
