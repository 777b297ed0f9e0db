"""The live simulation core: tail input validation, watchdog, and agreement with episodes."""

import math

import numpy as np
import pytest

from ucika_sim.physics.batch import evaluate_batch
from ucika_sim.physics.design import TABLE1
from ucika_sim.physics.live import MAX_EXTRAPOLATION_S, MAX_PENDING_SAMPLES, DivergedError, LiveSimulation, TailInput, TailLimits, tail_at
from ucika_sim.physics.model_options import PHYSICAL
from ucika_sim.physics.model import harmonic_tail

OMEGA = 2 * math.pi * TABLE1.frequency_hz


def test_tail_at_extrapolates_a_harmonic_sample():
    t0 = 0.3
    sample = np.array([t0, *harmonic_tail(t0, TABLE1.amplitude_rad, OMEGA)])
    for lag in (0.0, 0.005, 0.01):
        exact = harmonic_tail(t0 + lag, TABLE1.amplitude_rad, OMEGA)
        assert tail_at(t0 + lag, sample)[0] == pytest.approx(exact[0], abs=TABLE1.amplitude_rad * 1e-3)
    assert tail_at(t0 - 1.0, sample)[0] == sample[1]  # never extrapolates backwards
    late = tail_at(t0 + 10.0, sample)  # far past the last sample: held where extrapolation stops
    assert late == pytest.approx((tail_at(t0 + MAX_EXTRAPOLATION_S, sample)[0], 0.0, 0.0))


def test_valid_samples_are_taken_and_bad_ones_counted():
    tail = TailInput(limits=TailLimits(max_angle_rad=1.0, max_age_s=0.5))
    assert tail.offer(1.0, 0.1, 0.2, 0.3, now_s=1.0) is None
    assert "non-finite" in tail.offer(1.01, math.nan, 0.0, 0.0, now_s=1.01)
    assert "non-finite" in tail.offer(1.01, 0.0, math.inf, 0.0, now_s=1.01)
    assert "angle" in tail.offer(1.01, 1.5, 0.0, 0.0, now_s=1.01)
    assert "stale" not in (tail.offer(1.02, 0.0, 0.0, 0.0, now_s=1.02) or "")
    assert "away from now" in tail.offer(0.2, 0.0, 0.0, 0.0, now_s=1.03)  # too old
    assert "away from now" in tail.offer(2.0, 0.0, 0.0, 0.0, now_s=1.03)  # from the future
    assert "older than the last" in tail.offer(1.015, 0.0, 0.0, 0.0, now_s=1.03)
    assert tail.counts == {"accepted": 2, "non_finite": 2, "out_of_range": 1, "stale": 3, "bad_frame_id": 0, "buffer_full": 0}
    assert tail.sample[0] == 1.02  # rejected samples never replaced the latest valid one


def test_samples_sent_ahead_wait_for_their_stamp():
    tail = TailInput(limits=TailLimits(max_age_s=0.5))
    assert tail.offer(1.0, 0.1, 0.0, 0.0, now_s=1.0) is None
    assert tail.offer(1.01, 0.2, 0.0, 0.0, now_s=1.0) is None  # ahead of now: buffered
    assert tail.offer(1.02, 0.3, 0.0, 0.0, now_s=1.0) is None
    assert tail.sample[1] == 0.1 and len(tail.pending) == 2 and tail.newest_stamp_s == 1.02
    assert tail.tail(1.005)[0][1] == 0.1  # not yet
    assert tail.tail(1.01)[0][1] == 0.2  # at its stamp
    assert tail.tail(1.05)[0][1] == 0.3 and not tail.pending  # a step past two stamps lands on the newer
    assert tail.counts["accepted"] == 3


