"""The rules a run holds its designs to: what counts (eligibility), how far a design is from counting
(constraint violations and margins for the searches), and which bounds and limits hold the best one.

Plain functions of a design or an episode record (:class:`ucika_optimiser.run.EpisodeRecord`) and the
run's settings (:class:`ucika_optimiser.run.RunSettings`); :mod:`ucika_optimiser.run` uses them.
"""

from __future__ import annotations

import math

import numpy as np

from ucika_sim.physics.design import DESIGN_FIELDS, FixedConstants
from ucika_sim.physics.metrics import OBJECTIVES, EpisodeStatus


def design_key(design) -> bytes:
    """Exact identity of a design (its float64 bytes), for matching recorded episodes."""
    return np.ascontiguousarray(design, dtype=np.float64).tobytes()


def span_chord_violation(positions) -> np.ndarray:
    """How far designs (n, 8) break the span > chord rule [m]; 0 where they keep it."""
    positions = np.asarray(positions, dtype=float)
    span, half_chord = positions[:, DESIGN_FIELDS.index("fin_span_m")], positions[:, DESIGN_FIELDS.index("fin_half_chord_m")]
    # A design exactly on the rule is invalid too: nudge by the smallest length that counts.
    return np.maximum(0.0, 2.0 * half_chord - span + 1e-12)


def tail_tip_excursion_body_lengths(designs, constants: FixedConstants = FixedConstants()) -> np.ndarray:
    """Peak-to-peak excursion of the fin's trailing edge, 2 (l2 + 2 CC) sin A, in body lengths; designs (n, 8)."""
    designs = np.atleast_2d(np.asarray(designs, dtype=float))
    amplitude, l2, half_chord = designs[:, 0], designs[:, 4], designs[:, 6]
    return 2.0 * (l2 + 2.0 * half_chord) * np.sin(amplitude) / constants.body_length_m


def known_margins(designs, settings) -> np.ndarray:
    """Margins (n, k) of the rules known before simulating designs (n, 8), >= 0 where kept: span > chord,
    (L - 2 CC) / L less the smallest share that counts, and, when set, the amplitude limit,
    1 - excursion / limit. What a gradient search linearises, where Deb's rules use violations."""
    designs = np.atleast_2d(np.asarray(designs, dtype=float))
    span, half_chord = designs[:, DESIGN_FIELDS.index("fin_span_m")], designs[:, DESIGN_FIELDS.index("fin_half_chord_m")]
    columns = [(span - 2.0 * half_chord) / span - 1e-9]
    limit = settings.max_tail_tip_excursion_body_lengths
    if limit > 0:
        columns.append(1.0 - tail_tip_excursion_body_lengths(designs) / limit)
    return np.column_stack(columns)


def episode_margins(record, settings) -> np.ndarray:
    """Margins of the eligibility rules an episode measures smoothly, >= 0 where kept, each a share of its
    limit: the speed floor, in the physical model the power balance (both signs), with the motor the RMS
    current and the tracking error. NaN where the episode failed. The time to steady, counted in whole
    tail cycles, is no margin: it stays a rule of eligibility alone."""
    metrics = record.metrics
    floor = settings.min_mean_speed_mps
    margins = [(metrics["mean_speed"] - floor) / max(abs(floor), 1e-3)]
    if settings.require_steady and not settings.model.is_paper:
        limit = max(settings.max_power_balance_error, 1e-6)
        margins += [1.0 - metrics["power_balance_error"] / limit, 1.0 + metrics["power_balance_error"] / limit]
    if settings.model.motor:
        margins.append(1.0 - metrics["rms_current_ratio"] / max(settings.max_rms_current_ratio, 1e-6))
        margins.append(1.0 - metrics["tracking_error_ratio"] / max(settings.max_tracking_error_ratio, 1e-6))
    if settings.max_turning_radius_m > 0:
        margins.append(1.0 - metrics["turning_radius"] / settings.max_turning_radius_m)
    margins = np.array(margins, dtype=float)
    return margins if record.ok else np.full(margins.shape, np.nan)


