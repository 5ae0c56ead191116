"""pripg_deploy_node: see README.md."""
