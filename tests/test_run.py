"""The optimisation run core: settings, objective rules, determinism, resume by replay."""

import math

import numpy as np
import pytest

from design_helpers import EASY_TAIL, UNDRIVABLE_TAIL
from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.rules import design_key, eligibility_violation, ineligibility, objective_value, span_chord_violation
from ucika_optimiser.run import EpisodeRecord, EvaluationStopped, RunSettings, in_process_evaluator, run_optimisation
from ucika_sim.physics.batch import evaluate_batch
from ucika_sim.physics.design import DESIGN_FIELDS, TABLE1
from ucika_sim.physics.metrics import EpisodeStatus

PAPER = RunSettings()  # 5 particles x 40 iterations, eta_froude


def test_settings_validate_and_round_trip():
    with pytest.raises(ValueError, match="objective"):
        RunSettings(objective="fastest")
    with pytest.raises(ValueError, match="fin_span_m"):
        RunSettings(upper=PAPER.upper[:5] + (0.5,) + PAPER.upper[6:])  # beyond DESIGN_BOUNDS
    narrow = RunSettings(objective="speed", pso=PSOSettings(seed=3), lower=(0.05,) + PAPER.lower[1:])
    assert RunSettings.from_dict(narrow.to_dict()) == narrow
    assert PAPER.episodes_total == 200


@pytest.mark.parametrize("field, bad, limit", [
    ("min_mean_speed_mps", math.nan, "must be finite"),
    ("max_power_balance_error", -0.1, "must be >= 0"),
    ("max_rms_current_ratio", True, "must be a real number"),
    ("max_tracking_error_ratio", "0.1", "must be a real number"),
    ("max_tail_tip_excursion_body_lengths", math.inf, "must be finite"),
])
def test_a_bad_limit_is_refused_in_one_line_naming_it(field, bad, limit):
    with pytest.raises(ValueError) as error:
        RunSettings(**{field: bad})
    assert str(error.value) == f"{field} = {bad!r} is invalid: {limit}"
    assert RunSettings(min_mean_speed_mps=-0.5).min_mean_speed_mps == -0.5  # a floor below zero is a floor


def test_span_chord_violation():
    rows = np.array([TABLE1.as_array()] * 2)
    rows[1, DESIGN_FIELDS.index("fin_span_m")] = 0.1  # chord 0.14 > span
    violation = span_chord_violation(rows)
    assert violation[0] == 0.0 and violation[1] == pytest.approx(0.04)


def record_of(design, settings=PAPER):
    return in_process_evaluator(settings)(np.asarray([design.as_array()]))[0]


def test_objective_rules():
    table1 = record_of(TABLE1)
    assert objective_value(table1, PAPER) == table1.metrics["eta_froude"]
    assert objective_value(table1, RunSettings(objective="speed")) == table1.metrics["mean_speed"]
    assert math.isnan(objective_value(table1, RunSettings(min_mean_speed_mps=0.2)))
    late = RunSettings(episode=PAPER.episode.__class__(duration_s=30.0, steady_start_s=5.0))
    assert math.isnan(objective_value(record_of(TABLE1, late), late))  # not steady by 5 s
    assert not math.isnan(objective_value(record_of(TABLE1, late), RunSettings(episode=late.episode, require_steady=False)))
    failed = EpisodeRecord.failed(TABLE1.as_array(), EpisodeStatus.DIVERGED, "diverged")
    assert math.isnan(objective_value(failed, PAPER))


def test_a_tail_the_motor_cannot_drive_does_not_count_for_the_physical_run():
    # The test (c): saturated and behind (tests/test_physical_model.py), and ineligible here,
    # by each motor rule in turn once the rules before it are relaxed.
    settings = RunSettings.physical(min_mean_speed_mps=0.0)
    undrivable, drivable = in_process_evaluator(settings)([UNDRIVABLE_TAIL.as_array(), EASY_TAIL.as_array()])
    assert undrivable.ok and ineligibility(undrivable, settings).startswith("RMS current")
    assert eligibility_violation(undrivable, settings) > 0 and math.isnan(objective_value(undrivable, settings))
    loose_current = RunSettings.physical(min_mean_speed_mps=0.0, max_rms_current_ratio=10.0)
    assert ineligibility(undrivable, loose_current).startswith("tracking error")
    assert ineligibility(drivable, settings) == "" and objective_value(drivable, settings) > 0