def test_a_first_sample_sent_ahead_leaves_the_tail_held_until_its_stamp():
    """The replay's first commands arrive before their stamps: until one is due there is nothing to follow."""
    tail = TailInput(limits=TailLimits(max_age_s=0.5))
    assert tail.offer(1.1, 0.2, 0.0, 0.0, now_s=1.0) is None and tail.sample is None
    held, event = tail.tail(1.0)
    assert held.shape == (5,) and held[1] == 0.0 and held[2] == 0.0 and event == "waiting"
    assert tail.tail(1.05)[1] is None and tail.tail(1.05)[0][1] == 0.0  # still held, no event
    sample, event = tail.tail(1.1)
    assert sample[1] == 0.2 and event == "resumed"


def test_bad_samples_sent_ahead_are_refused_and_never_buffered():
    tail = TailInput(limits=TailLimits(max_age_s=0.5))
    assert tail.offer(1.02, 0.3, 0.0, 0.0, now_s=1.0) is None
    assert "non-finite" in tail.offer(1.03, math.nan, 0.0, 0.0, now_s=1.0)
    assert "older than the last one (1.020000 s)" in tail.offer(1.015, 0.0, 0.0, 0.0, now_s=1.0)  # out of order
    assert "away from now" in tail.offer(1.6, 0.0, 0.0, 0.0, now_s=1.0)  # further ahead than max_age_s
    assert [sample[0] for sample in tail.pending] == [1.02]
    flood = TailInput(limits=TailLimits(max_age_s=0.5))
    for k in range(1, MAX_PENDING_SAMPLES + 1):
        assert flood.offer(1e-4 * k, 0.0, 0.0, 0.0, now_s=0.0) is None
    assert "already waiting" in flood.offer(0.2, 0.0, 0.0, 0.0, now_s=0.0)
    assert len(flood.pending) == MAX_PENDING_SAMPLES and flood.counts["buffer_full"] == 1


@pytest.mark.parametrize("lookahead_steps", [1, 20])
def test_a_buffered_command_stream_swims_exactly_as_one_command_per_step(lookahead_steps):
    """The lock-stepped replay's two ways of feeding the simulator, 200 Hz steps of the motor-driven
    tail: a command arriving at its step, or commands sent ``lookahead_steps`` ahead. Tolerance: none."""
    step, steps = 0.005, 400

    def command(k):
        t = k * step
        return (t, *harmonic_tail(t, TABLE1.amplitude_rad, OMEGA))

    def swim(ahead):
        sim, tail = LiveSimulation(TABLE1, options=PHYSICAL), TailInput()
        sent = 0
        for k in range(steps):
            now = k * step
            while sent <= k + ahead:
                assert tail.offer(*command(sent), now_s=now) is None
                sent += 1
            sample, _ = tail.tail(now)
            assert sample[0] == pytest.approx(now)  # the step's own command, not a later one
            sim.advance_to((k + 1) * step, sample)
        return sim.state.copy()

    assert np.array_equal(swim(0), swim(lookahead_steps))


def test_watchdog_holds_the_tail_and_resumes():
    tail = TailInput(timeout_s=0.2)
    _, event = tail.tail(0.0)
    assert event == "waiting" and tail.holding  # nothing received yet: held at 0, not a fault
    tail.offer(1.0, 0.05, 1.0, 0.0, now_s=1.0)
    sample, event = tail.tail(1.1)
    assert event == "resumed" and sample[1] == 0.05
    held, event = tail.tail(1.3)  # 0.3 s without a sample
    assert event == "stopped"
    assert held[1] == pytest.approx(0.05 + 1.0 * MAX_EXTRAPOLATION_S)  # where the tail got to
    assert held[2] == 0.0 and held[3] == 0.0
    _, event = tail.tail(1.4)
    assert event is None  # reported once
    tail.offer(1.5, 0.0, 0.0, 0.0, now_s=1.5)
    _, event = tail.tail(1.5)
    assert event == "resumed" and not tail.holding


def test_measured_joint_states_give_rate_and_acceleration():
    tail = TailInput()
    for k in range(5):
        t = 0.01 * k
        assert tail.offer_measurement(t, 0.5 * t**2, None, now_s=t) is None
    # position 0.5 t^2: the velocity by differences lags half a step, the acceleration is 1.
    assert tail.sample[2] == pytest.approx(0.04 - 0.005, abs=1e-12)
    assert tail.sample[3] == pytest.approx(1.0)
    assert "non-finite" in tail.offer_measurement(0.05, math.nan, None, now_s=0.05)


