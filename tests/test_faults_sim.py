"""Hostile requests, parameters and tail input given to the simulator: each must fail cleanly.

The simulator runs as ``ros2 run`` starts it (a separate process in this
run's ROS domain). A case passes when the simulator answers with a clear
one-line error naming what was wrong (an outcome status and message, a
refused parameter with its reason, a counted rejection, a FATAL line at
start-up), loses nothing it had, and keeps serving: a normal episode
request afterwards gets the normal answer.

The module ends with one summary line: cases tried, handled with a clear
error, crashes, hangs.
"""

import math
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from fault_helpers import count_case, new_tally, summary_fixture
from ros_helpers import installed_executable, process_log, wait_for_node
from test_simulator_node import HELPERS, Probe, diagnostics_status, get_parameter, set_parameter, table1_speed

START_TIMEOUT_S = 60

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture("simulator", _tally)


def record(clear: bool, crashed: bool = False, hung: bool = False, wrong: bool = False, lost: bool = False) -> None:
    """``wrong``: served as if fine (status OK, a value taken) where a refusal or another answer was due;
    ``lost``: the node stopped serving (what it holds, its live state, is gone)."""
    count_case(_tally, clear, crashed, hung, wrong, lost)


@pytest.fixture
def probe(ros_node, ros_executor):
    return Probe(ros_node, ros_executor)


def start_simulator(ros_processes, probe, *args):
    proc = ros_processes.run("ucika_sim", "simulator", *(("--ros-args", *args) if args else ()))
    wait_for_node(probe.node, "simulator", timeout=START_TIMEOUT_S, proc=proc)
    return proc


def call_case(probe, proc, srv_type, name, request, timeout=30.0):
    """A service call that may crash the simulator or never be answered: both are recorded and fail the test."""
    try:
        return probe.call(srv_type, name, request, timeout=timeout)
    except AssertionError:
        crashed = proc.poll() is not None
        record(False, crashed=crashed, hung=not crashed)
        raise AssertionError(f"{name}: {'the simulator exited' if crashed else 'no reply'}; log:\n{process_log(proc)}") from None


def still_serving(probe, proc):
    """The simulator is alive and answers a normal episode request as before."""
    from ucika_msgs.srv import RunEpisode

    assert proc.poll() is None, process_log(proc)
    outcome = call_case(probe, proc, RunEpisode, "/run_episode", RunEpisode.Request(use_current_parameters=True)).outcome
    return outcome.status == 0 and outcome.mean_speed_mps == pytest.approx(table1_speed(), rel=1e-9)


def one_line(text: str) -> bool:
    return "\n" not in text.strip() and text.strip() != ""


# -- 1. work limits and failures of the episode services ---------------------------------------------


