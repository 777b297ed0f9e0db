"""ROS 2 node ``simulator``: the live UC-Ika 1 and its episode services.

Live: the canonical model (:mod:`ucika_sim.physics.live`) integrated at a fixed
physics rate, driven by the latest tail command (``tail_command``,
ucika_msgs/TailCommand) or by a measured joint state (``measured_joint_states``,
sensor_msgs/JointState, the real motor's encoder), publishing the body state
at a fixed rate. On real time, or on simulated time (it then publishes
``/clock``) at a set real-time factor or as fast as possible.

Episodes: ``run_episode`` and ``run_episode_batch`` integrate whole episodes
faster than real time with the batch evaluator (a 30 s episode in about a
millisecond), on a small pool of worker threads of the node: the executor's
one thread keeps running the live loop while a batch integrates.

Every model constant is a ROS parameter with a descriptor; a change is
validated as a whole (bounds, span > chord) before it is taken.
"""

from __future__ import annotations

import collections
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from tf2_msgs.msg import TFMessage
from ucika_msgs.msg import MotorState, TailCommand
from ucika_msgs.srv import RunEpisode, RunEpisodeBatch
from visualization_msgs.msg import MarkerArray

from ucika_sim.physics.design import DESIGN_FIELDS, Design, FixedConstants
from ucika_sim.physics.live import DUE_TOLERANCE_S, DivergedError, LiveSimulation, TailInput, TailLimits, tail_at
from ucika_sim.physics.model_options import ModelOptions
from ucika_sim.physics.warm_up import warm_kernels
from ucika_sim.visual.fish_geometry import FishGeometry, fin_trailing_edge_xy
from ucika_sim.visual.markers import MARKER_LIFETIME_S, FishMarkers, MovingTransforms, static_transforms, trail_point
from ucika_sim.visual.urdf import LinkNames, robot_urdf

from . import conversions as conv
from . import visual_topics as vt
from .node_runner import NodeStartupError, run_node
from .parameters import StrictParameters
from .episode_services import EpisodeServices
from .simulator_parameters import CONSTANT_FIELDS, MOTOR_PARAMETERS, OPTION_FIELDS, declare_simulator_parameters, motor_from_parameters
from .stamp_grid import StampGrid

#: A rejected tail sample is logged at most this often per rule that refused it [s, wall].
REJECTION_LOG_INTERVAL_S = 1.0
#: Lock-stepped, the current /clock is published again after this long without a tail sample [s, wall].
LOCKSTEP_CLOCK_REPEAT_S = 0.05
#: State topics: reliable, a short queue; subscribers that fall behind want the latest state.
STATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Samples per second of the fin tip's trail: about 17 a cycle of the fastest tail in the bounds
#: is smooth enough to draw, and keeps a marker message small whatever the publish rate.
TRAIL_SAMPLE_RATE_HZ = 25.0
#: Tail commands: reliable so that no command of a lock-stepped run is lost, and deep enough for
#: a stream sent ahead of its stamps (tail_driver's lookahead_s) arriving in a burst.
COMMAND_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: /clock as rclpy's time source subscribes to it (best effort, depth 1) accepts a reliable publisher.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)

def _marker_lifetime_s(marker_rate_hz: float) -> float:
    """Three marker periods, at least MARKER_LIFETIME_S: a late message never lets the fish blink out."""
    return max(MARKER_LIFETIME_S, 3.0 / marker_rate_hz) if marker_rate_hz > 0 else MARKER_LIFETIME_S


