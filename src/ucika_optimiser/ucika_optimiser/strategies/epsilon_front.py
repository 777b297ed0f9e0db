"""The front of two objectives by the epsilon-constraint method: each end by the multi-start search,
the inside by local searches of one objective with the other held above a level.

Haimes, Lasdon and Wismer's epsilon-constraint method (1971; Miettinen, *Nonlinear Multiobjective
Optimization*, 1999, sect. 3.2): a point of the front is the optimum of one objective with the other
constrained, ``max f1 subject to f0 >= eps``. The ends are the two single-objective optima, found by
:class:`ucika_optimiser.strategies.multistart.MultiStartSQP` (so they are the converged answers of each
objective alone); then ``interior_points`` levels of the first objective, evenly spaced between its
values at the two ends, each get an SLSQP search of the second objective from the best design found
so far that keeps the level, with the catalogue fields (the gear ratio) held there. The front is
every eligible episode at catalogue values that no other dominates, so each search's path adds to
it too. Only two objectives: a front of three is the swarm's (:mod:`ucika_optimiser.strategies.mopso`).

Ask/tell like the multi-start search: ``tell(values, objectives=, margins=)`` takes the values
(n, 2) in the caller's sense with NaN where an episode does not count, the objectives where it does
not count as well, and the episodes' constraint margins. A design asked for twice is answered from
what was told the first time (the two ends' screens are the same points), so each is simulated
once. Everything follows from the settings and the told values: a replay is bit-identical.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .multistart import MultiStartSettings, MultiStartSQP
from .recast import LocalSearch, Outcome, SearchPool
from .base import is_int
from .front import non_dominated


@dataclass(frozen=True)
class EpsilonFrontSettings:
    """Settings of :class:`EpsilonConstraintFront`.

    multistart: the ends' searches (its ``maximize`` is set per objective; its seed is the run's).
    interior_points: levels of the first objective between the ends, one local search each.
    search_evaluations, search_iterations: one interior search's caps (episodes, SLSQP iterations).
    """

    multistart: MultiStartSettings = MultiStartSettings()
    interior_points: int = 6
    search_evaluations: int = 400
    search_iterations: int = 40

    def __post_init__(self):
        if not isinstance(self.multistart, MultiStartSettings):
            raise ValueError(f"EpsilonFrontSettings.multistart must be a MultiStartSettings, got {type(self.multistart).__name__}")
        if not is_int(self.interior_points) or self.interior_points < 0:
            raise ValueError(f"EpsilonFrontSettings.interior_points = {self.interior_points!r} is invalid: must be an integer >= 0")
        for name in ("search_evaluations", "search_iterations"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise ValueError(f"EpsilonFrontSettings.{name} = {value!r} is invalid: must be an integer >= 1")

    def replace(self, **changes) -> "EpsilonFrontSettings":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "EpsilonFrontSettings":
        data = dict(data)
        return cls(multistart=MultiStartSettings(**data.pop("multistart", {})), **data)


@dataclass
class _Told:
    values: np.ndarray  # (n, 2), NaN where the episode does not count
    objectives: np.ndarray  # (n, 2), NaN where it failed
    margins: np.ndarray  # (n, m)


class EpsilonConstraintFront:
    """Ask/tell front of two objectives over the box ``lower``-``upper`` (d,); see the module docstring.

    signs: (2,) +1 where an objective is maximised, -1 where minimised.
    known_margins, catalogue: as for :class:`ucika_optimiser.strategies.multistart.MultiStartSQP`.
    """

    def __init__(self, lower, upper, settings: EpsilonFrontSettings, signs, known_margins: Optional[Callable] = None,
                 catalogue: Optional[dict] = None):
        if not isinstance(settings, EpsilonFrontSettings):
            raise TypeError(f"settings must be an EpsilonFrontSettings, got {type(settings).__name__}")
        signs = np.asarray(signs, dtype=float)
        if signs.shape != (2,) or not np.all(np.abs(signs) == 1.0):
            raise ValueError(f"signs must be two of +1/-1 (the epsilon-constraint front has two objectives), got {signs.tolist()}")
        self._settings = settings
        self._signs = signs
        self._make = lambda k: MultiStartSQP(
            lower, upper, settings.multistart.replace(maximize=bool(signs[k] > 0)), known_margins=known_margins, catalogue=catalogue
        )
        self._coordinates = self._make(0)  # its maps between design units and the unit box
        self._cache: dict = {}  # design bytes -> (values (2,), objectives (2,), margins (m,))
        self._front = np.empty((0, len(np.atleast_1d(lower))))
        self._front_values = np.empty((0, 2))
        self._ends: list = []
        self._interior: list = []  # (level, LocalSearch)
        self._driver = self._drive()
        self._asked: Optional[np.ndarray] = None  # the driver's points (n, d), all of them
        self._missing: Optional[np.ndarray] = None  # rows of _asked not in the cache
        self._finished = False
        self.stop_reason = ""
        self._iteration = 0
        self._n_evaluations = 0
        self._advance(None)

    # -- the plan, as a generator of batches -----------------------------------
    def _drive(self):
        for k in range(2):
            search = self._coordinates if k == 0 else self._make(k)
            try:
                while not search.done:
                    told = yield search.ask()
                    search.tell(told.values[:, k], objective=told.objectives[:, k], margins=told.margins)
            finally:
                search.close()
            self._ends.append(search)
        if any(end.best_position is None for end in self._ends):
            self.stop_reason = "an end has no eligible design"
            return
        levels = self._levels()
        pool = SearchPool()
        fixed = np.zeros(self._front.shape[1], dtype=bool)
        fixed[self._coordinates.catalogue_dimensions] = True
        known = self._coordinates.known_unit_margins
        try:
            for level in levels:
                start = self._start_for(level)
                if start is None:
                    continue
                search = LocalSearch(
                    start=self._coordinates.to_unit(start)[0], fixed=fixed,
                    known_margins=None if known(self._coordinates.to_unit(start)) is None else known,
                    max_evaluations=self._settings.search_evaluations, max_iterations=self._settings.search_iterations,
                    ftol=self._settings.multistart.ftol, fd_step=self._settings.multistart.fd_step, tag=level,
                )
                self._interior.append((level, search))
                pool.start(search)
            while True:
                batch = pool.ask()
                if batch is None:
                    break
                owners = pool.owners()
                told = yield self._coordinates.to_design(batch)
                level_of = {id(search): level for level, search in self._interior}
                outcomes = []
                for row, search in enumerate(owners):
                    level = level_of[id(search)]
                    first = self._signs[0] * told.objectives[row, 0]
                    slack = (first - level) / max(abs(level), 1e-12)
                    margins = np.append(np.asarray(told.margins[row], dtype=float), slack)
                    eligible = bool(np.all(np.isfinite(told.values[row])) and slack >= 0)
                    outcomes.append(Outcome(float(-self._signs[1] * told.objectives[row, 1]), margins, eligible))
                pool.tell(outcomes)
        finally:
            pool.close()

    def _levels(self) -> list:
        """Levels (gain units, sign * value) of the first objective between its values at the two ends."""
        high = self._signs[0] * self._ends[0].best_value
        low = self._signs[0] * self._value_of(self._ends[1].best_position)[0]
        count = self._settings.interior_points
        return [low + (high - low) * j / (count + 1) for j in range(1, count + 1)] if high > low else []

    def _value_of(self, design) -> np.ndarray:
        return self._cache[np.asarray(design, dtype=float).tobytes()][1]

    def _start_for(self, level: float):
        """The design at catalogue values with the best second objective among those keeping the level."""
        gains = self._front_values * self._signs
        keep = gains[:, 0] >= level
        if not np.any(keep):
            return None
        return self._front[np.flatnonzero(keep)[np.argmax(gains[keep, 1])]]

    # -- ask / tell -------------------------------------------------------------
    def _advance(self, told: Optional[_Told]) -> None:
        """Run the plan until it asks for a design not yet told (or ends)."""
        while True:
            try:
                points = self._driver.send(told) if told is not None else next(self._driver)
            except StopIteration:
                self._finished = True
                self.stop_reason = self.stop_reason or "converged"
                self._asked = self._missing = None
                return
            seen, missing = set(), []
            for k, row in enumerate(points):
                key = row.tobytes()
                if key not in self._cache and key not in seen:  # two searches may ask for the same design
                    seen.add(key)
                    missing.append(k)
            missing = np.array(missing, dtype=int)
            self._asked = points
            if missing.size:
                self._missing = missing
                return
            told = self._from_cache(points)

    def _from_cache(self, points) -> _Told:
        rows = [self._cache[row.tobytes()] for row in points]
        return _Told(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))

    @property
    def done(self) -> bool:
        return self._finished

    @property
    def iteration(self) -> int:
        return self._iteration

    @property
    def n_evaluations(self) -> int:
        return self._n_evaluations

    def ask(self) -> np.ndarray:
        """The designs (n, d) not yet evaluated that the plan needs next."""
        if self._finished:
            raise RuntimeError(f"the front's search is done ({self.stop_reason})")
        return self._asked[self._missing].copy()

    def tell(self, values, objectives, margins) -> None:
        """values (n, 2) of the last ask() (NaN where an episode does not count), objectives (n, 2) (NaN:
        failed), margins (n, m) of the episodes' simulated constraints."""
        if self._finished or self._missing is None:
            raise RuntimeError("tell() without ask()")
        points = self._asked[self._missing]
        n = len(points)
        values, objectives = np.asarray(values, dtype=float), np.asarray(objectives, dtype=float)
        margins = np.asarray(margins, dtype=float).reshape(n, -1)
        if values.shape != (n, 2) or objectives.shape != (n, 2):
            raise ValueError(f"tell() expects values and objectives of shape ({n}, 2), got {values.shape} and {objectives.shape}")
        for row in range(n):
            self._cache[points[row].tobytes()] = (values[row].copy(), objectives[row].copy(), margins[row].copy())
        self._n_evaluations += n
        self._iteration += 1
        counts = self._coordinates.at_catalogue(points) & np.all(np.isfinite(values), axis=1)
        if np.any(counts):
            designs = np.vstack([self._front, points[counts]])
            front_values = np.vstack([self._front_values, values[counts]])
            keep = non_dominated(-front_values * self._signs)
            self._front, self._front_values = designs[keep], front_values[keep]
        asked = self._asked
        self._missing = None
        self._advance(self._from_cache(asked))

    def close(self) -> None:
        """End the live searches' threads (the run loop stopped early)."""
        if not self._finished:
            self._driver.close()
            self._finished = True
            self.stop_reason = "stopped"

    @property
    def archive_positions(self) -> np.ndarray:
        """The front's designs (a, d), each at catalogue values."""
        return self._front.copy()

    @property
    def archive_objectives(self) -> np.ndarray:
        """Their objectives (a, 2), in the caller's sense."""
        return self._front_values.copy()

    def report(self) -> dict:
        """The ends' searches (each a multi-start report) and the interior searches' levels and ends."""
        interior = []
        for level, search in self._interior:
            result = search.result
            interior.append({
                "level": float(self._signs[0] * level),
                "status": "running" if result is None else result.status,
                "episodes": 0 if result is None else result.evaluations,
                "best_value": None if result is None or result.best_point is None else float(-self._signs[1] * result.best_objective),
            })
        return {"stop_reason": self.stop_reason, "ends": [end.report() for end in self._ends], "interior": interior}
