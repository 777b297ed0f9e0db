"""The periodic steady state, solved for directly (``episode_mode = "periodic"``).

A steady swim is a limit cycle: after one tail period T = 1/f the body's
velocities and the tail's states come back to where they were. Let P map the
motion state z at the tail's phase 0 (the surge and sway speeds; the tail
angle and its rate when a motor drives the tail; the yaw rate when the body
yaws) to the state one period later. The steady swim is the fixed point
P(z) = z, and its metrics are the means over that one period.

The solve is Broyden's ("good") method on G(z) = P(z) - z, batched over the
designs. Each iteration costs one period of integration, where Newton with a
finite-difference Jacobian would cost one per coordinate more. It runs twice
(:func:`coarse_to_fine`). First on the same model at an eighth of the steps,
from the launch with the Jacobian -I. That is exact for the coordinates that
forget their start within a period (sway, tail, yaw rate), so the first step
is one period of plain time-marching, and the secant updates then learn the
slow surge mode that makes marching slow. Then on the full steps, from the
coarse cycle, with the coarse map's finite-difference Jacobian there: 2 to 10
periods (3 or 4 typically, on bench_batch's 64 designs) reach the tolerance.
Time-marching converges only as fast as the surge settles (MODEL.md: about
20 s for a slow design).

Every design's iterations depend on its own row alone, so a result does not
depend on the batch it came in, and the solve is deterministic. A design whose
solve fails (no convergence within :data:`MAX_SOLVE_PERIODS`, or a step that
made the swim diverge) falls back to time-marching from the launch, one period
at a time, until the same tolerances hold or the episode's duration has
passed. :class:`PeriodicSolve` counts both outcomes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .metrics import EpisodeStatus

#: Converged when the surge speed's P(z) - z is below this, in units of its scale (a speed scale of
#: 0.1 m/s: 1e-11 m/s): the slow surge mode amplifies it by 1 / (1 - its multiplier) in the means.
PERIODIC_TOLERANCE = 1e-10
#: The same for the other coordinates. They forget their start within a period, so their error in the
#: means is about their residual, nothing amplifies it; a tighter one costs a period more on the
#: motor-driven designs whose located switches leave the map at about 1e-10 of rounding.
FAST_TOLERANCE = 1e-8
#: Broyden iterations (periods) before a design falls back to time-marching.
MAX_SOLVE_PERIODS = 40
#: Largest Broyden step, in units of the coordinates' scales: a secant from far away may overshoot.
MAX_STEP = 5.0
#: Speed scale [m/s] of the residual and the step.
SPEED_SCALE_MPS = 0.1

_OK = int(EpisodeStatus.OK)


@dataclass
class PeriodicSolve:
    """How each design's periodic state was found, arrays of shape (n,).

    periods: tail periods integrated (solve and fallback); fallback: the solve
    failed and time-marching took over; converged: the tolerances hold at the
    end (False only where the fallback ran out of time); residual: the largest
    component of P(z) - z of the period reported, in units of its tolerance
    (below 1: converged).
    """

    periods: np.ndarray
    fallback: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    #: Periods of the coarse solve that gave the initial guess (:func:`coarse_to_fine`), each an eighth of a period's work.
    coarse_periods: np.ndarray = None
    #: The solve's last motion state (n, d) and Broyden Jacobian of G (n, d, d), both in the scales' units.
    motion: np.ndarray = None
    jacobian: np.ndarray = None

    @property
    def fallback_count(self) -> int:
        return int(np.count_nonzero(self.fallback))

    @property
    def unconverged_count(self) -> int:
        return int(np.count_nonzero(~self.converged))

    def summary(self) -> str:
        """One line: how many designs, periods per design, fallbacks and unconverged."""
        n = len(self.periods)
        mean = float(np.mean(self.periods)) if n else 0.0
        return (f"periodic solve: {n} designs, {mean:.1f} periods each on average, "
                f"{self.fallback_count} fell back to time-marching, {self.unconverged_count} not converged")


def solve_periodic(period_map, starts, motion, scales, frequency_hz, fallback_duration_s, *, tolerance=PERIODIC_TOLERANCE,
                   fast_tolerance=FAST_TOLERANCE, max_periods=MAX_SOLVE_PERIODS, guess=None, jacobian=None, fallback=True):
    """Solve P(z) = z for every row and return the converged period.

    Parameters
    ----------
    period_map : callable
        ``period_map(rows, states) -> (end_states, extras, status)``: integrate one tail period
        from ``states`` (m, n_state) at phase 0 for the batch rows ``rows`` (m,) and return the
        states one period later (m, n_state), the kernel's extras (m, k) and status (m,).
    starts : ndarray, shape (n, n_state)
        The launch states: the initial guess, and where the fallback starts marching. Every entry
        outside ``motion`` is set to it at the start of every period (positions and integrals 0).
    motion : sequence of int
        The state's columns that carry over from period to period (the map's coordinates, d of them).
    scales : ndarray, shape (n, d)
        A unit for each coordinate: residual and step are measured in it. The first coordinate is
        the surge speed, held to ``tolerance``; the others to :data:`FAST_TOLERANCE`.
    frequency_hz : ndarray, shape (n,)
    fallback_duration_s : float
        The longest march of a fallback [s] (at least one period).
    max_periods : int
        Broyden iterations (periods, the first included) before a design falls back.
    guess, jacobian : ndarray, shape (n, d) and (n, d, d), optional
        The first motion state (scaled; default: the launch's) and Jacobian of G (scaled; default -I).
    fallback : bool
        False: no march; a row that did not converge keeps its last period (a coarse solve).

    Returns
    -------
    start_states, end_states : ndarray, shape (n, n_state)
        The reported period's first and last state; the means of its integrals are the swim's.
    extras : ndarray, shape (n, k)
    status : ndarray of int64, shape (n,)
    solve : PeriodicSolve
    """
    starts = np.asarray(starts, dtype=float)
    motion = np.asarray(motion, dtype=int)
    n, d = len(starts), len(motion)
    scales = np.asarray(scales, dtype=float)
    z = (starts[:, motion] / scales if guess is None else np.array(guess, dtype=float))
    start_states = starts.copy()
    end_states = np.full_like(starts, np.nan)
    periods = np.zeros(n, dtype=np.int64)
    residual = np.full(n, np.inf)
    converged = np.zeros(n, dtype=bool)
    status = np.full(n, _OK, dtype=np.int64)
    extras = None

    def run(rows, scaled):
        """One period from the scaled motion states of ``rows``: (G scaled, end states, extras, status)."""
        nonlocal extras
        states = starts[rows].copy()
        states[:, motion] = scaled * scales[rows]
        end, row_extras, row_status = period_map(rows, states)
        if extras is None:
            extras = np.full((n, row_extras.shape[1]), np.nan)
        np.add.at(periods, rows, 1)
        with np.errstate(invalid="ignore", over="ignore"):
            g = end[:, motion] / scales[rows] - scaled
        return g, states, end, row_extras, np.asarray(row_status, dtype=np.int64)

    limits = np.full(d, fast_tolerance)
    limits[0] = tolerance

    def keep(rows, g, states, end, row_extras, row_status):
        start_states[rows], end_states[rows], extras[rows], status[rows] = states, end, row_extras, row_status
        with np.errstate(invalid="ignore"):
            residual[rows] = np.where(row_status == _OK, np.max(np.abs(g) / limits, axis=1, initial=0.0), np.inf)
        converged[rows] = residual[rows] < 1.0

    rows = np.arange(n)
    g, states, end, row_extras, row_status = run(rows, z)
    keep(rows, g, states, end, row_extras, row_status)
    broyden = np.tile(-np.eye(d), (n, 1, 1)) if jacobian is None else np.array(jacobian, dtype=float)  # G's Jacobian, scaled
    failed = status != _OK
    active = ~converged & ~failed
    for _ in range(max_periods - 1):
        rows = np.flatnonzero(active)
        if not len(rows):
            break
        step = -np.linalg.solve(broyden[rows], g[rows][:, :, None])[:, :, 0]
        size = np.max(np.abs(step), axis=1)
        step *= np.minimum(1.0, MAX_STEP / np.maximum(size, 1e-300))[:, None]
        new_g, states, end, row_extras, row_status = run(rows, z[rows] + step)
        ok = row_status == _OK
        failed[rows[~ok]] = True
        active[rows[~ok]] = False
        rows, step, new_g = rows[ok], step[ok], new_g[ok]
        states, end, row_extras, row_status = states[ok], end[ok], row_extras[ok], row_status[ok]
        change = new_g - g[rows]
        predicted = np.einsum("nij,nj->ni", broyden[rows], step)
        broyden[rows] += np.einsum("ni,nj->nij", change - predicted, step) / np.sum(step * step, axis=1)[:, None, None]
        z[rows] += step
        g[rows] = new_g
        keep(rows, new_g, states, end, row_extras, row_status)
        active[rows] = ~converged[rows]
    marched = (failed | active) if fallback else np.zeros(n, dtype=bool)
    if np.any(marched):
        _march(run, keep, starts, motion, scales, marched, converged, status, frequency_hz, fallback_duration_s)
    solve = PeriodicSolve(periods, marched, converged, residual, motion=z, jacobian=broyden)
    return start_states, end_states, extras, status, solve


#: The coarse solve's steps per cycle are the fine one's divided by this; its tolerance is
#: :data:`COARSE_TOLERANCE` (its own cycle is off the fine one's by its discretisation error anyway).
COARSE_FACTOR = 8
COARSE_TOLERANCE = 1e-4


def finite_difference_jacobian(period_map, starts, motion, scales, z, step=1e-5):
    """The Jacobian of G = P(z) - z at the scaled motion states ``z`` (n, d) by forward differences of
    ``step`` scale units, shape (n, d, d), NaN where a period failed: d + 1 periods per row, in one call."""
    starts = np.asarray(starts, dtype=float)
    motion = np.asarray(motion, dtype=int)
    n, d = z.shape
    rows = np.tile(np.arange(n), d + 1)
    scaled = np.tile(z, (d + 1, 1))
    for j in range(d):
        scaled[(j + 1) * n:(j + 2) * n, j] += step
    states = starts[rows].copy()
    states[:, motion] = scaled * scales[rows]
    end, _, status = period_map(rows, states)
    with np.errstate(invalid="ignore", over="ignore"):
        g = np.where((np.asarray(status) == _OK)[:, None], end[:, motion] / scales[rows] - scaled, np.nan)
    base = g[:n]
    return np.stack([(g[(j + 1) * n:(j + 2) * n] - base) / step for j in range(d)], axis=2)


def coarse_to_fine(coarse_map, fine_map, starts, motion, scales, frequency_hz, fallback_duration_s, max_periods=MAX_SOLVE_PERIODS):
    """:func:`solve_periodic` on ``fine_map``, started from the cycle of a solve on ``coarse_map`` (the same
    model at 1/COARSE_FACTOR of the steps) and the coarse map's finite-difference Jacobian there: the
    iterations that bring the launch to the cycle then cost an eighth of a period each, and the fine
    solve starts next to its cycle with a Jacobian Broyden's updates need not learn. A row whose coarse
    solve failed starts the fine one from the launch with -I. Returns as :func:`solve_periodic`; the
    solve's ``coarse_periods`` counts the coarse periods (those of the Jacobian included)."""
    starts = np.asarray(starts, dtype=float)
    motion = np.asarray(motion, dtype=int)
    d = len(motion)
    *_, coarse_status, coarse = solve_periodic(coarse_map, starts, motion, scales, frequency_hz, fallback_duration_s,
                                               tolerance=COARSE_TOLERANCE, fast_tolerance=COARSE_TOLERANCE,
                                               max_periods=max_periods, fallback=False)
    launch = starts[:, motion] / scales
    good = (coarse_status == _OK) & np.all(np.isfinite(coarse.motion), axis=1)
    guess = np.where(good[:, None], coarse.motion, launch)
    jacobian = finite_difference_jacobian(coarse_map, starts, motion, scales, guess)
    usable = good & np.all(np.isfinite(jacobian), axis=(1, 2))
    usable[usable] = np.abs(np.linalg.det(jacobian[usable])) > 1e-12
    guess = np.where(usable[:, None], guess, launch)
    jacobian = np.where(usable[:, None, None], jacobian, -np.eye(d)[None, :, :])
    result = solve_periodic(fine_map, starts, motion, scales, frequency_hz, fallback_duration_s,
                            max_periods=max_periods, guess=guess, jacobian=jacobian)
    result[-1].coarse_periods = coarse.periods + d + 1
    return result


def _march(run, keep, starts, motion, scales, fallback, converged, status, frequency_hz, duration_s):
    """Time-march the ``fallback`` rows from their launch, one period at a time, in place."""
    rows = np.flatnonzero(fallback)
    scaled = starts[rows][:, motion] / scales[rows]
    budget = np.maximum(np.floor(duration_s * frequency_hz[rows]), 1).astype(int)
    marched = np.zeros(len(rows), dtype=int)
    status[rows] = _OK
    converged[rows] = False
    going = np.ones(len(rows), dtype=bool)
    while np.any(going):
        index = np.flatnonzero(going)
        g, states, end, row_extras, row_status = run(rows[index], scaled[index])
        keep(rows[index], g, states, end, row_extras, row_status)
        marched[index] += 1
        scaled[index] = g + scaled[index]
        going[index] = (row_status == _OK) & ~converged[rows[index]] & (marched[index] < budget[index])
