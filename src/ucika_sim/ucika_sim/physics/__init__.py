"""The physics core, free of ROS: the models, the design and its bounds, episodes, the batch and
reference integrators, metrics, the live simulation and the analysis of swims."""