def test_paper_budget_beats_table1_and_a_larger_budget_does_better():
    """Done-when of the optimiser: no particle placed at Table 1, same model and bounds."""
    for objective in ("eta_froude", "speed", "eta_paper"):
        settings = RunSettings(objective=objective, pso=PSOSettings(seed=11))
        table1 = objective_value(record_of(TABLE1, settings), settings)
        paper = run_optimisation(settings, in_process_evaluator(settings))
        assert paper.best_value >= table1, objective
        larger = RunSettings(objective=objective, pso=PSOSettings(n_particles=20, n_iterations=60, seed=11))
        bigger = run_optimisation(larger, in_process_evaluator(larger))
        if objective == "eta_froude":
            assert bigger.best_value > paper.best_value
        else:
            # speed and eta_paper peak on a corner of the bounds, which the
            # paper's budget may already reach: a larger one cannot be worse.
            assert bigger.best_value >= paper.best_value * (1 - 1e-12)
        assert not np.allclose(paper.best_design, TABLE1.as_array())


def test_the_fastest_design_is_not_the_most_efficient():
    fast = run_optimisation(RunSettings(objective="speed"), in_process_evaluator(PAPER))
    efficient = run_optimisation(PAPER, in_process_evaluator(PAPER))
    assert not np.allclose(fast.best_design, efficient.best_design, rtol=0.05)
    fast_record, efficient_record = fast.best_record, efficient.best_record
    assert fast_record.metrics["mean_speed"] > efficient_record.metrics["mean_speed"]
    assert efficient_record.metrics["eta_froude"] > fast_record.metrics["eta_froude"]


def test_runs_are_bit_identical_and_resume_reproduces_them():
    evaluator = in_process_evaluator(PAPER)
    first = run_optimisation(PAPER, evaluator)
    again = run_optimisation(PAPER, evaluator)
    assert np.array_equal(first.best_design, again.best_design) and first.history == again.history
    # A run killed after 83 episodes: resume re-evaluates only the rest.
    recorded = {design_key(r.design): r for r in first.records[:83]}
    resumed = run_optimisation(PAPER, evaluator, recorded=recorded)
    assert resumed.episodes_reused == 83 and resumed.episodes_evaluated == 200 - 83
    assert np.array_equal(resumed.best_design, first.best_design)
    assert resumed.history == first.history


def test_failed_episodes_never_become_best():
    evaluator = in_process_evaluator(PAPER)

    def flaky(designs):
        records = evaluator(designs)
        records[0] = EpisodeRecord.failed(designs[0], EpisodeStatus.WORKER_FAILED, "worker died")
        return records

    result = run_optimisation(PAPER, flaky)
    assert result.failures == 40
    assert result.best_record.ok
    assert result.best_value == evaluate_batch([result.best_design]).objective("eta_froude")[0]


def test_a_stopped_evaluation_keeps_its_finished_episodes():
    evaluator = in_process_evaluator(PAPER)
    calls = []
    logged = []

    def dying(designs):
        calls.append(len(designs))
        if len(calls) == 3:
            partial = evaluator(designs)[:2] + [None] * (len(designs) - 2)
            raise EvaluationStopped("no simulator worker answered", partial)
        return evaluator(designs)

    result = run_optimisation(PAPER, dying, on_episode=lambda record, iteration, particle: logged.append((iteration, particle)))
    assert result.stopped_early == "no simulator worker answered"
    assert len(result.history) == 2  # the third iteration was never told
    assert logged[-2:] == [(2, 0), (2, 1)] and len(logged) == 12
    # Resuming from what was logged reaches the uninterrupted result.
    full = run_optimisation(PAPER, evaluator)
    recorded = {design_key(r.design): r for r in full.records[:12]}
    assert run_optimisation(PAPER, evaluator, recorded=recorded).history == full.history


