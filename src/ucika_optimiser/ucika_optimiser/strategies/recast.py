"""Sequential local searches (scipy's SLSQP) driven by ask/tell, several in lockstep.

scipy.optimize.minimize calls its objective itself; a run loop that evaluates
designs in batches on remote workers wants to be asked for points instead.
Each :class:`LocalSearch` therefore runs ``minimize(method="SLSQP")`` in a
thread of its own whose objective posts the points it needs and waits; a
:class:`SearchPool` collects the posts of every live search into one batch
(:meth:`SearchPool.ask`) and hands each its outcomes back
(:meth:`SearchPool.tell`). This is the "recasting" of a sequential optimiser
as an ask/tell one that nevergrad uses for its scipy wrappers. Each search
computes only from the outcomes it is told, and the pool orders a batch by
search, so a search's sequence of points, and the pool's of batches, depend
on the told values alone: replaying recorded outcomes reproduces them bit
for bit.

Coordinates are the unit box [0, 1]^d of the caller (a strategy scales its
design box onto it). A search may hold some coordinates fixed; it moves the
others. The gradient is by finite differences, forward with a step of
``fd_step`` of the unit range (backward at the upper bound), asked as one
batch per gradient; the episode's constraint margins come with the same
outcomes, so their Jacobian costs nothing more. Known constraints
(``known_margins``, computed from the point alone) are differenced locally.

Plain numpy/scipy and the standard library's threading; no ROS.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from scipy.optimize import minimize

#: SLSQP's exit codes that mean it converged (0) or can go no further from where it is (8: the line
#: search found no descent, the point is as good as the model of the problem allows).
CONVERGED = (0,)


class _Stopped(Exception):
    """Raised inside a search's thread to unwind minimize() when the pool closes or its budget is spent."""


@dataclass
class Outcome:
    """What a search is told of one point: the objective to minimise (NaN: the episode failed), the margins
    of its simulated constraints (>= 0 where kept, NaN: unknown), and whether the point counts for the run
    (every rule of the run kept, the ones that are no margin too)."""

    objective: float
    margins: np.ndarray
    eligible: bool


@dataclass
class SearchResult:
    """How a local search ended: its best point seen and why it stopped."""

    best_point: Optional[np.ndarray]  # (d,) unit coordinates of the best eligible point it evaluated, None if none
    best_objective: float  # its objective (minimised), inf if none
    status: str  # "converged", "stalled" (SLSQP's other exits), "budget", "failed" (an episode failed), "stopped"
    message: str
    iterations: int
    evaluations: int
    final_point: Optional[np.ndarray] = None  # where SLSQP ended (maybe not eligible)


