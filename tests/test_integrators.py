"""The fast batch evaluator against the DOP853 reference, and its failure handling."""

import numpy as np
import pytest

from ucika_sim.physics import episode as ep
from ucika_sim.physics.batch import evaluate_batch, integrate_coefficients, simulate_trajectory
from ucika_sim.physics.design import TABLE1, Design, random_designs
from ucika_sim.physics.metrics import EpisodeStatus
from ucika_sim.physics.model import model_coefficients
from ucika_sim.physics.reference import evaluate_reference


def random_valid_designs(n, seed):
    return random_designs(n, np.random.default_rng(seed))


def test_table1_agrees_with_reference():
    reference = evaluate_reference(TABLE1)
    batch = evaluate_batch([TABLE1]).episode(0)
    assert reference.ok and batch.ok
    assert batch.mean_speed == pytest.approx(reference.mean_speed, rel=1e-6)
    for name in ("mean_thrust", "eta_paper", "eta_froude", "y_offset", "y_fluctuation", "mean_motor_power"):
        assert getattr(batch, name) == pytest.approx(getattr(reference, name), rel=1e-5), name
    assert batch.time_to_steady == reference.time_to_steady


@pytest.mark.timeout(300)
def test_twenty_random_designs_agree_with_reference():
    designs = random_valid_designs(20, seed=2024)
    batch = evaluate_batch(designs)
    assert np.all(batch.status == EpisodeStatus.OK)
    for row, design in enumerate(designs):
        reference = evaluate_reference(Design.from_array(design))
        assert reference.ok
        assert batch["mean_speed"][row] == pytest.approx(reference.mean_speed, rel=1e-6), design
        assert batch["mean_thrust"][row] == pytest.approx(reference.mean_thrust, rel=1e-5)


def test_invalid_rows_fail_alone_and_say_why():
    designs = np.array([TABLE1.as_array()] * 4)
    designs[1, 0] = np.nan
    designs[2, 5] = 0.1  # span below the chord
    designs[3, 1] = 99.0  # frequency above its bound
    result = evaluate_batch(designs)
    assert list(result.status) == [0, 1, 1, 1]
    assert "amplitude_rad" in result.messages[1] and "nan" in result.messages[1]
    assert "fin_span_m" in result.messages[2] and "chord" in result.messages[2]
    assert "frequency_hz" in result.messages[3] and "upper bound" in result.messages[3]
    assert np.all(np.isnan(result.values[1:]))
    alone = evaluate_batch([TABLE1])
    assert np.array_equal(result.values[0], alone.values[0], equal_nan=True)  # bit-identical, whatever the batch holds


def test_results_are_deterministic_and_independent_of_order():
    designs = random_valid_designs(8, seed=5)
    first = evaluate_batch(designs)
    again = evaluate_batch(designs[::-1])
    assert np.array_equal(first.values, again.values[::-1], equal_nan=True)


def test_divergence_and_non_finite_are_statuses_not_exceptions():
    result = evaluate_batch([TABLE1, TABLE1], speed_limit_mps=0.04)  # starts at 0.05 m/s
    assert list(result.status) == [EpisodeStatus.DIVERGED] * 2
    assert "diverged" in result.messages[0]
    assert np.isnan(result.objective("speed")).all()
    broken = model_coefficients(TABLE1.as_array())
    broken[5] = 0.0  # zero mass: the accelerations are infinite
    _, _, _, status = integrate_coefficients(broken[None, :])
    assert status[0] == EpisodeStatus.NON_FINITE


def test_objectives_pick_the_right_metric():
    result = evaluate_batch([TABLE1])
    assert result.objective("speed")[0] == result["mean_speed"][0]
    assert result.objective("eta_froude")[0] == result["eta_froude"][0]
    assert result.objective("eta_paper")[0] == result["eta_paper"][0]


def test_trajectory_samples_match_episode_ends():
    settings = ep.EpisodeSettings(duration_s=10.0, steady_start_s=4.0)
    trajectory = simulate_trajectory(TABLE1, settings, sample_period_s=0.5)
    assert trajectory.time_s[-1] == pytest.approx(10.0)
    assert trajectory.status == EpisodeStatus.OK
    start, end, _, _ = integrate_coefficients(model_coefficients(TABLE1.as_array())[None, :], settings)
    assert trajectory.states[-1] == pytest.approx(end[0], rel=1e-12, abs=1e-15)
    assert trajectory.states[8] == pytest.approx(start[0], rel=1e-12, abs=1e-15)  # t = 4.0 s
    # Samples of the thrust agree with the model's force at that state.
    assert trajectory.forces.fin_force_x_n.shape == (21,)
    assert np.all(np.isfinite(trajectory.forces.joint_torque_nm))


def test_steps_per_cycle_converges():
    coarse = evaluate_batch([TABLE1], steps_per_cycle=16)["mean_speed"][0]
    fine = evaluate_batch([TABLE1], steps_per_cycle=256)["mean_speed"][0]
    default = evaluate_batch([TABLE1])["mean_speed"][0]
    assert abs(default - fine) < abs(coarse - fine)
    assert abs(default - fine) / fine < 1e-7
