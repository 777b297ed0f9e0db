"""The simulator and tail_driver nodes, started as separate processes the way ``ros2 run`` does."""

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_helpers import wait_for_node

HELPERS = Path(__file__).parent / "helpers"
TABLE1_SPEED = None  # filled lazily from the in-process evaluator


def table1_speed():
    global TABLE1_SPEED
    if TABLE1_SPEED is None:
        from ucika_sim.physics.batch import evaluate_batch
        from ucika_sim.physics.design import TABLE1

        TABLE1_SPEED = float(evaluate_batch([TABLE1])["mean_speed"][0])
    return TABLE1_SPEED


class Probe:
    """A test node: subscriptions that keep every message, and blocking service calls."""

    def __init__(self, node, executor):
        self.node = node
        self.executor = executor
        executor.add_node(node)
        self.inbox = {}

    def listen(self, msg_type, topic, depth=1000, qos=None, matched_timeout=None):
        """Keep every message of ``topic``; with ``matched_timeout`` [s], wait until a publisher is matched
        (a lock-stepped simulator runs as fast as it can: an unmatched probe misses its start)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        box = self.inbox.setdefault(topic, [])
        subscription = self.node.create_subscription(
            msg_type, topic, box.append, qos or QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        )
        if matched_timeout is not None:
            self.spin_until(lambda: subscription.get_publisher_count() > 0, matched_timeout, f"a publisher of {topic} matched")
        return box

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout, what="condition"):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, srv_type, name, request, timeout=30.0):
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"a reply from {name}")
        return future.result()


@pytest.fixture
def probe(ros_node, ros_executor):
    return Probe(ros_node, ros_executor)


def start(ros_processes, probe, package, executable, node_name, *args, namespace="/"):
    proc = ros_processes.run(package, executable, *args)
    wait_for_node(probe.node, node_name, namespace=namespace, timeout=30, proc=proc)
    return proc


def diagnostics_status(probe, box):
    probe.spin_until(lambda: len(box) > 0, 5, "a diagnostics message")
    status = box[-1].status[0]
    return status, {kv.key: kv.value for kv in status.values}


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def stamp_s(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.timeout(120)
def test_graph_types_services_and_rates(probe, ros_processes):
    from geometry_msgs.msg import PoseStamped
    from ucika_msgs.msg import TailCommand

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver")
    expected_topics = {
        "/pose": "geometry_msgs/msg/PoseStamped",
        "/twist": "geometry_msgs/msg/TwistStamped",
        "/odom": "nav_msgs/msg/Odometry",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/fin_wrench": "geometry_msgs/msg/WrenchStamped",
        "/tail_command": "ucika_msgs/msg/TailCommand",
        "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    }
    expected_services = {
        "/run_episode": "ucika_msgs/srv/RunEpisode",
        "/run_episode_batch": "ucika_msgs/srv/RunEpisodeBatch",
        "/pause": "std_srvs/srv/SetBool",
        "/reset": "std_srvs/srv/Trigger",
        "/tail_driver/start": "std_srvs/srv/Trigger",
        "/tail_driver/stop": "std_srvs/srv/Trigger",
        "/simulator/set_parameters": "rcl_interfaces/srv/SetParameters",
    }

    def graph_complete():
        topics = dict((name, types[0]) for name, types in probe.node.get_topic_names_and_types())
        services = dict((name, types[0]) for name, types in probe.node.get_service_names_and_types())
        return all(topics.get(k) == v for k, v in expected_topics.items()) and all(
            services.get(k) == v for k, v in expected_services.items()
        )

    probe.spin_until(graph_complete, 20, "every topic and service of the simulator and tail driver")
    poses = probe.listen(PoseStamped, "/pose")
    commands = probe.listen(TailCommand, "/tail_command")
    probe.spin_for(4.0)
    # Both publish on a fixed stamp grid at their configured rate; on a busy
    # machine a few messages may still be lost on the way to this process.
    for box, rate in ((poses, 50.0), (commands, 100.0)):
        stamps = np.array(sorted(stamp_s(msg) for msg in box))
        window = stamps[stamps >= stamps[-1] - 3.0]
        assert np.median(np.diff(window)) == pytest.approx(1.0 / rate, rel=0.01)
        assert len(window) >= 0.85 * 3.0 * rate
    assert poses[-1].header.frame_id == "odom"
    assert poses[-1].pose.position.x > 0.0


@pytest.mark.timeout(180)
def test_live_mode_agrees_with_episode_mode(probe, ros_processes):
    """Simulated time as fast as possible, lock-stepped with the tail driver, against RunEpisode."""
    from geometry_msgs.msg import PoseStamped
    from ucika_msgs.srv import RunEpisode

    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0", "-p", "lockstep:=true",
    )
    poses = probe.listen(PoseStamped, "/pose", depth=5000, matched_timeout=30)
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver", "--ros-args", "-p", "use_sim_time:=true")
    started = time.monotonic()
    probe.spin_until(lambda: poses and stamp_s(poses[-1]) >= 30.0, 150, "30 s of simulated time")
    wall = time.monotonic() - started

    def nearest(t):
        return min(poses, key=lambda msg: abs(stamp_s(msg) - t))

    first, last = nearest(15.0), nearest(30.0)
    assert abs(stamp_s(first) - 15.0) < 0.05 and abs(stamp_s(last) - 30.0) < 0.05
    live_speed = (last.pose.position.x - first.pose.position.x) / (stamp_s(last) - stamp_s(first))
    reply = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(use_current_parameters=True))
    assert reply.outcome.status == 0
    assert reply.outcome.mean_speed_mps == pytest.approx(table1_speed(), rel=1e-9)
    assert live_speed == pytest.approx(reply.outcome.mean_speed_mps, rel=0.02)
    assert wall < 30.0  # faster than real time


@pytest.mark.timeout(240)
def test_the_planar_model_live_turns_with_a_biased_driver_as_its_episode_does(probe, ros_processes):
    """model:=planar: the body yaws; a tail_driver with a bias turns it clockwise on /pose, /odom and
    /tf, along the heading the episode service gives the same model (timed from the driver's start)."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from ucika_msgs.msg import TailCommand
    from std_srvs.srv import Trigger
    from ucika_msgs.srv import RunEpisode
    from ucika_sim.physics.model_options import PLANAR_MODEL
    from ucika_sim.ros import conversions as conv

    bias = "-p", "tail_bias_rad:=0.15"
    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "model:=planar", *bias, "-p", "tail_model:=kinematic",
        "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0", "-p", "lockstep:=true",
        # Never a step without its command: a driver stalled past the default 1 s on a loaded machine
        # left the biased tail held, a rudder that turned the body three times as far.
        "-p", "lockstep_timeout_s:=60.0",
    )
    poses = probe.listen(PoseStamped, "/pose", depth=5000, matched_timeout=30)
    odometry = probe.listen(Odometry, "/odom", depth=5000, matched_timeout=30)
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver", "--ros-args", "-p", "use_sim_time:=true",
          "-p", "autostart:=false", *bias)
    # Started once the probe hears the driver, so that the first command (the stroke's t = 0) is kept.
    commands = probe.listen(TailCommand, "/tail_command", depth=5000, matched_timeout=30)
    assert probe.call(Trigger, "/tail_driver/start", Trigger.Request()).success
    probe.spin_until(lambda: commands and poses and stamp_s(poses[-1]) >= stamp_s(commands[0]) + 12.0, 200,
                     "12 s of simulated time after the driver's first command")
    origin = stamp_s(commands[0])  # the stroke's t = 0

    def heading(pose):
        return 2.0 * math.atan2(pose.orientation.z, pose.orientation.w)

    def nearest(box, t):
        return min(box, key=lambda msg: abs(stamp_s(msg) - t))

    model = conv.model_options_msg(PLANAR_MODEL.replace(tail_model="kinematic", tail_bias_rad=0.15))
    request = RunEpisode.Request(use_current_parameters=True, duration_s=12.0, steady_start_s=6.0, model=model,
                                 return_trajectory=True, trajectory_sample_period_s=0.02)
    reply = probe.call(RunEpisode, "/run_episode", request)
    assert reply.outcome.status == 0, reply.outcome.message
    assert reply.outcome.turn_rate_rad_s < 0 and reply.outcome.yaw_amplitude_rad > 0
    episode_time, episode_heading = np.array(reply.trajectory.time_s), np.array(reply.trajectory.heading_rad)
    for t in (2.0, 6.0, 12.0):
        live = nearest(poses, origin + t)
        # The tail held to starboard turns the body clockwise: -0.38 rad by 12 s, most of it at the start.
        expected = float(np.interp(stamp_s(live) - origin, episode_time, episode_heading))
        assert expected < -0.1 and heading(live.pose) == pytest.approx(expected, abs=0.01), t
    odom = nearest(odometry, origin + 12.0)
    assert heading(odom.pose.pose) == pytest.approx(heading(nearest(poses, stamp_s(odom)).pose), abs=1e-12)
    assert odom.twist.twist.angular.z != 0.0 and math.isfinite(odom.twist.twist.angular.z)


