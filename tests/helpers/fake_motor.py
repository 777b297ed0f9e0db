"""Test helper process: plays a real tail motor's driver, publishing its encoder
as sensor_msgs/JointState (position and velocity of one joint) at 100 Hz.

Usage: python fake_motor.py TOPIC JOINT AMPLITUDE_RAD FREQUENCY_HZ
The joint follows theta2 = -A sin(2 pi f t) from the moment it starts.
Runs until SIGINT/SIGTERM, then exits 0.
"""
import math
import sys

from rclpy.node import Node
from ucika_sim.ros.node_runner import run_node
from sensor_msgs.msg import JointState


class FakeMotor(Node):

    def __init__(self, topic, joint, amplitude, frequency):
        super().__init__('fake_tail_motor')
        self._pub = self.create_publisher(JointState, topic, 10)
        self._joint, self._amplitude, self._omega = joint, amplitude, 2 * math.pi * frequency
        self._start = self.get_clock().now()
        self.create_timer(0.01, self._publish)

    def _publish(self):
        now = self.get_clock().now()
        t = (now - self._start).nanoseconds * 1e-9
        msg = JointState(name=[self._joint])
        msg.header.stamp = now.to_msg()
        msg.position = [-self._amplitude * math.sin(self._omega * t)]
        msg.velocity = [-self._amplitude * self._omega * math.cos(self._omega * t)]
        self._pub.publish(msg)


def main():
    topic, joint, amplitude, frequency = sys.argv[1:5]
    run_node(lambda: FakeMotor(topic, joint, float(amplitude), float(frequency)))


if __name__ == '__main__':
    main()
