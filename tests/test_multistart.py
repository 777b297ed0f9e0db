"""The multi-start SQP search and the epsilon-constraint front on problems whose answers are known."""

import threading

import numpy as np
import pytest

from ucika_optimiser.strategies.epsilon_front import EpsilonConstraintFront, EpsilonFrontSettings
from ucika_optimiser.strategies.front import non_dominated
from ucika_optimiser.strategies.multistart import MultiStartSettings, MultiStartSQP

SETTINGS = MultiStartSettings(screen_size=32, max_evaluations=5000, seed=1, maximize=False)


def drive(search, problem, log=None):
    """Ask/tell until done; problem(points) -> (values, objective, margins)."""
    while not search.done:
        points = search.ask()
        if log is not None:
            log.append(points.copy())
        values, objective, margins = problem(points)
        search.tell(values, objective=objective, margins=margins)
    search.close()
    return search


def bowl(points):
    """Minimise (x0 - 0.7)^2 + (x1 + 2)^2 + x2^2 on [-1, 1]^3 with x0 + x2 <= 0.5 simulated: the optimum
    (0.6, -1, -0.1) sits on the lower bound of x1 and on the constraint."""
    x = np.atleast_2d(points)
    objective = (x[:, 0] - 0.7) ** 2 + (x[:, 1] + 2.0) ** 2 + x[:, 2] ** 2
    margin = 0.5 - x[:, 0] - x[:, 2]
    return np.where(margin >= 0, objective, np.nan), objective, margin[:, None]


def test_it_walks_onto_the_bound_and_the_constraint_and_two_searches_agree():
    search = drive(MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS), bowl)
    assert search.stop_reason == "converged"
    assert np.allclose(search.best_position, [0.6, -1.0, -0.1], atol=1e-4)
    assert search.best_value == pytest.approx(1.02, abs=1e-6)
    report = search.report()
    assert report["agreeing_searches"] >= 2 and report["relaxed_agreeing"] >= 2
    assert search.n_evaluations < 1000


def test_a_catalogue_dimension_is_relaxed_then_rounded_to_a_catalogue_value():
    # The continuous optimum of x1 is 3.3; the catalogue's nearest values are 3 and 4, and 3 is better.
    def problem(points):
        x = np.atleast_2d(points)
        objective = (x[:, 0] - 0.2) ** 2 + (np.log(x[:, 1]) - np.log(3.3)) ** 2
        return objective, objective, np.empty((len(x), 0))

    catalogue = (1.0, 2.0, 3.0, 4.0, 8.0)
    search = drive(MultiStartSQP([0, 1], [1, 8], SETTINGS, catalogue={1: catalogue}), problem)
    assert search.best_position[1] == 3.0 and search.best_position[0] == pytest.approx(0.2, abs=1e-4)
    report = search.report()
    assert report["relaxed_best"][1] == pytest.approx(3.3, rel=1e-3)
    assert {s["phase"] for s in report["searches"]} == {"relaxed", "rounded"}


def test_neighbouring_catalogue_values_are_both_searched_however_close_they_lie():
    # 3.0 and 3.3 lie 0.03 of the unit box apart (log scale over 1-8); the relaxed optimum 3.22 is nearer
    # 3.3. Before: the rounding took the start at 3.0 and dropped the one at 3.3 as too close to it.
    def problem(points):
        x = np.atleast_2d(points)
        objective = (x[:, 0] - 0.2) ** 2 + (np.log(x[:, 1]) - np.log(3.22)) ** 2
        return objective, objective, np.empty((len(x), 0))

    search = drive(MultiStartSQP([0, 1], [1, 8], SETTINGS, catalogue={1: (1.0, 2.0, 3.0, 3.3, 8.0)}), problem)
    rounded = {s["best"][1] for s in search.report()["searches"] if s["phase"] == "rounded"}
    assert {3.0, 3.3} <= rounded
    assert search.best_position[1] == 3.3


def test_the_rounding_keeps_its_budget_when_the_relaxed_searches_never_agree():
    # Before: searches that never agreed spent the whole budget relaxed, and the answer was the best
    # screened point (the only catalogue designs evaluated).
    def problem(points):
        x = np.atleast_2d(points)
        objective = (x[:, 0] - 0.2) ** 2 + (np.log(x[:, 1]) - np.log(3.3)) ** 2
        return objective, objective, np.empty((len(x), 0))

    settings = SETTINGS.replace(agreement=0.0, max_evaluations=300, search_evaluations=60)
    search = drive(MultiStartSQP([0, 1], [1, 8], settings, catalogue={1: (1.0, 2.0, 3.0, 4.0, 8.0)}), problem)
    assert any(s["phase"] == "rounded" for s in search.report()["searches"])
    assert search.best_position[1] == 3.0 and search.best_position[0] == pytest.approx(0.2, abs=1e-3)
    assert search.n_evaluations <= 300


