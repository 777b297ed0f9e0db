"""What the single- and the multi-objective swarm share: checks of their inputs, the classes of
Deb's rules, the constraint's violations, the re-drawn starts, the flight and the replay check.

Plain numpy, no state of its own: the swarms (:mod:`ucika_optimiser.pso`,
:mod:`ucika_optimiser.mopso`) pass their generator, bounds and arrays in.
Units and shapes: positions, bounds and velocities in design units, ``n``
particles, ``d`` variables.
"""

from __future__ import annotations

import numbers
from typing import Callable, Iterator, Optional

import numpy as np

#: Ranking classes of Deb's rules (lower is better): a feasible point with finite
#: values, an infeasible one (ranked by its violation), a failed evaluation.
FEASIBLE, INFEASIBLE, FAILED = 0, 1, 2

Constraint = Callable[[np.ndarray], np.ndarray]


def is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def validated_bounds(lower, upper):
    """The bounds as float arrays (d,), or ValueError naming what is wrong."""
    try:
        lo = np.array(lower, dtype=float)
        hi = np.array(upper, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'bounds must be numeric arrays: {exc}') from None
    if lo.ndim != 1 or hi.ndim != 1 or lo.size == 0:
        raise ValueError(f'bounds must be 1-D arrays of shape (d,), got lower {lo.shape} '
                         f'and upper {hi.shape}')
    if lo.shape != hi.shape:
        raise ValueError(f'lower {lo.shape} and upper {hi.shape} differ in shape')
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f'bounds of dimension {j} are not finite: [{lo[j]}, {hi[j]}]')
    bad = ~(hi > lo)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f'dimension {j}: upper bound {hi[j]} must exceed lower bound {lo[j]}')
    return lo, hi


def validated_initial_positions(initial_positions, lower: np.ndarray, upper: np.ndarray,
                                n: int) -> np.ndarray:
    """A caller's starting positions as a (k, d) array, k <= n, clipped onto the bounds."""
    d = lower.size
    if initial_positions is None:
        return np.empty((0, d))
    try:
        given = np.array(initial_positions, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'initial_positions must be numeric: {exc}') from None
    if given.ndim != 2 or given.shape[1] != d or given.shape[0] > n:
        raise ValueError(f'initial_positions must have shape (k, {d}) with k <= {n} '
                         f'(n_particles), got {given.shape}')
    if not np.all(np.isfinite(given)):
        i = int(np.flatnonzero(~np.all(np.isfinite(given), axis=1))[0])
        raise ValueError(f'initial_positions[{i}] is not finite: {given[i]}')
    return np.clip(given, lower, upper)


def constraint_violations(constraint: Optional[Constraint], x: np.ndarray) -> np.ndarray:
    """Violation of positions x (n, d) -> (n,) in [0, inf]: negative counts as 0, NaN as inf."""
    if constraint is None:
        return np.zeros(x.shape[0])
    raw = np.asarray(constraint(x.copy()), dtype=float)
    if raw.shape != (x.shape[0],):
        raise ValueError(f'constraint must return shape ({x.shape[0]},) for positions '
                         f'{x.shape}, got {raw.shape}')
    return np.maximum(np.where(np.isnan(raw), np.inf, raw), 0.0)


def redraw_infeasible(x: np.ndarray, violations: Callable[[np.ndarray], np.ndarray], given: int,
                      attempts: int, rng: np.random.Generator, lower: np.ndarray,
                      span: np.ndarray) -> np.ndarray:
    """Random starts x (n, d) with those that break the constraint drawn again, at most
    ``attempts`` times each, the least violating draw kept; the first ``given`` rows (the
    caller's) are kept as they are. Draws ``(k, d)`` per attempt for the k still infeasible."""
    n, d = x.shape
    violation = violations(x)
    violation[:given] = 0.0
    best_x, best_violation = x.copy(), violation.copy()
    for _ in range(attempts):
        bad = np.flatnonzero(best_violation > 0)
        if bad.size == 0:
            break
        trial = lower + rng.random((bad.size, d)) * span
        full = best_x.copy()
        full[bad] = trial
        trial_violation = violations(full)[bad]
        better = trial_violation < best_violation[bad]
        best_x[bad[better]] = trial[better]
        best_violation[bad[better]] = trial_violation[better]
    return best_x


def flight_velocity(x, v, personal_best, guide, w, c1, r1, c2, r2) -> np.ndarray:
    """The particle swarm's velocity update ``w v + c1 r1 (p - x) + c2 r2 (g - x)``, shape (n, d).

    x, v, personal_best (p), guide (g): (n, d); w, c1, c2, r1, r2: scalars or arrays that
    broadcast against (n, d) (per particle ``(n, 1)``, per dimension ``(n, d)``).
    """
    return w * v + c1 * r1 * (personal_best - x) + c2 * r2 * (guide - x)


def check_replayed_positions(expected: Optional[Iterator], x: np.ndarray, k: int) -> None:
    """Compare the replayed positions x of iteration k with the next recorded ones, bit for bit."""
    if expected is None:
        return
    try:
        recorded = np.asarray(next(expected), dtype=float)
    except StopIteration:
        raise ValueError(f'replay: no recorded positions for iteration {k}') from None
    if recorded.shape != x.shape or not np.array_equal(recorded, x):
        raise ValueError(f'replay: recorded positions of iteration {k} differ '
                         'from the replayed ones (seed, settings, bounds or '
                         'constraint changed?)')