@dataclass
class LocalSearch:
    """One SLSQP run from ``start`` (d,) in the unit box; ``fixed`` (d,) bool: coordinates held at their start.

    known_margins: positions (n, d) -> (n, k) margins >= 0 where kept, or None.
    max_evaluations: the most points this search may ask for (a gradient counts its rows).
    tag: anything the strategy wants to know the search by (e.g. its phase and catalogue value).
    """

    start: np.ndarray
    fixed: np.ndarray
    known_margins: Optional[Callable[[np.ndarray], np.ndarray]] = None
    max_evaluations: int = 600
    max_iterations: int = 60
    ftol: float = 1e-9
    fd_step: float = 1e-4
    restarts: int = 1
    tag: object = None
    result: Optional[SearchResult] = field(default=None, init=False)

    def __post_init__(self):
        self.start = np.clip(np.asarray(self.start, dtype=float), 0.0, 1.0)
        self.fixed = np.asarray(self.fixed, dtype=bool)
        self._free = np.flatnonzero(~self.fixed)
        self._posted: Optional[np.ndarray] = None
        self._told: Optional[list] = None
        self._stop = False
        self._alive = True
        self._evaluations = 0
        self._values: dict = {}
        self._gradients: dict = {}
        self._best = (math.inf, None)
        self._worst = -math.inf  # the largest objective simulated
        self._n_margins: Optional[int] = None  # simulated margins per outcome, once the first is told
        self._iterations = 0

    # -- inside the thread -------------------------------------------------
    def _full(self, free_part: np.ndarray) -> np.ndarray:
        point = self.start.copy()
        point[self._free] = free_part
        return point

    def _ask(self, pool: "SearchPool", points: np.ndarray) -> list:
        if self._evaluations + len(points) > self.max_evaluations:
            raise _Stopped("budget")
        with pool.condition:
            self._posted = points
            pool.condition.notify_all()
            while self._told is None and not self._stop:
                pool.condition.wait()
            if self._stop:
                raise _Stopped("stopped")
            told, self._told = self._told, None
        self._evaluations += len(points)
        return told

    def _known(self, points: np.ndarray) -> np.ndarray:
        if self.known_margins is None:
            return np.empty((len(points), 0))
        return np.asarray(self.known_margins(points), dtype=float).reshape(len(points), -1)

    def _note(self, points, told) -> None:
        for point, outcome in zip(points, told):
            if outcome.eligible and outcome.objective < self._best[0]:
                self._best = (float(outcome.objective), point.copy())

    def _penalised(self, known: np.ndarray):
        """What a search is told of a point it must not or could not simulate: worse than anything seen, every
        simulated margin broken, so that SLSQP's line search steps back from it."""
        worst = self._worst if math.isfinite(self._worst) else 1.0
        return worst + abs(worst) + 1.0, np.concatenate([np.full(self._n_margins, -1.0), known])

    def _value(self, pool, free_part):
        key = free_part.tobytes()
        if key not in self._values:
            point = self._full(free_part)[None, :]
            known = self._known(point)[0]
            if np.any(known < 0) and self._n_margins is not None:
                # A line-search trial beyond a rule known without simulating (span > chord, the amplitude
                # limit): not worth an episode, and maybe not a valid design at all.
                self._values[key] = self._penalised(known)
                return self._values[key]
            told = self._ask(pool, point)
            self._note(point, told)
            outcome = told[0]
            margins = np.nan_to_num(np.asarray(outcome.margins, dtype=float), nan=-1.0)
            if self._n_margins is None:
                self._n_margins = margins.size
            if not math.isfinite(outcome.objective):
                if not self._values:
                    raise _Stopped("failed")  # the start itself failed: nothing to step back to
                self._values[key] = self._penalised(known)
                return self._values[key]
            self._worst = max(self._worst, float(outcome.objective))
            self._values[key] = (float(outcome.objective), np.concatenate([margins, known]))
        return self._values[key]

    def _gradient(self, pool, free_part):
        key = free_part.tobytes()
        if key not in self._gradients:
            f0, c0 = self._value(pool, free_part)
            steps = np.where(free_part + self.fd_step <= 1.0, self.fd_step, -self.fd_step)
            rows = np.tile(free_part, (len(free_part), 1))
            rows[np.arange(len(free_part)), np.arange(len(free_part))] += steps
            # A forward step across a rule known without simulating is taken backwards instead.
            crossing = np.any(self._known(np.array([self._full(row) for row in rows])) < 0, axis=1)
            steps = np.where(crossing & (free_part - steps >= 0.0) & (free_part - steps <= 1.0), -steps, steps)
            rows = np.tile(free_part, (len(free_part), 1))
            rows[np.arange(len(free_part)), np.arange(len(free_part))] += steps
            points = np.array([self._full(row) for row in rows])
            told = self._ask(pool, points)
            self._note(points, told)
            objective = np.array([outcome.objective for outcome in told])
            if not np.all(np.isfinite(objective)):
                raise _Stopped("failed")
            known = self._known(points)
            margins = np.array(
                [np.concatenate([np.nan_to_num(np.asarray(o.margins, dtype=float), nan=-1.0), k]) for o, k in zip(told, known)]
            )
            self._gradients[key] = ((objective - f0) / steps, ((margins - c0) / steps[:, None]).T)
        return self._gradients[key]

    def _run(self, pool: "SearchPool") -> None:
        status, message, final = "stopped", "", None
        try:
            point = self.start[self._free]
            for attempt in range(self.restarts + 1):
                scale = abs(self._value(pool, point)[0]) or 1.0
                outcome = minimize(
                    lambda x: self._value(pool, x)[0] / scale,
                    point,
                    jac=lambda x: self._gradient(pool, x)[0] / scale,
                    method="SLSQP",
                    bounds=[(0.0, 1.0)] * len(point),
                    constraints=[{"type": "ineq", "fun": lambda x: self._value(pool, x)[1], "jac": lambda x: self._gradient(pool, x)[1]}],
                    options={"maxiter": self.max_iterations, "ftol": self.ftol},
                )
                self._iterations += int(outcome.nit)
                final = self._full(np.clip(outcome.x, 0.0, 1.0))
                status = "converged" if outcome.status in CONVERGED else "stalled"
                message = str(outcome.message)
                best = self._best[1]
                # One more go from the best point seen when SLSQP gave up elsewhere (an infeasible linearisation,
                # the iteration limit): a start on the feasible side usually converges.
                if status == "converged" or best is None or np.array_equal(best[self._free], point):
                    break
                point = best[self._free]
        except _Stopped as stopped:
            status, message = str(stopped), f"ended: {stopped}"
        except (ValueError, ArithmeticError) as error:  # scipy refusing a non-finite model of the problem
            status, message = "failed", f"{type(error).__name__}: {error}"
        self.result = SearchResult(
            best_point=None if self._best[1] is None else self._best[1].copy(),
            best_objective=self._best[0],
            status=status,
            message=message,
            iterations=self._iterations,
            evaluations=self._evaluations,
            final_point=final,
        )
        with pool.condition:
            self._alive = False
            self._posted = None
            pool.condition.notify_all()