@pytest.mark.timeout(180)
def test_requests_beyond_the_work_limits_are_refused_and_the_node_keeps_serving(probe, ros_processes):
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode, RunEpisodeBatch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.ros.conversions import design_to_msg

    proc = start_simulator(ros_processes, probe)
    good = design_to_msg(TABLE1)
    invalid = EpisodeOutcome.STATUS_INVALID_REQUEST
    single = [
        # 3,000,001 samples: raised outside the callback's error handling, and the node exited 1.
        (RunEpisode.Request(design=good, return_trajectory=True, trajectory_sample_period_s=1e-5), "max_trajectory_samples = 200000"),
        # 1,875,001 samples, legal before: 1.46 GB of RSS.
        (RunEpisode.Request(design=good, return_trajectory=True, trajectory_sample_period_s=1.6e-5), "max_trajectory_samples"),
        (
            RunEpisode.Request(design=good, duration_s=3600.0, steady_start_s=10.0, return_trajectory=True, trajectory_sample_period_s=5e-324),
            "max_trajectory_samples",
        ),
    ]
    for request, words in single:
        outcome = call_case(probe, proc, RunEpisode, "/run_episode", request).outcome
        clear = outcome.status == invalid and words in outcome.message and one_line(outcome.message)
        serving = still_serving(probe, proc)
        record(clear and serving, wrong=outcome.status == EpisodeOutcome.STATUS_OK, lost=not serving)
        assert outcome.status == invalid and words in outcome.message, outcome.message
        assert one_line(outcome.message)
    reply = call_case(probe, proc, RunEpisode, "/run_episode", RunEpisode.Request(design=good, return_trajectory=True, trajectory_sample_period_s=0.001))
    assert reply.outcome.status == 0 and len(reply.trajectory.time_s) == 30001  # within the limit: served

    batches = [
        (RunEpisodeBatch.Request(designs=[good] * 1025, duration_s=1.0, steady_start_s=0.5), "1025 designs is more than max_batch_designs = 1024"),
        (RunEpisodeBatch.Request(designs=[good] * 1000, duration_s=3600.0, steady_start_s=10.0), "max_batch_episode_seconds = 100000"),
        # The periodic mode's worst case: 40 periods and a fallback march each, 1000 x 126.6 s here; the same
        # request in the window mode, 1000 x 100 s, is within the limit.
        (RunEpisodeBatch.Request(designs=[good] * 1000, duration_s=100.0, steady_start_s=50.0, episode_mode="periodic"),
         "1000 periodic episodes (up to 40 tail periods and a fallback of duration_s = 100 s each) are up to 126"),
    ]
    for request, words in batches:
        started = time.monotonic()
        outcomes = call_case(probe, proc, RunEpisodeBatch, "/run_episode_batch", request, timeout=60).outcomes
        # Refused as a whole: one outcome, not one per design (answering each cost the live loop its rate).
        clear = len(outcomes) == 1 and outcomes[0].status == invalid and words in outcomes[0].message
        record(clear and still_serving(probe, proc))
        assert clear, outcomes[0].message if outcomes else "no outcomes"
        assert time.monotonic() - started < 30  # refused, not run
    # The limits are parameters: lowered, a batch of three is refused; raised again, served.
    assert set_parameter(probe, "max_batch_designs", 2).successful
    outcomes = call_case(probe, proc, RunEpisodeBatch, "/run_episode_batch", RunEpisodeBatch.Request(designs=[good] * 3)).outcomes
    record([o.status for o in outcomes] == [invalid] and "max_batch_designs = 2" in outcomes[0].message)
    assert "max_batch_designs = 2" in outcomes[0].message
    assert set_parameter(probe, "max_batch_designs", 1024).successful
    outcomes = call_case(probe, proc, RunEpisodeBatch, "/run_episode_batch", RunEpisodeBatch.Request(designs=[good] * 3)).outcomes
    assert [o.status for o in outcomes] == [0, 0, 0]
    assert not set_parameter(probe, "max_trajectory_samples", 10**9).successful  # descriptor range
    assert still_serving(probe, proc)


def test_an_unexpected_failure_in_an_episode_service_is_an_outcome(ros_context, monkeypatch):
    """Whatever raises inside the callbacks (here the evaluator itself) becomes STATUS_WORKER_FAILED."""
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode, RunEpisodeBatch
    from ucika_sim.ros import episode_services, simulator_node
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.ros.conversions import design_to_msg

    from rclpy.executors import SingleThreadedExecutor

    node = simulator_node.SimulatorNode(context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)

    def serve(callback, request, response):
        # The callbacks are coroutines awaiting a worker thread: run them as the node's executor would.
        task = executor.create_task(callback, request, response)
        executor.spin_until_future_complete(task, timeout_sec=30.0)
        assert task.done(), "no reply within 30 s"
        return task.result()

    try:
        def broken(*args, **kwargs):
            raise MemoryError("no room for the batch")

        monkeypatch.setattr(episode_services, "evaluate_batch", broken)
        good = design_to_msg(TABLE1)
        reply = serve(node._on_run_episode, RunEpisode.Request(design=good), RunEpisode.Response())
        batch = serve(node._on_run_episode_batch, RunEpisodeBatch.Request(designs=[good, good]), RunEpisodeBatch.Response())
        clear = (
            reply.outcome.status == EpisodeOutcome.STATUS_WORKER_FAILED
            and "MemoryError: no room for the batch" in reply.outcome.message
            and [o.status for o in batch.outcomes] == [EpisodeOutcome.STATUS_WORKER_FAILED] * 2
        )
        record(clear)
        assert clear, (reply.outcome.message, [o.message for o in batch.outcomes])
        assert math.isnan(reply.outcome.objective_value) and reply.outcome.design == good
        # With use_current_parameters the failed outcome names the design that was tried, the node's own.
        current = serve(node._on_run_episode, RunEpisode.Request(use_current_parameters=True), RunEpisode.Response())
        assert current.outcome.status == EpisodeOutcome.STATUS_WORKER_FAILED
        assert current.outcome.design == design_to_msg(node.design) and current.outcome.design != RunEpisode.Request().design
        monkeypatch.undo()
        served = serve(node._on_run_episode, RunEpisode.Request(design=good), RunEpisode.Response())
        assert served.outcome.status == 0 and served.outcome.mean_speed_mps == pytest.approx(table1_speed(), rel=1e-9)
    finally:
        executor.shutdown()
        node.destroy_node()


