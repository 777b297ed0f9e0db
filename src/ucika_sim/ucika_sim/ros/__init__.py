"""The ROS 2 shell: the nodes (simulator, tail driver, recorder, Foxglove bridge) and what they
share (node start-up and shutdown, strict parameters, message conversions, recording, topics)."""
