"""Batch evaluation in the periodic mode: every model's period map for :mod:`ucika_sim.physics.periodic`.

The period map is the model's own batch kernel (the paper's RK4,
:mod:`ucika_sim.physics.batch`; the physical and planar models' exponential
RK4, :mod:`ucika_sim.physics.physical_batch`) run for one tail period from a
given state, so the periodic mode integrates exactly what the window mode
does, at the same steps per cycle. Its metrics are the window mode's, taken
over the converged period. Every mean (mean_thrust and eta_paper's tail travel
included) is the steady swim's. ``time_to_steady`` is NaN: no launch is
simulated. The lateral offset and the planar mean heading are measured from
their values at the period's start (phase 0), where the window mode's come
from the launch.
"""

from __future__ import annotations

import numpy as np

from . import episode as ep
from .design import FixedConstants, as_design_array, validate_design_array
from .metrics import BatchMetrics, EpisodeStatus, compute_metrics, compute_physical_metrics
from .model_options import PAPER, STAND_IN_MOTOR, ModelOptions, MotorParameters
from .periodic import COARSE_FACTOR, MAX_SOLVE_PERIODS, SPEED_SCALE_MPS, PeriodicSolve, coarse_to_fine


def _paper_map(coefficients, steps_per_cycle, speed_limit_mps):
    from .paper_batch import _integrate_batch

    def period(rows, states):
        c = coefficients[rows]
        m = len(rows)
        end = np.full((m, ep.STATE_SIZE), np.nan)
        status = np.empty(m, dtype=np.int64)
        _integrate_batch(
            c, 2.0 * np.pi / c[:, 1], np.zeros(m), np.ascontiguousarray(states), int(steps_per_cycle),
            float(speed_limit_mps), np.full((m, 2), np.nan), np.full((m, ep.STATE_SIZE), np.nan), end, status,
        )
        return end, np.zeros((m, 0)), status

    return period


def _physical_map(coefficients, steps, speed_limit_mps, n_state):
    from .physical_batch import N_EXTRAS, integrate_physical_batch, new_caches

    # Each design's step matrices, kept from period to period: filling them anew cost about as much as the period.
    caches = new_caches(len(coefficients))

    def period(rows, states):
        c = np.ascontiguousarray(coefficients[rows])
        row_caches = caches[rows]  # a copy (fancy indexing), written back after the call
        m = len(rows)
        end = np.full((m, n_state), np.nan)
        extras = np.full((m, N_EXTRAS), np.nan)
        status = np.empty(m, dtype=np.int64)
        integrate_physical_batch(
            c, 2.0 * np.pi / c[:, 1], np.zeros(m), np.ascontiguousarray(states), np.ascontiguousarray(steps[rows]),
            float(speed_limit_mps), np.full((m, 2), np.nan), np.full((m, n_state), np.nan), end, extras, status, row_caches,
        )
        caches[rows] = row_caches
        return end, extras, status

    return period


def _scales(coefficients, motion, amplitude_columns):
    """The solve's unit of each motion coordinate, shape (n, d): a speed scale for the body's
    velocities, the amplitude A for the tail angle and A omega for the rates."""
    amplitude = np.abs(coefficients[:, 0])
    rate = amplitude * coefficients[:, 1]
    columns = []
    for column in motion:
        kind = amplitude_columns.get(column, "speed")
        columns.append({"speed": np.full(len(coefficients), SPEED_SCALE_MPS), "angle": amplitude, "rate": rate}[kind])
    return np.stack(columns, axis=1)