def test_cma_strategy_is_deterministic_resumes_and_beats_table1():
    settings = RunSettings(strategy="cma", pso=PSOSettings(n_particles=8, n_iterations=25, seed=4))
    assert RunSettings.from_dict(settings.to_dict()) == settings
    with pytest.raises(ValueError, match="strategy"):
        RunSettings(strategy="annealing")
    evaluator = in_process_evaluator(settings)
    first = run_optimisation(settings, evaluator)
    again = run_optimisation(settings, evaluator)
    assert first.history == again.history and np.array_equal(first.best_design, again.best_design)
    assert first.history == sorted(first.history)  # best so far never falls
    assert first.best_value > objective_value(record_of(TABLE1, settings), settings)
    assert first.best_value == first.best_record.metrics["eta_froude"]
    # killed after 83 episodes, mid-generation: the resumed run is the uninterrupted one
    recorded = {design_key(r.design): r for r in first.records[:83]}
    resumed = run_optimisation(settings, evaluator, recorded=recorded)
    assert resumed.episodes_reused >= 83 and resumed.episodes_reused + resumed.episodes_evaluated == 200
    assert resumed.history == first.history and np.array_equal(resumed.best_design, first.best_design)


def test_cma_strategies_alive_at_once_draw_as_alone_and_leave_numpy_global_generator_alone():
    from ucika_optimiser.strategies.cmaes import CMAESStrategy

    settings = PSOSettings(n_particles=6, n_iterations=5, seed=3)
    lower, upper = np.zeros(3), np.ones(3)

    def values(positions):
        return -np.sum((positions - 0.7) ** 2, axis=1)

    alone = CMAESStrategy(lower, upper, settings)
    alone_positions = []
    while not alone.done:
        positions = alone.ask()
        alone_positions.append(positions)
        alone.tell(values(positions))
    np.random.seed(11)
    global_state = np.random.get_state()[1].copy()
    first, second = CMAESStrategy(lower, upper, settings), CMAESStrategy(lower, upper, settings)
    for expected in alone_positions:  # interleaved asks: each strategy keeps its own stream
        a, b = first.ask(), second.ask()
        assert np.array_equal(a, expected) and np.array_equal(b, expected)
        first.tell(values(a))
        second.tell(values(b))
    assert np.array_equal(np.random.get_state()[1], global_state)


def test_cma_strategy_ranks_infeasible_designs_below_feasible_ones():
    from ucika_optimiser.strategies.cmaes import CMAESStrategy

    lower, upper = np.zeros(2), np.ones(2)
    # feasible only for x0 < 0.5; maximise x0 + x1
    strategy = CMAESStrategy(lower, upper, PSOSettings(n_particles=10, n_iterations=30, seed=1), constraint=lambda x: np.maximum(x[:, 0] - 0.5, 0.0))
    while not strategy.done:
        x = strategy.ask()
        strategy.tell(x.sum(axis=1))
    assert strategy.best_position[0] <= 0.5 and strategy.best_value > 1.4


@pytest.mark.parametrize("lower, upper, message", [
    ([0.0, 0.0], [1.0], "differ in shape"),
    ([], [], "shape"),
    ([0.0, 1.0], [1.0, 1.0], "dimension 1"),
    ([0.0, math.nan], [1.0, 1.0], "dimension 1"),
    (["a", 0.0], [1.0, 1.0], "numeric"),
])
def test_cma_strategy_checks_its_box_as_the_swarm_does(lower, upper, message):
    from ucika_optimiser.strategies.cmaes import CMAESStrategy
    from ucika_optimiser.strategies.pso import ParticleSwarm

    for strategy in (CMAESStrategy, ParticleSwarm):
        with pytest.raises(ValueError, match=message):
            strategy(lower, upper, PSOSettings(n_particles=4))