class SimulatorNode(EpisodeServices, StrictParameters, Node):
    """The simulated UC-Ika 1: live state topics, tail input, episode services."""

    def __init__(self, **kwargs):
        super().__init__("simulator", **kwargs)
        declare_simulator_parameters(self)
        self.tail_source = self.get_parameter("tail_source").value
        try:
            self.design, self.constants, self.options, self.motor = self._candidate([])
            self._check_speed_limit([])
        except ValueError as error:  # DesignError included
            raise NodeStartupError(self.get_name(), str(error)) from None
        self.clock_mode = self.get_parameter("clock_mode").value
        self.simulated = self.clock_mode == "simulated"
        self.paused = self.get_parameter("start_paused").value
        self._lockstep_waiting_since = None
        self.current_tail = None  # the tail sample the last advance used
        self.publish_grid = StampGrid(max_lag_s=1.0)  # real-time publishing stamps

        start = 0.0 if self.simulated else self._ros_now()
        self.sim = LiveSimulation(
            self.design,
            self.constants,
            physics_rate_hz=self.get_parameter("physics_rate_hz").value,
            initial_speed_mps=self.get_parameter("initial_speed_mps").value,
            start_time_s=start,
            options=self._live_options(),
            motor=self.motor,
            max_body_speed_mps=self.get_parameter("max_body_speed_mps").value,
        )
        self.body_faults = 0  # diverged or non-finite live states, since start
        self._faults_reported = 0  # body_faults at the last diagnostics message
        self._last_fault = ""
        self._rejection_logged_at: dict[str, float] = {}  # rule -> time.monotonic() of its last warning
        self.tail_input = TailInput(timeout_s=self.get_parameter("command_timeout_s").value, limits=self._tail_limits())
        self._warm_up()
        self._start_episode_pool()

        # A deeper history lets a reliable subscriber that falls behind (a recorder) catch up losslessly.
        depth = self.get_parameter("publisher_depth").value
        state_qos = QoSProfile(depth=max(depth, STATE_QOS.depth), reliability=STATE_QOS.reliability)
        clock_qos = QoSProfile(depth=max(depth, CLOCK_QOS.depth), reliability=CLOCK_QOS.reliability)
        self.pose_pub = self.create_publisher(PoseStamped, "pose", state_qos)
        self.twist_pub = self.create_publisher(TwistStamped, "twist", state_qos)
        self.odom_pub = self.create_publisher(Odometry, "odom", state_qos)
        self.wrench_pub = self.create_publisher(WrenchStamped, "fin_wrench", state_qos)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.clock_pub = self.create_publisher(ClockMsg, "/clock", clock_qos) if self.simulated else None
        if self.tail_source == "command":
            # The simulator reports the tail joint as a real encoder would.
            self.joint_pub = self.create_publisher(JointState, "joint_states", state_qos)
            self.tail_sub = self.create_subscription(TailCommand, "tail_command", self._on_tail_command, COMMAND_QOS)
        else:
            # The motor driver publishes the joint state; the simulator only listens.
            self.joint_pub = None
            self.tail_sub = self.create_subscription(JointState, "measured_joint_states", self._on_joint_state, COMMAND_QOS)
        self._state_qos = state_qos
        self.motor_pub = None
        self._update_motor_publisher()

        # The fish for RViz and Foxglove: its TF tree, its URDF and markers.
        self.tf_pub = self.create_publisher(TFMessage, vt.TF_TOPIC, vt.TF_QOS)
        self.tf_static_pub = self.create_publisher(TFMessage, vt.TF_STATIC_TOPIC, vt.LATCHED_QOS)
        self.description_pub = self.create_publisher(String, vt.DESCRIPTION_TOPIC, vt.LATCHED_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, vt.MARKERS_TOPIC, vt.MARKER_QOS)
        self._visuals_key = None
        self.trail = collections.deque()  # (t, Point) of the fin tip, in odom
        self._next_marker_s = -math.inf
        self._make_visuals()

        self.create_service(SetBool, "pause", self._on_pause)
        self.create_service(Trigger, "reset", self._on_reset)
        # The episode callbacks are coroutines that await a worker thread. A
        # callback group holds while its callback is suspended, so in the
        # node's default (mutually exclusive) group a running batch would
        # still keep the live timer out; a reentrant group of their own lets
        # the timer, the other services and further episode requests run.
        episodes = ReentrantCallbackGroup()
        self.create_service(RunEpisode, "run_episode", self._on_run_episode, callback_group=episodes)
        self.create_service(RunEpisodeBatch, "run_episode_batch", self._on_run_episode_batch, callback_group=episodes)

        self._make_state_messages()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.loop_timer = None
        self._make_loop_timer()
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady_clock)
        rate = self.get_parameter("publish_rate_hz").value
        self.get_logger().info(
            f"simulating UC-Ika 1 ({self.options.family} model, "
            f"{self._live_options().tail_model} tail) on {self.clock_mode.replace('_', ' ')} at {rate:g} Hz, tail from "
            f"{'tail_command' if self.tail_source == 'command' else 'measured_joint_states'}"
        )

    def _live_options(self) -> ModelOptions:
        """The live model: a measured joint (a real motor) drives the fin itself, bypassing the motor model."""
        if self.tail_source == "joint_state" and self.options.motor:
            return self.options.replace(tail_model="kinematic")
        return self.options

    def _warm_up(self):
        """Compile (or load from numba's cache) every kernel now, not inside the first call."""
        self.get_logger().info(f"numerical kernels ready in {warm_kernels(self.design, self.constants):.1f} s")

    def destroy_node(self):
        # Queued requests are dropped; a running one finishes (it is bounded
        # by max_batch_episode_seconds), so no worker outlives the node.
        self._episode_pool.shutdown(wait=True, cancel_futures=True)
        return super().destroy_node()

    # -- parameters -----------------------------------------------------
    def _candidate(self, parameters):
        """Design, constants, model options and motor with ``parameters`` applied; ValueError names what is wrong."""
        names = DESIGN_FIELDS + CONSTANT_FIELDS + OPTION_FIELDS + MOTOR_PARAMETERS
        values = {name: self.get_parameter(name).value for name in names}
        values.update({p.name: p.value for p in parameters if p.name in values})
        return (
            Design(**{name: values[name] for name in DESIGN_FIELDS}),
            FixedConstants(**{name: values[name] for name in CONSTANT_FIELDS}),
            ModelOptions(**{name: values[name] for name in OPTION_FIELDS}),
            motor_from_parameters(values),
        )

    def _check_speed_limit(self, parameters) -> None:
        """The divergence limit must leave room for the initial speed: a reset body would be diverged at once."""
        values = {name: self.get_parameter(name).value for name in ("max_body_speed_mps", "initial_speed_mps")}
        values.update({p.name: p.value for p in parameters if p.name in values})
        if abs(values["initial_speed_mps"]) >= values["max_body_speed_mps"]:
            raise ValueError(
                f"max_body_speed_mps = {values['max_body_speed_mps']:g} is invalid: "
                f"must exceed |initial_speed_mps| = {abs(values['initial_speed_mps']):g}"
            )

    def _validate_parameters(self, parameters) -> SetParametersResult:
        """Refuse a change that leaves the model invalid; the running simulation is untouched."""
        for parameter in parameters:
            value = parameter.value
            if isinstance(value, float) and not math.isfinite(value):
                return SetParametersResult(successful=False, reason=f"{parameter.name} = {value} is invalid: must be finite")
            if parameter.name == "clock_mode" and value not in ("real_time", "simulated"):
                return SetParametersResult(successful=False, reason=f"clock_mode = {value!r}: choose real_time or simulated")
            if parameter.name == "tail_source" and value not in ("command", "joint_state"):
                return SetParametersResult(successful=False, reason=f"tail_source = {value!r}: choose command or joint_state")
        try:
            self._candidate(parameters)
            self._check_speed_limit(parameters)
        except ValueError as error:  # DesignError included
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        names = {p.name for p in parameters}
        if names & set(DESIGN_FIELDS + CONSTANT_FIELDS + OPTION_FIELDS + MOTOR_PARAMETERS):
            self.design, self.constants, self.options, self.motor = self._candidate([])
            self.sim.set_model(self.design, self.constants, self._live_options(), self.motor)
            self._update_motor_publisher()
            self.get_logger().info(f"model parameters changed: {', '.join(sorted(names))}")
        if names & {"command_timeout_s", "max_command_age_s", "max_tail_angle_rad", "max_tail_velocity_rad_s", "max_tail_acceleration_rad_s2"}:
            self.tail_input.timeout_s = self.get_parameter("command_timeout_s").value
            self.tail_input.limits = self._tail_limits()
        if "physics_rate_hz" in names:
            self.sim.physics_rate_hz = self.get_parameter("physics_rate_hz").value
        if "max_body_speed_mps" in names:
            self.sim.max_body_speed_mps = self.get_parameter("max_body_speed_mps").value
        if "initial_speed_mps" in names:
            self.sim.initial_speed_mps = self.get_parameter("initial_speed_mps").value
        if names & {"publish_rate_hz", "real_time_factor", "lockstep", "lockstep_timeout_s"}:
            self.publish_grid.restart()
            self._make_loop_timer()
        if names & {"odom_frame", "base_frame", "tail_joint_name"}:
            self._make_state_messages()
        if names & set(DESIGN_FIELDS + CONSTANT_FIELDS + OPTION_FIELDS + ("odom_frame", "base_frame", "tail_joint_name", "publish_tf")):
            self._make_visuals(force="publish_tf" in names or bool(names & {"odom_frame", "base_frame", "tail_joint_name"}))
        if "marker_rate_hz" in names:
            self._next_marker_s = -math.inf
            self._build_markers()

    def _update_motor_publisher(self) -> None:
        """motor_state (what a real motor driver reports) is offered while the tail is motor-driven and
        simulated, and withdrawn otherwise: a topic that never carries a message misleads a user."""
        wanted = self.tail_source == "command" and self.options.motor
        if wanted and self.motor_pub is None:
            self.motor_pub = self.create_publisher(MotorState, "motor_state", self._state_qos)
        elif not wanted and self.motor_pub is not None:
            self.destroy_publisher(self.motor_pub)
            self.motor_pub = None

    def _tail_limits(self) -> TailLimits:
        return TailLimits(
            max_angle_rad=self.get_parameter("max_tail_angle_rad").value,
            max_velocity_rad_s=self.get_parameter("max_tail_velocity_rad_s").value,
            max_acceleration_rad_s2=self.get_parameter("max_tail_acceleration_rad_s2").value,
            max_age_s=self.get_parameter("max_command_age_s").value,
        )

    # -- time ------------------------------------------------------------
    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _now(self) -> float:
        """The simulator's current time [s]: simulated time, or ROS time."""
        return self.sim.time_s if self.simulated else self._ros_now()

    def _make_loop_timer(self):
        if self.loop_timer is not None:
            self.destroy_timer(self.loop_timer)
        period = 1.0 / self.get_parameter("publish_rate_hz").value
        if self.simulated:
            factor = self.get_parameter("real_time_factor").value
            wall_period = period / factor if factor > 0 else 0.0
            if self._stepped_by_samples():
                # Each arriving sample steps the simulation (see _on_tail_command); the
                # timer only starts the run and ends a wait that timed out, instead of
                # polling flat out on a core the tail driver and a recorder need.
                wall_period = min(0.01, self.get_parameter("lockstep_timeout_s").value)
            self.loop_timer = self.create_timer(wall_period, self._simulated_tick, clock=self._steady_clock)
        else:
            self.loop_timer = self.create_timer(period, self._real_time_tick)

    # -- live loop -------------------------------------------------------
    def _real_time_tick(self):
        """Publish every state of the fixed-rate grid that is due.

        States are stamped on a regular grid of ROS time; a tick that fires
        late (a busy machine) publishes the grid points it missed instead of
        skipping them, so the rate holds and stamps stay evenly spaced.
        """
        now = self._ros_now()
        period = 1.0 / self.get_parameter("publish_rate_hz").value
        for stamp in self.publish_grid.due(now, period):
            if self.paused:
                self.sim.time_s = max(self.sim.time_s, stamp)  # the paused interval is not simulated
            else:
                self._advance(stamp)
            self._publish_state(stamp)

    def _simulated_tick(self):
        if self.paused:
            return
        period = 1.0 / self.get_parameter("publish_rate_hz").value
        if self.get_parameter("lockstep").value and not self._lockstep_ready():
            waiting = self._lockstep_waiting_since
            if waiting is not None and time.monotonic() - waiting > LOCKSTEP_CLOCK_REPEAT_S:
                # A tail that subscribed after this /clock went out would wait for it forever: say it again.
                self.clock_pub.publish(ClockMsg(clock=conv.seconds_to_time(self.sim.time_s)))
            return
        self._advance(self.sim.time_s + period)
        self.clock_pub.publish(ClockMsg(clock=conv.seconds_to_time(self.sim.time_s)))
        self._publish_state(self.sim.time_s)

    def _stepped_by_samples(self) -> bool:
        """Lock-stepped as fast as possible: the tail samples set the pace."""
        return self.simulated and self.get_parameter("lockstep").value and self.get_parameter("real_time_factor").value == 0.0

    def _lockstep_ready(self) -> bool:
        # A sample stamped at the current time or later has arrived (one sent ahead waits in the
        # tail input's buffer until its stamp): the step from now on is known.
        newest = self.tail_input.newest_stamp_s
        if newest is not None and newest >= self.sim.time_s - 1e-9:
            self._lockstep_waiting_since = None
            return True
        if newest is None and self.sim.time_s == 0.0 and not self.get_parameter("start_paused").value:
            # The run starts once the tail's publisher is up (a driver started after this node sends
            # its first sample before it has matched us, then waits for /clock to move, so the first
            # step goes without a sample); until then nothing moves, however long it takes. Started
            # paused, the caller starts the tail before resuming: the first step waits for its sample.
            self._lockstep_waiting_since = None
            if self.tail_sub.get_publisher_count() > 0:
                return True
            self.get_logger().info(f"lockstep: waiting for a publisher on {self.tail_sub.topic_name} to start", throttle_duration_sec=5.0)
            return False
        wall = time.monotonic()
        if self._lockstep_waiting_since is None:
            self._lockstep_waiting_since = wall
        if wall - self._lockstep_waiting_since < self.get_parameter("lockstep_timeout_s").value:
            return False
        self.get_logger().warn(
            f"lockstep: no tail sample for t = {self.sim.time_s:.3f} s within "
            f"{self.get_parameter('lockstep_timeout_s').value:g} s; advancing without it",
            throttle_duration_sec=5.0,
        )
        self._lockstep_waiting_since = None
        return True

    def _advance(self, until_s: float):
        """Integrate to ``until_s`` with the tail input (watchdog applied); a sample sent ahead
        takes over at its own stamp, not at the start of the next step."""
        pending = self.tail_input.pending
        while True:
            self.tail_input.take_due(self.sim.time_s)  # what is left waits for a stamp after now
            if not (pending and pending[0][0] < until_s - DUE_TOLERANCE_S):
                break
            self._advance_with_tail(float(pending[0][0]))
        self._advance_with_tail(until_s)

    def _advance_with_tail(self, until_s: float):
        tail, event = self.tail_input.tail(self.sim.time_s)
        if event == "waiting":
            # Not a fault: a driver started after the simulator, or not yet matched, has sent nothing yet.
            self.get_logger().info(
                f"waiting for the first tail sample on {self.tail_sub.topic_name}: the tail is held at 0 rad until one is due"
            )
        elif event == "stopped":
            self.get_logger().warn(
                f"no valid tail sample for more than {self.tail_input.timeout_s:g} s: "
                f"holding the tail still at {self.tail_input.held_angle_rad:.4f} rad"
            )
        elif event == "resumed":
            self.get_logger().info(f"following the tail samples on {self.tail_sub.topic_name}")
        self.current_tail = tail
        try:
            self.sim.advance_to(until_s, tail)
        except DivergedError as error:
            # A state the model cannot describe is a fault, never data: the
            # body restarts from its initial state, so what is published stays
            # physical, and /diagnostics reports ERROR.
            self.body_faults += 1
            self._last_fault = str(error)
            self.get_logger().error(f"{error}; resetting the body state (fault {self.body_faults})", throttle_duration_sec=1.0)
            self.sim.reset()
            self.sim.time_s = until_s

    def _take_sample(self, reason, kind: str):
        if reason is None:
            return
        # Throttled per rule, not per call site as rclpy's throttle is: a flood of one fault
        # must not hide the first sample refused by another rule.
        rule = (kind, self.tail_input.last_rejected_rule)
        now = time.monotonic()
        if now - self._rejection_logged_at.get(rule, -math.inf) >= REJECTION_LOG_INTERVAL_S:
            self._rejection_logged_at[rule] = now
            self.get_logger().warn(f"rejected {kind}: {reason}")

    def _on_tail_command(self, msg: TailCommand):
        reason = self.tail_input.check_frame_id(msg.header.frame_id)
        if reason is not None:
            self._take_sample(reason, "tail command")
            return
        now = self._now()
        if not self.paused:
            # Integrate up to now with the previous command before switching.
            self._advance(now)
        reason = self.tail_input.offer(
            conv.time_to_seconds(msg.header.stamp), msg.angle_rad, msg.velocity_rad_s, msg.acceleration_rad_s2, now
        )
        self._take_sample(reason, "tail command")
        if self._stepped_by_samples():
            self._simulated_tick()

    def _on_joint_state(self, msg: JointState):
        reason = self.tail_input.check_frame_id(msg.header.frame_id)
        if reason is not None:
            self._take_sample(reason, "joint state")
            return
        name = self.get_parameter("tail_joint_name").value
        if name not in msg.name:
            self._take_sample(f"no joint named {name!r} in {list(msg.name)}", "joint state")
            return
        index = list(msg.name).index(name)
        if index >= len(msg.position):
            self._take_sample(f"joint state has no position for {name!r}", "joint state")
            return
        velocity = msg.velocity[index] if index < len(msg.velocity) else None
        now = self._now()
        if not self.paused:
            self._advance(now)
        reason = self.tail_input.offer_measurement(conv.time_to_seconds(msg.header.stamp), msg.position[index], velocity, now)
        self._take_sample(reason, "joint state")
        if self._stepped_by_samples():
            self._simulated_tick()

    def _make_state_messages(self):
        """The state messages, built once and updated in place each tick (building an
        Odometry with its covariances costs more than the whole physics step)."""
        odom_frame = self.get_parameter("odom_frame").value
        base_frame = self.get_parameter("base_frame").value
        self.pose_msg = PoseStamped()
        self.pose_msg.header.frame_id = odom_frame
        # The body does not rotate in this model, so base_link axes stay parallel to odom's.
        self.twist_msg = TwistStamped()
        self.twist_msg.header.frame_id = base_frame
        self.odom_msg = Odometry(child_frame_id=base_frame)
        self.odom_msg.header.frame_id = odom_frame
        self.wrench_msg = WrenchStamped()
        self.wrench_msg.header.frame_id = base_frame
        self.joint_msg = JointState(name=[self.get_parameter("tail_joint_name").value])

    def _build_markers(self) -> None:
        """The fish's markers for the current geometry and frames, lasting three marker periods."""
        lifetime = _marker_lifetime_s(self.get_parameter("marker_rate_hz").value)
        self.fish_markers = FishMarkers(self.geometry, self.frames, self.options.fin_force_at_mid_chord, lifetime_s=lifetime)

    def _make_visuals(self, force: bool = False):
        """Geometry, frame names and TF messages of the current design; publishes the URDF and the
        static transform again when the drawn geometry changed (or ``force``: names or publish_tf did)."""
        geometry = FishGeometry.from_design(self.design, self.constants, self.options.peduncle_height_m)
        key = (geometry, self.options.fin_force_at_mid_chord)  # the latter places the force arrow
        if key == self._visuals_key and not force:
            return
        self._visuals_key = key
        self.geometry = geometry
        self.publish_tf = self.get_parameter("publish_tf").value
        self.frames = LinkNames(
            odom=self.get_parameter("odom_frame").value,
            base=self.get_parameter("base_frame").value,
            tail_joint=self.get_parameter("tail_joint_name").value,
        )
        self.moving_transforms = MovingTransforms(geometry, self.frames)
        self._build_markers()
        self.description_pub.publish(String(data=robot_urdf(geometry, self.frames)))
        if self.publish_tf:
            self.tf_static_pub.publish(static_transforms(geometry, self.frames, conv.seconds_to_time(self._now())))

    def _publish_visuals(self, now_s: float, stamp, x: float, y: float, theta: float, force_xy, heading: float = 0.0):
        """/tf every tick; markers at marker_rate_hz, with the fin tip's trail sampled at TRAIL_SAMPLE_RATE_HZ."""
        if self.publish_tf:
            self.tf_pub.publish(self.moving_transforms.update(stamp, x, y, theta, heading))
        rate = self.get_parameter("marker_rate_hz").value
        if rate <= 0:
            return
        trail_s = self.get_parameter("trail_duration_s").value
        trail = self.trail
        if trail_s > 0 and (not trail or now_s >= trail[-1][0] + 1.0 / TRAIL_SAMPLE_RATE_HZ - 1e-9):
            trail.append((now_s, trail_point(*fin_trailing_edge_xy(self.geometry, x, y, theta, heading))))
        while trail and (trail[0][0] < now_s - trail_s or trail[0][0] > now_s):  # too old, or time went back (a reset clock)
            trail.popleft()
        # Due on a grid of simulated/ROS time; a clock that jumped back starts the grid again.
        # (1e-9 s of slack: simulated time is a sum of steps and lands a rounding error short of the grid.)
        if now_s < self._next_marker_s - 1.0 / rate or now_s >= self._next_marker_s - 1e-9:
            self._next_marker_s = (math.floor(now_s * rate + 1e-6) + 1) / rate
            self.marker_pub.publish(self.fish_markers.update(stamp, theta, force_xy, [point for _, point in trail]))

    def _publish_state(self, now_s: float):
        stamp = conv.seconds_to_time(now_s)
        tail = self.current_tail if self.current_tail is not None else np.array([now_s, 0.0, 0.0, 0.0])
        command = tail_at(now_s, np.asarray(tail, dtype=float))
        # The motor's state serves the tail motion, the forces and motor_state: settle it once.
        reading = self.sim.motor_reading(command) if self.sim.options.motor else None
        motion = self.sim.tail_motion(command, reading)
        forces = self.sim.forces(motion, command, reading)
        theta, dtheta, _ = motion
        # vx, vy: the body-frame velocity (in the 2-DOF models the world's too, the heading held at 0).
        x, y, vx, vy = (float(value) for value in self.sim.state[:4])
        heading = self.sim.heading_rad

        pose, twist, odom, wrench = self.pose_msg, self.twist_msg, self.odom_msg, self.wrench_msg
        pose.header.stamp = twist.header.stamp = odom.header.stamp = wrench.header.stamp = stamp
        pose.pose.position.x = odom.pose.pose.position.x = x
        pose.pose.position.y = odom.pose.pose.position.y = y
        twist.twist.linear.x = odom.twist.twist.linear.x = vx
        twist.twist.linear.y = odom.twist.twist.linear.y = vy
        twist.twist.angular.z = odom.twist.twist.angular.z = self.sim.yaw_rate_rad_s
        orientation_z, orientation_w = math.sin(0.5 * heading), math.cos(0.5 * heading)
        pose.pose.orientation.z = odom.pose.pose.orientation.z = orientation_z
        pose.pose.orientation.w = odom.pose.pose.orientation.w = orientation_w
        self.pose_pub.publish(pose)
        self.twist_pub.publish(twist)
        self.odom_pub.publish(odom)

        force_x, force_y = float(forces.fin_force_x_n), float(forces.fin_force_y_n)
        wrench.wrench.force.x, wrench.wrench.force.y = force_x, force_y
        # Moment about the body's centre of mass of the fin force acting at point 2 (eq. 2).
        lever_x = -self.constants.body_length_m / 2 - self.design.peduncle_length_m * math.cos(theta)
        lever_y = -self.design.peduncle_length_m * math.sin(theta)
        wrench.wrench.torque.z = lever_x * force_y - lever_y * force_x
        self.wrench_pub.publish(wrench)
        self._publish_visuals(now_s, stamp, x, y, float(theta), (force_x, force_y), heading)

        if self.joint_pub is not None:
            joint = self.joint_msg
            joint.header.stamp = stamp
            joint.position = [float(theta)]
            joint.velocity = [float(dtheta)]
            joint.effort = [float(forces.joint_torque_nm)]
            self.joint_pub.publish(joint)
        if self.motor_pub is not None and reading is not None:
            self.motor_pub.publish(
                MotorState(
                    header=self.joint_msg.header,
                    voltage_v=reading.voltage_v,
                    current_a=reading.current_a,
                    electrical_power_w=reading.electrical_power_w,
                    duty=reading.duty,
                    joint_torque_nm=reading.joint_torque_nm,
                    voltage_saturated=reading.voltage_saturated,
                    current_saturated=reading.current_saturated,
                )
            )

    def _publish_diagnostics(self):
        source = self.tail_input
        status = DiagnosticStatus(name="simulator: tail input", hardware_id="ucika_sim")
        if source.holding:
            status.level = DiagnosticStatus.WARN
            status.message = f"no valid tail sample for more than {source.timeout_s:g} s: tail held still"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "following tail samples"
        status.values = [KeyValue(key=key, value=str(value)) for key, value in source.counts.items()]
        status.values.append(KeyValue(key="source", value=self.tail_source))
        status.values.append(KeyValue(key="time_s", value=f"{self.sim.time_s:.3f}"))
        body = DiagnosticStatus(name="simulator: body state", hardware_id="ucika_sim")
        new_faults = self.body_faults - self._faults_reported
        self._faults_reported = self.body_faults
        if new_faults:
            body.level = DiagnosticStatus.ERROR
            body.message = f"{new_faults} diverged state(s) since the last report, body reset: {self._last_fault}"
        else:
            body.level = DiagnosticStatus.OK
            body.message = "body state within the model's range"
        body.values = [
            KeyValue(key="faults", value=str(self.body_faults)),
            KeyValue(key="max_body_speed_mps", value=f"{self.sim.max_body_speed_mps:g}"),
        ]
        array = DiagnosticArray(status=[status, body])
        array.header.stamp = conv.seconds_to_time(self._now())
        self.diagnostics_pub.publish(array)

    # -- services ----------------------------------------------------------
    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        response.success = True
        response.message = "paused" if self.paused else "running"
        self.get_logger().info(f"simulation {response.message}")
        return response

    def _on_reset(self, request, response):
        self.sim.reset()
        response.success = True
        response.message = f"body state reset at t = {self.sim.time_s:.3f} s"
        self.get_logger().info(response.message)
        return response


def main(args=None):
    return run_node(SimulatorNode, args)


if __name__ == "__main__":
    main()
