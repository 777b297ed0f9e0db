"""ROS 2 node ``tail_driver``: the harmonic tail command, as the real tail motor takes it.

Publishes ``tail_command`` (ucika_msgs/TailCommand): theta2 = -A sin(2 pi f t)
with its first and second derivatives (eq. 1), stamped with the node's clock,
at ``publish_rate_hz``. With ``forward_position_controller`` set it also
publishes the angle as std_msgs/Float64MultiArray on
``forward_command_topic``, the ``~/commands`` input of a ros2_control
forward_position_controller, so a ros2_control hardware stack takes it
unchanged. ``~/start`` and ``~/stop`` (std_srvs/Trigger) start and stop it;
stopping sends one last command holding the current angle.

With ``lookahead_s`` > 0 each command goes out that long before its stamp
(the same TailCommand, the same stamps): a simulator buffers them by stamp
and applies each at its time, so a lock-stepped simulator on simulated time
steps through the buffered commands instead of waiting for a round trip
/clock -> tail_driver -> tail_command at every step.
"""

from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from ucika_msgs.msg import TailCommand

from ucika_sim.physics.design import DESCRIPTIONS, DESIGN_BOUNDS, TABLE1
from ucika_sim.physics.model import harmonic_tail
from ucika_sim.physics.model_options import MODEL_OPTION_BOUNDS
from .node_runner import NodeStartupError, events_executor, quiet_at_shutdown, run_node
from .parameters import StrictParameters, float_descriptor
from .stamp_grid import StampGrid
from .conversions import seconds_to_time

#: Reliable, so a lock-stepped simulator or a motor driver misses no command; deep enough for a
#: lookahead's worth of commands sent at once.
COMMAND_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: Longest lookahead: under the simulator's default max_command_age_s (0.5 s), past which a
#: command counts as stale, with room for the delivery.
MAX_LOOKAHEAD_S = 0.25


