"""The long-time reference: the steady swim by waiting for it, the yardstick of both episode modes.

The same models and batch integrators as the episodes, run from the launch for
300 s (doubled for a design still settling, :func:`settled_reference`), every
mean over the whole tail cycles of the last 30 s.
"""

from __future__ import annotations

import numpy as np

from . import episode as ep
from .batch import evaluate_batch
from .design import FixedConstants, as_design_array
from .metrics import BatchMetrics
from .model_options import PAPER, STAND_IN_MOTOR, ModelOptions, MotorParameters


#: The long-time reference: this long an episode [s] from the launch, its means over the whole
#: tail cycles of the last :data:`REFERENCE_WINDOW_S`.
REFERENCE_DURATION_S = 300.0
REFERENCE_WINDOW_S = 30.0


def long_time_reference(designs, constants: FixedConstants = FixedConstants(), steps_per_cycle: int = 128,
                        options: ModelOptions = PAPER, motor: MotorParameters = STAND_IN_MOTOR,
                        duration_s: float = REFERENCE_DURATION_S, initial_speed_mps: float = 0.05) -> BatchMetrics:
    """The steady swim by waiting for it: ``duration_s`` of time-marching from the launch, every mean
    (mean_thrust's too) over the whole cycles of the last :data:`REFERENCE_WINDOW_S`. The yardstick both
    episode modes are scored against; a design still settling at its end is not settled in it either."""
    settings = ep.EpisodeSettings(duration_s=duration_s, steady_start_s=duration_s - REFERENCE_WINDOW_S,
                                  initial_speed_mps=initial_speed_mps)
    return evaluate_batch(designs, settings, constants, steps_per_cycle, options=options, motor=motor, steady_means=True)


def settled_reference(designs, constants: FixedConstants = FixedConstants(), steps_per_cycle: int = 128,
                      options: ModelOptions = PAPER, motor: MotorParameters = STAND_IN_MOTOR,
                      tolerance: float = 1e-7, max_duration_s: float = ep.MAX_DURATION_S):
    """:func:`long_time_reference`, run twice as long for every design whose mean speed still changes
    by more than ``tolerance`` (relative) from one duration to twice it, up to ``max_duration_s``.

    Returns the metrics (n rows, the longest run's of each design) and each design's duration [s],
    shape (n,); NaN where it had not settled by ``max_duration_s``.
    """
    designs = as_design_array(designs)
    duration = REFERENCE_DURATION_S
    metrics = long_time_reference(designs, constants, steps_per_cycle, options, motor, duration)
    used = np.full(len(designs), np.nan)
    open_rows = np.arange(len(designs))
    while len(open_rows) and 2 * duration <= max_duration_s:
        longer = long_time_reference(designs[open_rows], constants, steps_per_cycle, options, motor, 2 * duration)
        with np.errstate(divide="ignore", invalid="ignore"):
            change = np.abs(longer["mean_speed"] / metrics["mean_speed"][open_rows] - 1.0)
        metrics.values[open_rows] = longer.values
        metrics.status[open_rows] = longer.status
        settled = ~(change > tolerance)  # a failed episode (NaN) is settled: it will not get better
        used[open_rows[settled]] = 2 * duration
        open_rows = open_rows[~settled]
        duration *= 2
    return metrics, used
