"""Names and QoS of the topics that draw the fish, shared by the simulator and the bags that record it.

``/tf`` and ``/tf_static`` are global, as tf2 has them; ``robot_description``
and ``markers`` are relative, in the simulator's namespace like its other
topics. Part of the ROS shell (rclpy QoS profiles only).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
DESCRIPTION_TOPIC = "robot_description"
MARKERS_TOPIC = "markers"

#: /tf as tf2's TransformBroadcaster offers it (DynamicBroadcasterQoS).
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: /tf_static and robot_description: latched, so a subscriber that comes later still gets the last one
#: (tf2's StaticBroadcasterQoS, robot_state_publisher's robot_description).
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Markers: the latest drawing is what matters.
MARKER_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