def drive_with_commands(sim, duration_s, command_rate_hz, record=(15.0, 30.0)):
    positions = {}
    period = 1.0 / command_rate_hz
    for k in range(1, int(round(duration_s * command_rate_hz)) + 1):
        t_command = (k - 1) * period
        sample = (t_command, *harmonic_tail(t_command, TABLE1.amplitude_rad, OMEGA))
        sim.advance_to(k * period, sample)
        for mark in record:
            if abs(k * period - mark) < 1e-9:
                positions[mark] = sim.state[0]
    return positions


def test_live_simulation_driven_by_100hz_commands_matches_the_episode():
    sim = LiveSimulation(TABLE1, physics_rate_hz=1000.0)
    positions = drive_with_commands(sim, 30.0, 100.0)
    live_speed = (positions[30.0] - positions[15.0]) / 15.0
    episode_speed = evaluate_batch([TABLE1])["mean_speed"][0]
    assert live_speed == pytest.approx(episode_speed, rel=0.01)


def test_held_tail_glides_to_rest_and_reset_restores_the_start():
    sim = LiveSimulation(TABLE1)
    held = (0.0, 0.0, 0.0, 0.0)
    sim.advance_to(5.0, held)
    assert 0 < sim.state[2] < 0.05 and sim.state[1] == 0.0
    sim.reset()
    # The body's four states; the physical model's tail states (angle, rate) stay at rest.
    assert list(sim.state[:4]) == [0.0, 0.0, 0.05, 0.0] and not sim.state[4:].any()
    assert sim.time_s == 5.0


def test_non_finite_state_raises_and_keeps_the_old_state():
    sim = LiveSimulation(TABLE1)
    sim.advance_to(1.0, (0.0, 0.0, 0.0, 0.0))
    before = sim.state.copy()
    sim.coefficients = sim.coefficients.copy()
    sim.coefficients[5] = 0.0  # zero mass
    with pytest.raises(FloatingPointError, match="non-finite"):
        sim.advance_to(2.0, (1.0, 0.1, 1.0, 0.0))
    assert np.array_equal(sim.state, before) and sim.time_s == 1.0


def test_default_limits_are_what_the_tail_can_do():
    limits = TailLimits()
    # The fastest harmonic stroke of the design bounds (30 deg at 5 Hz) fits inside them ...
    amplitude, omega = math.radians(30.0), 2 * math.pi * 5.0
    assert amplitude * omega < limits.max_velocity_rad_s and amplitude * omega**2 < limits.max_acceleration_rad_s2
    # ... and the full-scale samples that drove the model to 1e14 m do not.
    tail = TailInput(limits=limits)
    assert "velocity" in tail.offer(0.0, 1.57, 49.9, 0.0, now_s=0.0)
    assert "acceleration" in tail.offer(0.0, 1.57, 0.0, 4999.0, now_s=0.0)


def test_extrapolated_and_held_angles_stay_within_the_limit():
    limit = 1.0
    tail = TailInput(timeout_s=0.2, limits=TailLimits(max_angle_rad=limit))
    # Legal at its stamp, at the limit and moving outwards at the largest legal rate.
    assert tail.offer(1.0, 0.99, 19.9, 1999.0, now_s=1.0) is None
    for lag in (0.001, 0.01, 0.05, 1.0):
        theta, dtheta, ddtheta = tail_at(1.0 + lag, tail.sample)
        assert abs(theta) <= limit
    assert tail_at(1.05, tail.sample) == (limit, 0.0, 0.0)  # stopped at the limit, not moving on
    held, event = tail.tail(1.5)
    assert event == "stopped" and held[1] == limit and held[2] == held[3] == 0.0
    # Limits narrowed after the sample: the hold obeys the limits in force.
    tail = TailInput(timeout_s=0.2, limits=TailLimits(max_angle_rad=1.5))
    tail.offer(1.0, 1.4, 0.0, 0.0, now_s=1.0)
    tail.limits = TailLimits(max_angle_rad=0.5)
    held, _ = tail.tail(1.5)
    assert held[1] == 0.5


