"""The planar model through the stack: its options, messages, trajectories, live loop and run settings."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ucika_sim.physics.batch import evaluate_batch, simulate_trajectory
from ucika_sim.physics.design import TABLE1
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import METRIC_NAMES, PLANAR_METRIC_NAMES
from ucika_sim.physics.model import harmonic_tail
from ucika_sim.physics.model_options import PAPER, PHYSICAL, PLANAR_MODEL, PRESETS, ModelOptions

SHORT = EpisodeSettings(duration_s=6.0, steady_start_s=3.0)
TURNING = PLANAR_MODEL.replace(tail_model="kinematic", tail_bias_rad=0.15)


def test_the_planar_preset_is_the_physical_model_with_the_yaw():
    assert PRESETS["planar"] == PHYSICAL.replace(body_yaw=True)
    assert [options.family for options in (PAPER, PHYSICAL, PLANAR_MODEL)] == ["paper", "physical", "planar"]
    assert PHYSICAL.planar is None and PLANAR_MODEL.planar.tail_bias_rad == 0.0
    assert TURNING.planar.tail_bias_rad == 0.15 and TURNING.planar.yaw_free


@pytest.mark.parametrize(
    "changes, words",
    [
        (dict(tail_bias_rad=0.1), ["tail_bias_rad", "body_yaw"]),  # a held heading cannot turn
        (dict(body_yaw=True, tail_bias_rad=0.6), ["tail_bias_rad", "0.523599"]),
        (dict(body_yaw=True, tail_bias_rad=math.nan), ["tail_bias_rad", "finite"]),
        (dict(body_yaw="yes"), ["body_yaw", "true or false"]),
    ],
)
def test_model_options_refuse_a_bias_they_cannot_honour(changes, words):
    with pytest.raises(ValueError) as error:
        ModelOptions(**changes)
    for word in words:
        assert word in str(error.value)


def test_a_model_options_message_of_the_older_definition_means_a_held_heading():
    from ucika_sim.ros import conversions as conv

    recorded = conv.model_options_msg(PHYSICAL)
    older = SimpleNamespace(**{name: getattr(recorded, name) for name in PHYSICAL.to_dict() if name not in ("body_yaw", "tail_bias_rad")})
    assert conv.model_options_from_msg(older) == PHYSICAL
    assert conv.model_options_from_msg(conv.model_options_msg(TURNING)) == TURNING


def test_the_batch_takes_the_planar_model_from_the_options():
    from ucika_sim.physics.planar_batch import evaluate_planar_batch

    by_options = evaluate_batch([TABLE1], SHORT, options=TURNING)
    direct = evaluate_planar_batch([TABLE1], SHORT, options=TURNING)
    np.testing.assert_array_equal(by_options.values, direct.values)
    episode = by_options.episode(0)
    assert episode.ok and episode.turn_rate < 0 and 0 < episode.turning_radius < 100
    # The planar columns of a 2-DOF episode are NaN: no heading was integrated.
    assert all(math.isnan(value) for value in evaluate_batch([TABLE1], SHORT, options=PHYSICAL).values[0, -len(PLANAR_METRIC_NAMES):])


def test_a_planar_trajectory_carries_the_heading_and_world_frame_velocities():
    from ucika_sim.ros import conversions as conv

    trajectory = simulate_trajectory(TABLE1, SHORT, 0.005, options=TURNING)
    assert trajectory.status == 0 and trajectory.heading_rad[-1] < -0.1
    msg = conv.trajectory_msg(trajectory, 0.005)
    x, y, t = np.array(msg.x_m), np.array(msg.y_m), np.array(msg.time_s)
    # The message's velocities are the world's: the positions' rates, whatever the heading.
    np.testing.assert_allclose(np.gradient(x, t)[5:-5], np.array(msg.vx_mps)[5:-5], atol=2e-4)
    np.testing.assert_allclose(np.gradient(y, t)[5:-5], np.array(msg.vy_mps)[5:-5], atol=2e-4)
    assert np.array(msg.heading_rad) == pytest.approx(trajectory.heading_rad)
    held = conv.trajectory_msg(simulate_trajectory(TABLE1, SHORT, 0.5, options=PHYSICAL), 0.5)
    assert set(held.heading_rad) == {0.0}


def test_the_run_bag_draws_the_planar_fish_turned():
    from ucika_optimiser.ros import records as rr
    from ucika_sim.ros import conversions as conv

    trajectory = conv.trajectory_msg(simulate_trajectory(TABLE1, SHORT, 0.1, options=TURNING), 0.1)
    messages = dict(list(rr.trajectory_messages(trajectory, design=TABLE1, options=TURNING))[-1][1])
    pose, twist = messages[rr.BEST_POSE_TOPIC], messages[rr.BEST_TWIST_TOPIC]
    heading = trajectory.heading_rad[-1]
    assert 2.0 * math.atan2(pose.pose.orientation.z, pose.pose.orientation.w) == pytest.approx(heading)
    # The twist is in base_link: the world velocity turned back by the heading.
    vx, vy = trajectory.vx_mps[-1], trajectory.vy_mps[-1]
    assert twist.twist.linear.x == pytest.approx(math.cos(heading) * vx + math.sin(heading) * vy)
    assert twist.twist.linear.y == pytest.approx(-math.sin(heading) * vx + math.cos(heading) * vy)
    body = messages[rr.TF_TOPIC].transforms[0]
    assert 2.0 * math.atan2(body.transform.rotation.z, body.transform.rotation.w) == pytest.approx(heading)
    # An EpisodeTrajectory without headings (a bag of the older definition) is drawn with the heading held.
    older = SimpleNamespace(**{name: getattr(trajectory, name) for name in trajectory.get_fields_and_field_types() if name != "heading_rad"})
    pose = dict(list(rr.trajectory_messages(older))[-1][1])[rr.BEST_POSE_TOPIC]
    assert (pose.pose.orientation.z, pose.pose.orientation.w) == (0.0, 1.0)


@pytest.mark.parametrize("tail_model", ["kinematic", "motor"])
def test_the_live_loop_follows_the_planar_episode(tail_model):
    from ucika_sim.physics.live import LiveSimulation

    options = TURNING.replace(tail_model=tail_model)
    trajectory = simulate_trajectory(TABLE1, SHORT, 1.0, options=options)
    live = LiveSimulation(TABLE1, options=options)
    omega = 2.0 * math.pi * TABLE1.frequency_hz
    headings = []
    for k in range(1, 601):  # commands at 100 Hz, as the tail driver sends them
        stamp = (k - 1) * 0.01
        theta, dtheta, ddtheta = harmonic_tail(stamp, TABLE1.amplitude_rad, omega)
        live.advance_to(k * 0.01, (stamp, theta + 0.15, dtheta, ddtheta))
        if k % 100 == 0:
            headings.append(live.heading_rad)
    assert live.planar and len(live.state) == len(trajectory.states[0])
    # The live loop holds the motor's modes through a 1 ms step; the episode locates every switch.
    np.testing.assert_allclose(headings, trajectory.heading_rad[1:], rtol=0.02, atol=2e-4)
    assert live.yaw_rate_rad_s != 0.0 and math.isfinite(live.tail_motion((0.15, 0.0, 0.0))[2])


def test_run_settings_of_the_planar_model():
    from ucika_optimiser.rules import binding_limits, ineligibility
    from ucika_optimiser.run import EpisodeRecord, RunSettings

    settings = RunSettings.preset("planar")
    assert settings.model == PLANAR_MODEL and settings.max_tail_tip_excursion_body_lengths == 0.0
    assert settings.objective == "eta_electrical" and RunSettings.preset("physical").max_tail_tip_excursion_body_lengths == 0.2
    with pytest.raises(ValueError, match="model = 'bogus'"):
        RunSettings.preset("bogus")
    with pytest.raises(ValueError, match="max_turning_radius_m.*planar model"):
        RunSettings.physical(max_turning_radius_m=1.0)
    # Rules of steadiness aside (a 6 s episode is not steady), the turning radius decides.
    turning = RunSettings.planar(model=TURNING.replace(tail_model="motor"), max_turning_radius_m=1.0, min_mean_speed_mps=0.0,
                                 require_steady=False)
    assert RunSettings.from_dict(turning.to_dict()) == turning
    batch = evaluate_batch([TABLE1], SHORT, options=turning.model)
    record = EpisodeRecord(batch.designs[0], {name: float(batch[name][0]) for name in METRIC_NAMES}, int(batch.status[0]))
    radius = record.metrics["turning_radius"]
    assert radius > 1.0 and ineligibility(record, turning) == f"turning radius {radius:.3g} m beyond 1 m"
    loose = dataclasses.replace(turning, max_turning_radius_m=radius * 1.005)
    assert ineligibility(record, loose) == ""
    assert any(line.startswith("turning radius at its limit") for line in binding_limits(record, loose))


def test_a_turn_is_no_yaw_and_has_no_lateral_excursion():
    settings = EpisodeSettings()
    straight, turning = (evaluate_batch([TABLE1], settings, options=TURNING.replace(tail_bias_rad=bias)).episode(0)
                         for bias in (0.0, 0.4))
    assert abs(turning.turn_rate) * 15.0 > 0.05 and abs(straight.turn_rate) * 15.0 < 0.05
    # The heading's ramp is the turn, not the stroke's yaw: the amplitude comes from the yaw rate.
    ramp_only = abs(turning.turn_rate) * 15.0 / math.sqrt(12.0) * math.sqrt(2.0)
    assert turning.yaw_amplitude < ramp_only and turning.yaw_amplitude == pytest.approx(straight.yaw_amplitude, rel=0.3)
    # Straight, it is about the heading's own swing, sqrt(2) RMS about its mean from the samples (which
    # also holds the slow drift and the stroke's harmonics: within 10%).
    trajectory = simulate_trajectory(TABLE1, settings, 0.001, options=TURNING.replace(tail_bias_rad=0.0))
    window = trajectory.heading_rad[trajectory.time_s >= 30.0 - 22 / TABLE1.frequency_hz]
    assert straight.yaw_amplitude == pytest.approx(math.sqrt(2.0) * window.std(), rel=0.1)
    assert straight.yaw_amplitude > 0.01
    assert math.isfinite(straight.head_excursion) and straight.head_excursion > 0
    assert math.isnan(turning.head_excursion) and math.isnan(turning.tail_tip_excursion_body_lengths)
