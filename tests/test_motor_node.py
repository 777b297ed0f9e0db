"""The simulator with the motor-driven tail: achieved joint states, motor_state, the
physical model live against its episodes, and the hardware swap-in bypassing the motor."""

import math
import sys

import pytest

from ros_helpers import wait_for_node
from test_simulator_node import HELPERS, probe, start, stamp_s  # noqa: F401  (probe is a fixture)


@pytest.mark.timeout(180)
def test_motor_driven_tail_live_reports_the_motor_and_agrees_with_its_episode(probe, ros_processes):
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState
    from ucika_msgs.msg import MotorState, TailCommand
    from ucika_msgs.srv import RunEpisode
    from ucika_sim.ros import conversions as conv
    from ucika_sim.physics.model_options import PHYSICAL

    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "model:=physical", "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0",
        "-p", "lockstep:=true", "-p", "publish_rate_hz:=200.0",
    )
    poses = probe.listen(PoseStamped, "/pose", depth=10000, matched_timeout=30)
    joints = probe.listen(JointState, "/joint_states", depth=10000, matched_timeout=30)
    motor = probe.listen(MotorState, "/motor_state", depth=10000, matched_timeout=30)
    commands = probe.listen(TailCommand, "/tail_command", depth=10000)
    start(
        ros_processes, probe, "ucika_sim", "tail_driver", "tail_driver",
        "--ros-args", "-p", "use_sim_time:=true", "-p", "publish_rate_hz:=400.0",
    )
    probe.spin_until(lambda: poses and stamp_s(poses[-1]) >= 30.0, 170, "30 s of simulated time")

    # motor_state carries what a driver reports, consistent with the stand-in motor.
    assert len(motor) > 1000
    assert max(abs(msg.current_a) for msg in motor) <= 2.75 + 1e-9
    assert all(abs(msg.duty) <= 1.0 + 1e-9 for msg in motor)
    assert any(msg.electrical_power_w > 0 for msg in motor)
    # joint_states are the achieved tail, not the command: close to it, not equal.
    steady = [msg for msg in joints if stamp_s(msg) > 15.0]
    achieved_amplitude = max(abs(msg.position[0]) for msg in steady)
    assert achieved_amplitude == pytest.approx(math.pi / 60, rel=0.1)
    by_stamp = {round(stamp_s(msg), 4): msg.angle_rad for msg in commands}
    lags = [abs(msg.position[0] - by_stamp[round(stamp_s(msg), 4)]) for msg in steady if round(stamp_s(msg), 4) in by_stamp]
    assert lags and max(lags) > 1e-4 and max(lags) < 0.5 * math.pi / 60
    assert any(abs(msg.effort[0]) > 0 for msg in steady)

    def nearest(t):
        return min(poses, key=lambda msg: abs(stamp_s(msg) - t))

    first, last = nearest(15.0), nearest(30.0)
    live_speed = (last.pose.position.x - first.pose.position.x) / (stamp_s(last) - stamp_s(first))
    request = RunEpisode.Request(use_current_parameters=True, objective="cost_of_transport")
    request.model = conv.model_options_msg(PHYSICAL)
    reply = probe.call(RunEpisode, "/run_episode", request)
    assert reply.outcome.status == 0, reply.outcome.message
    assert reply.outcome.mean_electrical_power_w > 0 and reply.outcome.cost_of_transport > 0
    assert live_speed == pytest.approx(reply.outcome.mean_speed_mps, rel=0.03)


@pytest.mark.timeout(60)
def test_an_episode_request_with_a_bad_motor_is_refused_by_name(probe, ros_processes):
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisodeBatch
    from ucika_sim.ros import conversions as conv
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.model_options import PHYSICAL

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")
    request = RunEpisodeBatch.Request(designs=[conv.design_to_msg(TABLE1)], objective="cost_of_transport")
    request.model = conv.model_options_msg(PHYSICAL)
    request.motor.resistance_ohm = -1.0
    reply = probe.call(RunEpisodeBatch, "/run_episode_batch", request)
    assert reply.outcomes[0].status == EpisodeOutcome.STATUS_INVALID_REQUEST
    assert "resistance_ohm" in reply.outcomes[0].message
    request.motor.resistance_ohm = 2.18
    request.model.tail_model = "hydraulic"
    reply = probe.call(RunEpisodeBatch, "/run_episode_batch", request)
    assert reply.outcomes[0].status == EpisodeOutcome.STATUS_INVALID_REQUEST and "tail_model" in reply.outcomes[0].message
    # The paper's model has no motor: its objectives are refused, the node keeps serving.
    paper = RunEpisodeBatch.Request(designs=[conv.design_to_msg(TABLE1)], objective="cost_of_transport")
    reply = probe.call(RunEpisodeBatch, "/run_episode_batch", paper)
    assert reply.outcomes[0].status == EpisodeOutcome.STATUS_INVALID_REQUEST
    request.model.tail_model = "motor"
    reply = probe.call(RunEpisodeBatch, "/run_episode_batch", request)
    assert reply.outcomes[0].status == EpisodeOutcome.STATUS_OK
    assert reply.outcomes[0].design.gear_ratio == 30.0 and reply.outcomes[0].rms_current_a > 0


@pytest.mark.timeout(120)
def test_the_hardware_swap_in_bypasses_the_motor_model(probe, ros_processes):
    from geometry_msgs.msg import TwistStamped

    start(
        ros_processes, probe, "ucika_sim", "simulator", "simulator",
        "--ros-args", "-p", "model:=physical", "-p", "tail_source:=joint_state", "-r", "measured_joint_states:=/motor/joint_states",
    )
    twists = probe.listen(TwistStamped, "/twist")
    motor = ros_processes.run_argv(sys.executable, HELPERS / "fake_motor.py", "/motor/joint_states", "tail_joint", str(math.pi / 60), "1.502")
    wait_for_node(probe.node, "fake_tail_motor", timeout=30, proc=motor)
    probe.spin_for(6.0)
    # The measured joint drives the fin: no motor model, so no motor_state of the simulator's own.
    assert probe.node.count_publishers("/motor_state") == 0
    recent = [msg.twist.linear.x for msg in twists[-50:]]
    assert recent and sum(recent) / len(recent) > 0.06


@pytest.mark.timeout(120)
def test_motor_state_is_offered_only_while_the_tail_is_motor_driven(probe, ros_processes):
    """Before: the kinematic model advertised a motor_state that never carried a message."""
    from ucika_msgs.msg import MotorState, TailCommand

    from test_simulator_node import set_parameter

    start(ros_processes, probe, "ucika_sim", "simulator", "simulator")

    def offered():
        return probe.node.count_publishers("/motor_state") > 0

    probe.spin_until(lambda: any(name == "/pose" for name, _ in probe.node.get_topic_names_and_types()), 20, "/pose")
    assert not offered()
    assert set_parameter(probe, "tail_model", "motor").successful
    motor = probe.listen(MotorState, "/motor_state")
    publisher = probe.node.create_publisher(TailCommand, "/tail_command", 10)

    def sent_and_reported():
        msg = TailCommand(angle_rad=0.01)
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.header.frame_id = "tail_joint"
        publisher.publish(msg)
        return len(motor) > 0

    probe.spin_until(sent_and_reported, 30, "a motor_state message")
    assert set_parameter(probe, "tail_model", "kinematic").successful
    probe.spin_until(lambda: not offered(), 30, "motor_state withdrawn")