def test_overlong_frame_ids_are_refused_and_counted():
    tail = TailInput()
    assert tail.check_frame_id("tail_joint") is None and tail.check_frame_id("") is None
    reason = tail.check_frame_id("x" * 100_000)
    assert "frame_id" in reason and "256" in reason
    assert tail.counts["bad_frame_id"] == 1


def test_a_body_faster_than_the_limit_is_a_divergence():
    sim = LiveSimulation(TABLE1, max_body_speed_mps=0.04)
    with pytest.raises(DivergedError, match="speed 0.05 m/s beyond max_body_speed_mps = 0.04"):
        sim.advance_to(0.01, (0.0, 0.0, 0.0, 0.0))  # starts at 0.05 m/s: already beyond
    assert sim.time_s == 0.0
    sim.max_body_speed_mps = 1.0
    sim.advance_to(0.01, (0.0, 0.0, 0.0, 0.0))
    assert sim.time_s == 0.01


def test_divergence_keeps_the_old_state():
    sim = LiveSimulation(TABLE1, max_body_speed_mps=1.0)
    sim.advance_to(0.5, (0.0, 0.0, 0.0, 0.0))
    before = sim.state.copy()
    sim.state[2] = 2.0  # a body moving at twice the limit
    start = sim.state.copy()
    with pytest.raises(DivergedError, match="max_body_speed_mps"):
        sim.advance_to(0.6, (0.0, 0.0, 0.0, 0.0))
    assert np.array_equal(sim.state, start) and sim.time_s == 0.5
    assert not np.array_equal(before, start)
    with pytest.raises(ValueError, match="max_body_speed_mps"):
        LiveSimulation(TABLE1, max_body_speed_mps=math.nan)


def mean_joint_power_of_a_live_swim(command_rate_hz, duration_s=8.0, steady_start_s=4.0, sample_rate_hz=1000.0):
    """Mean joint power tau_j dtheta2 [W] of the motor-driven live tail over the episode's whole-cycle
    window, the command given as the tail driver gives it: a harmonic sample every 1 / command_rate_hz."""
    sim = LiveSimulation(TABLE1, physics_rate_hz=1000.0, options=PHYSICAL)
    cycles = math.floor((duration_s - steady_start_s) * TABLE1.frequency_hz)
    window_start = duration_s - cycles / TABLE1.frequency_hz
    period = 1.0 / sample_rate_hz
    powers = []
    for k in range(1, int(round(duration_s * sample_rate_hz)) + 1):
        stamp = math.floor(((k - 1) * period + 1e-12) * command_rate_hz) / command_rate_hz
        sample = (stamp, *harmonic_tail(stamp, TABLE1.amplitude_rad, OMEGA))
        sim.advance_to(k * period, sample)
        command = tail_at(k * period, np.asarray(sample))
        reading = sim.motor_reading(command)
        if k * period > window_start + 1e-9:
            powers.append(reading.joint_torque_nm * sim.tail_motion(command, reading)[1])
    return float(np.mean(powers))


def test_the_live_motor_driven_tail_draws_the_episodes_joint_power():
    # The mean joint power is a small residual of a large reactive swing (Table 1: 0.012 W mean,
    # 0.080 W standard deviation), so it shows any lag or energy error of the live loop magnified.
    from ucika_sim.physics.episode import EpisodeSettings

    episode = evaluate_batch([TABLE1], EpisodeSettings(duration_s=8.0, steady_start_s=4.0), options=PHYSICAL).episode(0)
    live = mean_joint_power_of_a_live_swim(command_rate_hz=1000.0)
    assert live == pytest.approx(episode.mean_motor_power, rel=0.01)
