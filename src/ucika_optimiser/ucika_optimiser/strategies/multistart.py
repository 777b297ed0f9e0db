"""Multi-start SQP: a quasi-random screen, local SLSQP searches from its best distinct points, and a
discrete variable relaxed, then rounded (the default search of the physical model).

The design problem is smooth and low-dimensional, and its optima sit on bounds and on constraints
(the amplitude limit, the motor's RMS current, the speed floor), where a population method spends
most of its budget creeping towards the boundary. A gradient method with the constraints
linearised (SLSQP, Kraft 1988, through scipy) walks onto them in a few dozen iterations. Global
reach comes from many starts (Rinnooy Kan and Timmer's multi-start, 1987): a scrambled Sobol screen
(scipy.stats.qmc), local searches from its best points that lie apart from each other, in rounds,
until two searches agree on the best value (within ``agreement``; not before ``min_starts``) or ``max_starts`` is spent (a
share of the budget kept for the rounding). The
number of searches that agree is the answer's reproducibility.

A discrete variable (the catalogue's gear ratio) is searched as a continuous one first (its
relaxation, in log scale between the bounds), because the physics is defined between the
catalogue's values; each relaxed optimum within ``rounding_share`` of the best is then searched
again at the catalogue values on either side of it, with the discrete variable held. Only designs
at catalogue values count as answers. The relaxed optimum says which value the design would want.

Ask/tell like :class:`ucika_optimiser.strategies.pso.ParticleSwarm`: ``tell`` takes the values (NaN where an
episode does not count), and also each episode's objective where it does not count and the
margins of its simulated constraints (>= 0 where kept), which the local searches need.
Constraints known before simulating (``known_margins``) keep the screen's points and the
searches' linearisations feasible. Everything is a function of the seed and the told values, so
a replayed run is bit-identical (:mod:`ucika_optimiser.strategies.recast`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from scipy.stats import qmc

from .recast import LocalSearch, Outcome, SearchPool
from .base import BestSoFar, deb_keys, is_int, is_real, validated_bounds

#: Starts closer than this to an earlier start or a search's end (Euclidean, in the unit box, over
#: the square root of the dimension) lie in a basin already searched.
START_SEPARATION = 0.1
#: Local searches' worth of the run's budget kept for the rounding stage.
ROUNDING_RESERVE = 4
#: Sobol candidates drawn per screened point, so that enough of them keep the known constraints
#: (about one in eight keeps the fish's amplitude limit).
SCREEN_OVERSAMPLING = 16


@dataclass(frozen=True)
class MultiStartSettings:
    """Settings of :class:`MultiStartSQP` (all counts are episodes unless named otherwise).

    screen_size: Sobol points evaluated first (they keep the known constraints).
    starts_per_round: local searches started together.
    max_starts: most local searches of the first stage in all.
    min_starts: fewest local searches of the first stage before two that agree end it (a landscape
        with a wide basin beside a better narrow one needs more than the first two).
    agreement: searches whose best is within this share of the best agree on it.
    rounding_share: relaxed optima within this share of the best are rounded.
    max_evaluations: the run's cap.
    search_evaluations, search_iterations: one local search's caps.
    fd_step: finite-difference step, a share of each variable's range.
    ftol: SLSQP's tolerance on the (scaled) objective.
    seed: the Sobol scramble's seed.
    maximize: maximise (True) or minimise the told values.
    """

    screen_size: int = 256
    starts_per_round: int = 2
    max_starts: int = 16
    min_starts: int = 2
    agreement: float = 0.01
    rounding_share: float = 0.05
    max_evaluations: int = 20000
    search_evaluations: int = 800
    search_iterations: int = 60
    fd_step: float = 1e-4
    ftol: float = 1e-9
    seed: int = 0
    maximize: bool = True

    def __post_init__(self):
        for name in ("screen_size", "starts_per_round", "max_starts", "min_starts", "max_evaluations", "search_evaluations",
                     "search_iterations"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise ValueError(f"MultiStartSettings.{name} = {value!r} is invalid: must be an integer >= 1")
        if self.min_starts > self.max_starts:
            raise ValueError(f"MultiStartSettings.min_starts = {self.min_starts!r} is invalid: must not exceed max_starts = {self.max_starts!r}")
        if not is_int(self.seed) or self.seed < 0:
            raise ValueError(f"MultiStartSettings.seed = {self.seed!r} is invalid: must be an integer >= 0")
        for name, low, high in (("agreement", 0.0, 1.0), ("rounding_share", 0.0, 1.0), ("fd_step", 1e-12, 0.1), ("ftol", 0.0, 1.0)):
            value = getattr(self, name)
            if not is_real(value) or not low <= value <= high:
                raise ValueError(f"MultiStartSettings.{name} = {value!r} is invalid: must be in [{low:g}, {high:g}]")
        if not isinstance(self.maximize, bool):
            raise ValueError(f"MultiStartSettings.maximize = {self.maximize!r} is invalid: must be a bool")

    def replace(self, **changes) -> "MultiStartSettings":
        return dataclasses.replace(self, **changes)


class MultiStartSQP(BestSoFar):
    """Ask/tell multi-start SLSQP over the box ``lower``-``upper`` (d,); see the module docstring.

    known_margins: positions (n, d) in design units -> (n, k) margins of constraints known before
        simulating (>= 0 where kept), or None.
    catalogue: {dimension: allowed values} of discrete dimensions (values outside the bounds dropped);
        such a dimension is relaxed, then rounded, and searched in log scale.
    """

    def __init__(self, lower, upper, settings: MultiStartSettings, known_margins: Optional[Callable] = None,
                 catalogue: Optional[dict] = None):
        if not isinstance(settings, MultiStartSettings):
            raise TypeError(f"settings must be a MultiStartSettings, got {type(settings).__name__}")
        self._settings = settings
        self._lower, self._upper = validated_bounds(lower, upper)
        d = self._lower.size
        self._known = known_margins
        self._catalogue = {}
        self._log = np.zeros(d, dtype=bool)
        for dim, values in (catalogue or {}).items():
            if not 0 <= dim < d:
                raise ValueError(f"catalogue dimension {dim} is outside 0..{d - 1}")
            values = np.array(sorted(v for v in values if self._lower[dim] <= v <= self._upper[dim]), dtype=float)
            if values.size == 0:
                raise ValueError(f"no catalogue value of dimension {dim} lies in [{self._lower[dim]}, {self._upper[dim]}]")
            if np.any(values <= 0):
                raise ValueError(f"catalogue values of dimension {dim} must be positive (searched in log scale)")
            self._log[dim] = True
            self._catalogue[dim] = values
        self._start_best(settings.maximize)
        self._pool = SearchPool()
        self._phase = "screen"
        self._searches: list = []  # (phase, LocalSearch), in start order
        self._screen_points = self._screen()
        self._screened = None  # (unit points, sort keys) once told
        self._batch: Optional[np.ndarray] = None
        self._finished = False
        self.stop_reason = ""
        self._last = None

    # -- coordinates ---------------------------------------------------------
    def to_design(self, unit: np.ndarray) -> np.ndarray:
        """Unit-box points (n, d) in design units: linear per variable, log-linear for a catalogue one."""
        unit = np.atleast_2d(unit)
        x = self._lower + unit * (self._upper - self._lower)
        for dim in self._catalogue:
            low, high = math.log(self._lower[dim]), math.log(self._upper[dim])
            x[:, dim] = np.exp(low + unit[:, dim] * (high - low)) if high > low else self._lower[dim]
            # exp(log(v)) is v only to rounding: a catalogue point must be the catalogue's own number.
            values = self._catalogue[dim]
            nearest = values[np.argmin(np.abs(x[:, dim, None] - values), axis=1)]
            x[:, dim] = np.where(np.abs(x[:, dim] - nearest) <= 1e-9 * nearest, nearest, x[:, dim])
        # Rounding must not step a point at its bound beyond it (an invalid design).
        return np.clip(x, self._lower, self._upper)

    def to_unit(self, design: np.ndarray) -> np.ndarray:
        """Design-unit points (n, d) in the unit box (the inverse of :meth:`to_design`)."""
        design = np.atleast_2d(np.asarray(design, dtype=float))
        span = np.where(self._upper > self._lower, self._upper - self._lower, 1.0)
        unit = (design - self._lower) / span
        for dim in self._catalogue:
            low, high = math.log(self._lower[dim]), math.log(self._upper[dim])
            unit[:, dim] = (np.log(design[:, dim]) - low) / (high - low) if high > low else 0.0
        return np.clip(unit, 0.0, 1.0)

    def at_catalogue(self, design: np.ndarray) -> np.ndarray:
        """(n,) True where every catalogue field of the design-unit points (n, d) is a catalogue value."""
        design = np.atleast_2d(np.asarray(design, dtype=float))
        ok = np.ones(len(design), dtype=bool)
        for dim, values in self._catalogue.items():
            ok &= np.isin(design[:, dim], values)
        return ok

    @property
    def catalogue_dimensions(self) -> list:
        return list(self._catalogue)

    def known_unit_margins(self, unit: np.ndarray) -> Optional[np.ndarray]:
        """Margins (n, k) of the known rules at unit-box points, or None without such rules."""
        return None if self._known is None else self._known_margins(unit)

    def _catalogue_units(self, dim) -> np.ndarray:
        low, high = math.log(self._lower[dim]), math.log(self._upper[dim])
        if high == low:
            return np.zeros(1)
        return (np.log(self._catalogue[dim]) - low) / (high - low)

    def _rounded(self, unit: np.ndarray) -> np.ndarray:
        """Points (n, d) with each catalogue coordinate at its nearest catalogue value (in log scale)."""
        unit = np.array(unit, dtype=float, copy=True)
        for dim in self._catalogue:
            values = self._catalogue_units(dim)
            unit[:, dim] = values[np.argmin(np.abs(unit[:, dim, None] - values), axis=1)]
        return unit

    def _at_catalogue(self, unit: np.ndarray) -> np.ndarray:
        """(n,) True where every catalogue coordinate is a catalogue value."""
        unit = np.atleast_2d(unit)
        ok = np.ones(len(unit), dtype=bool)
        for dim in self._catalogue:
            ok &= np.min(np.abs(unit[:, dim, None] - self._catalogue_units(dim)), axis=1) < 1e-12
        return ok

    def _known_margins(self, unit: np.ndarray) -> np.ndarray:
        if self._known is None:
            return np.empty((len(unit), 0))
        return np.asarray(self._known(self.to_design(unit)), dtype=float).reshape(len(unit), -1)

    # -- the stages ------------------------------------------------------------
    def _screen(self) -> np.ndarray:
        """screen_size scrambled-Sobol points that keep the known constraints (the least violating if too few do)."""
        d, n = self._lower.size, self._settings.screen_size
        count = 1 << max(0, math.ceil(math.log2(n * SCREEN_OVERSAMPLING)))
        candidates = self._rounded(qmc.Sobol(d, scramble=True, seed=np.random.default_rng(self._settings.seed)).random(count))
        violation = np.sum(np.maximum(0.0, -self._known_margins(candidates)), axis=1)
        order = np.argsort(violation, kind="stable")
        return candidates[np.sort(order[:n])] if np.count_nonzero(violation == 0) >= n else candidates[order[:n]]

    def _search(self, start: np.ndarray, fixed: np.ndarray, phase: str) -> LocalSearch:
        s = self._settings
        return LocalSearch(
            start=start, fixed=fixed, known_margins=self._known_margins if self._known is not None else None,
            max_evaluations=s.search_evaluations, max_iterations=s.search_iterations, ftol=s.ftol, fd_step=s.fd_step,
            tag=phase,
        )

    def _starts(self, count: int) -> list:
        """The next ``count`` screened points, best first, apart from earlier starts and searches' ends."""
        taken = [search.start for _, search in self._searches]
        taken += [p for _, search in self._searches if search.result for p in (search.result.best_point, search.result.final_point) if p is not None]
        d = self._lower.size
        chosen = []
        for point in self._screened[0]:
            if len(chosen) == count:
                break
            if all(np.linalg.norm(point - other) / math.sqrt(d) >= START_SEPARATION for other in taken + chosen):
                chosen.append(point)
        return chosen

    def _first_stage(self) -> str:
        return "relaxed" if self._catalogue else "local"

    def _agreeing(self, phase: str) -> list:
        """The searches of a phase whose best is within ``agreement`` of the phase's best (best first)."""
        ended = [search for p, search in self._searches if p == phase and search.result and search.result.best_point is not None]
        if not ended:
            return []
        best = min(search.result.best_objective for search in ended)
        tolerance = self._settings.agreement * abs(best)
        return sorted((s for s in ended if s.result.best_objective <= best + tolerance), key=lambda s: s.result.best_objective)

    def _plan(self) -> bool:
        """Start the next searches when none is live; False when the run is complete."""
        s = self._settings
        stage = self._first_stage()
        if self._phase == "screen":
            self._phase = stage
            return self._start_round(stage)
        if self._phase == stage:
            started = sum(1 for p, _ in self._searches if p == stage)
            agreed = len(self._agreeing(stage)) >= 2 and started >= s.min_starts
            # The rounding searches keep a share of the budget: a relaxed optimum is no answer.
            affordable = self._n_evaluations + (s.starts_per_round + ROUNDING_RESERVE) * s.search_evaluations <= s.max_evaluations
            if not agreed and started < s.max_starts and (affordable or stage == "local"):
                if self._start_round(stage, min(s.starts_per_round, s.max_starts - started)):
                    return True
            if stage == "local":
                return False
            self._phase = "rounded"
            return self._start_rounding()
        return False

    def _start_round(self, phase: str, count: Optional[int] = None) -> bool:
        starts = self._starts(count or self._settings.starts_per_round)
        fixed = np.zeros(self._lower.size, dtype=bool)
        for start in starts:
            search = self._search(start, fixed, phase)
            self._searches.append((phase, search))
            self._pool.start(search)
        return bool(starts)

    def _start_rounding(self) -> bool:
        """Searches at the catalogue values either side of each relaxed optimum near the best."""
        ended = [search for p, search in self._searches if p == "relaxed" and search.result and search.result.best_point is not None]
        if not ended:
            return False
        best = min(search.result.best_objective for search in ended)
        near = sorted((s for s in ended if s.result.best_objective <= best + self._settings.rounding_share * abs(best)),
                      key=lambda s: s.result.best_objective)
        fixed = np.zeros(self._lower.size, dtype=bool)
        dims = list(self._catalogue)
        fixed[dims] = True
        starts = []
        for search in near:
            point = search.result.best_point
            options = [[]]
            for dim in self._catalogue:
                values = self._catalogue_units(dim)
                right = int(np.searchsorted(values, point[dim]))
                sides = sorted({min(right, len(values) - 1), max(right - 1, 0)})
                options = [chosen + [(dim, values[k])] for chosen in options for k in sides]
            for chosen in options:
                start = point.copy()
                for dim, value in chosen:
                    start[dim] = value
                # Starts at different catalogue values are different searches however close they lie: neighbouring
                # gear ratios are a few hundredths of the unit box apart (a COT run lost its 70:1 rounding so).
                if all(not np.array_equal(start[dims], other[dims])
                       or np.linalg.norm(start - other) / math.sqrt(start.size) >= START_SEPARATION / 2 for other in starts):
                    starts.append(start)
        for start in starts:
            search = self._search(start, fixed, "rounded")
            self._searches.append(("rounded", search))
            self._pool.start(search)
        return bool(starts)

    # -- ask / tell ------------------------------------------------------------
    def _next_batch(self) -> Optional[np.ndarray]:
        if self._finished:
            return None
        if self._batch is None:
            if self._phase == "screen" and self._screened is None:
                self._batch = self._screen_points
            else:
                while True:
                    batch = self._pool.ask()
                    if batch is not None:
                        if self._n_evaluations + len(batch) > self._settings.max_evaluations:
                            self._finish("max_evaluations")
                            return None
                        self._batch = batch
                        break
                    if not self._plan():
                        self._finish("converged")
                        return None
        return self._batch

    def _finish(self, reason: str) -> None:
        self._pool.close()
        self._finished = True
        self.stop_reason = reason
        self._batch = None

    def close(self) -> None:
        """End the live searches' threads (the run loop stopped early)."""
        if not self._finished:
            self._finish("stopped")

    @property
    def done(self) -> bool:
        return self._next_batch() is None

    def ask(self) -> np.ndarray:
        """The next points (n, d) in design units; n varies (a screen, one point per search, or gradients)."""
        batch = self._next_batch()
        if batch is None:
            raise RuntimeError(f"the multi-start search is done ({self.stop_reason})")
        return self.to_design(batch)

    def tell(self, values, objective=None, margins=None) -> None:
        """values (n,) of the last ask() in the caller's sense, NaN where the episode does not count;
        objective (n,) the objective where it does not count as well (NaN: failed); margins (n, m) of
        the episodes' simulated constraints (>= 0 kept). Without objective or margins the searches
        see only the values (an episode that does not count then ends its search)."""
        if self._batch is None:
            raise RuntimeError("tell() without ask()")
        unit = self._batch
        n = len(unit)
        values = np.asarray(values, dtype=float)
        if values.shape != (n,):
            raise ValueError(f"tell() expects {n} values, got shape {values.shape}")
        objective = values if objective is None else np.asarray(objective, dtype=float)
        margins = np.empty((n, 0)) if margins is None else np.asarray(margins, dtype=float).reshape(n, -1)
        if objective.shape != (n,):
            raise ValueError(f"tell() expects {n} objective values, got shape {objective.shape}")
        eligible = np.isfinite(values)
        counts = self._at_catalogue(unit)
        violation = np.sum(np.maximum(0.0, -np.nan_to_num(margins, nan=-1.0)), axis=1) + np.sum(
            np.maximum(0.0, -self._known_margins(unit)), axis=1)
        # Deb's rules over the designs that may be answers; a relaxed point is infeasible as an answer.
        rank_violation = np.where(eligible & counts, 0.0, np.maximum(violation, 1e-12) + np.where(counts, 0.0, 1.0))
        klass, metric = deb_keys(np.where(counts, values, np.nan), rank_violation, self._sign)
        positions = self.to_design(unit)
        self._offer_best(positions, values, klass, metric)
        self._count_tell(n)
        self._last = {"positions": positions, "values": values.copy(), "violations": rank_violation}
        self._batch = None
        if self._phase == "screen" and self._screened is None:
            key = np.where(eligible, self._sign * values, np.inf)
            order = np.lexsort((violation, key))
            self._screened = (unit[order], key[order])
            return
        self._pool.tell([Outcome(float(self._sign * o), m, bool(e)) for o, m, e in zip(objective, margins, eligible)])

    # -- what it found ---------------------------------------------------------
    def report(self) -> dict:
        """The searches (phase, start and best in design units, objective, status, episodes) and the agreement."""
        searches = []
        for phase, search in self._searches:
            result = search.result
            searches.append({
                "phase": phase,
                "start": self.to_design(search.start)[0].tolist(),
                "best": None if result is None or result.best_point is None else self.to_design(result.best_point)[0].tolist(),
                "best_value": None if result is None or result.best_point is None else self._sign * result.best_objective,
                "status": "running" if result is None else result.status,
                "iterations": 0 if result is None else result.iterations,
                "episodes": 0 if result is None else result.evaluations,
            })
        final = "rounded" if self._catalogue else "local"
        agreeing = self._agreeing(final)
        relaxed = self._agreeing("relaxed")
        return {
            "stop_reason": self.stop_reason,
            "searches": searches,
            "final_searches": sum(1 for p, _ in self._searches if p == final),
            "agreeing_searches": len(agreeing),
            "relaxed_agreeing": len(self._agreeing(self._first_stage())),
            "relaxed_best": None if not relaxed else self.to_design(relaxed[0].result.best_point)[0].tolist(),
            "relaxed_best_value": None if not relaxed else self._sign * relaxed[0].result.best_objective,
        }

    def snapshot(self) -> dict:
        """:meth:`BestSoFar._population_snapshot`: the last batch stands for the population."""
        return self._population_snapshot()
