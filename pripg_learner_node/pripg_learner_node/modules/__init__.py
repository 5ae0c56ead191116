"""The networks and the deployable policy file: all the deploy node needs of the learner."""