class SearchPool:
    """Live local searches; one batch of every search's next points at a time (see the module docstring)."""

    def __init__(self):
        self.condition = threading.Condition()
        self.searches: list = []
        self._batch: Optional[list] = None

    def start(self, search: LocalSearch) -> None:
        self.searches.append(search)
        thread = threading.Thread(target=search._run, args=(self,), daemon=True, name=f"slsqp-{len(self.searches)}")
        search._thread = thread
        thread.start()

    @property
    def live(self) -> list:
        return [search for search in self.searches if search._alive]

    def ask(self) -> Optional[np.ndarray]:
        """The next points of every live search, stacked (search order); None when no search is live."""
        if self._batch is None:
            with self.condition:
                while any(search._alive and search._posted is None for search in self.searches):
                    self.condition.wait()
                self._batch = [(search, search._posted) for search in self.searches if search._alive]
        if not self._batch:
            self._batch = None
            return None
        return np.vstack([points for _, points in self._batch])

    def owners(self) -> list:
        """The search that asked for each row of the last ask()'s batch."""
        if self._batch is None:
            raise RuntimeError("owners() without ask()")
        return [search for search, points in self._batch for _ in range(len(points))]

    def tell(self, outcomes: list) -> None:
        """Outcomes (one per point of the last ask(), in order) to the searches that asked."""
        if self._batch is None:
            raise RuntimeError("tell() without ask()")
        if len(outcomes) != sum(len(points) for _, points in self._batch):
            raise ValueError(f"tell() expects {sum(len(p) for _, p in self._batch)} outcomes, got {len(outcomes)}")
        with self.condition:
            offset = 0
            for search, points in self._batch:
                search._told = outcomes[offset: offset + len(points)]
                search._posted = None
                offset += len(points)
            self._batch = None
            self.condition.notify_all()

    def close(self) -> None:
        """End every live search (their threads unwind at once) and wait for them."""
        with self.condition:
            for search in self.searches:
                search._stop = True
            self.condition.notify_all()
        for search in self.searches:
            search._thread.join()
        self._batch = None