@pytest.mark.timeout(120)
def test_started_paused_and_lock_stepped_the_first_step_waits_for_its_tail_sample(probe, ros_processes):
    """The replay starts the tail before it resumes the simulator: the first step is the commanded one,
    however late the command arrives (a first step taken without it made two replays differ)."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_srvs.srv import SetBool
    from ucika_msgs.msg import TailCommand

    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0", "-p", "lockstep:=true",
        "-p", "publish_rate_hz:=200.0", "-p", "start_paused:=true", "-p", "lockstep_timeout_s:=30.0",
    )
    clocks = probe.listen(Clock, "/clock")
    joints = probe.listen(JointState, "/joint_states")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")
    assert probe.call(SetBool, "/pause", SetBool.Request(data=False)).message == "running"
    probe.spin_for(1.5)
    assert not any(msg.clock.sec or msg.clock.nanosec for msg in clocks), "stepped without its first tail sample"
    command = TailCommand(angle_rad=0.01, velocity_rad_s=0.5)
    command.header.frame_id = "tail_joint"
    publisher.publish(command)
    probe.spin_until(lambda: joints, 10, "the first step's joint state")
    assert joints[0].header.stamp.nanosec == 5_000_000
    assert joints[0].position[0] == pytest.approx(0.01 + 0.5 * 0.005, rel=1e-9)


@pytest.mark.timeout(120)
def test_a_driver_sending_ahead_skips_no_command_when_the_clock_has_run_through_its_lookahead(probe, ros_processes):
    """Lock-stepped, the simulator steps through the commands sent ahead while the driver is not scheduled:
    the driver then wakes to a /clock a whole lookahead (and a step) later, and sends every command from
    where it stopped (a grid restart there left 0.1 s of a replay without commands)."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from ucika_msgs.msg import TailCommand

    commands = probe.listen(TailCommand, "/tail_command")
    clock_pub = probe.node.create_publisher(Clock, "/clock", 10)
    start(
        ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver",
        "--ros-args", "-p", "use_sim_time:=true", "-p", "publish_rate_hz:=200.0", "-p", "lookahead_s:=0.1",
    )
    probe.spin_until(lambda: probe.node.count_subscribers("/clock") > 0, 10, "the driver's /clock subscription")
    step_ns = 5_000_000
    # Each /clock a lookahead and a step after the last: the most a lock-stepped simulator runs ahead.
    # (With a stall limit of 0.1 s alone, rounding made the grid restart at the 10th.)
    for now_ns in range(21 * step_ns, 12 * 21 * step_ns + 1, 21 * step_ns):
        sec, nanosec = divmod(now_ns, 1_000_000_000)
        clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        probe.spin_until(lambda: commands and stamp_ns(commands[-1]) >= now_ns + 19 * step_ns, 10, f"the commands to {now_ns} ns + 0.1 s")
    stamps = [stamp_ns(msg) for msg in commands]
    gaps = [(a, b) for a, b in zip(stamps, stamps[1:]) if b - a != step_ns]
    assert not gaps and stamps[-1] >= 12 * 21 * step_ns + 19 * step_ns, gaps