class TailDriverNode(StrictParameters, Node):
    """Publishes the harmonic tail command at a fixed rate."""

    def __init__(self):
        super().__init__("tail_driver")
        for name in ("amplitude_rad", "frequency_hz"):
            low, high = DESIGN_BOUNDS[name]
            self.declare(name, getattr(TABLE1, name), float_descriptor(DESCRIPTIONS[name], low, high))
        low, high = MODEL_OPTION_BOUNDS["tail_bias_rad"]
        self.declare(
            "tail_bias_rad",
            0.0,
            float_descriptor("tail bias theta0 [rad]: theta2 = theta0 - A sin(2 pi f t); a yawing body (the planar model) turns, > 0 clockwise", low, high),
        )
        self.declare("publish_rate_hz", 100.0, float_descriptor("command rate [Hz]", 1.0, 1000.0))
        self.declare("autostart", True, ParameterDescriptor(description="start commanding at once"))
        self.declare(
            "lookahead_s",
            0.0,
            ParameterDescriptor(
                description="send each command this long before its stamp, for a receiver that buffers commands by stamp "
                "(the simulator); 0 = at its stamp [s]",
                floating_point_range=[FloatingPointRange(from_value=0.0, to_value=MAX_LOOKAHEAD_S, step=0.0)],
                read_only=True,
            ),
        )
        self.declare(
            "forward_position_controller",
            False,
            ParameterDescriptor(description="also publish the angle as Float64MultiArray for a ros2_control forward_position_controller"),
        )
        self.declare(
            "forward_command_topic",
            "/forward_position_controller/commands",
            ParameterDescriptor(description="topic of the forward_position_controller's ~/commands input", read_only=True),
        )
        self.lookahead_s = self.get_parameter("lookahead_s").value
        if self.lookahead_s > 0 and self.get_parameter("forward_position_controller").value:
            raise NodeStartupError(
                self.get_name(),
                "lookahead_s > 0 needs forward_position_controller:=false: a forward_position_controller applies each command as it arrives",
            )
        self.amplitude_rad = self.get_parameter("amplitude_rad").value
        self.tail_bias_rad = self.get_parameter("tail_bias_rad").value
        self.omega_rad_s = 2 * math.pi * self.get_parameter("frequency_hz").value
        self.phase_origin_s = 0.0  # t0 of theta2 = -A sin(omega (t - t0))
        self.running = False
        # Lock-stepped, the simulator runs through the commands sent ahead while this node is not
        # scheduled: waking up lookahead_s behind is waiting, not a stall to skip commands over.
        self.command_grid = StampGrid(max_lag_s=0.1 + self.lookahead_s)  # stamps of the commands

        self.command_pub = self.create_publisher(TailCommand, "tail_command", COMMAND_QOS)
        self.forward_pub = None
        if self.get_parameter("forward_position_controller").value:
            self.forward_pub = self.create_publisher(
                Float64MultiArray, self.get_parameter("forward_command_topic").value, COMMAND_QOS
            )
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.timer = self._command_timer(self.get_parameter("publish_rate_hz").value)
        if self.get_parameter("autostart").value:
            self.start()

    def _command_timer(self, rate_hz: float):
        return self.create_timer(1.0 / rate_hz, quiet_at_shutdown(self, self._tick))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def start(self):
        self.phase_origin_s = self._now()
        self.command_grid.restart(self.phase_origin_s)
        self.running = True
        self.get_logger().info(
            f"commanding theta2 = {self.tail_bias_rad:.4f} - {self.amplitude_rad:.4f} sin(2 pi {self.omega_rad_s / (2 * math.pi):.4f} t) "
            f"at {self.get_parameter('publish_rate_hz').value:g} Hz"
        )
        self._tick()

    def _on_start(self, request, response):
        if self.running:
            response.success, response.message = False, "already running"
        else:
            self.start()
            response.success, response.message = True, "started"
        return response

    def _on_stop(self, request, response):
        if not self.running:
            response.success, response.message = False, "not running"
            return response
        now = self._now()
        if self.lookahead_s > 0 and self.command_grid.next_s is not None:
            now = max(now, self.command_grid.next_s)  # after the commands already sent ahead, or it would be out of order
        theta, _, _ = self._command(now)
        self.running = False
        self._publish(now, float(theta), 0.0, 0.0)  # hold where the tail is
        response.success, response.message = True, f"stopped, holding {theta:.4f} rad"
        self.get_logger().info(response.message)
        return response

    def _validate(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if isinstance(parameter.value, float) and not math.isfinite(parameter.value):
                return SetParametersResult(successful=False, reason=f"{parameter.name} = {parameter.value} is invalid: must be finite")
        return SetParametersResult(successful=True)

    def _apply(self, parameters):
        for parameter in parameters:
            if parameter.name == "amplitude_rad":
                self.amplitude_rad = parameter.value
            elif parameter.name == "tail_bias_rad":
                self.tail_bias_rad = parameter.value
            elif parameter.name == "frequency_hz":
                # Keep the phase continuous across a frequency change, from the first command not yet sent.
                now = self._now()
                if self.lookahead_s > 0 and self.running and self.command_grid.next_s is not None:
                    now = max(now, self.command_grid.next_s)
                phase = self.omega_rad_s * (now - self.phase_origin_s)
                self.omega_rad_s = 2 * math.pi * parameter.value
                self.phase_origin_s = now - phase / self.omega_rad_s
            elif parameter.name == "publish_rate_hz":
                self.command_grid.restart()
                self.destroy_timer(self.timer)
                self.timer = self._command_timer(parameter.value)

    def _tick(self):
        """Publish every command of the fixed-rate grid that is due.

        A tick that fires late (a busy machine) sends the commands it missed,
        each stamped with its own time, instead of skipping them; after a
        stall of more than 0.1 s the grid restarts at now.
        """
        if not self.running:
            return
        now = self._now()
        period = 1.0 / self.get_parameter("publish_rate_hz").value
        for stamp in self.command_grid.due(now + self.lookahead_s, period):
            theta, dtheta, ddtheta = self._command(stamp)
            self._publish(stamp, float(theta), float(dtheta), float(ddtheta))

    def _command(self, stamp_s: float):
        """(theta2, dtheta2, ddtheta2) commanded for ``stamp_s``: the harmonic about the bias."""
        theta, dtheta, ddtheta = harmonic_tail(stamp_s - self.phase_origin_s, self.amplitude_rad, self.omega_rad_s)
        return theta + self.tail_bias_rad, dtheta, ddtheta

    def _publish(self, now_s, theta, dtheta, ddtheta):
        msg = TailCommand(angle_rad=theta, velocity_rad_s=dtheta, acceleration_rad_s2=ddtheta)
        msg.header.stamp = seconds_to_time(now_s)
        msg.header.frame_id = "tail_joint"
        self.command_pub.publish(msg)
        if self.forward_pub is not None:
            self.forward_pub.publish(Float64MultiArray(data=[theta]))


def main(args=None):
    # rclpy's C++ events executor: a command per simulated step on simulated time costs a
    # fraction of the Python executor's wait per /clock message.
    return run_node(TailDriverNode, args, make_executor=events_executor)


if __name__ == "__main__":
    main()
