"""Test helper process: publishes a fixed TailCommand on a topic at 20 Hz.

Usage: python tail_command_talker.py TOPIC ANGLE VELOCITY ACCELERATION
Runs until SIGINT/SIGTERM, then exits 0.
"""
import sys

from rclpy.node import Node
from ucika_sim.ros.node_runner import run_node
from ucika_msgs.msg import TailCommand


class Talker(Node):

    def __init__(self, topic, angle, velocity, acceleration):
        super().__init__('tail_command_talker')
        self._pub = self.create_publisher(TailCommand, topic, 10)
        self._values = (angle, velocity, acceleration)
        self.create_timer(0.05, self._publish)

    def _publish(self):
        msg = TailCommand()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = 'tail_joint'
        msg.angle_rad, msg.velocity_rad_s, msg.acceleration_rad_s2 = self._values
        self._pub.publish(msg)


def main():
    topic, *values = sys.argv[1:5]
    run_node(lambda: Talker(topic, *map(float, values)))


if __name__ == '__main__':
    main()