@pytest.mark.timeout(120)
def test_hardware_swap_in_takes_a_motor_joint_state(probe, ros_processes):
    """A separate process plays the real motor's driver; the simulator follows its encoder."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import TwistStamped

    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "tail_source:=joint_state", "-r", "measured_joint_states:=/motor/joint_states",
    )
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    twists = probe.listen(TwistStamped, "/twist")
    motor = ros_processes.run_argv(sys.executable, HELPERS / "fake_motor.py", "/motor/joint_states", "tail_joint", str(math.pi / 60), "1.502")
    wait_for_node(probe.node, "fake_tail_motor", timeout=30, proc=motor)
    probe.spin_until(lambda: diagnostics and int(diagnostics[-1].status[0].values[0].value) > 100, 20, "accepted motor samples")
    probe.spin_for(5.0)
    status, values = diagnostics_status(probe, diagnostics)
    assert status.level == DiagnosticStatus.OK and values["source"] == "joint_state"
    assert int(values["accepted"]) > 400 and int(values["non_finite"]) == 0
    # The simulator does not publish a joint state of its own: the motor driver does.
    assert probe.node.count_publishers("/joint_states") == 0
    # Driven by the motor the body speeds up (a still tail would let it slow down from 0.05 m/s).
    recent = [msg.twist.linear.x for msg in twists[-50:]]
    assert sum(recent) / len(recent) > 0.06


@pytest.mark.timeout(60)
def test_forward_position_controller_command(probe, ros_processes):
    from std_msgs.msg import Float64MultiArray
    from ucika_msgs.msg import TailCommand

    forward = probe.listen(Float64MultiArray, "/forward_position_controller/commands")
    commands = probe.listen(TailCommand, "/tail_command")
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver", "--ros-args", "-p", "forward_position_controller:=true")
    probe.spin_until(lambda: len(forward) > 20 and len(commands) > 20, 20, "commands on both topics")
    angles = {round(msg.angle_rad, 12) for msg in commands}
    assert all(len(msg.data) == 1 and abs(msg.data[0]) <= math.pi / 60 + 1e-12 for msg in forward)
    assert sum(round(msg.data[0], 12) in angles for msg in forward) >= len(forward) - 2


@pytest.mark.timeout(90)
def test_watchdog_holds_the_tail_and_resumes(probe, ros_processes):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver")
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    joints = probe.listen(JointState, "/joint_states")
    probe.spin_until(lambda: diagnostics and diagnostics[-1].status[0].level == DiagnosticStatus.OK, 10, "diagnostics OK")
    assert probe.call(Trigger, "/tail_driver/stop", Trigger.Request()).success
    probe.spin_until(lambda: diagnostics[-1].status[0].level == DiagnosticStatus.WARN, 5, "the watchdog warning")
    assert "held still" in diagnostics[-1].status[0].message
    probe.spin_for(0.5)
    assert all(msg.velocity[0] == 0.0 for msg in joints[-10:])
    held = {msg.position[0] for msg in joints[-10:]}
    assert len(held) == 1 and abs(held.pop()) <= math.pi / 60 + 1e-9
    assert probe.call(Trigger, "/tail_driver/start", Trigger.Request()).success
    probe.spin_until(lambda: diagnostics[-1].status[0].level == DiagnosticStatus.OK, 5, "diagnostics OK again")
    probe.spin_for(0.3)
    assert any(msg.velocity[0] != 0.0 for msg in joints[-10:])


@pytest.mark.timeout(90)
def test_bad_tail_commands_are_rejected_counted_and_harmless(probe, ros_processes):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from ucika_msgs.msg import TailCommand
    from ucika_msgs.srv import RunEpisode

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    poses = probe.listen(PoseStamped, "/pose")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")
    now = probe.node.get_clock().now()
    bad = [
        TailCommand(angle_rad=math.nan),
        TailCommand(velocity_rad_s=math.inf),
        TailCommand(angle_rad=3.0),
        TailCommand(acceleration_rad_s2=1e9),
        TailCommand(),  # stamped 10 s ago, below
    ]
    for index, msg in enumerate(bad):
        stamp = now if index < 4 else now - type(now - now)(nanoseconds=10_000_000_000)
        msg.header.stamp = stamp.to_msg()
        publisher.publish(msg)
    probe.spin_for(2.5)
    _, values = diagnostics_status(probe, diagnostics)
    assert values["non_finite"] == "2" and values["out_of_range"] == "2" and values["stale"] == "1"
    assert values["accepted"] == "0"
    assert all(math.isfinite(msg.pose.position.x) for msg in poses)
    reply = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(use_current_parameters=True))
    assert reply.outcome.mean_speed_mps == pytest.approx(table1_speed(), rel=1e-9)


def set_parameter(probe, name, value):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    return probe.call(SetParameters, "/simulator/set_parameters", request).results[0]


def get_parameter(probe, name):
    from rcl_interfaces.srv import GetParameters

    return probe.call(GetParameters, "/simulator/get_parameters", GetParameters.Request(names=[name])).values[0].double_value


@pytest.mark.timeout(90)
def test_bad_parameters_are_refused_with_the_reason(probe, ros_processes):
    from rcl_interfaces.srv import DescribeParameters
    from ucika_msgs.srv import RunEpisode

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    described = probe.call(DescribeParameters, "/simulator/describe_parameters", DescribeParameters.Request(names=["fin_span_m"]))
    descriptor = described.descriptors[0]
    assert "span" in descriptor.description and descriptor.floating_point_range[0].to_value == pytest.approx(0.40)

    def current_speed():
        reply = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(use_current_parameters=True))
        return reply.outcome.mean_speed_mps

    before = current_speed()
    assert before == pytest.approx(table1_speed(), rel=1e-9)
    for name, value, words in (
        ("amplitude_rad", 1.0, "out of range"),
        ("amplitude_rad", math.nan, "amplitude_rad"),
        ("fin_span_m", 0.1, "chord"),
        ("fin_half_chord_m", 0.14, "chord"),
        ("water_density_kg_m3", 5.0, "out of range"),
        ("frequency_hz", "fast", "type"),
    ):
        result = set_parameter(probe, name, value)
        assert not result.successful, (name, value)
        assert words in result.reason, result.reason
        assert current_speed() == before  # the running model is untouched
    assert get_parameter(probe, "fin_span_m") == 0.26
    result = set_parameter(probe, "fin_span_m", 0.30)
    assert result.successful, result.reason
    assert get_parameter(probe, "fin_span_m") == 0.30
    assert current_speed() > before  # a larger span swims faster (the paper's trend)


@pytest.mark.timeout(90)
def test_bad_episode_requests_fail_clearly_and_the_node_keeps_serving(probe, ros_processes):
    from ucika_msgs.msg import Design, EpisodeOutcome
    from ucika_msgs.srv import RunEpisode, RunEpisodeBatch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.ros.conversions import design_to_msg

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    good = design_to_msg(TABLE1)
    nan_design = design_to_msg(TABLE1)
    nan_design.frequency_hz = math.nan
    cases = [
        (RunEpisode.Request(design=nan_design), EpisodeOutcome.STATUS_INVALID_DESIGN, "frequency_hz"),
        (RunEpisode.Request(design=Design()), EpisodeOutcome.STATUS_INVALID_DESIGN, "amplitude_rad"),
        (RunEpisode.Request(design=good, objective="fastest"), EpisodeOutcome.STATUS_INVALID_REQUEST, "objective"),
        (RunEpisode.Request(design=good, duration_s=10.0, steady_start_s=12.0), EpisodeOutcome.STATUS_INVALID_REQUEST, "steady_start_s"),
        (RunEpisode.Request(design=good, duration_s=math.inf), EpisodeOutcome.STATUS_INVALID_REQUEST, "duration_s"),
        (
            RunEpisode.Request(design=good, return_trajectory=True, trajectory_sample_period_s=0.0),
            EpisodeOutcome.STATUS_INVALID_REQUEST,
            "trajectory_sample_period_s",
        ),
    ]
    for request, status, word in cases:
        outcome = probe.call(RunEpisode, "/run_episode", request).outcome
        assert outcome.status == status and word in outcome.message, outcome.message
        assert math.isnan(outcome.objective_value)
    reply = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(design=good, objective="speed", return_trajectory=True))
    assert reply.outcome.status == 0 and reply.outcome.objective_value == pytest.approx(table1_speed(), rel=1e-9)
    assert len(reply.trajectory.time_s) == 1501 and reply.trajectory.x_m[-1] > 2.0
    batch = probe.call(RunEpisodeBatch, "/run_episode_batch", RunEpisodeBatch.Request(designs=[good, nan_design, good]))
    assert [o.status for o in batch.outcomes] == [0, EpisodeOutcome.STATUS_INVALID_DESIGN, 0]
    assert batch.outcomes[0].mean_speed_mps == batch.outcomes[2].mean_speed_mps == pytest.approx(table1_speed(), rel=1e-9)
    empty = probe.call(RunEpisodeBatch, "/run_episode_batch", RunEpisodeBatch.Request(designs=[]))
    assert list(empty.outcomes) == []
    # The periodic mode through the service: the steady cycle, said how it was found, the same as the core's.
    periodic = probe.call(RunEpisodeBatch, "/run_episode_batch",
                          RunEpisodeBatch.Request(designs=[good, nan_design], episode_mode="periodic")).outcomes
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.episode import EpisodeSettings

    core = evaluate_batch([TABLE1], EpisodeSettings(episode_mode="periodic"))
    assert [o.status for o in periodic] == [0, EpisodeOutcome.STATUS_INVALID_DESIGN]
    assert periodic[0].episode_mode == "periodic" and periodic[0].periodic_converged and not periodic[0].periodic_fallback
    assert periodic[0].periodic_periods == core.periodic.periods[0] > 0
    assert periodic[0].mean_speed_mps == core["mean_speed"][0] and math.isnan(periodic[0].time_to_steady_s)
    window = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(design=good)).outcome
    assert window.episode_mode == "window" and window.periodic_periods == 0
    short = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(design=good, duration_s=5.0, steady_start_s=2.0,
                                                                     episode_mode="periodic")).outcome
    assert short.status == 0 and short.mean_speed_mps == core["mean_speed"][0]  # the duration is only the fallback's
    bad_mode = probe.call(RunEpisode, "/run_episode", RunEpisode.Request(design=good, episode_mode="steady")).outcome
    assert bad_mode.status == EpisodeOutcome.STATUS_INVALID_REQUEST and "episode_mode = 'steady'" in bad_mode.message


@pytest.mark.timeout(60)
def test_pause_and_reset(probe, ros_processes):
    from geometry_msgs.msg import PoseStamped
    from std_srvs.srv import SetBool, Trigger

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    poses = probe.listen(PoseStamped, "/pose")
    probe.spin_for(1.0)
    assert probe.call(SetBool, "/pause", SetBool.Request(data=True)).message == "paused"
    probe.spin_for(0.3)
    frozen = poses[-1].pose.position.x
    probe.spin_for(0.5)
    assert poses[-1].pose.position.x == frozen
    assert probe.call(SetBool, "/pause", SetBool.Request(data=False)).message == "running"
    probe.spin_for(0.5)
    assert poses[-1].pose.position.x > frozen
    assert probe.call(Trigger, "/reset", Trigger.Request()).success
    probe.spin_for(0.3)
    assert poses[-1].pose.position.x < frozen


@pytest.mark.timeout(180)
def test_a_long_batch_does_not_stop_live_publishing(probe, ros_processes):
    """A batch of several seconds runs while /pose keeps its 50 Hz, and its reply is still right.

    Before the episode services ran off the executor's thread, /pose stopped
    for the whole batch: one gap as long as the call.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ucika_msgs.srv import RunEpisodeBatch
    from ucika_sim.ros import conversions as conv
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model_options import PHYSICAL

    # Work for seconds whatever the machine: 300 physical episodes of 600 s, over the default limit on a
    # request's episode-seconds (120 of them took 1.86 s once, too little to tell a blocked loop).
    start(ros_processes, probe, "ucika_sim", "simulator", "simulator", "--ros-args", "-p", "max_batch_episode_seconds:=200000.0")
    arrivals = []
    probe.node.create_subscription(
        PoseStamped, "/pose", lambda msg: arrivals.append(time.monotonic()), QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    )
    probe.spin_until(lambda: len(arrivals) >= 50, 30, "/pose at its rate")
    client = probe.node.create_client(RunEpisodeBatch, "/run_episode_batch")
    assert client.wait_for_service(timeout_sec=30)
    n_designs = 300
    request = RunEpisodeBatch.Request(designs=[conv.design_to_msg(TABLE1)] * n_designs, duration_s=600.0, steady_start_s=300.0)
    request.model = conv.model_options_msg(PHYSICAL)
    started = time.monotonic()
    future = client.call_async(request)
    probe.spin_until(future.done, 150, "the batch's reply")
    finished = time.monotonic()
    during = [t for t in arrivals if started <= t <= finished]
    elapsed = finished - started
    # Long enough that a blocked loop would show: 2 s is 100 missed poses at 50 Hz.
    assert elapsed > 2.0, f"the batch took only {elapsed:.2f} s: too little load to test anything"
    gaps = np.diff([started] + during + [finished])
    longest = int(np.argmax(gaps))
    # A blocked loop shows one gap as long as the call (> 2 s); a busy 2-core machine can
    # still delay a 50 Hz tick by a few hundred ms now and then, which is not what this tests.
    assert gaps.max() <= 1.0, (
        f"/pose stopped for {gaps.max() * 1000:.0f} ms, {([started] + during)[longest] - started:.2f} s into a {elapsed:.1f} s batch "
        f"({int(np.sum(gaps > 0.1))} gaps over 100 ms)"
    )
    assert len(during) >= 0.8 * 50.0 * elapsed, f"{len(during)} poses in {elapsed:.2f} s, expected about {50.0 * elapsed:.0f}"

    outcomes = future.result().outcomes
    expected = evaluate_batch([TABLE1], EpisodeSettings(duration_s=600.0, steady_start_s=300.0), options=PHYSICAL)
    assert [o.status for o in outcomes] == [0] * n_designs
    speeds = [o.mean_speed_mps for o in outcomes]
    assert speeds == pytest.approx([float(expected["mean_speed"][0])] * n_designs, rel=1e-9)


