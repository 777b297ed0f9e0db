"""What the single-objective ask/tell strategies share (:class:`ucika_optimiser.pso.ParticleSwarm`,
:class:`ucika_optimiser.cmaes.CMAESStrategy`): the check of the search box, the constraint's
violations, Deb's feasibility rules as sort keys, and the best-so-far they report.

Deb's rules [K. Deb, Comput. Methods Appl. Mech. Eng. 186, 2000]: a feasible design with a
finite value beats any infeasible one; among infeasible designs the lower violation wins,
whatever their values; a feasible design with a non-finite value (a failed evaluation) is the
worst. Plain numpy, no state of its own.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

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
