"""The resume check, free of ROS: true records pass, forged or impossible ones are caught."""

import copy
import json
import math

import numpy as np
import pytest

from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, objective_values
from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.resume_check import RecordedEpisode, ResumeRefused, check_recorded, inconsistency, recorded_best
from ucika_optimiser.run import EpisodeRecord, EvaluationStopped, RunSettings, design_key, in_process_evaluator, objective_value, run_optimisation
from ucika_sim.physics.design import DESIGN_FIELDS
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import EpisodeStatus

SHORT = EpisodeSettings(duration_s=10.0, steady_start_s=5.0)
PAPER = RunSettings(pso=PSOSettings(n_particles=5, n_iterations=6), episode=SHORT)
PHYSICAL = RunSettings.physical(strategy="pso", pso=PSOSettings(n_particles=5, n_iterations=6), episode=SHORT)


def bag_of(settings):
    """The RecordedEpisodes a run's bag would hold, and the run."""
    result = run_optimisation(settings, in_process_evaluator(settings))
    episodes = [RecordedEpisode(k, record, objective_value(record, settings)) for k, record in enumerate(result.records, start=1)]
    return episodes, result


@pytest.fixture(scope="module")
def paper_bag():
    return bag_of(PAPER)


@pytest.mark.parametrize("settings", [PAPER, PHYSICAL], ids=["paper", "physical"])
def test_the_records_of_real_runs_are_consistent(settings):
    # 300 random designs each (failed ones included): no false alarm.
    rng = np.random.default_rng(4)
    lower, upper = np.array(settings.lower), np.array(settings.upper)
    designs = settings.designs_from_positions((lower + (upper - lower) * rng.random((300, 8)))[:, settings.free])
    records = in_process_evaluator(settings)(designs)
    assert {record.status for record in records} >= {EpisodeStatus.OK, EpisodeStatus.INVALID_DESIGN}
    for k, record in enumerate(records, start=1):
        assert inconsistency(RecordedEpisode(k, record, objective_value(record, settings)), settings) == ""


def forged(episode, **metrics):
    record = copy.deepcopy(episode.record)
    record.metrics.update(metrics)
    return RecordedEpisode(episode.index, record, episode.objective_value)


def test_impossible_records_are_named_with_their_metric(paper_bag):
    episodes, _ = paper_bag
    ok = next(episode for episode in episodes if math.isfinite(episode.objective_value))  # steady, counted
    invalid = ok.record.design.copy()
    invalid[DESIGN_FIELDS.index("fin_span_m")] = 0.01  # span < chord: not simulated
    failed = RecordedEpisode(99, in_process_evaluator(PAPER)(invalid[None, :])[0], math.nan)
    assert failed.record.status == EpisodeStatus.INVALID_DESIGN
    cases = [
        (forged(ok, eta_froude=5.0), "eta_froude = 5 is outside [0.0, 1.0]"),
        (forged(ok, mean_speed=math.nan), "mean_speed = nan"),
        (forged(ok, mean_speed=150.0), "mean_speed = 150"),
        (forged(ok, mean_motor_power=-1.0), "mean_motor_power = -1"),
        (forged(ok, time_to_steady=11.0), "time_to_steady = 11"),
        (forged(ok, speed_body_lengths=ok.record.metrics["speed_body_lengths"] * 1.5), "speed_body_lengths"),
        (forged(ok, cost_of_transport=1.0), "cost_of_transport = 1 in a model without a motor"),
        (forged(failed, mean_speed=0.3), f"with status {EpisodeStatus(failed.record.status).name}"),
        (RecordedEpisode(ok.index, ok.record, 5.0), "objective_value = 5"),
    ]
    for episode, words in cases:
        assert words in inconsistency(episode, PAPER)
    assert inconsistency(ok, PAPER) == ""


def test_a_true_bag_passes_and_keeps_every_episode(paper_bag):
    episodes, result = paper_bag
    calls = []

    def evaluate(designs):
        calls.append(len(designs))
        return in_process_evaluator(PAPER)(designs)

    check = check_recorded(episodes, PAPER, evaluate)
    assert calls == [1]  # only the best is evaluated again
    assert [episode.record for episode in check.reproduced] == [next(e.record for e in episodes if e.record is result.best_record)]
    assert check.dropped == [] and len(check.recorded) == len({design_key(e.record.design) for e in episodes})


def test_a_forged_best_is_refused_naming_the_episode_and_the_metric(paper_bag):
    episodes, result = paper_bag
    victim = next(episode for episode in episodes if episode.record.ok and episode.record is not result.best_record)
    plausible = result.best_value + 0.01  # within [0, 1]: only evaluating it again finds it out
    for value in (5.0, plausible):
        tampered = [forged(e, eta_froude=value) if e is victim else e for e in episodes]
        tampered = [RecordedEpisode(e.index, e.record, value if e.index == victim.index else e.objective_value) for e in tampered]
        with pytest.raises(ResumeRefused, match=rf"episode {victim.index} does not reproduce: eta_froude recorded {value:.10g}"):
            check_recorded(tampered, PAPER, in_process_evaluator(PAPER))
    # Only the stated objective_value forged: that claims the best too.
    claimed = [RecordedEpisode(e.index, e.record, 5.0 if e is victim else e.objective_value) for e in episodes]
    assert victim.index in [episode.index for episode in recorded_best(claimed, PAPER)]
    with pytest.raises(ResumeRefused, match=rf"episode {victim.index} does not reproduce: objective_value recorded 5"):
        check_recorded(claimed, PAPER, in_process_evaluator(PAPER))


