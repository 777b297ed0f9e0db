"""Batch integration of the planar model: the physical model's kernel, on the planar state.

:func:`ucika_sim.physics.physical_batch.integrate_physical_batch` integrates a
planar coefficient row (it has more columns than a physical one) with the
planar derivative and state: the same exponential RK4 across the motor's
switches, its linear part the servo over the planar model's effective joint
inertia (:func:`ucika_sim.physics.planar.joint_effective_inertia`), the rest
(the yaw's coupling with the tail included) in the RK4 part.
"""

from __future__ import annotations

import numpy as np

from . import episode as ep
from .metrics import METRIC_NAMES, PLANAR_METRIC_NAMES, BatchMetrics, EpisodeStatus
from .planar import PLANAR, PLANAR_STATE_SIZE, PlanarOptions, planar_coefficients


def evaluate_planar_batch(designs, settings=ep.EpisodeSettings(), constants=None, steps_per_cycle: int = 128,
                          speed_limit_mps=None, options=None, motor=None, planar: PlanarOptions | None = None,
                          steady_means: bool = False) -> BatchMetrics:
    """Planar-model episodes of n designs, as :func:`ucika_sim.physics.batch.evaluate_batch`.

    ``options`` default to :data:`ucika_sim.physics.model_options.PLANAR_MODEL`; ``planar`` (the
    planar model's own options) to ``options.planar``, or :data:`ucika_sim.physics.planar.PLANAR`
    for options that hold the heading. With the yaw free the speed is the mean surge speed and the
    swim's power the surge drag's (:func:`ucika_sim.physics.planar_metrics.physical_view`); the planar columns
    (:data:`ucika_sim.physics.metrics.PLANAR_METRIC_NAMES`) are filled, NaN where an episode failed.
    """
    from .design import FixedConstants, as_design_array, validate_design_array
    from .metrics import cycle_x_length, whole_cycle_window_start
    from .model_options import PLANAR_MODEL, STAND_IN_MOTOR
    from .physical_batch import N_EXTRAS, integrate_physical_batch, launch_states, new_caches, physical_steps_per_cycle

    constants = FixedConstants() if constants is None else constants
    options = PLANAR_MODEL if options is None else options
    planar = (options.planar or PLANAR) if planar is None else planar
    motor = STAND_IN_MOTOR if motor is None else motor
    speed_limit_mps = ep.DEFAULT_SPEED_LIMIT_MPS if speed_limit_mps is None else speed_limit_mps
    designs = as_design_array(designs)
    errors = validate_design_array(designs)
    rows = np.array([index for index, error in enumerate(errors) if error is None], dtype=int)
    n = len(designs)
    window_start = whole_cycle_window_start(designs[:, 1], settings) if n else np.empty(0)
    window_state = np.full((n, PLANAR_STATE_SIZE), np.nan)
    end_state = np.full((n, PLANAR_STATE_SIZE), np.nan)
    extras = np.full((n, N_EXTRAS), np.nan)
    cycle_x = np.full((n, cycle_x_length(designs[rows, 1], settings.duration_s)), np.nan)
    status = np.full(n, int(EpisodeStatus.INVALID_DESIGN), dtype=np.int64)
    if len(rows):
        coefficients = np.ascontiguousarray(planar_coefficients(designs[rows], options, motor, planar, constants))
        sub = {name: np.full((len(rows), width), np.nan) for name, width in
               (("window", PLANAR_STATE_SIZE), ("end", PLANAR_STATE_SIZE), ("extras", N_EXTRAS), ("cycles", cycle_x.shape[1]))}
        sub_status = np.empty(len(rows), dtype=np.int64)
        integrate_physical_batch(
            coefficients, np.full(len(rows), settings.duration_s), np.ascontiguousarray(window_start[rows]),
            launch_states(coefficients, PLANAR_STATE_SIZE, settings.initial_speed_mps),
            physical_steps_per_cycle(coefficients, motor, steps_per_cycle), float(speed_limit_mps),
            sub["cycles"], sub["window"], sub["end"], sub["extras"], sub_status, new_caches(len(rows)),
        )
        window_state[rows], end_state[rows], extras[rows], status[rows] = sub["window"], sub["end"], sub["extras"], sub_status
        cycle_x[rows] = sub["cycles"]
    messages = [str(error) if error is not None else "" for error in errors]
    return planar_batch_metrics(designs, settings, window_start, window_state, end_state, cycle_x, status, extras,
                                options, motor, planar, messages, constants, steady_means=steady_means)


def planar_batch_metrics(designs, settings, window_start, window_state, end_state, cycle_x, status, extras, options, motor,
                         planar, messages, constants, duration_s=None, steady_means=False):
    """The metrics of n planar episodes from their raw results (those of
    :func:`ucika_sim.physics.metrics.compute_physical_metrics`, planar states) and ``planar``, their options."""
    from .metrics import compute_physical_metrics
    from .planar_metrics import physical_view, planar_metrics, planar_power_balance

    duration = settings.duration_s if duration_s is None else duration_s
    metrics = compute_physical_metrics(
        designs, settings, window_start, physical_view(window_state, planar.yaw_free), physical_view(end_state, planar.yaw_free),
        cycle_x, status, extras, options, motor, messages, constants, duration, steady_means,
    )
    columns = slice(len(METRIC_NAMES) - len(PLANAR_METRIC_NAMES), None)
    metrics.values[:, columns] = planar_metrics(
        window_state, end_state, window_start, duration, constants.body_length_m, metrics.designs[:, 1])
    metrics.values[:, METRIC_NAMES.index("power_balance_error")] = planar_power_balance(window_state, end_state)
    metrics.values[metrics.status != EpisodeStatus.OK] = np.nan
    return metrics
