"""The periodic mode (ucika_sim.physics.periodic): the steady swim solved for, against waiting for it."""

from __future__ import annotations

import numpy as np
import pytest

from ucika_sim.physics.batch import evaluate_batch
from ucika_sim.physics.design import TABLE1, random_designs
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import EpisodeStatus
from ucika_sim.physics.model_options import PAPER, PHYSICAL, PLANAR_MODEL
from ucika_sim.physics.periodic import PeriodicSolve, solve_periodic
from ucika_sim.physics.long_time import settled_reference
from ucika_sim.physics.periodic_batch import episode_work_s, evaluate_periodic_batch

PERIODIC = EpisodeSettings(episode_mode="periodic")
#: Table 1 and 20 random designs inside the bounds.
DESIGNS = np.vstack([TABLE1.as_array()[None, :], random_designs(20, np.random.default_rng(2026))])
#: What each model's means are checked on: speed, power and efficiency.
MODELS = {
    "paper": (PAPER, ("mean_speed", "mean_motor_power", "eta_froude", "eta_paper", "mean_thrust")),
    "physical": (PHYSICAL, ("mean_speed", "mean_electrical_power", "eta_electrical", "mean_thrust")),
    "kinematic": (PHYSICAL.replace(tail_model="kinematic"), ("mean_speed", "mean_motor_power", "eta_froude")),
    "planar": (PLANAR_MODEL, ("mean_speed", "mean_electrical_power", "eta_electrical", "yaw_amplitude")),
}


def _relative(a, b):
    return np.abs(a - b) / np.abs(b)


@pytest.mark.parametrize("model", MODELS)
def test_the_periodic_means_agree_with_the_settled_long_time_reference(model):
    """Table 1 and 20 random designs: every mean within 1e-5 relative of the long-time reference, run
    for 300 s and longer (doubling) until its mean speed changes by less than 1e-7."""
    options, names = MODELS[model]
    periodic = evaluate_batch(DESIGNS, PERIODIC, options=options)
    reference, duration = settled_reference(DESIGNS, options=options)
    assert np.all(periodic.status == EpisodeStatus.OK), periodic.messages
    assert np.all(np.isfinite(duration)), f"the reference did not settle: {duration}"
    assert periodic.periodic.fallback_count == 0 and periodic.periodic.unconverged_count == 0
    for name in names:
        worst = np.max(_relative(periodic[name], reference[name]))
        assert worst < 1e-5, f"{name}: worst {worst:.2e}"
    # The 30 s window is what the periodic mode improves on: further from the same reference.
    window = evaluate_batch(DESIGNS, options=options)
    assert np.max(_relative(window["mean_speed"], reference["mean_speed"])) > 1e-3


def test_the_fallback_marches_to_the_same_cycle_and_is_counted():
    """With the solve cut to two periods every design falls back to time-marching; marched long
    enough, the fast-settling ones reach the same cycle, and those the march could not settle are
    counted as not converged."""
    designs = DESIGNS[:8]
    solved = evaluate_batch(designs, PERIODIC, options=PHYSICAL)
    marched = evaluate_periodic_batch(designs, EpisodeSettings(duration_s=600.0, episode_mode="periodic"),
                                      options=PHYSICAL, max_solve_periods=2)
    assert marched.periodic.fallback_count == len(designs)
    assert np.all(marched.periodic.periods > solved.periodic.periods)
    converged = marched.periodic.converged
    assert converged.sum() >= 4
    assert np.max(_relative(marched["mean_speed"][converged], solved["mean_speed"][converged])) < 1e-5
    short = evaluate_periodic_batch(designs, EpisodeSettings(duration_s=2.0, steady_start_s=1.0, episode_mode="periodic"),
                                    options=PHYSICAL, max_solve_periods=2)
    assert short.periodic.unconverged_count == len(designs)
    assert "8 fell back to time-marching, 8 not converged" in short.periodic.summary()
    # The record says so, and the rules refuse what did not converge (tests/test_rules.py).
    assert np.all(short.status == EpisodeStatus.OK)


