"""The learner's ROS side: the vector env over topics, sim states, the graph launcher, CPU pinning."""