class ConstraintViolation:
    """The swarm's constraint on its positions (Deb's rules rank by it).

    Known before simulating: span > chord and, when set, the amplitude limit.
    In the physical model also the eligibility rules once an episode has run
    (:func:`eligibility_violation`), so that a swarm that starts among designs
    the motor cannot drive is led towards ones it can, instead of wandering
    among equally failed ones. The run loop hands those in (:meth:`learn`)
    before it tells the swarm; recorded episodes give the same numbers on
    replay, so a resumed run stays bit-identical.
    """

    def __init__(self, settings):
        self.settings = settings
        self.measured = {}

    def learn(self, positions, records) -> None:
        """Remember the eligibility violations of evaluated swarm positions (n, free fields)."""
        if self.settings.model.is_paper:
            return
        for position, record in zip(positions, records):
            self.measured[design_key(position)] = eligibility_violation(record, self.settings)

    def __call__(self, positions):
        designs = self.settings.designs_from_positions(positions)
        total = span_chord_violation(designs)
        if not self.settings.model.is_paper:
            # A design that breaks span > chord cannot be simulated, so none of the episode's rules
            # can be checked: it counts as breaking one by one unit, as an undefined metric does in
            # eligibility_violation. In metres alone, designs just across the line look nearly
            # feasible and draw a swarm that has no eligible design yet away from simulated ones.
            total = total + np.where(total > 0, 1.0, 0.0)
        limit = self.settings.max_tail_tip_excursion_body_lengths
        if limit > 0:
            total = total + np.maximum(0.0, tail_tip_excursion_body_lengths(designs) - limit)
        if self.measured:
            total = total + np.array([self.measured.get(design_key(position), 0.0) for position in np.atleast_2d(positions)])
        return total


def eligibility_violation(record, settings) -> float:
    """How far a simulated episode is from counting for the run, each rule as a dimensionless shortfall (0: eligible).

    A failed episode has no measure (0 here; its NaN value makes it the worst).
    """
    if not record.ok:
        return 0.0
    metrics = record.metrics
    with np.errstate(invalid="ignore"):
        shortfalls = [
            (settings.min_mean_speed_mps - metrics["mean_speed"]) / max(abs(settings.min_mean_speed_mps), 1e-3),
        ]
        if settings.require_steady and settings.episode.episode_mode == "periodic":
            shortfalls.append(0.0 if record.periodic_converged else 1.0)
        elif settings.require_steady:
            shortfalls.append((metrics["time_to_steady"] - settings.episode.steady_start_s) / settings.episode.duration_s)
        if settings.require_steady and not settings.model.is_paper:
            shortfalls.append(abs(metrics["power_balance_error"]) - settings.max_power_balance_error)
        if settings.model.motor:
            shortfalls.append(metrics["rms_current_ratio"] - settings.max_rms_current_ratio)
            shortfalls.append(metrics["tracking_error_ratio"] - settings.max_tracking_error_ratio)
        if settings.max_turning_radius_m > 0:
            shortfalls.append((metrics["turning_radius"] - settings.max_turning_radius_m) / settings.max_turning_radius_m)
    # A rule whose metric is undefined (NaN) counts as broken by one unit.
    return float(sum(1.0 if not math.isfinite(value) else max(value, 0.0) for value in shortfalls))


def ineligibility(record, settings) -> str:
    """Why an episode does not count for the run ('' if it does)."""
    if not record.ok:
        return record.message or EpisodeStatus(record.status).name
    metrics = record.metrics
    if settings.require_steady and settings.episode.episode_mode == "periodic":
        if not record.periodic_converged:
            return f"its periodic cycle did not converge, even marching {settings.episode.duration_s:g} s"
    elif settings.require_steady and not metrics["time_to_steady"] <= settings.episode.steady_start_s:
        return f"not steady by {settings.episode.steady_start_s:g} s"
    if settings.require_steady and not settings.model.is_paper:
        if not abs(metrics["power_balance_error"]) <= settings.max_power_balance_error:
            return f"thrust and drag power differ by {metrics['power_balance_error']:.3g} (limit {settings.max_power_balance_error:g})"
    if not metrics["mean_speed"] >= settings.min_mean_speed_mps:
        return f"slower than {settings.min_mean_speed_mps:g} m/s"
    if settings.model.motor:
        if not metrics["rms_current_ratio"] <= settings.max_rms_current_ratio:
            return f"RMS current {metrics['rms_current_ratio']:.3g} of the continuous rating"
        if not metrics["tracking_error_ratio"] <= settings.max_tracking_error_ratio:
            return f"tracking error {metrics['tracking_error_ratio']:.3g} of the amplitude"
    limit = settings.max_tail_tip_excursion_body_lengths
    if limit > 0 and tail_tip_excursion_body_lengths(record.design)[0] > limit:
        return f"tail-tip excursion beyond {limit:g} body lengths"
    radius = settings.max_turning_radius_m
    if radius > 0 and not metrics["turning_radius"] <= radius:
        return f"turning radius {metrics['turning_radius']:.3g} m beyond {radius:g} m"
    return ""


