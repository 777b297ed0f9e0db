"""ucika_msgs: generated Python types, defaults, and transport over the ROS graph.

These are transport tests of the interfaces (a trivial service callback), not
of the physics.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ros_helpers import spin_until, wait_until

pytestmark = pytest.mark.timeout(90)

DESIGN_FIELDS = ['amplitude_rad', 'frequency_hz', 'body_vertical_semi_axis_m',
                 'body_horizontal_semi_axis_m', 'peduncle_length_m', 'fin_span_m',
                 'fin_half_chord_m', 'gear_ratio']

HELPERS = Path(__file__).parent / 'helpers'


def make_design(i=0):
    from ucika_msgs.msg import Design

    return Design(amplitude_rad=0.3 + i, frequency_hz=1.5 + i,
                  body_vertical_semi_axis_m=0.06 + i, body_horizontal_semi_axis_m=0.04 + i,
                  peduncle_length_m=0.05 + i, fin_span_m=0.1 + i, fin_half_chord_m=0.02 + i)


def design_tuple(d):
    return tuple(getattr(d, f) for f in DESIGN_FIELDS)


def test_generated_types_import_and_have_the_agreed_fields():
    from ucika_msgs import msg, srv

    assert list(msg.Design.get_fields_and_field_types()) == DESIGN_FIELDS
    assert set(msg.Design.get_fields_and_field_types().values()) == {'double'}
    assert msg.TailCommand.get_fields_and_field_types() == {
        'header': 'std_msgs/Header', 'angle_rad': 'double', 'velocity_rad_s': 'double',
        'acceleration_rad_s2': 'double'}
    outcome = msg.EpisodeOutcome.get_fields_and_field_types()
    assert outcome['design'] == 'ucika_msgs/Design'
    assert outcome['status'] == 'uint8' and outcome['message'] == 'string'
    for name in ['duration_s', 'steady_start_s', 'mean_speed_mps', 'mean_thrust_n', 'eta_paper',
                 'eta_froude', 'eta_froude_no_regen', 'mean_motor_power_w', 'strouhal',
                 'speed_body_lengths_per_s', 'time_to_steady_s', 'y_offset_m',
                 'y_fluctuation_m', 'objective_value', 'mean_electrical_power_w', 'eta_electrical',
                 'cost_of_transport', 'cost_of_transport_j_per_kg_m', 'energy_per_metre_j_per_m', 'tail_amplitude_rad',
                 'tracking_error_rms_rad', 'tracking_error_ratio', 'voltage_saturation_fraction',
                 'current_saturation_fraction', 'peak_current_a', 'rms_current_a', 'rms_current_ratio',
                 'strouhal_trailing_edge', 'power_balance_error', 'yaw_amplitude_rad', 'mean_heading_rad',
                 'turn_rate_rad_s', 'path_speed_mps', 'turning_radius_m', 'head_excursion_m', 'tail_tip_excursion_m',
                 'tail_tip_excursion_body_lengths']:
        assert outcome[name] == 'double', name
    assert msg.Design().gear_ratio == 30.0  # a design that names no gear ratio gets the default
    assert msg.ModelOptions().tail_model == 'kinematic' and msg.ModelOptions().body_drag_factor == 1.0
    assert msg.ModelOptions().body_yaw is False and msg.ModelOptions().tail_bias_rad == 0.0
    assert msg.MotorParameters().resistance_ohm == 2.18 and msg.MotorParameters().continuous_current_a == 1.4
    motor_state = msg.MotorState.get_fields_and_field_types()
    assert motor_state['voltage_saturated'] == 'boolean' and motor_state['current_a'] == 'double'
    request = srv.RunEpisodeBatch.Request.get_fields_and_field_types()
    assert request['model'] == 'ucika_msgs/ModelOptions' and request['motor'] == 'ucika_msgs/MotorParameters'
    traj = msg.EpisodeTrajectory.get_fields_and_field_types()
    assert traj.pop('sample_period_s') == 'double'
    assert traj == {k: 'sequence<double>' for k in [
        'time_s', 'x_m', 'y_m', 'vx_mps', 'vy_mps', 'heading_rad', 'tail_angle_rad', 'tail_velocity_rad_s',
        'fin_force_x_n', 'fin_force_y_n', 'joint_torque_nm']}
    progress = msg.OptimiserProgress.get_fields_and_field_types()
    assert progress['best_design'] == 'ucika_msgs/Design'
    assert progress['iteration'] == 'uint32' and progress['episodes_total'] == 'uint32'
    swarm = msg.SwarmState.get_fields_and_field_types()
    assert swarm['positions'] == 'sequence<ucika_msgs/Design>'
    assert swarm['personal_best_values'] == 'sequence<double>'
    assert swarm['global_best'] == 'ucika_msgs/Design'
    front = msg.ParetoFront.get_fields_and_field_types()
    assert front['designs'] == 'sequence<ucika_msgs/Design>' and front['objective_values'] == 'sequence<double>'
    assert front['objective_names'] == front['directions'] == 'sequence<string>' and front['rows'] == 'uint32'
    assert srv.RunEpisodeBatch.Request.get_fields_and_field_types()['designs'] == \
        'sequence<ucika_msgs/Design>'
    assert srv.RunEpisodeBatch.Response.get_fields_and_field_types() == {
        'outcomes': 'sequence<ucika_msgs/EpisodeOutcome>'}


def test_defaults_and_status_constants():
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode, RunEpisodeBatch

    req = RunEpisode.Request()
    assert req.duration_s == 30.0
    assert req.steady_start_s == 15.0
    assert req.objective == 'eta_paper'
    assert req.trajectory_sample_period_s == 0.02
    assert req.use_current_parameters is False and req.return_trajectory is False
    batch = RunEpisodeBatch.Request()
    assert (batch.duration_s, batch.steady_start_s, batch.objective) == (30.0, 15.0, 'eta_paper')
    assert list(batch.designs) == []
    assert len(RunEpisode.Response().trajectory.time_s) == 0
    assert (EpisodeOutcome.STATUS_OK, EpisodeOutcome.STATUS_INVALID_DESIGN,
            EpisodeOutcome.STATUS_DIVERGED, EpisodeOutcome.STATUS_NON_FINITE,
            EpisodeOutcome.STATUS_WORKER_FAILED) == (0, 1, 2, 3, 4)
    from ucika_sim.physics.metrics import EpisodeStatus
    # Every status the physics gives has its constant, of the same value, for every consumer of outcomes.
    assert all(getattr(EpisodeOutcome, f'STATUS_{status.name}', None) == status.value for status in EpisodeStatus)
    assert EpisodeOutcome().status == EpisodeOutcome.STATUS_OK


def _subscribe(node, topic, received):
    from ucika_msgs.msg import TailCommand

    return node.create_subscription(TailCommand, topic, received.append, 10)


def test_tail_command_between_two_nodes(make_node, ros_executor):
    from ucika_msgs.msg import TailCommand

    talker, listener = make_node('tail_talker'), make_node('tail_listener')
    ros_executor.add_node(talker)
    ros_executor.add_node(listener)
    received = []
    _subscribe(listener, 'tail_command', received)
    pub = talker.create_publisher(TailCommand, 'tail_command', 10)
    assert wait_until(lambda: pub.get_subscription_count() > 0, timeout=10)

    sent = TailCommand()
    sent.header.frame_id = 'tail_joint'
    sent.header.stamp.sec = 12
    sent.angle_rad, sent.velocity_rad_s, sent.acceleration_rad_s2 = 0.25, -1.5, 9.75
    pub.publish(sent)
    assert spin_until(ros_executor, lambda: received, timeout=10), 'no TailCommand received'
    got = received[0]
    assert (got.angle_rad, got.velocity_rad_s, got.acceleration_rad_s2) == (0.25, -1.5, 9.75)
    assert got.header.frame_id == 'tail_joint' and got.header.stamp.sec == 12


def test_tail_command_from_another_process(ros_node, ros_executor, ros_processes):
    """Cross-process: a helper process publishes, this process subscribes."""
    ros_executor.add_node(ros_node)
    received = []
    _subscribe(ros_node, 'tail_command_xproc', received)
    proc = ros_processes.run_argv(sys.executable, HELPERS / 'tail_command_talker.py',
                                  'tail_command_xproc', '-0.5', '3.25', '-12.0')
    assert spin_until(ros_executor, lambda: received or proc.poll() is not None, timeout=20)
    assert received, f'helper exited with {proc.returncode} before publishing'
    got = received[-1]
    assert (got.angle_rad, got.velocity_rad_s, got.acceleration_rad_s2) == (-0.5, 3.25, -12.0)
    assert got.header.frame_id == 'tail_joint' and got.header.stamp.sec > 0
    ros_processes.assert_clean_stop(proc)


def _call(executor, client, request, timeout=10.0):
    assert client.wait_for_service(timeout_sec=timeout), f'{client.srv_name} not available'
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), f'no response from {client.srv_name} within {timeout} s'
    return future.result()


def test_run_episode_round_trip(make_node, ros_executor):
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisode

    def handle(request, response):
        out = response.outcome
        out.design = request.design
        out.duration_s = request.duration_s
        out.steady_start_s = request.steady_start_s
        out.objective_value = 2.0 * request.design.frequency_hz
        out.status = EpisodeOutcome.STATUS_OK
        out.message = f'{request.objective} current={request.use_current_parameters}'
        if request.return_trajectory:
            period = request.trajectory_sample_period_s
            response.trajectory.sample_period_s = period
            response.trajectory.time_s = [i * period for i in range(4)]
            response.trajectory.x_m = [0.0, 0.1, 0.2, 0.3]
        return response

    server, client_node = make_node('episode_server'), make_node('episode_client')
    server.create_service(RunEpisode, 'run_episode', handle)
    client = client_node.create_client(RunEpisode, 'run_episode')
    ros_executor.add_node(server)
    ros_executor.add_node(client_node)

    request = RunEpisode.Request(design=make_design(), duration_s=12.0, steady_start_s=6.0,
                                 objective='speed', return_trajectory=True,
                                 trajectory_sample_period_s=0.5)
    response = _call(ros_executor, client, request)
    assert design_tuple(response.outcome.design) == design_tuple(make_design())
    assert (response.outcome.duration_s, response.outcome.steady_start_s) == (12.0, 6.0)
    assert response.outcome.objective_value == pytest.approx(3.0)
    assert response.outcome.message == 'speed current=False'
    assert response.trajectory.sample_period_s == 0.5
    assert list(response.trajectory.time_s) == [0.0, 0.5, 1.0, 1.5]
    assert list(response.trajectory.x_m) == [0.0, 0.1, 0.2, 0.3]

    # Defaults travel too; no trajectory unless asked.
    response = _call(ros_executor, client, RunEpisode.Request(use_current_parameters=True))
    assert response.outcome.duration_s == 30.0
    assert response.outcome.message == 'eta_paper current=True'
    assert len(response.trajectory.time_s) == 0


def test_run_episode_batch_round_trip(make_node, ros_executor):
    from ucika_msgs.msg import EpisodeOutcome
    from ucika_msgs.srv import RunEpisodeBatch

    def handle(request, response):
        outcomes = []
        for i, design in enumerate(request.designs):
            out = EpisodeOutcome(design=design, duration_s=request.duration_s,
                                 steady_start_s=request.steady_start_s,
                                 objective_value=float(i))
            if design.amplitude_rad > 2.0:
                out.status = EpisodeOutcome.STATUS_INVALID_DESIGN
                out.message = 'amplitude_rad out of bounds'
            outcomes.append(out)
        response.outcomes = outcomes
        return response

    server, client_node = make_node('batch_server'), make_node('batch_client')
    server.create_service(RunEpisodeBatch, 'run_episode_batch', handle)
    client = client_node.create_client(RunEpisodeBatch, 'run_episode_batch')
    ros_executor.add_node(server)
    ros_executor.add_node(client_node)

    designs = [make_design(i) for i in range(3)]
    response = _call(ros_executor, client,
                     RunEpisodeBatch.Request(designs=designs, duration_s=8.0,
                                             objective='eta_froude'))
    assert len(response.outcomes) == 3
    for i, out in enumerate(response.outcomes):
        assert design_tuple(out.design) == design_tuple(designs[i])
        assert (out.duration_s, out.steady_start_s, out.objective_value) == (8.0, 15.0, float(i))
    assert [o.status for o in response.outcomes] == [
        EpisodeOutcome.STATUS_OK, EpisodeOutcome.STATUS_OK, EpisodeOutcome.STATUS_INVALID_DESIGN]
    assert response.outcomes[2].message == 'amplitude_rad out of bounds'


#: tf2_msgs/msg/TFMessage's type hash in ROS 2 Jazzy (the hash robot_state_publisher's /tf carries).
OFFICIAL_TF_MESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


def stand_ins_needed(env=None):
    from ros_helpers import REPO_ROOT

    result = subprocess.run(['bash', str(REPO_ROOT / 'scripts' / 'stand_ins.sh'), str(REPO_ROOT)],
                            capture_output=True, text=True, timeout=30, env=env, check=True)
    return result.stdout.split()


def test_tf2_msgs_has_the_official_type_hash_and_a_stand_in_only_where_it_is_missing():
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    from ros_helpers import INSTALL_DIR
    from tf2_msgs.msg import TFMessage

    share = Path(get_package_share_directory('tf2_msgs'))
    hashes = json.loads((share / 'msg' / 'TFMessage.json').read_text())['type_hashes']
    assert hashes[0] == {'type_name': 'tf2_msgs/msg/TFMessage', 'hash_string': OFFICIAL_TF_MESSAGE_HASH}
    assert TFMessage.get_fields_and_field_types() == {'transforms': 'sequence<geometry_msgs/TransformStamped>'}
    needed = 'tf2_msgs' in stand_ins_needed()
    assert needed == (INSTALL_DIR / 'tf2_msgs').is_dir()  # built exactly where no real one is installed
    assert needed == (Path(get_package_prefix('tf2_msgs')) == INSTALL_DIR / 'tf2_msgs')
    # visualization_msgs comes with the wheels' common interfaces: no stand-in.
    assert not Path(get_package_prefix('visualization_msgs')).is_relative_to(INSTALL_DIR)


def test_a_real_tf2_msgs_anywhere_on_the_prefix_path_means_no_stand_in(tmp_path):
    from ros_helpers import INSTALL_DIR

    empty, real = tmp_path / 'empty', tmp_path / 'real'
    empty.mkdir()
    (real / 'share' / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (real / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'tf2_msgs').touch()
    own = INSTALL_DIR / 'tf2_msgs'  # the workspace's own stand-in never counts as the real one
    assert stand_ins_needed(dict(os.environ, AMENT_PREFIX_PATH=f'{own}:{empty}')) == ['tf2_msgs']
    assert stand_ins_needed(dict(os.environ, AMENT_PREFIX_PATH=f'{own}:{empty}:{real}')) == []


def test_an_outcome_from_a_bag_older_than_energy_per_metre_gets_it_derived():
    from types import SimpleNamespace

    from ucika_optimiser.ros import records as rr
    from ucika_optimiser.run import RunSettings, in_process_evaluator, objective_value
    from ucika_sim.ros import conversions as conv
    from ucika_sim.physics.design import TABLE1

    settings = RunSettings.physical()
    record = in_process_evaluator(settings)(TABLE1.as_array()[None, :])[0]
    outcome = rr.outcome_from_record(record, settings, objective_value(record, settings))
    assert rr.record_from_outcome(outcome).metrics['energy_per_metre'] == record.metrics['energy_per_metre']
    fields = {name: getattr(outcome, name) for name in outcome.get_fields_and_field_types()}
    old = SimpleNamespace(**{k: v for k, v in fields.items() if k != conv.OUTCOME_FIELDS['energy_per_metre']})
    derived = rr.record_from_outcome(old).metrics
    assert derived['energy_per_metre'] == pytest.approx(
        record.metrics['mean_electrical_power'] / record.metrics['mean_speed'], rel=1e-12)
    assert derived['energy_per_metre'] > 0