#: tf2_msgs/msg/TFMessage's type hash in ROS 2 Jazzy (what robot_state_publisher's /tf carries).
OFFICIAL_TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def latched_qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def transforms_by_child(messages):
    """{child frame: [(stamp_s, transform), ...]} of TFMessages."""
    found = {}
    for message in messages:
        for transform in message.transforms:
            found.setdefault(transform.child_frame_id, []).append((stamp_s(transform), transform))
    return found


@pytest.mark.timeout(120)
def test_the_fish_is_drawn_live_from_the_state_it_publishes(probe, ros_processes):
    """TF follows pose and joint_states stamp for stamp; the URDF and markers follow the design, also when it changes."""
    import xml.etree.ElementTree as ET

    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage
    from ucika_sim.visual.fish_geometry import yaw_of_quaternion
    from visualization_msgs.msg import Marker, MarkerArray

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator", "--ros-args", "-p", "publish_rate_hz:=100.0")
    start(ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver")
    # Subscribed after the simulator started: the latched topics still deliver their message.
    static = probe.listen(TFMessage, "/tf_static", qos=latched_qos())
    descriptions = probe.listen(String, "/robot_description", qos=latched_qos())
    tf = probe.listen(TFMessage, "/tf")
    poses = probe.listen(PoseStamped, "/pose")
    joints = probe.listen(JointState, "/joint_states")
    markers = probe.listen(MarkerArray, "/markers")
    probe.spin_until(lambda: len(tf) > 0, 60, "the first /tf message")
    probe.spin_for(3.0)

    [publisher] = probe.node.get_publishers_info_by_topic("/tf")
    assert str(publisher.topic_type_hash) == OFFICIAL_TF_MESSAGE_HASH
    assert static and static[-1].transforms[0].header.frame_id == "tail_link"
    fin = static[-1].transforms[0]
    assert fin.child_frame_id == "fin_link" and fin.transform.translation.x == pytest.approx(-0.140)

    moving = transforms_by_child(tf)
    bodies, tails = dict(moving["base_link"]), dict(moving["tail_link"])
    pose_at = {stamp_s(msg): msg.pose.position for msg in poses}
    angle_at = {stamp_s(msg): msg.position[0] for msg in joints}
    common = sorted(set(bodies) & set(pose_at) & set(angle_at) & set(tails))
    assert len(common) >= 150, len(common)  # about 100 Hz for 3 s, a few lost on a busy machine
    for stamp in common:
        body, tail = bodies[stamp].transform, tails[stamp].transform
        assert bodies[stamp].header.frame_id == "odom" and tails[stamp].header.frame_id == "base_link"
        assert (body.translation.x, body.translation.y) == (pose_at[stamp].x, pose_at[stamp].y)
        assert tail.translation.x == pytest.approx(-0.130)  # the tail joint is at the rear of the body, l1/2
        rotation = (tail.rotation.x, tail.rotation.y, tail.rotation.z, tail.rotation.w)
        assert yaw_of_quaternion(rotation) == pytest.approx(angle_at[stamp], abs=1e-12)
    angles = np.array([angle_at[stamp] for stamp in common])
    assert angles.max() - angles.min() > 0.05  # the tail moved: the check above compared real motion

    marker_stamps = np.array([stamp_s(array.markers[0]) for array in markers])
    assert np.median(np.diff(marker_stamps)) == pytest.approx(0.1, rel=0.01)  # marker_rate_hz default 10
    parts = {marker.id: marker for marker in markers[-1].markers}
    body = parts[0]
    assert body.type == Marker.SPHERE and body.header.frame_id == "base_link"
    assert (body.scale.x, body.scale.y, body.scale.z) == pytest.approx((0.260, 0.100, 0.168))
    assert parts[2].header.frame_id == "fin_link" and parts[2].scale.z == pytest.approx(0.26)
    assert parts[3].type == Marker.ARROW and parts[4].type == Marker.LINE_STRIP and len(parts[4].points) >= 10

    def fin_span(description):
        box = ET.fromstring(description.data).find("link[@name='fin_link']/visual/geometry/box")
        return float(box.get("size").split()[2])

    assert fin_span(descriptions[-1]) == pytest.approx(0.26)
    count = len(descriptions)
    assert set_parameter(probe, "fin_span_m", 0.30).successful
    probe.spin_until(lambda: len(descriptions) > count, 5, "a new robot_description")
    assert fin_span(descriptions[-1]) == pytest.approx(0.30)
    probe.spin_until(lambda: markers[-1].markers[2].scale.z == pytest.approx(0.30), 5, "markers of the new fin")

    assert set_parameter(probe, "publish_tf", False).successful
    probe.spin_for(0.5)
    count = len(tf)
    probe.spin_for(1.0)
    assert len(tf) == count  # publish_tf:=false stops /tf
