"""pripg_cli: the pip route's `ros2` command (ros2cli is not on PyPI).

main.py dispatches `ros2 run|pkg|topic|node|param|bag`; each graph command is one short-lived
hidden node (/_ros2cli_<pid>) that discovers the graph itself, since there is no ros2 daemon
(graph.py). A real ROS 2 install uses its own ros2cli instead.
"""
