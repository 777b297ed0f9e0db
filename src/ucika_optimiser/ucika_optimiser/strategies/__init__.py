"""The search strategies, free of ROS, each in its file, over the ask/tell interface of base.py."""