@pytest.mark.parametrize("changes, field", [
    (dict(n_particles=1), "n_particles"),
    (dict(max_evaluations=30), "max_evaluations"),
    (dict(stagnation_iterations=5), "stagnation_iterations"),
])
def test_cma_strategy_refuses_settings_it_would_ignore_naming_the_field(changes, field):
    from ucika_optimiser.strategies.cmaes import CMAESStrategy

    pso = PSOSettings(**changes)
    for build in (lambda: CMAESStrategy(np.zeros(2), np.ones(2), pso), lambda: RunSettings(strategy="cma", pso=pso)):
        with pytest.raises(ValueError, match=f"PSOSettings.{field} = ") as error:
            build()
        assert "\n" not in str(error.value)
    RunSettings(pso=pso)  # the swarm honours them


def test_cma_strategy_checks_its_settings_and_constraint_types_and_the_constraint_shape():
    from ucika_optimiser.strategies.cmaes import CMAESStrategy

    with pytest.raises(TypeError, match="PSOSettings"):
        CMAESStrategy(np.zeros(2), np.ones(2), {"n_particles": 5})
    with pytest.raises(TypeError, match="callable"):
        CMAESStrategy(np.zeros(2), np.ones(2), PSOSettings(), constraint=3.0)
    strategy = CMAESStrategy(np.zeros(2), np.ones(2), PSOSettings(), constraint=lambda x: np.zeros(1))
    population = strategy.ask()
    with pytest.raises(ValueError, match=rf"constraint must return shape \({len(population)},\)"):
        strategy.tell(np.zeros(len(population)))


@pytest.mark.timeout(600)
def test_the_multistart_run_is_bit_identical_and_a_killed_run_resumes_to_it():
    """The physical default (eta_electrical by multi-start SQP): two runs ask the same designs in the same
    order, and a run killed mid-way resumes from its finished episodes to the same answer and history."""
    from ucika_optimiser.run import GEAR
    from ucika_sim.physics.model_options import GEAR_RATIOS

    settings = RunSettings.physical(pso=PSOSettings(seed=4))
    evaluator = in_process_evaluator(settings)
    first = run_optimisation(settings, evaluator)
    again = run_optimisation(settings, evaluator)
    assert [design_key(r.design) for r in first.records] == [design_key(r.design) for r in again.records]
    assert np.array_equal(first.best_design, again.best_design) and first.history == again.history
    assert first.best_design[GEAR] in GEAR_RATIOS and first.search["stop_reason"] == "converged"
    calls = []

    def dying(designs):
        calls.append(len(designs))
        if len(calls) == 25:
            raise EvaluationStopped("killed", evaluator(designs)[:1] + [None] * (len(designs) - 1))
        return evaluator(designs)

    logged = []
    stopped = run_optimisation(settings, dying, on_episode=lambda record, iteration, particle: logged.append(record))
    assert stopped.stopped_early == "killed" and 0 < len(logged) < len(first.records)
    resumed = run_optimisation(settings, evaluator, recorded={design_key(r.design): r for r in logged})
    assert resumed.episodes_reused >= len(logged) and resumed.episodes_reused + resumed.episodes_evaluated == len(first.records)
    assert np.array_equal(resumed.best_design, first.best_design) and resumed.history == first.history


def test_the_periodic_mode_counts_a_converged_cycle_as_steady_and_refuses_one_that_is_not():
    """No launch, no time to steady: the steady rule asks the periodic solve instead, in the run loop and in
    the resume check's view of a record."""
    import dataclasses

    from ucika_optimiser.rules import eligibility_violation
    from ucika_sim.physics.episode import EpisodeSettings

    periodic = RunSettings(episode=EpisodeSettings(episode_mode="periodic"))
    record = record_of(TABLE1, periodic)
    assert math.isnan(record.metrics["time_to_steady"]) and record.periodic_converged
    assert objective_value(record, periodic) == pytest.approx(record.metrics["eta_froude"])
    assert ineligibility(record, periodic) == "" and eligibility_violation(record, periodic) == 0.0
    unconverged = dataclasses.replace(record, periodic_converged=False)
    assert ineligibility(unconverged, periodic) == "its periodic cycle did not converge, even marching 30 s"
    assert math.isnan(objective_value(unconverged, periodic)) and eligibility_violation(unconverged, periodic) == 1.0
    # The same record under the window's rule: no time to steady, so not steady.
    assert "not steady" in ineligibility(record, RunSettings())