def evaluate_periodic_batch(
    designs,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(episode_mode="periodic"),
    constants: FixedConstants = FixedConstants(),
    steps_per_cycle: int = 128,
    speed_limit_mps: float = ep.DEFAULT_SPEED_LIMIT_MPS,
    options: ModelOptions = PAPER,
    motor: MotorParameters = STAND_IN_MOTOR,
    max_solve_periods: int = MAX_SOLVE_PERIODS,
) -> BatchMetrics:
    """The steady periodic swim of n designs, as :func:`ucika_sim.physics.batch.evaluate_batch`.

    ``settings.initial_speed_mps`` is the solve's initial guess and where a fallback march
    starts, ``settings.duration_s`` the longest fallback march; the window is not used. The
    result's ``periodic`` field says how each design's cycle was found
    (:class:`ucika_sim.physics.periodic.PeriodicSolve`). ``max_solve_periods``: the solve's
    iterations before a design falls back.
    """
    from .model import model_coefficients, physical_coefficients
    from .physical_batch import N_EXTRAS, launch_states, physical_steps_per_cycle
    from .planar import PLANAR, PLANAR_STATE_SIZE, YAW_RATE, planar_coefficients

    designs = as_design_array(designs)
    errors = validate_design_array(designs)
    rows = np.array([index for index, error in enumerate(errors) if error is None], dtype=int)
    n = len(designs)
    planar = (options.planar or PLANAR) if options.body_yaw else None
    n_state = ep.STATE_SIZE if options.is_paper and planar is None else (PLANAR_STATE_SIZE if planar else ep.PHYSICAL_STATE_SIZE)
    start_state = np.full((n, n_state), np.nan)
    end_state = np.full((n, n_state), np.nan)
    status = np.full(n, int(EpisodeStatus.INVALID_DESIGN), dtype=np.int64)
    solve = PeriodicSolve(np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool), np.ones(n, dtype=bool), np.full(n, np.nan),
                          coarse_periods=np.zeros(n, dtype=np.int64))
    extras = np.full((n, N_EXTRAS), np.nan)  # the paper's kernel has none: its rows stay NaN, unread
    if len(rows):
        valid = designs[rows]
        if n_state == ep.STATE_SIZE:
            coefficients = model_coefficients(valid, constants)
            period_map = _paper_map(coefficients, steps_per_cycle, speed_limit_mps)
            coarse_map = _paper_map(coefficients, max(steps_per_cycle // COARSE_FACTOR, 8), speed_limit_mps)
            starts = np.tile(ep.initial_state(settings), (len(rows), 1))
            motion, kinds = (ep.VX, ep.VY), {}
        else:
            if planar:
                coefficients = np.ascontiguousarray(planar_coefficients(valid, options, motor, planar, constants))
            else:
                coefficients = np.ascontiguousarray(physical_coefficients(valid, options, motor, constants))
            steps = physical_steps_per_cycle(coefficients, motor, steps_per_cycle)
            period_map = _physical_map(coefficients, steps, speed_limit_mps, n_state)
            coarse_steps = physical_steps_per_cycle(coefficients, motor, max(steps_per_cycle // COARSE_FACTOR, 8))
            coarse_map = _physical_map(coefficients, coarse_steps, speed_limit_mps, n_state)
            starts = launch_states(coefficients, n_state, settings.initial_speed_mps)
            motion = [ep.P_VX, ep.P_VY]
            if planar and planar.yaw_free:
                motion.append(YAW_RATE)
            if options.motor:
                motion += [ep.P_THETA, ep.P_DTHETA]
            kinds = {ep.P_THETA: "angle", ep.P_DTHETA: "rate", YAW_RATE: "rate"}
        first, last, row_extras, row_status, row_solve = coarse_to_fine(
            coarse_map, period_map, starts, motion, _scales(coefficients, motion, kinds), valid[:, 1], settings.duration_s,
            max_periods=max_solve_periods)
        start_state[rows], end_state[rows], status[rows] = first, last, row_status
        extras[rows, : row_extras.shape[1]] = row_extras
        for name in ("periods", "fallback", "converged", "residual", "coarse_periods"):
            getattr(solve, name)[rows] = getattr(row_solve, name)
    messages = [str(error) if error is not None else "" for error in errors]
    frequency = np.where(np.isfinite(designs[:, 1]) & (designs[:, 1] > 0), designs[:, 1], 1.0)
    period_s = 1.0 / frequency
    no_cycles = np.full((n, 2), np.nan)
    if n_state == ep.STATE_SIZE:
        metrics = compute_metrics(designs, settings, start_state, end_state, no_cycles, status, messages, constants,
                                  window_start_s=0.0, duration_s=period_s, steady_means=True)
    elif planar:
        from .planar_batch import planar_batch_metrics

        metrics = planar_batch_metrics(designs, settings, np.zeros(n), start_state, end_state, no_cycles, status, extras,
                                       options, motor, planar, messages, constants, period_s, True)
    else:
        metrics = compute_physical_metrics(designs, settings, np.zeros(n), start_state, end_state, no_cycles, status,
                                           extras, options, motor, messages, constants, period_s, True)
    metrics.periodic = solve
    return metrics


def episode_work_s(frequency_hz, duration_s: float, episode_mode: str) -> float:
    """The most simulated time [s] a batch of designs with these tail frequencies [Hz] can cost:
    ``duration_s`` [s] each in the window mode; in the periodic mode the solve's periods and a
    fallback march of ``duration_s`` each (a request's size check, made before its settings are)."""
    frequency_hz = np.asarray(frequency_hz, dtype=float)
    if episode_mode != "periodic":
        return float(len(frequency_hz) * duration_s)
    with np.errstate(divide="ignore", invalid="ignore"):
        solve = np.where(frequency_hz > 0, MAX_SOLVE_PERIODS / frequency_hz, 0.0)
    return float(np.sum(solve + duration_s))
