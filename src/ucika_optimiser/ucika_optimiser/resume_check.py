"""What a resume may take from a run bag: recorded episodes checked before they are trusted.

A bag is a file anyone can rewrite with valid CRCs. Before a resume replays
it, the recorded best episode (of each objective, for a front) is evaluated
again through the run's own evaluator: the evaluation is deterministic, so a
best that does not reproduce within :data:`REPRODUCE_RTOL` means the bag (or
the simulator) is not what made the run, and the resume is refused. Every
episode whose recorded numbers cannot be true (non-finite where the episode
succeeded, a value outside what its metric can be, metrics that disagree with
each other or with the status) is dropped from the replay, so the run
evaluates it again. Free of ROS.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from ucika_sim.physics.batch import DEFAULT_SPEED_LIMIT_MPS
from ucika_sim.physics.design import FixedConstants, design_error
from ucika_sim.physics.metrics import GRAVITY_MPS2, METRIC_NAMES, PLANAR_METRIC_NAMES, EpisodeStatus
from ucika_sim.physics.planar_metrics import TURNING_HEADING_CHANGE_RAD

from .pareto import ParetoSettings, objective_values
from .rules import design_key, objective_value
from .run import EpisodeRecord, EvaluationStopped, RunSettings

#: A re-evaluated episode reproduces its record when every metric is within this relative
#: tolerance (or REPRODUCE_ATOL). The evaluation is deterministic: on the same machine the
#: numbers are bit-identical, and this leaves room only for another CPU's rounding.
REPRODUCE_RTOL = 1e-9
REPRODUCE_ATOL = 1e-12
# Rounding leaves a share computed as a difference a few ulps below 0 (-2e-18 seen).
_SLACK = 1e-9

#: Metrics of the motor-driven tail: NaN in the paper's model, finite with a motor.
MOTOR_METRICS = (
    "mean_electrical_power",
    "eta_electrical",
    "cost_of_transport",
    "cost_of_transport_j_per_kg_m",
    "energy_per_metre",
    "voltage_saturation_fraction",
    "current_saturation_fraction",
    "peak_current",
    "rms_current",
    "rms_current_ratio",
)
#: What each metric can be: (lowest, highest); None: unbounded on that side.
METRIC_RANGES = {
    "eta_froude": (0.0, 1.0),
    "eta_froude_no_regen": (0.0, 1.0),
    "eta_electrical": (0.0, 1.0),
    "voltage_saturation_fraction": (0.0, 1.0),
    "current_saturation_fraction": (0.0, 1.0),
    "mean_motor_power": (0.0, None),
    "mean_electrical_power": (0.0, None),
    "y_fluctuation": (0.0, None),
    "tail_amplitude": (0.0, None),
    "tracking_error_rms": (0.0, None),
    "tracking_error_ratio": (0.0, None),
    "peak_current": (0.0, None),
    "rms_current": (0.0, None),
    "rms_current_ratio": (0.0, None),
    # An episode faster than the speed limit ends as DIVERGED, not OK.
    "mean_speed": (-DEFAULT_SPEED_LIMIT_MPS, DEFAULT_SPEED_LIMIT_MPS),
    "yaw_amplitude": (0.0, None),
    "mean_heading": (-math.pi * 1e6, math.pi * 1e6),
    "path_speed": (0.0, DEFAULT_SPEED_LIMIT_MPS),
    "turning_radius": (0.0, math.inf),
    "head_excursion": (0.0, None),
    "tail_tip_excursion": (0.0, None),
    "tail_tip_excursion_body_lengths": (0.0, None),
}
#: Metrics that may be +inf in a good episode: a swim that does not turn at all has no radius.
MAY_BE_INFINITE = ("turning_radius",)
#: Metrics in world Y, NaN for a swim that turns (ucika_sim.physics.planar_metrics).
LATERAL_EXCURSIONS = ("head_excursion", "tail_tip_excursion", "tail_tip_excursion_body_lengths")


def turned(metrics: dict, run) -> bool:
    """Whether an episode's heading may have changed by TURNING_HEADING_CHANGE_RAD over its window (the
    window is the steady window's whole cycles, so half the threshold over the steady window's length)."""
    window = run.episode.duration_s - run.episode.steady_start_s
    return abs(metrics["turn_rate"]) * window > 0.5 * TURNING_HEADING_CHANGE_RAD


#: Shares of power: within [0, 1] in steady swimming only; before it, a decelerating body's
#: thrust power is negative (eta_froude down to -0.86 seen in 10 s physical episodes).
EFFICIENCIES = ("eta_froude", "eta_froude_no_regen", "eta_electrical")


class ResumeRefused(ValueError):
    """The bag cannot be trusted for a resume; the message says which episode and metric, in one line."""


@dataclass
class RecordedEpisode:
    """One /optimiser/episodes message of a bag: its place, the record and the objective value it claims."""

    index: int  # 1-based position among the bag's episodes
    record: EpisodeRecord
    objective_value: float


def _values(record: EpisodeRecord, settings) -> np.ndarray:
    """The objective values the run sees, shape (M,) (M = 1 for a single-objective run)."""
    if isinstance(settings, ParetoSettings):
        return objective_values(record, settings)
    return np.array([objective_value(record, settings)])


def _objectives(settings) -> list:
    """(name, direction) of each objective of the run."""
    if isinstance(settings, ParetoSettings):
        return list(zip(settings.objectives, settings.directions))
    return [(settings.objective, settings.direction)]


def _run(settings) -> RunSettings:
    return settings.run if isinstance(settings, ParetoSettings) else settings


def _differ(a: float, b: float, rtol: float = REPRODUCE_RTOL, atol: float = REPRODUCE_ATOL) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) != math.isnan(b)
    return not math.isclose(a, b, rel_tol=rtol, abs_tol=atol)


def inconsistency(episode: RecordedEpisode, settings) -> str:
    """What in a recorded episode cannot be true ('' if nothing): the metric and why, in a few words."""
    record, run = episode.record, _run(settings)
    metrics = record.metrics
    missing = [name for name in METRIC_NAMES if name not in metrics]
    if missing:
        return f"{missing[0]} is missing"
    if record.status not in set(EpisodeStatus):
        return f"status {record.status} is no EpisodeStatus"
    if not np.all(np.isfinite(record.design)):
        return "its design is not finite"
    if record.ok and design_error(record.design) is not None:
        return f"status OK for an invalid design ({design_error(record.design)})"
    if not record.ok:
        finite = [name for name in METRIC_NAMES if not math.isnan(metrics[name])]
        if finite:
            return f"{finite[0]} = {metrics[finite[0]]:.6g} with status {EpisodeStatus(record.status).name} (must be NaN)"
    else:
        periodic = run.episode.episode_mode == "periodic"
        steady = periodic or metrics["time_to_steady"] <= run.episode.steady_start_s
        for name in METRIC_NAMES:
            value = metrics[name]
            if name in MOTOR_METRICS and not run.model.motor:
                if not math.isnan(value):
                    return f"{name} = {value:.6g} in a model without a motor (must be NaN)"
                continue
            if name in PLANAR_METRIC_NAMES and not run.model.body_yaw:
                if not math.isnan(value):
                    return f"{name} = {value:.6g} in a model that holds the heading (must be NaN)"
                continue
            if name in LATERAL_EXCURSIONS and math.isnan(value) and turned(metrics, run):
                continue
            if name == "time_to_steady" and periodic:
                if not math.isnan(value):
                    return f"time_to_steady = {value:.6g} in the periodic mode, which simulates no launch (must be NaN)"
                continue
            if not (math.isfinite(value) or (value == math.inf and name in MAY_BE_INFINITE)):
                return f"{name} = {value} with status OK"
            low, high = METRIC_RANGES.get(name, (None, None))
            if name in EFFICIENCIES and not steady:
                low = high = None
            if name == "time_to_steady":
                low, high = 0.0, run.episode.duration_s
            if (low is not None and value < low - _SLACK) or (high is not None and value > high + _SLACK):
                return f"{name} = {value:.6g} is outside [{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        body_length = FixedConstants().body_length_m
        if _differ(metrics["speed_body_lengths"], metrics["mean_speed"] / body_length, rtol=1e-6):
            return f"speed_body_lengths = {metrics['speed_body_lengths']:.6g} is not mean_speed / {body_length:g} m"
        if run.model.motor and _differ(metrics["cost_of_transport_j_per_kg_m"], metrics["cost_of_transport"] * GRAVITY_MPS2, rtol=1e-6):
            return f"cost_of_transport_j_per_kg_m = {metrics['cost_of_transport_j_per_kg_m']:.6g} is not cost_of_transport g"
        if run.model.motor and _differ(metrics["energy_per_metre"] * metrics["mean_speed"], metrics["mean_electrical_power"], rtol=1e-6):
            return f"energy_per_metre = {metrics['energy_per_metre']:.6g} J/m is not mean_electrical_power / mean_speed"
        if run.model.body_yaw:
            if _differ(metrics["tail_tip_excursion_body_lengths"], metrics["tail_tip_excursion"] / body_length, rtol=1e-6):
                return f"tail_tip_excursion_body_lengths = {metrics['tail_tip_excursion_body_lengths']:.6g} is not tail_tip_excursion / {body_length:g} m"
            turn = abs(metrics["turn_rate"])
            radius = metrics["path_speed"] / turn if turn > 0 else math.inf
            if radius != metrics["turning_radius"] and _differ(metrics["turning_radius"], radius, rtol=1e-6):
                return f"turning_radius = {metrics['turning_radius']:.6g} m is not path_speed / |turn_rate|"
    recomputed = _values(record, settings)[0]
    if _differ(episode.objective_value, recomputed, rtol=1e-12, atol=0.0):
        return f"objective_value = {episode.objective_value:.6g}, its metrics give {recomputed:.6g}"
    return ""


def recorded_best(episodes: list, settings) -> list:
    """The episodes the bag says are best: per objective by the metrics, and by the recorded objective_value.

    Returns RecordedEpisodes (each once), in bag order; [] when none counts.
    """
    chosen = {}
    for k, (_name, direction) in enumerate(_objectives(settings)):
        sign = 1.0 if direction == "maximise" else -1.0
        scored = [(sign * _values(episode.record, settings)[k], episode) for episode in episodes]
        if k == 0:
            # The value the bag states beside the metrics: a forged one there claims the best too.
            scored += [(sign * episode.objective_value, episode) for episode in episodes]
        scored = [(value, episode) for value, episode in scored if math.isfinite(value)]
        if scored:
            best = max(scored, key=lambda item: item[0])[1]
            chosen[best.index] = best
    return [chosen[index] for index in sorted(chosen)]


def mismatch(recorded: EpisodeRecord, fresh: EpisodeRecord, recorded_objective: float, fresh_objective: float) -> str:
    """How a re-evaluated episode differs from its record ('' if it reproduces): the first metric that differs."""
    if recorded.status != fresh.status:
        return f"status recorded {EpisodeStatus(recorded.status).name if recorded.status in set(EpisodeStatus) else recorded.status}, re-evaluated {EpisodeStatus(fresh.status).name}"
    for name in METRIC_NAMES:
        a, b = recorded.metrics.get(name, math.nan), fresh.metrics[name]
        if _differ(a, b):
            return f"{name} recorded {a:.10g}, re-evaluated {b:.10g}"
    if _differ(recorded_objective, fresh_objective):
        return f"objective_value recorded {recorded_objective:.10g}, re-evaluated {fresh_objective:.10g}"
    return ""


def settings_difference(recorded, current, name: str = "") -> str:
    """The first setting that differs between two settings dictionaries ('' if none): its dotted name and both values."""
    if isinstance(recorded, dict) and isinstance(current, dict):
        for key in sorted(set(recorded) | set(current)):
            field = f"{name}.{key}" if name else str(key)
            if key not in recorded or key not in current:
                return f"{field} is {'missing from the bag' if key not in recorded else 'missing from settings.json'}"
            difference = settings_difference(recorded[key], current[key], field)
            if difference:
                return difference
        return ""
    if recorded != current:
        return f"{name} = {json.dumps(current)} in settings.json, {json.dumps(recorded)} in the bag"
    return ""


def check_bag_settings(recorded_texts: list, settings, settings_json: dict, has_episodes: bool) -> None:
    """Refuse (ResumeRefused) a resume whose settings.json is not what the bag's own settings records say.

    recorded_texts: the JSON of every settings record of the bag (a run writes one, first); settings:
    the run's settings as read from settings.json, whose dictionary is ``settings_json``. settings.json
    can be edited after the run: resumed under other settings (a seed, a bound), one bag would hold two runs.
    Settings are compared as the run sees them (an edit to 7.0 of a 7 is none); the line names the
    setting as written in the files where they differ there (a seed edited in pso, not the copy the
    settings pass on to multistart).
    """
    if not recorded_texts:
        if has_episodes:
            raise ResumeRefused("its bag holds episodes but no settings record: nothing shows they are settings.json's run; start a new run")
        return
    current = json.loads(settings.to_json())
    for text in recorded_texts:
        try:
            data = json.loads(text)
            recorded = json.loads(type(settings).from_dict(data).to_json())
        except (ValueError, KeyError, TypeError, AttributeError) as error:
            raise ResumeRefused(f"the bag's settings record is not a run's settings ({type(error).__name__}: {error}); start a new run") from None
        difference = settings_difference(recorded, current) and (settings_difference(data, settings_json) or settings_difference(recorded, current))
        if difference:
            raise ResumeRefused(
                f"settings.json differs from the settings its bag records: {difference}; resumed, the bag would mix two runs: "
                "restore settings.json, or start a new run"
            )


def _same_outcome(first: RecordedEpisode, later: RecordedEpisode) -> str:
    """How two records of one design differ ('' if they agree); the objective value as recorded by each."""
    return mismatch(first.record, later.record, first.objective_value, later.objective_value)


def without_repeats(episodes: list, settings) -> tuple:
    """(episodes with each design once, [(repeat, first)]) of a bag's RecordedEpisodes, in bag order.

    The evaluation is deterministic: a design recorded twice with different outcomes means the bag was
    altered, and the resume is refused (ResumeRefused names both episodes), unless the first record cannot
    be true (:func:`inconsistency`): a resume evaluates such an episode again and records the true one
    after it, which then counts. An exact repeat is what a run writes when it meets one design twice; it
    is used once, and returned so that the caller names it.
    """
    first_of, unique, repeats = {}, {}, []
    for episode in episodes:
        key = design_key(episode.record.design)
        first = first_of.get(key)
        if first is None:
            first_of[key] = unique[key] = episode
            continue
        difference = _same_outcome(first, episode)
        if difference and inconsistency(first, settings):
            first_of[key] = unique[key] = episode  # the re-evaluation of an impossible record
            continue
        if difference:
            raise ResumeRefused(
                f"episodes {first.index} and {episode.index} record one design with different outcomes ({difference}); "
                "an evaluation has one outcome: the bag was altered, start a new run"
            )
        repeats.append((episode, first))
    return sorted(unique.values(), key=lambda episode: episode.index), repeats


@dataclass
class CheckedEpisodes:
    """What a resume may replay, and what the check found."""

    recorded: dict  # design_key -> EpisodeRecord, for run_optimisation / run_pareto
    reproduced: list  # RecordedEpisodes of the best that were re-evaluated and reproduced
    dropped: list  # (RecordedEpisode, reason): episodes evaluated again by the run


def check_recorded(episodes: list, settings, evaluate) -> CheckedEpisodes:
    """Check a bag's episodes before a resume trusts them.

    episodes: RecordedEpisodes in bag order, each design once (:func:`without_repeats`; episodes lost
    to a failed worker left out).
    evaluate: the run's evaluator (designs (m, 8) -> m EpisodeRecords).
    Raises ResumeRefused when the recorded best does not reproduce, EvaluationStopped
    when it could not be evaluated (no worker answered).
    """
    best = recorded_best(episodes, settings)
    if best:
        fresh = evaluate(np.array([episode.record.design for episode in best]))
        for episode, record in zip(best, fresh):
            if record.status == EpisodeStatus.WORKER_FAILED:
                raise EvaluationStopped(f"the bag's best episode {episode.index} could not be evaluated again: {record.message}", None)
            difference = mismatch(episode.record, record, episode.objective_value, _values(record, settings)[0])
            if difference:
                raise ResumeRefused(
                    f"the bag's best episode {episode.index} does not reproduce: {difference} "
                    f"(tolerance {REPRODUCE_RTOL:g} relative); the bag was altered or the simulator changed: start a new run"
                )
    recorded, dropped = {}, []
    for episode in episodes:
        reason = inconsistency(episode, settings)
        if reason:
            dropped.append((episode, reason))
        else:
            recorded[design_key(episode.record.design)] = episode.record
    return CheckedEpisodes(recorded=recorded, reproduced=best, dropped=sorted(dropped, key=lambda item: item[0].index))