def objective_value(record, settings) -> float:
    """The value the swarm sees (in the user's sense): the objective, or NaN when the episode does not count."""
    if ineligibility(record, settings):
        return math.nan
    return float(record.metrics[OBJECTIVES[settings.objective]])


#: A design "sits at" a bound or a limit when within this share of it.
BINDING_SHARE = 0.01
#: Units of the design fields, for the binding-limit lines.
_FIELD_UNITS = {"amplitude_rad": "rad", "frequency_hz": "Hz", "gear_ratio": ":1"}


def binding_limits(record, settings) -> list:
    """Every limit the design runs against, as lines a designer reads: each free design field at or within
    BINDING_SHARE of a search bound (with its side and value), and each rule at or within
    BINDING_SHARE of its limit (motor voltage or current, RMS current, tail-tip excursion, speed floor,
    power balance, tracking error). An empty list: the optimum is interior."""
    from ucika_sim.physics.design import DESCRIPTIONS

    lines = []
    design = np.asarray(record.design, dtype=float)
    for k, name in enumerate(DESIGN_FIELDS):
        low, high = settings.lower[k], settings.upper[k]
        if high <= low or (name == "gear_ratio" and settings.model.is_paper):
            continue
        unit = _FIELD_UNITS.get(name, "m")
        label = DESCRIPTIONS[name].split(" [")[0]
        value = f"{design[k]:g}:1" if unit == ":1" else f"{design[k]:.4g} {unit}"
        if name == "gear_ratio":
            at_low, at_high = design[k] <= low, design[k] >= high
        else:
            at_low = design[k] - low <= BINDING_SHARE * (abs(low) or high - low)
            at_high = high - design[k] <= BINDING_SHARE * (abs(high) or high - low)
        if at_low or at_high:
            lines.append(f"{label} at its {'lower' if at_low else 'upper'} bound, {value}")
    span, half_chord = design[DESIGN_FIELDS.index("fin_span_m")], design[DESIGN_FIELDS.index("fin_half_chord_m")]
    if span - 2.0 * half_chord <= BINDING_SHARE * span:
        lines.append(f"fin span at the span > chord rule, {span:.4g} m against a chord of {2.0 * half_chord:.4g} m")
    if not record.ok:
        return lines
    metrics = record.metrics
    near = 1.0 - BINDING_SHARE
    if settings.model.motor:
        if metrics["voltage_saturation_fraction"] > BINDING_SHARE:
            lines.append(f"motor voltage saturated {100 * metrics['voltage_saturation_fraction']:.0f}% of the time")
        if metrics["current_saturation_fraction"] > BINDING_SHARE:
            lines.append(f"motor current saturated {100 * metrics['current_saturation_fraction']:.0f}% of the time")
        if metrics["rms_current_ratio"] >= near * settings.max_rms_current_ratio:
            lines.append(f"RMS current at its limit, {100 * metrics['rms_current_ratio']:.1f}% of the motor's continuous rating")
        if settings.max_tracking_error_ratio > 0 and metrics["tracking_error_ratio"] >= near * settings.max_tracking_error_ratio:
            lines.append(f"tail tracking error at its limit, {100 * metrics['tracking_error_ratio']:.1f}% of the amplitude")
    limit = settings.max_tail_tip_excursion_body_lengths
    if limit > 0:
        excursion = tail_tip_excursion_body_lengths(design)[0]
        if excursion >= near * limit:
            lines.append(f"tail-tip excursion at its limit, {excursion:.3g} body lengths peak to peak")
    floor = settings.min_mean_speed_mps
    if floor > 0 and metrics["mean_speed"] <= floor * (1.0 + BINDING_SHARE):
        lines.append(f"speed floor, {metrics['mean_speed']:.4g} m/s")
    if settings.require_steady and not settings.model.is_paper and settings.max_power_balance_error > 0:
        if abs(metrics["power_balance_error"]) >= near * settings.max_power_balance_error:
            lines.append(f"power balance at its limit, {100 * metrics['power_balance_error']:+.2f}%")
    radius = settings.max_turning_radius_m
    if radius > 0 and metrics["turning_radius"] >= near * radius:
        lines.append(f"turning radius at its limit, {metrics['turning_radius']:.3g} m")
    return lines


def binding_limit(record, settings) -> str:
    """:func:`binding_limits` as one line ("none" when the optimum is interior)."""
    return "; ".join(binding_limits(record, settings)) or "none"
