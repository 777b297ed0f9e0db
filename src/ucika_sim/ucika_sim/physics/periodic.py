"""The periodic steady state, solved for directly (``episode_mode = "periodic"``).

A steady swim is a limit cycle: after one tail period T = 1/f the body's
velocities and the tail's states come back to where they were. Let P map the
motion state z at the tail's phase 0 (the surge and sway speeds; the tail
angle and its rate when a motor drives the tail; the yaw rate when the body
yaws) to the state one period later. The steady swim is the fixed point
P(z) = z, and its metrics are the means over that one period.

The solve is Broyden's ("good") method on G(z) = P(z) - z, batched over the
designs. Each iteration costs one period of integration, where Newton with a
finite-difference Jacobian would cost one per coordinate more. The initial
Jacobian is -I, which is exact for the coordinates that forget their start
within a period (sway, tail, yaw rate). The first step is therefore one
period of plain time-marching. After it the secant updates learn the slow
surge mode that makes time-marching slow, so the solve converges
superlinearly where marching converges only as fast as the surge settles
(MODEL.md: about 20 s for a slow design).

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

from .episode import EPISODE_MODES  # noqa: F401  (re-exported: the modes live with the settings)
from .metrics import EpisodeStatus
#: Converged when the surge speed's P(z) - z is below this, in units of its scale (a speed scale of
#: 0.1 m/s: 1e-11 m/s): the slow surge mode amplifies it by 1 / (1 - its multiplier) in the means.
PERIODIC_TOLERANCE = 1e-10
#: The same for the other coordinates. They forget their start within a period, so their error in the
#: means is about their residual; and the located switches of a saturated motor leave the map noisy
#: at about 1e-9 in them (sway speed 1e-10 m/s), where the surge speed's noise is 1e-11.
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
                   max_periods=MAX_SOLVE_PERIODS):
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
    z = starts[:, motion] / scales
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
        periods[rows] += 1
        with np.errstate(invalid="ignore", over="ignore"):
            g = end[:, motion] / scales[rows] - scaled
        return g, states, end, row_extras, np.asarray(row_status, dtype=np.int64)

    limits = np.full(d, FAST_TOLERANCE)
    limits[0] = tolerance

    def keep(rows, g, states, end, row_extras, row_status):
        start_states[rows], end_states[rows], extras[rows], status[rows] = states, end, row_extras, row_status
        with np.errstate(invalid="ignore"):
            residual[rows] = np.where(row_status == _OK, np.max(np.abs(g) / limits, axis=1, initial=0.0), np.inf)
        converged[rows] = residual[rows] < 1.0

    rows = np.arange(n)
    g, states, end, row_extras, row_status = run(rows, z)
    keep(rows, g, states, end, row_extras, row_status)
    broyden = np.tile(-np.eye(d), (n, 1, 1))  # the Jacobian of G, scaled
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
    fallback = failed | active
    if np.any(fallback):
        _march(run, keep, starts, motion, scales, fallback, converged, status, frequency_hz, tolerance, fallback_duration_s)
    return start_states, end_states, extras, status, PeriodicSolve(periods, fallback, converged, residual)


def _march(run, keep, starts, motion, scales, fallback, converged, status, frequency_hz, tolerance, duration_s):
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