# -- 6. legal-limit tail input, divergence -----------------------------------------------------------


def publish_alternating(probe, publisher, make, values, seconds, rate_hz=100.0):
    """Publish samples alternating in sign at rate_hz, stamped now, for ``seconds``."""
    period = 1.0 / rate_hz
    deadline = time.monotonic() + seconds
    sign = 1.0
    while time.monotonic() < deadline:
        msg = make(*(sign * value for value in values))
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        publisher.publish(msg)
        sign = -sign
        probe.spin_for(period)


def assert_states_physical(poses, twists, max_speed, seconds):
    assert poses and twists
    for msg in poses:
        position = msg.pose.position
        assert math.isfinite(position.x) and math.isfinite(position.y)
        assert math.hypot(position.x, position.y) <= max_speed * seconds + 1.0
    for msg in twists:
        linear = msg.twist.linear
        assert math.isfinite(linear.x) and math.isfinite(linear.y) and math.hypot(linear.x, linear.y) <= max_speed


@pytest.mark.timeout(150)
def test_full_scale_tail_commands_never_give_absurd_states(probe, ros_processes):
    """Alternating full-scale tail commands at 100 Hz: once 140 m/s on /twist; now rejected or harmless."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    from ucika_msgs.msg import TailCommand

    proc = start_simulator(ros_processes, probe)
    poses = probe.listen(PoseStamped, "/pose", depth=5000)
    twists = probe.listen(TwistStamped, "/twist", depth=5000)
    joints = probe.listen(JointState, "/joint_states", depth=5000)
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")

    def command(angle, velocity, acceleration):
        return TailCommand(angle_rad=angle, velocity_rad_s=velocity, acceleration_rad_s2=acceleration)

    started = time.monotonic()
    # Legal under the former limits (50 rad/s, 5000 rad/s^2), beyond what the tail can do.
    publish_alternating(probe, publisher, command, (1.57, 49.9, 4999.0), 2.0)
    probe.spin_for(1.2)  # diagnostics come once a second
    _, values = diagnostics_status(probe, diagnostics)
    # None taken; how many were counted by now depends on the machine's load, so only "many".
    rejected = int(values["out_of_range"]) if values["accepted"] == "0" else 0
    # Legal under the default limits: at the angle limit, the largest rate and acceleration, alternating.
    publish_alternating(probe, publisher, command, (1.57, 19.9, 1999.0), 2.0)
    assert call_case(probe, proc, Trigger, "/reset", Trigger.Request()).success
    publish_alternating(probe, publisher, command, (1.57, 19.9, 1999.0), 1.0)
    probe.spin_for(1.0)  # commands stop: the watchdog holds the tail
    elapsed = time.monotonic() - started
    assert_states_physical(poses, twists, 10.0, elapsed)
    assert all(abs(msg.position[0]) <= math.pi / 2 + 1e-12 for msg in joints)
    held = joints[-1]
    assert held.velocity[0] == 0.0 and abs(held.position[0]) <= math.pi / 2 + 1e-12
    status = [d for d in diagnostics if len(d.status) > 1]
    assert status and status[-1].status[1].name == "simulator: body state"
    record(rejected >= 20 and still_serving(probe, proc))
    assert rejected >= 20, values  # the former-limit samples are out of range now


@pytest.mark.timeout(150)
def test_a_diverging_body_is_a_reported_fault_never_data(probe, ros_processes):
    """Joint-state mode (x = -2.8e14 m once): a body beyond max_body_speed_mps is reset, logged and an ERROR."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from sensor_msgs.msg import JointState

    limit = 0.08  # a fast tail stroke takes the body past this within a second
    proc = start_simulator(
        ros_processes, probe, "-p", "tail_source:=joint_state", "-r", "measured_joint_states:=/motor/joint_states",
        "-p", f"max_body_speed_mps:={limit}",
    )
    poses = probe.listen(PoseStamped, "/pose", depth=5000)
    twists = probe.listen(TwistStamped, "/twist", depth=5000)
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    publisher = probe.node.create_publisher(JointState, "/motor/joint_states", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")
    # Full-scale alternating encoder readings: every one refused now (the rate or its difference is beyond the limits).
    started = time.monotonic()
    publish_alternating(probe, publisher, lambda p, v: JointState(name=["tail_joint"], position=[p], velocity=[v]), (1.57, 49.9), 2.0)
    probe.spin_for(1.2)  # diagnostics come once a second
    _, values = diagnostics_status(probe, diagnostics)
    refused = int(values["out_of_range"]) if values["accepted"] == "0" else 0
    motor = ros_processes.run_argv(
        sys.executable, HELPERS / "fake_motor.py", "/motor/joint_states", "tail_joint", "0.5", "5.0"
    )
    wait_for_node(probe.node, "fake_tail_motor", timeout=30, proc=motor)

    def body_error():
        return any(len(d.status) > 1 and d.status[1].level == DiagnosticStatus.ERROR for d in diagnostics)

    try:
        probe.spin_until(body_error, 20, "an ERROR on the body state")
    except AssertionError:
        record(False)
        raise
    error = next(d.status[1] for d in diagnostics if len(d.status) > 1 and d.status[1].level == DiagnosticStatus.ERROR)
    values = {kv.key: kv.value for kv in error.values}
    assert_states_physical(poses, twists, limit, time.monotonic() - started)
    logged = "diverged" in process_log(proc) and "max_body_speed_mps" in process_log(proc)
    clear = "max_body_speed_mps = 0.08" in error.message and int(values["faults"]) >= 1 and logged
    ros_processes.stop(motor)
    record(clear and refused >= 20 and still_serving(probe, proc))
    assert clear, (error.message, values)
    assert refused >= 20


# -- 11, 12. parameters and start-up overrides ---------------------------------------------------------


# -- motors physics forbids -------------------------------------------------------------------------

#: Motors an episode request took before, each with status OK: k_e = 0 with R = 1e-300 gave eta_electrical
#: 3.1e297, the ideal drive (R = k_e = 0, unlimited) gave inf, and k_e < k_t a motor drawing less than it converts.
IMPOSSIBLE_MOTORS = [
    ({"back_emf_constant_v_s_per_rad": 0.0, "resistance_ohm": 1e-300}, "back_emf_constant_v_s_per_rad"),
    ({"back_emf_constant_v_s_per_rad": 0.0, "resistance_ohm": 0.0, "supply_voltage_v": math.inf}, "back_emf_constant_v_s_per_rad"),
    ({"back_emf_constant_v_s_per_rad": 0.005}, "torque_constant_nm_per_a = 0.011 and back_emf_constant_v_s_per_rad = 0.005"),
    ({"supply_voltage_v": math.inf, "peak_current_a": math.inf, "continuous_current_a": math.inf}, "supply_voltage_v"),
]


def motor_request_msg(changes):
    """The stand-in motor as a message with ``changes`` set, unchecked (as a client may send it)."""
    from ucika_msgs.msg import MotorParameters as MotorParametersMsg
    from ucika_sim.physics.model_options import STAND_IN_MOTOR

    return MotorParametersMsg(**(STAND_IN_MOTOR.to_dict() | changes))


@pytest.mark.timeout(180)
def test_an_episode_request_for_a_motor_physics_forbids_is_refused_by_name(probe, ros_processes):
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.model_options import PHYSICAL
    from ucika_sim.ros.conversions import design_to_msg, model_options_msg

    proc = start_simulator(ros_processes, probe)
    for changes, words in IMPOSSIBLE_MOTORS:
        request = RunEpisode.Request(design=design_to_msg(TABLE1), duration_s=4.0, steady_start_s=2.0, objective="eta_electrical",
                                     model=model_options_msg(PHYSICAL), motor=motor_request_msg(changes))
        outcome = call_case(probe, proc, RunEpisode, "/run_episode", request).outcome
        clear = outcome.status == EpisodeOutcome.STATUS_INVALID_REQUEST and words in outcome.message and one_line(outcome.message)
        serving = still_serving(probe, proc)
        record(clear and serving, wrong=outcome.status == EpisodeOutcome.STATUS_OK, lost=not serving)
        assert clear, (changes, outcome.status, outcome.eta_electrical, outcome.message)


def motor_cases():
    """(changes, field) of every motor parameter at its bounds and beyond; k_t and k_e together, as they are one constant."""
    from ucika_sim.physics.model_options import MOTOR_BOUNDS

    cases = []
    for name, limits in MOTOR_BOUNDS.items():
        low, high = limits[:2]
        if name == "back_emf_constant_v_s_per_rad":
            continue
        for value in (low, high, low - 0.5 * max(abs(low), 1.0), 2.0 * high + 1.0, math.inf):
            changes = {name: value}
            if name == "torque_constant_nm_per_a":
                changes["back_emf_constant_v_s_per_rad"] = value
            cases.append((changes, name))
    return cases


@pytest.mark.timeout(300)
def test_the_episode_request_and_the_parameter_service_accept_the_same_motors(probe, ros_processes):
    # Before: supply_voltage_v = inf (and the current limits) passed a request, and the parameter service refused it.
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter
    from ucika_msgs.msg import Design as DesignMsg
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode
    from ucika_sim.physics.model_options import PHYSICAL, STAND_IN_MOTOR
    from ucika_sim.ros.conversions import model_options_msg

    proc = start_simulator(ros_processes, probe)

    from ucika_sim.ros.simulator_parameters import MOTOR_PARAMETER_UNITS

    def set_motor(changes):
        """The same motor fields through the parameter service, each in its parameter's unit."""
        parameters = []
        for field, value in changes.items():
            name, scale = MOTOR_PARAMETER_UNITS.get(field, (field, 1.0))
            parameters.append(Parameter(name, value=float(value) * scale).to_parameter_msg())
        return call_case(probe, proc, SetParametersAtomically, "/simulator/set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=parameters)).result

    disagree = []
    for changes, name in motor_cases():
        # An all-zero design is refused after the motor is checked: INVALID_DESIGN means the motor was taken, without an episode run.
        request = RunEpisode.Request(design=DesignMsg(), duration_s=4.0, steady_start_s=2.0, model=model_options_msg(PHYSICAL),
                                     motor=motor_request_msg(changes))
        outcome = call_case(probe, proc, RunEpisode, "/run_episode", request).outcome
        by_request = outcome.status != EpisodeOutcome.STATUS_INVALID_REQUEST
        result = set_motor(changes)
        if result.successful:
            assert set_motor({key: getattr(STAND_IN_MOTOR, key) for key in changes}).successful
        named = by_request or (name in outcome.message and one_line(outcome.message))
        same = by_request == result.successful and named
        record(same, wrong=by_request != result.successful)
        if not same:
            disagree.append(f"{changes}: request {'took' if by_request else 'refused'} it ({outcome.message!r}), "
                            f"parameters {'took' if result.successful else 'refused'} it ({result.reason!r})")
    assert not disagree, "\n".join(disagree)
    assert still_serving(probe, proc)


def forged_motor(**fields):
    """A MotorParameters built past its checks, as no request or parameter can build it any more."""
    import dataclasses

    from ucika_sim.physics.model_options import STAND_IN_MOTOR, MotorParameters

    motor = object.__new__(MotorParameters)
    for name, value in (dataclasses.asdict(STAND_IN_MOTOR) | fields).items():
        object.__setattr__(motor, name, value)
    return motor


def test_physically_impossible_metrics_are_a_status_never_a_result():
    # Before: eta_electrical 3.1e297 with status OK, taken by an optimiser as its best.
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.metrics import EpisodeStatus
    from ucika_sim.physics.model_options import PHYSICAL

    settings = EpisodeSettings(duration_s=4.0, steady_start_s=2.0)
    batch = evaluate_batch([TABLE1], settings, options=PHYSICAL, motor=forged_motor(back_emf_constant_v_s_per_rad=0.0, resistance_ohm=1e-300))
    episode = batch.episode(0)
    clear = (episode.status == EpisodeStatus.UNPHYSICAL.name and "eta_electrical" in episode.message and one_line(episode.message)
             and math.isnan(episode.eta_electrical) and math.isnan(batch.objective("eta_electrical")[0]))
    record(clear, wrong=episode.status == EpisodeStatus.OK.name)
    assert clear, (episode.status, episode.eta_electrical, episode.message)
    # A real motor's episode of the same design is untouched.
    assert evaluate_batch([TABLE1], settings, options=PHYSICAL).episode(0).status == "OK"


@pytest.mark.timeout(120)
def test_bad_parameter_sets_and_tail_frames_are_refused_by_name(probe, ros_processes):
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from ucika_msgs.msg import TailCommand

    proc = start_simulator(ros_processes, probe)
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")

    def set_case(name, value):
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return call_case(probe, proc, SetParameters, "/simulator/set_parameters", request).results[0]

    refusals = [
        ("", 1.0, "a parameter name must not be empty"),
        ("no_such_parameter", 1.0, "no_such_parameter"),
        ("publish_rate_hz", "fast", "publish_rate_hz = 'fast' has the wrong type: string given, double expected"),
        ("episode_steps_per_cycle", 10**12, "episode_steps_per_cycle"),
        ("episode_steps_per_cycle", 2.5, "episode_steps_per_cycle = 2.5 has the wrong type"),
        ("physics_rate_hz", 1e9, "physics_rate_hz"),
        ("max_body_speed_mps", 0.01, "initial_speed_mps"),
    ]
    for name, value, words in refusals:
        result = set_case(name, value)
        clear = not result.successful and words in result.reason and one_line(result.reason)
        record(clear and proc.poll() is None)
        assert clear, (name, value, result.reason)
    # An integer for a double is taken, as a double.
    result = set_case("publish_rate_hz", 20)
    record(result.successful)
    assert result.successful, result.reason
    assert get_parameter(probe, "publish_rate_hz") == 20.0

    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")
    msg = TailCommand()
    msg.header.frame_id = "x" * 100_000
    msg.header.stamp = probe.node.get_clock().now().to_msg()
    publisher.publish(msg)
    probe.spin_for(2.5)
    _, values = diagnostics_status(probe, diagnostics)
    clear = values["bad_frame_id"] == "1" and values["accepted"] == "0" and "frame_id of 100000 characters" in process_log(proc)
    record(clear)
    assert clear, values
    assert still_serving(probe, proc)


@pytest.mark.timeout(120)
def test_bad_commands_sent_ahead_are_refused_by_name_and_never_buffered(probe, ros_processes):
    """A lock-stepped simulator on simulated time, held paused at t = 0, given a stream sent ahead of its stamps
    (what tail_driver's lookahead_s sends) with a NaN, an out-of-order and a too-far-ahead command in it."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool
    from ucika_msgs.msg import TailCommand

    proc = start_simulator(
        ros_processes, probe, "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0", "-p", "lockstep:=true",
        "-p", "publish_rate_hz:=200.0", "-p", "start_paused:=true", "-p", "lockstep_timeout_s:=30.0",
    )
    diagnostics = probe.listen(DiagnosticArray, "/diagnostics")
    clocks = probe.listen(Clock, "/clock")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 100)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")

    def command(stamp_ns, angle=0.0):
        msg = TailCommand(angle_rad=angle)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = "tail_joint"
        return msg

    step_ns = 5_000_000
    for msg in [command(k * step_ns, 0.01) for k in range(5)]:  # t = 0 to 20 ms: taken, 4 of them ahead
        publisher.publish(msg)
    # Sent back to back: the log is throttled per rule, so no refusal hides another's.
    for msg in (command(25_000_000, math.nan), command(10_000_000), command(900_000_000)):
        publisher.publish(msg)
    expected_log = ("non-finite value in tail sample", "is older than the last one (0.020000 s)", "0.900 s is -0.900 s away from now")
    expected_counts = {"accepted": "5", "non_finite": "1", "stale": "2"}

    def counted_and_logged():
        if not diagnostics:
            return False
        values = {kv.key: kv.value for kv in diagnostics[-1].status[0].values}
        return all(values.get(k) == v for k, v in expected_counts.items()) and all(t in process_log(proc) for t in expected_log)

    try:
        probe.spin_until(counted_and_logged, 60, "the three refusals counted and logged")
    except AssertionError:
        pass
    clear = counted_and_logged()
    _, values = diagnostics_status(probe, diagnostics)
    log = process_log(proc)
    record(clear)
    assert clear, (values, log)
    # Resumed, the simulator steps through what it buffered (five steps) and then waits for more.
    assert call_case(probe, proc, SetBool, "/pause", SetBool.Request(data=False)).success
    wanted = {step_ns * k for k in range(1, 6)}
    probe.spin_until(lambda: wanted <= {msg.clock.nanosec for msg in clocks}, 60, "the five buffered steps")
    probe.spin_for(0.5)  # and no step beyond them (a step that is not taken can only be waited for)
    stepped = {msg.clock.nanosec for msg in clocks}
    clear = wanted <= stepped and max(stepped) == 5 * step_ns
    record(clear and proc.poll() is None)
    assert clear, sorted(stepped)
    assert still_serving(probe, proc)


@pytest.mark.timeout(60)
def test_the_tail_driver_refuses_a_lookahead_with_a_forward_position_controller():
    result = subprocess.run(
        [installed_executable("ucika_sim", "tail_driver"), "--ros-args", "-p", "lookahead_s:=0.1", "-p", "forward_position_controller:=true"],
        capture_output=True, text=True, timeout=START_TIMEOUT_S,
    )
    output = (result.stdout + result.stderr).strip()
    clear = result.returncode == 2 and one_line(output) and "cannot start" in output and "lookahead_s > 0 needs forward_position_controller:=false" in output
    record(clear, crashed="Traceback" in output)
    assert clear, output


STARTUP_REFUSALS = [
    (["-p", "episode_steps_per_cycle:=1000000000000"], "episode_steps_per_cycle = 1000000000000 is invalid: out of range [8, 4096]"),
    (["-p", "physics_rate_hz:=1e12"], "physics_rate_hz"),
    (["-p", "frequency_hz:=fast"], "frequency_hz = 'fast' has the wrong type: string given, double expected"),
    (["-p", "fin_span_m:=0.1"], "fin_span_m = 0.1 is invalid"),
    (["-p", "max_body_speed_mps:=0.01"], "max_body_speed_mps = 0.01 is invalid"),
    (["-p", "marker_rate_hz:=1e6"], "marker_rate_hz = 1000000.0 is invalid: out of range [0, 100]"),
    (["-p", "publish_tf:=maybe"], "publish_tf = 'maybe' has the wrong type: string given, bool expected"),
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args, words", STARTUP_REFUSALS, ids=[a[1].split(":=")[0] for a, _ in STARTUP_REFUSALS])
def test_bad_start_up_overrides_are_refused_in_one_line(args, words):
    try:
        result = subprocess.run(
            [installed_executable("ucika_sim", "simulator"), "--ros-args", *args], capture_output=True, text=True, timeout=START_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        record(False, hung=True)
        raise
    output = (result.stdout + result.stderr).strip()
    crashed = "Traceback" in output or result.returncode != 2
    clear = one_line(output) and "cannot start" in output and words in output
    record(clear, crashed=crashed)
    assert not crashed, output
    assert clear, output


@pytest.mark.timeout(90)
def test_an_integer_override_for_a_double_is_taken(probe, ros_processes):
    """``-p publish_rate_hz:=20`` (what most users type) crashed the simulator with a traceback."""
    from geometry_msgs.msg import PoseStamped

    proc = start_simulator(ros_processes, probe, "-p", "publish_rate_hz:=20", "-p", "physics_rate_hz:=500")
    poses = probe.listen(PoseStamped, "/pose")
    try:
        probe.spin_until(lambda: len(poses) >= 20, 15, "20 poses")
    except AssertionError:
        record(False, crashed=proc.poll() is not None)
        raise
    rate = get_parameter(probe, "publish_rate_hz")
    stamps = sorted(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 for msg in poses)
    period = float(np.median(np.diff(stamps)))  # stamps are on the rate's grid
    record(rate == 20.0 and period == pytest.approx(0.05, rel=0.05) and proc.poll() is None)
    assert rate == 20.0 and get_parameter(probe, "physics_rate_hz") == 500.0
    assert period == pytest.approx(0.05, rel=0.05)
    ros_processes.assert_clean_stop(proc)


@pytest.mark.timeout(60)
def test_the_tail_driver_takes_an_integer_rate_too(probe, ros_processes):
    from rcl_interfaces.srv import GetParameters

    proc = ros_processes.run("ucika_sim", "tail_driver", "--ros-args", "-p", "publish_rate_hz:=20", "-p", "autostart:=false")
    wait_for_node(probe.node, "tail_driver", timeout=START_TIMEOUT_S, proc=proc)
    reply = probe.call(GetParameters, "/tail_driver/get_parameters", GetParameters.Request(names=["publish_rate_hz"]))
    value = reply.values[0].double_value
    record(value == 20.0 and proc.poll() is None)
    assert value == 20.0
    ros_processes.assert_clean_stop(proc)


@pytest.mark.parametrize("value", ["1000000000000", "1" + "0" * 30, "0"])
def test_evaluate_refuses_unbounded_steps_per_cycle(value):
    """``ucika-evaluate --steps-per-cycle 1e12`` hung, 1e30 was a numba traceback."""
    try:
        result = subprocess.run(
            [shutil.which("ucika-evaluate"), "--steps-per-cycle", value], capture_output=True, text=True, timeout=60
        )
    except subprocess.TimeoutExpired:
        record(False, hung=True)
        raise
    crashed = "Traceback" in result.stderr or result.returncode != 2
    clear = one_line(result.stderr) and "--steps-per-cycle" in result.stderr and "[4, 4096]" in result.stderr
    record(clear, crashed=crashed)
    assert not crashed and clear, result.stderr


URDF_REFUSALS = [
    (["--L", "0.1"], 2, "fin_span_m"),
    (["--peduncle-height", "5"], 2, "--peduncle-height"),
    (["--base-frame", "base link"], 2, "--base-frame"),
    (["-o", "/proc/no/such/folder/fish.urdf"], 1, "cannot write"),
]


@pytest.mark.parametrize("args, code, words", URDF_REFUSALS, ids=[a[0] for a, _, _ in URDF_REFUSALS])
def test_ucika_urdf_refuses_bad_input_in_one_line(args, code, words, tmp_path):
    argv = [shutil.which("ucika-urdf"), *(["-o", str(tmp_path / "fish.urdf")] if "-o" not in args else []), *args]
    try:
        result = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        record(False, hung=True)
        raise
    crashed = "Traceback" in result.stderr or result.returncode != code
    clear = one_line(result.stderr) and result.stderr.startswith("ucika-urdf: error:") and words in result.stderr
    record(clear and not (tmp_path / "fish.urdf").exists(), crashed=crashed)
    assert not crashed and clear, result.stderr
    assert not (tmp_path / "fish.urdf").exists()  # nothing half-written


@pytest.mark.timeout(120)
def test_a_simulator_waiting_for_its_first_tail_sample_says_so_without_a_warning(probe, ros_processes):
    """Before: every start logged WARN "no valid tail sample for more than 0.2 s", a driver running or not."""
    from ucika_msgs.msg import TailCommand

    proc = start_simulator(ros_processes, probe)
    probe.spin_until(lambda: "waiting for the first tail sample on /tail_command" in process_log(proc), 30, "the waiting line")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)
    probe.spin_until(lambda: publisher.get_subscription_count() > 0, 10, "the simulator's subscription matched")

    def sent_and_followed():
        msg = TailCommand(angle_rad=0.01)
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.header.frame_id = "tail_joint"
        publisher.publish(msg)
        return "following the tail samples on /tail_command" in process_log(proc)

    probe.spin_until(sent_and_followed, 30, "the simulator following the samples")
    log = process_log(proc)
    clear = "no valid tail sample" not in log and "[WARN]" not in log
    record(clear)
    assert clear, log
    assert still_serving(probe, proc)


@pytest.mark.timeout(180)
def test_a_20000_design_request_is_refused_without_a_missing_pose_stamp(probe, ros_processes):
    """Before: the 20,000 refusal outcomes were built and serialised on the live loop's thread, and
    /pose stamps jumped 1.5 s on a busy machine (about 77 states never published)."""
    from geometry_msgs.msg import PoseStamped
    from ucika_msgs.msg import Design, EpisodeOutcome
    from ucika_msgs.srv import RunEpisodeBatch

    from test_simulator_node import stamp_ns

    proc = start_simulator(ros_processes, probe)
    poses = probe.listen(PoseStamped, "/pose", depth=10000)
    probe.spin_until(lambda: len(poses) >= 20, 30, "20 poses")
    before = len(poses)
    request = RunEpisodeBatch.Request(designs=[Design() for _ in range(20000)], duration_s=30.0, steady_start_s=15.0, objective="speed")
    reply = call_case(probe, proc, RunEpisodeBatch, "/run_episode_batch", request, timeout=120)
    after = len(poses)
    probe.spin_until(lambda: len(poses) >= after + 25, 60, "25 poses after the reply")
    stamps = [stamp_ns(msg) for msg in poses[before - 5:]]
    steps = {b - a for a, b in zip(stamps, stamps[1:])}
    refused = (len(reply.outcomes) == 1 and reply.outcomes[0].status == EpisodeOutcome.STATUS_INVALID_REQUEST
               and "20000 designs is more than max_batch_designs = 1024" in reply.outcomes[0].message)
    on_grid = max(abs(step - 20_000_000) for step in steps) <= 1_000  # 50 Hz, every stamp there
    clear = refused and on_grid
    record(clear)
    assert refused, [o.message for o in reply.outcomes[:1]]
    assert on_grid, sorted(steps)[-5:]
    assert still_serving(probe, proc)
