"""The multi-objective run core: settings, the front against single-objective optima, resume, the run folder's files."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from ucika_optimiser.strategies.mopso import MOPSOSettings
from ucika_optimiser.pareto import (
    DEFAULT_MOPSO,
    ParetoSettings,
    covers,
    knee_index,
    objective_values,
    representative_indices,
    run_pareto,
)
from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.run import EpisodeRecord, EvaluationStopped, RunSettings, design_key, in_process_evaluator, objective_value, run_optimisation
from ucika_sim.physics.design import TABLE1
from ucika_sim.physics.metrics import EpisodeStatus
from ucika_sim.physics.model_options import nearest_gear_ratio

# The swarm's front (its budget is fixed); the default, epsilon-constraint front is tested below.
SMALL = ParetoSettings(objectives=("speed", "cost_of_transport"), strategy="mopso", mopso=DEFAULT_MOPSO.replace(n_particles=10, n_iterations=8, seed=2))


def test_settings_validate_default_directions_and_round_trip():
    settings = ParetoSettings()
    assert settings.objectives == ("speed", "eta_electrical") and settings.strategy == "epsilon"
    assert settings.directions == ("maximise", "maximise") == settings.mopso.directions
    assert settings.run.objective == "speed" and not settings.run.model.is_paper
    assert ParetoSettings.from_dict(json.loads(settings.to_json())) == settings
    assert ParetoSettings.from_dict(json.loads(SMALL.to_json())) == SMALL
    # A run recorded before the strategy was a setting was the swarm's, and resumes as one.
    old = json.loads(SMALL.to_json())
    del old["strategy"], old["front"]
    assert ParetoSettings.from_dict(old).strategy == "mopso"
    with pytest.raises(ValueError, match="two objectives"):
        ParetoSettings(objectives=("speed", "cost_of_transport", "eta_electrical"), strategy="epsilon")
    with pytest.raises(ValueError, match="strategy"):
        ParetoSettings(strategy="nsga")
    three = ParetoSettings(objectives=("speed", "cost_of_transport", "eta_electrical"), directions=("maximise", "minimise", "minimise"))
    assert ParetoSettings.from_dict(three.to_dict()) == three and three.mopso.directions[2] == "minimise"
    with pytest.raises(ValueError, match="two or three"):
        ParetoSettings(objectives=("speed",))
    with pytest.raises(ValueError, match="fastest"):
        ParetoSettings(objectives=("speed", "fastest"))
    with pytest.raises(ValueError, match="once"):
        ParetoSettings(objectives=("speed", "speed"))
    with pytest.raises(ValueError, match="directions"):
        ParetoSettings(directions=("maximise",))
    with pytest.raises(ValueError, match="motor-driven"):
        ParetoSettings(run=RunSettings(), objectives=("speed", "cost_of_transport"))


def test_knee_representatives_and_cover():
    # speed maximised, cost of transport minimised: the cost shoots up beyond 0.3 m/s, the knee
    front = np.array([[0.1, 0.1], [0.2, 0.12], [0.3, 0.15], [0.32, 1.0], [0.34, 2.0], [0.36, 3.0], [0.37, 4.0]])
    directions = ("maximise", "minimise")
    assert knee_index(front, directions) == 2
    picks = representative_indices(front, directions)
    assert len(picks) == 5 and picks[0] == 0 and picks[-1] == 6 and 2 in picks and picks == sorted(picks)
    assert covers(front, [0.3, 0.15], directions) and covers(front, [0.25, 0.2], directions)
    assert not covers(front, [0.3, 0.149], directions)
    assert covers(front, [0.3, 0.1499], directions, tolerance=0.01)
    assert not covers(front, [0.38, 4.0], directions, tolerance=0.01)


def test_ineligible_episodes_tell_nan_for_every_objective():
    evaluate = in_process_evaluator(SMALL.run)
    table1 = evaluate(TABLE1.as_array()[None, :])[0]
    values = objective_values(table1, SMALL)
    assert values.tolist() == [table1.metrics["mean_speed"], table1.metrics["cost_of_transport"]]
    slow = ParetoSettings(run=RunSettings.physical(min_mean_speed_mps=10.0))
    assert np.all(np.isnan(objective_values(table1, slow)))
    failed = EpisodeRecord.failed(TABLE1.as_array(), EpisodeStatus.DIVERGED, "diverged")
    assert np.all(np.isnan(objective_values(failed, SMALL)))


def test_front_is_non_dominated_eligible_and_rounded():
    result = run_pareto(SMALL, in_process_evaluator(SMALL.run))
    assert len(result.front_values) >= 3 and result.episodes_evaluated == SMALL.episodes_total
    gains = result.front_values * SMALL.signs
    for k, row in enumerate(gains):
        others = np.delete(gains, k, axis=0)
        assert not np.any(np.all(others >= row, axis=1) & np.any(others > row, axis=1))
    for design, values, record in zip(result.front_designs, result.front_values, result.front_records):
        assert np.array_equal(design, record.design)
        assert np.array_equal(values, objective_values(record, SMALL))  # eligible, and what the swarm was told
        assert design[-1] == nearest_gear_ratio(design[-1])  # a catalogue gear ratio
    assert np.all(np.diff(result.front_values[:, 0]) >= 0)  # sorted by the first objective
    assert [entry["front_size"] for entry in result.history][-1] == len(result.front_values)


def test_resume_from_the_recorded_episodes_gives_the_identical_archive():
    evaluate = in_process_evaluator(SMALL.run)
    full = run_pareto(SMALL, evaluate)
    logged, calls = [], []

    def dying(designs):
        # Killed during the sixth iteration's evaluation, after three of its episodes.
        calls.append(len(designs))
        if len(calls) == 6:
            raise EvaluationStopped("killed", evaluate(designs)[:3] + [None] * (len(designs) - 3))
        return evaluate(designs)

    stopped = run_pareto(SMALL, dying, on_episode=lambda record, iteration, particle: logged.append(record))
    assert stopped.stopped_early == "killed" and len(logged) == 5 * 10 + 3
    resumed = run_pareto(SMALL, evaluate, recorded={design_key(record.design): record for record in logged})
    # reused counts positions (a design the swarm asks twice is reused twice), evaluated only the rest
    assert resumed.episodes_reused >= len(logged) and resumed.episodes_reused + resumed.episodes_evaluated == SMALL.episodes_total
    assert np.array_equal(resumed.archive_positions, full.archive_positions)
    assert np.array_equal(resumed.front_values, full.front_values)
    assert np.array_equal(resumed.front_designs, full.front_designs)
    assert resumed.history == full.history


@pytest.mark.timeout(900)
def test_the_default_front_ends_at_the_single_objective_optima_and_resumes_bit_identically():
    """The default front (speed against eta_electrical, epsilon-constraint) at seed 3: its ends are the
    multi-start optima of each objective alone (the benchmark checks them over ten seeds against the best
    known values), it is non-dominated, at catalogue gear ratios, and a run killed mid-way resumes to it."""
    settings = ParetoSettings(mopso=DEFAULT_MOPSO.replace(seed=3))
    evaluate = in_process_evaluator(settings.run)
    front = run_pareto(settings, evaluate)
    assert len(front.front_values) >= 8 and front.search["stop_reason"] == "converged"
    for k, objective in enumerate(settings.objectives):
        single = RunSettings.physical(objective=objective, pso=PSOSettings(seed=3))
        optimum = run_optimisation(single, in_process_evaluator(single)).best_value
        assert front.front_values[:, k].max() == pytest.approx(optimum, rel=1e-9), objective
    gains = front.front_values * settings.signs
    for k, row in enumerate(gains):
        others = np.delete(gains, k, axis=0)
        assert not np.any(np.all(others >= row, axis=1) & np.any(others > row, axis=1))
    assert all(design[-1] == nearest_gear_ratio(design[-1]) for design in front.front_designs)
    interior = front.search["interior"]
    assert len(interior) == settings.front.interior_points and all(level["best_value"] is not None for level in interior)
    logged, calls = [], []

    def dying(designs):
        calls.append(len(designs))
        if len(calls) == 40:
            raise EvaluationStopped("killed", evaluate(designs)[:1] + [None] * (len(designs) - 1))
        return evaluate(designs)

    stopped = run_pareto(settings, dying, on_episode=lambda record, iteration, particle: logged.append(record))
    assert stopped.stopped_early == "killed"
    resumed = run_pareto(settings, evaluate, recorded={design_key(record.design): record for record in logged})
    assert resumed.episodes_reused == len(logged) and resumed.episodes_reused + resumed.episodes_evaluated == len(front.records)
    assert np.array_equal(resumed.front_values, front.front_values) and np.array_equal(resumed.front_designs, front.front_designs)
    assert resumed.history == front.history


def test_run_folder_files(tmp_path):
    from ucika_optimiser import report

    result = run_pareto(SMALL, in_process_evaluator(SMALL.run))
    table1 = in_process_evaluator(SMALL.run)(TABLE1.as_array()[None, :])[0]
    table1_values = objective_values(table1, SMALL)
    summary = report.write_pareto_summary(tmp_path, result, table1, table1_values, {"wall_time_s": 1.0})
    report.write_front_csv(tmp_path / "front.csv", result)
    report.plot_front(tmp_path / "front.png", result, np.concatenate([[objective_values(r, SMALL) for r in result.records]]), table1_values)
    rows = list(csv.DictReader(open(tmp_path / "front.csv")))
    assert len(rows) == len(result.front_values) == summary["front_size"]
    assert [float(row["speed"]) for row in rows] == result.front_values[:, 0].tolist()
    assert sum(int(row["knee"]) for row in rows) == 1 and int(rows[summary["knee_index"]]["knee"]) == 1
    assert (tmp_path / "front.png").stat().st_size > 5000
    markdown = (tmp_path / "summary.md").read_text()
    assert markdown.count("(knee)") == 1 and "| Table 1 |" in markdown
    assert len(summary["representative_indices"]) == min(5, summary["front_size"])
    # ucika-replay swims the knee: best_design and the shared settings are where it reads them
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["best_design"] == summary["front"][summary["knee_index"]]["design"]
    assert saved["settings"]["episode"]["duration_s"] == SMALL.run.episode.duration_s
    assert math.isclose(saved["front_ranges"]["speed"][1], result.front_values[:, 0].max())


def test_both_kinds_of_summary_record_a_run_alike(tmp_path):
    from ucika_optimiser import report

    evaluate = in_process_evaluator(SMALL.run)
    table1 = evaluate(TABLE1.as_array()[None, :])[0]
    single_settings = dataclasses.replace(SMALL.run, strategy="pso", pso=PSOSettings(n_particles=4, n_iterations=3, seed=5))
    single = run_optimisation(single_settings, evaluate)
    front = run_pareto(SMALL, evaluate)
    extra = {"wall_time_s": 2.5, "bag": "bag"}
    (tmp_path / "single").mkdir()
    (tmp_path / "front").mkdir()
    written = {
        "single": report.write_summary(tmp_path / "single", single, table1, objective_value(table1, single_settings), extra),
        "front": report.write_pareto_summary(tmp_path / "front", front, table1, objective_values(table1, SMALL), extra),
    }
    for kind, result, seed in (("single", single, 5), ("front", front, SMALL.mopso.seed)):
        summary = written[kind]
        assert json.loads((tmp_path / kind / "summary.json").read_text()) == summary
        assert summary["model"] == "physical" and summary["seed"] == seed and summary["wall_time_s"] == 2.5
        assert summary["table1_metrics"] == report._clean(table1.metrics) and summary["table1_design"]["fin_span_m"] == TABLE1.fin_span_m
        assert len(summary["history"]) == len(result.history) and summary["failed_episodes"] == result.failures
        assert summary["episodes_evaluated"] + summary["episodes_reused"] == len(result.records)
        assert summary["settings"] == report._clean(single_settings.to_dict() if kind == "single" else SMALL.run.to_dict())
    assert written["front"]["kind"] == "pareto" and "kind" not in written["single"]


def test_three_objectives_and_a_direction_of_ones_own(tmp_path):
    from ucika_optimiser import report

    # electrical efficiency minimised on purpose: the user's direction wins over the objective's own
    settings = ParetoSettings(
        objectives=("speed", "cost_of_transport", "eta_electrical"),
        directions=("maximise", "minimise", "minimise"),
        mopso=DEFAULT_MOPSO.replace(n_particles=10, n_iterations=6, seed=2),
    )
    result = run_pareto(settings, in_process_evaluator(settings.run))
    assert result.front_values.shape[1] == 3 and len(result.front_values) >= 2
    for values, record in zip(result.front_values, result.front_records):
        assert values[2] == record.metrics["eta_electrical"]
    gains = result.front_values * np.array([1.0, -1.0, -1.0])
    for k, row in enumerate(gains):
        others = np.delete(gains, k, axis=0)
        assert not np.any(np.all(others >= row, axis=1) & np.any(others > row, axis=1))
    report.plot_front(tmp_path / "front.png", result, result.front_values, [math.nan] * 3)
    assert (tmp_path / "front.png").stat().st_size > 5000
