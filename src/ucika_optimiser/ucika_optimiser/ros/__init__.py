"""The optimiser's ROS shell: its node, the message records of a run, and the live replay."""