def test_known_rules_keep_its_asks_inside_and_a_failed_episode_is_stepped_back_from():
    asked = []

    def problem(points):
        asked.append(points.copy())
        values, objective, margins = bowl(points)
        # Episodes beyond x1 > 0.5 fail (no objective at all).
        failed = points[:, 1] > 0.5
        objective = np.where(failed, np.nan, objective)
        return np.where(failed, np.nan, values), objective, np.where(failed[:, None], np.nan, margins)

    known = lambda points: (0.9 - points[:, 0])[:, None]  # x0 <= 0.9, known without simulating
    search = drive(MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS, known_margins=known), problem)
    assert np.all(np.vstack(asked)[:, 0] <= 0.9 + 1e-12)
    assert np.allclose(search.best_position, [0.6, -1.0, -0.1], atol=1e-4)


def test_runs_are_bit_identical_and_a_replay_of_told_values_asks_the_same():
    first, second = [], []
    a = drive(MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS), bowl, first)
    b = drive(MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS), bowl, second)
    assert len(first) == len(second) and all(np.array_equal(x, y) for x, y in zip(first, second))
    assert np.array_equal(a.best_position, b.best_position) and a.history == b.history
    other = drive(MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS.replace(seed=2)), bowl, [])
    assert not np.array_equal(other._screen_points, a._screen_points)


def test_closing_mid_run_ends_every_search_thread():
    before = threading.active_count()
    search = MultiStartSQP([-1, -1, -1], [1, 1, 1], SETTINGS)
    for _ in range(3):
        points = search.ask()
        search.tell(*bowl(points)[:1], objective=bowl(points)[1], margins=bowl(points)[2])
    assert threading.active_count() > before
    search.close()
    assert threading.active_count() == before and search.done and search.stop_reason == "stopped"
    with pytest.raises(RuntimeError, match="done"):
        search.ask()


@pytest.mark.parametrize("field, bad", [("screen_size", 0), ("agreement", 2.0), ("fd_step", 0.0), ("maximize", 1), ("seed", -1)])
def test_bad_settings_are_refused_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=field):
        MultiStartSettings(**{field: bad})


def test_non_dominated_keeps_the_front_once():
    gains = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.4, 0.4], [0.5, 0.5]])
    assert non_dominated(-gains).tolist() == [True, True, True, False, False]


def test_the_epsilon_front_of_two_bowls_lies_on_the_analytic_front_between_their_optima():
    # Maximise f0 = -(x0 - 1)^2 - x1^2 and f1 = -(x0 + 1)^2 - x1^2 on [-2, 2]^2: the front is x1 = 0,
    # x0 in [-1, 1], where f1 = -(2 - sqrt(-f0))^2.
    def problem(points):
        x = np.atleast_2d(points)
        values = np.column_stack([-(x[:, 0] - 1) ** 2 - x[:, 1] ** 2, -(x[:, 0] + 1) ** 2 - x[:, 1] ** 2])
        return values, values, np.empty((len(x), 0))

    settings = EpsilonFrontSettings(multistart=SETTINGS.replace(screen_size=16), interior_points=5)
    front = EpsilonConstraintFront([-2, -2], [2, 2], settings, signs=(1, 1))
    while not front.done:
        points = front.ask()
        assert len({row.tobytes() for row in points}) == len(points)  # nothing asked twice
        front.tell(*problem(points))
    values = front.archive_objectives
    assert values[:, 0].max() == pytest.approx(0.0, abs=1e-6) and values[:, 1].max() == pytest.approx(0.0, abs=1e-6)
    on_front = values[(values[:, 0] > -4 + 1e-3) & (values[:, 1] > -4 + 1e-3)]
    assert len(front.report()["interior"]) == 5
    levels = [level["level"] for level in front.report()["interior"]]
    for level, search in zip(levels, front.report()["interior"]):
        # Forward-difference gradients (a step of 1e-4 of the range) limit how tightly SLSQP lands on the
        # level's constraint: to about the step, here 0.1% of the value.
        assert search["best_value"] == pytest.approx(-(2 - np.sqrt(-level)) ** 2, rel=2e-3)
    assert np.all(on_front[:, 1] <= -(2 - np.sqrt(-on_front[:, 0])) ** 2 + 1e-9)