def test_impossible_episodes_are_evaluated_again_and_the_run_is_the_true_one(paper_bag):
    episodes, result = paper_bag
    victim = next(episode for episode in episodes if episode.record.ok and episode.record is not result.best_record)
    tampered = [forged(e, y_fluctuation=-1.0) if e is victim else e for e in episodes]
    check = check_recorded(tampered, PAPER, in_process_evaluator(PAPER))
    assert [(episode.index, "y_fluctuation" in reason) for episode, reason in check.dropped] == [(victim.index, True)]
    resumed = run_optimisation(PAPER, in_process_evaluator(PAPER), recorded=check.recorded)
    assert resumed.episodes_evaluated == 1 and resumed.history == result.history


def test_a_best_that_cannot_be_evaluated_stops_the_check(paper_bag):
    episodes, _ = paper_bag

    def no_worker(designs):
        return [EpisodeRecord.failed(row, EpisodeStatus.WORKER_FAILED, "no worker") for row in designs]

    with pytest.raises(EvaluationStopped, match="could not be evaluated again"):
        check_recorded(episodes, PAPER, no_worker)


def test_a_front_checks_the_best_of_each_objective():
    settings = ParetoSettings(  # physical, 30 s episodes
        objectives=("speed", "cost_of_transport"), strategy="mopso", mopso=DEFAULT_MOPSO.replace(n_particles=10, n_iterations=8, seed=2)
    )
    from ucika_optimiser.pareto import run_pareto

    result = run_pareto(settings, in_process_evaluator(settings.run))
    records = result.records
    episodes = [RecordedEpisode(k, r, objective_values(r, settings)[0]) for k, r in enumerate(records, start=1)]
    best = recorded_best(episodes, settings)
    values = np.array([objective_values(e.record, settings) for e in episodes])
    assert {e.index for e in best} >= {int(np.nanargmax(values[:, 0])) + 1, int(np.nanargmin(values[:, 1])) + 1}
    fastest = episodes[int(np.nanargmax(values[:, 0]))]
    tampered = [forged(e, mean_speed=e.record.metrics["mean_speed"] * 1.01) if e is fastest else e for e in episodes]
    with pytest.raises(ResumeRefused, match=f"episode {fastest.index} does not reproduce: mean_speed"):
        check_recorded(tampered, settings, in_process_evaluator(settings.run))


def test_a_physical_record_whose_energy_per_metre_lies_is_named():
    episodes, _ = bag_of(PHYSICAL)
    ok = next(episode for episode in episodes if episode.record.ok)
    assert inconsistency(ok, PHYSICAL) == ""
    lying = forged(ok, energy_per_metre=ok.record.metrics["energy_per_metre"] * 1.1)
    assert "energy_per_metre" in inconsistency(lying, PHYSICAL) and "mean_electrical_power / mean_speed" in inconsistency(lying, PHYSICAL)


def test_the_bags_settings_must_be_settings_json_and_the_line_names_the_edit():
    from ucika_optimiser.resume_check import check_bag_settings

    recorded = PAPER.to_json()
    check_bag_settings([recorded], PAPER, json.loads(recorded), has_episodes=True)  # the same run: taken
    edited = json.loads(recorded)
    edited["pso"]["seed"] = 7
    with pytest.raises(ResumeRefused, match=r"pso\.seed = 7 in settings.json, 0 in the bag"):
        check_bag_settings([recorded], RunSettings.from_dict(edited), edited, has_episodes=True)
    with pytest.raises(ResumeRefused, match="no settings record"):
        check_bag_settings([], PAPER, json.loads(recorded), has_episodes=True)
    with pytest.raises(ResumeRefused, match="not a run's settings"):
        check_bag_settings(["[1, 2]"], PAPER, json.loads(recorded), has_episodes=True)


def test_one_design_with_two_outcomes_is_refused_and_an_exact_repeat_is_used_once(paper_bag):
    from ucika_optimiser.resume_check import without_repeats

    episodes, _ = paper_bag
    ok = next(episode for episode in episodes if math.isfinite(episode.objective_value))
    repeat = RecordedEpisode(len(episodes) + 1, copy.deepcopy(ok.record), ok.objective_value)
    unique, repeats = without_repeats(episodes + [repeat], PAPER)
    assert [episode.index for episode in unique] == [episode.index for episode in episodes]
    assert [(later.index, first.index) for later, first in repeats] == [(repeat.index, ok.index)]
    other = forged(repeat, eta_froude=ok.record.metrics["eta_froude"] * 0.9)
    with pytest.raises(ResumeRefused, match=f"episodes {ok.index} and {repeat.index} record one design with different outcomes"):
        without_repeats(episodes + [other], PAPER)
    # An impossible record followed by its re-evaluation (what a resume writes): the re-evaluation counts.
    impossible = forged(ok, eta_froude=5.0)
    unique, repeats = without_repeats([impossible, repeat], PAPER)
    assert [episode.index for episode in unique] == [repeat.index] and repeats == []
