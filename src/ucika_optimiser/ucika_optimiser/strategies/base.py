"""What the ask/tell strategies share (:class:`ucika_optimiser.strategies.pso.ParticleSwarm`,
:class:`ucika_optimiser.strategies.cmaes.CMAESStrategy`, :class:`ucika_optimiser.strategies.mopso.MultiObjectiveSwarm`):
the checks of the search box, of settings' numbers and of initial positions, the constraint's
violations, Deb's feasibility rules as sort keys, and the best-so-far the single-objective ones
report; for the two swarms also the re-drawn infeasible starts, the flight (velocity update) and
the check of replayed positions.

Deb's rules [K. Deb, Comput. Methods Appl. Mech. Eng. 186, 2000]: a feasible design with a
finite value beats any infeasible one; among infeasible designs the lower violation wins,
whatever their values; a feasible design with a non-finite value (a failed evaluation) is the
worst. Plain numpy, no state of its own.
"""

from __future__ import annotations

import math
import numbers
from typing import Callable, Iterator, Optional

import numpy as np

#: Ranking classes of Deb's rules (lower is better).
FEASIBLE, INFEASIBLE, FAILED = 0, 1, 2

Constraint = Callable[[np.ndarray], np.ndarray]


def validated_bounds(lower, upper) -> tuple:
    """The search box as two float arrays of shape (d,); ValueError names the first bad dimension."""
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


def violations(constraint: Optional[Constraint], positions: np.ndarray) -> np.ndarray:
    """Constraint violation of positions (n, d) -> (n,) in [0, inf]: negative counts as 0, NaN as inf."""
    if constraint is None:
        return np.zeros(positions.shape[0])
    raw = np.asarray(constraint(positions.copy()), dtype=float)
    if raw.shape != (positions.shape[0],):
        raise ValueError(f'constraint must return shape ({positions.shape[0]},) for positions '
                         f'{positions.shape}, got {raw.shape}')
    return np.maximum(np.where(np.isnan(raw), np.inf, raw), 0.0)


def is_int(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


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


def redraw_infeasible(x: np.ndarray, violation_of: Callable[[np.ndarray], np.ndarray], given: int,
                      attempts: int, rng: np.random.Generator, lower: np.ndarray,
                      span: np.ndarray) -> np.ndarray:
    """Random starts x (n, d) with those that break the constraint drawn again, at most
    ``attempts`` times each, the least violating draw kept; the first ``given`` rows (the
    caller's) are kept as they are. Draws ``(k, d)`` per attempt for the k still infeasible."""
    n, d = x.shape
    violation = violation_of(x)
    violation[:given] = 0.0
    best_x, best_violation = x.copy(), violation.copy()
    for _ in range(attempts):
        bad = np.flatnonzero(best_violation > 0)
        if bad.size == 0:
            break
        trial = lower + rng.random((bad.size, d)) * span
        full = best_x.copy()
        full[bad] = trial
        trial_violation = violation_of(full)[bad]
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


def deb_keys(values: np.ndarray, violation: np.ndarray, sign: float) -> tuple:
    """Deb's rules as two sort keys per design, both minimised: (class (n,) int8, metric (n,)).

    values (n,) in the caller's sense, NaN or inf for a failed evaluation; violation (n,) >= 0;
    sign -1 when maximising, +1 when minimising. The metric is ``sign * value`` for a feasible
    design, the violation for an infeasible one, 0 for a failed one.
    """
    finite = np.isfinite(values)
    klass = np.where(violation > 0, INFEASIBLE, np.where(finite, FEASIBLE, FAILED)).astype(np.int8)
    score = sign * np.where(finite, values, 0.0)
    metric = np.where(klass == FEASIBLE, score, np.where(klass == INFEASIBLE, violation, 0.0))
    return klass, metric


class BestSoFar:
    """Counters and the best feasible design of an ask/tell strategy.

    A subclass sets ``_sign`` (-1 maximising, +1 minimising) and calls :meth:`_start_best`
    once, :meth:`_offer_best` and :meth:`_count_tell` on every tell.
    """

    _sign: float

    def _start_best(self, maximize: bool) -> None:
        self._sign = -1.0 if maximize else 1.0
        self._best_x: Optional[np.ndarray] = None
        self._best_value = -math.inf if maximize else math.inf
        self._iteration = 0
        self._n_evaluations = 0
        self._history: list[float] = []

    def _offer_best(self, positions: np.ndarray, values: np.ndarray, klass: np.ndarray,
                    metric: np.ndarray) -> None:
        """Take the best feasible one of positions (n, d) if it beats the best so far (first of equals)."""
        feasible = klass == FEASIBLE
        if feasible.any():
            i = int(np.flatnonzero(feasible)[np.argmin(metric[feasible])])
            if self._best_x is None or metric[i] < self._sign * self._best_value:
                self._best_x = positions[i].copy()
                self._best_value = float(values[i])

    def close(self) -> None:
        """End the search's threads when the run loop stops early (a strategy without any has none)."""

    def report(self) -> dict:
        """What the search says of how it ended, for the run's summary ({} when it says nothing)."""
        return {}

    def _population_snapshot(self) -> dict:
        """The keys of ParticleSwarm.snapshot() the run loop and its messages use, for a strategy with no
        personal bests: its last told batch (``self._last``: positions, values, violations) stands for the
        population and its own personal bests, the best so far for the global best."""
        if getattr(self, "_last", None) is None:
            raise RuntimeError("snapshot() describes the strategy after a tell(); none yet")
        return {
            "iteration": self._iteration,
            "positions": self._last["positions"].copy(),
            "values": self._last["values"].copy(),
            "violations": self._last["violations"].copy(),
            "personal_best_positions": self._last["positions"].copy(),
            "personal_best_values": self._last["values"].copy(),
            "global_best_position": self.best_position,
            "global_best_value": self._best_value,
            "n_evaluations": self._n_evaluations,
        }

    def _count_tell(self, evaluations: int) -> None:
        self._iteration += 1
        self._n_evaluations += evaluations
        self._history.append(self._best_value)

    @property
    def iteration(self) -> int:
        """Number of completed ``tell()`` calls."""
        return self._iteration

    @property
    def n_evaluations(self) -> int:
        """Objective evaluations told so far."""
        return self._n_evaluations

    @property
    def best_position(self) -> Optional[np.ndarray]:
        """Best feasible position with a finite value found so far, shape (d,); None if none yet."""
        return None if self._best_x is None else self._best_x.copy()

    @property
    def best_value(self) -> float:
        """Objective value at best_position; -inf (maximising) / +inf (minimising) if none yet."""
        return self._best_value

    @property
    def history(self) -> list:
        """Best-so-far value (best_value) after each tell(), a list of floats."""
        return list(self._history)