def test_a_periodic_result_does_not_depend_on_its_batch():
    """Bit-identical: one design alone, in a batch, and the batch again."""
    designs = DESIGNS[:6]
    for options in (PAPER, PHYSICAL, PLANAR_MODEL):
        batch = evaluate_batch(designs, PERIODIC, options=options)
        again = evaluate_batch(designs, PERIODIC, options=options)
        alone = evaluate_batch(designs[3:4], PERIODIC, options=options)
        np.testing.assert_array_equal(batch.values, again.values)
        np.testing.assert_array_equal(batch.values[3:4], alone.values)
        np.testing.assert_array_equal(batch.periodic.periods[3:4], alone.periodic.periods)


def test_the_periodic_metrics_are_those_of_one_steady_cycle():
    """No launch: time_to_steady is NaN; the power balance of a cycle closes (the physical model's
    thrust and drag power agree), where the window's transient leaves it open; invalid rows stay invalid."""
    designs = np.vstack([DESIGNS[:3], DESIGNS[:1]])
    designs[3, 1] = 9.0  # beyond the frequency bound
    batch = evaluate_batch(designs, PERIODIC, options=PHYSICAL)
    assert list(batch.status) == [0, 0, 0, int(EpisodeStatus.INVALID_DESIGN)]
    assert "frequency_hz" in batch.messages[3]
    assert np.all(np.isnan(batch["time_to_steady"]))
    assert np.max(np.abs(batch["power_balance_error"][:3])) < 1e-6
    assert batch.periodic.periods[3] == 0


def test_a_diverging_design_fails_in_the_periodic_mode_as_in_the_window_mode():
    window = evaluate_batch(DESIGNS[:2], speed_limit_mps=1e-3)
    periodic = evaluate_batch(DESIGNS[:2], PERIODIC, speed_limit_mps=1e-3)
    assert list(periodic.status) == list(window.status) == [int(EpisodeStatus.DIVERGED)] * 2
    assert np.all(periodic.periodic.fallback)


def test_an_unknown_episode_mode_is_refused_by_name():
    with pytest.raises(ValueError, match="episode_mode = 'steady' is invalid: must be one of window, periodic"):
        EpisodeSettings(episode_mode="steady")


def test_the_periodic_work_bound_counts_the_solve_and_the_fallback():
    assert episode_work_s([1.0, 2.0], 30.0, "window") == 60.0
    assert episode_work_s([1.0, 2.0], 30.0, "periodic") == pytest.approx(40.0 + 30.0 + 20.0 + 30.0)
    # A duration shorter than the default window start: the bound needs no settings (they were built with the
    # default steady_start_s, 15 s, and a 5 s periodic request was refused for it).
    assert episode_work_s([1.0], 5.0, "periodic") == pytest.approx(45.0)


def test_broyden_solves_a_linear_map_with_a_slow_mode_in_a_few_periods():
    """P(z) = A z + b with a multiplier of 0.999 (time-marching: about 23,000 periods to 1e-10): the solve
    converges in a dozen; the coordinates' scales do not change the answer."""
    matrix = np.array([[0.999, 0.01], [0.0, 0.1]])
    offset = np.array([0.002, 0.05])
    fixed = np.linalg.solve(np.eye(2) - matrix, offset)

    def period_map(rows, states):
        end = states.copy()
        end[:, :2] = states[:, :2] @ matrix.T + offset
        return end, np.zeros((len(rows), 0)), np.zeros(len(rows), dtype=np.int64)

    starts = np.zeros((2, 3))
    scales = np.array([[0.1, 0.1], [1.0, 3.0]])
    first, last, _, status, solve = solve_periodic(period_map, starts, [0, 1], scales, np.ones(2), 10.0)
    assert isinstance(solve, PeriodicSolve)
    assert np.all(status == 0) and np.all(solve.converged) and not np.any(solve.fallback)
    assert np.all(solve.periods <= 12)  # the fixed point is 26 scale units away in row 0: steps of at most 5
    np.testing.assert_allclose(first[:, :2], np.tile(fixed, (2, 1)), rtol=1e-8)
