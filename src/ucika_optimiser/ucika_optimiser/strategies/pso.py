"""Particle swarm optimisation (PSO) core: an ask/tell swarm, vectorised over particles.

This is the optimiser of the UC-Ika 1 paper, section 4.2 (eqs. 14-19): the
inertia-weight particle swarm of Shi & Eberhart [2, 3], itself a modification of
the original algorithm of Kennedy & Eberhart [1]. For particle ``i`` and
dimension ``j``, after the whole swarm has been evaluated::

    v_ij <- w v_ij + c1 r1_ij (p_ij - x_ij) + c2 r2_ij (g_ij - x_ij)
    v_ij <- clip(v_ij, -vmax_j, vmax_j)            (if a velocity clamp is set)
    x_ij <- x_ij + v_ij                            (then the boundary rule)

``p_i`` is the particle's personal best, ``g_i`` the best personal best in its
neighbourhood (the whole swarm for "gbest"; a ring of ``2 * ring_radius + 1``
particles, itself included, for "lbest"), and ``r1``, ``r2`` are drawn
uniformly in [0, 1) independently for every particle and dimension. The
inertia weight ``w`` falls linearly from ``inertia_start`` to ``inertia_end``
over the run [3] (equal values give a constant weight).

Defaults follow the paper: 5 particles, 40 iterations, c1 = c2 = 1.49 (the
values the paper reports as better than the classical c1 = c2 = 2), the
objective is maximised.

Design decisions (all documented here, tested in tests/test_pso.py):

* Units: positions, bounds and velocities are in the units of the design
  variables (one "iteration" is one evaluation of the whole swarm, so a velocity
  is a displacement per iteration). ``velocity_clamp`` is a fraction of each
  dimension's range ``upper - lower``.
* Initialisation: positions uniform in the bounds; a position violating the
  constraint is re-sampled (at most ``init_attempts`` times, after which the
  least violating sample is kept). Velocities uniform in ``[-vmax, vmax]``
  with ``vmax = velocity_clamp * range``; without a clamp
  ``INITIAL_VELOCITY_FRACTION * range`` is used instead.
* Ranking (Deb's feasibility rules [4]): a feasible position with a finite
  value beats any infeasible one; among infeasible positions the lower
  violation wins, whatever their values (so the caller may tell NaN for an
  infeasible design it did not simulate); a feasible position with a
  non-finite value (a failed episode) is the worst possible. A particle whose
  evaluations have all failed has no personal experience: its personal best
  follows its current position (no cognitive pull). ``best_position`` and
  ``best_value`` only ever report a feasible position with a finite value
  (``None`` and the worst value until one is found), so an invalid design
  never becomes the best.
* Boundaries are always enforced, so ``ask()`` never returns a point outside
  the bounds: "clip" puts the coordinate on the bound and zeroes that velocity
  component (absorbing wall); "reflect" mirrors it back inside and reverses
  that velocity component; "random" re-samples that coordinate uniformly in
  its range and zeroes that velocity component.
* Determinism: a single ``numpy.random.Generator(PCG64(seed))``; the draws are,
  in order, initial positions (plus re-samples of infeasible ones), initial
  velocities, then per update r1, r2 and (boundary "random" only) a full
  matrix of re-sample candidates. The number of draws never depends on the
  values told, so the same seed and the same values reproduce bit-identical
  positions. That is also how a killed run is resumed: re-create the swarm and
  feed it the recorded values (``ParticleSwarm.replay``).
* Initial positions given by the caller (``initial_positions``, shape (k, d),
  k <= n_particles) replace the first k random positions; coordinates
  outside the bounds are clipped onto them. The full (n, d) matrix of random
  positions is drawn all the same, so particles k..n-1 start exactly where
  they would without initial positions; given positions are never
  re-sampled for the constraint (only random ones are).
* Direction: ``direction="maximise"`` or ``"minimise"`` (the legacy boolean
  ``maximize`` says the same; either may be given). Internally a score
  ``sign * value`` is minimised; every value reported (``best_value``,
  ``history``, personal bests) is in the caller's sense.
* Budget and stopping. The swarm is done when the first of these happens,
  and ``stop_reason`` names it: ``"max_iterations"`` (``n_iterations``
  tells), ``"max_evaluations"`` (the optional cap ``max_evaluations``; the
  iteration that reaches it asks only the remaining ``m < n_particles``
  positions, the first m particles, and the others keep their state), or
  ``"stagnation"`` (optional: ``best_value`` has not improved by more than
  ``stagnation_tolerance``, in objective units, for ``stagnation_iterations``
  consecutive tells; while no feasible finite value is known there is
  nothing to improve, so those tells count as stagnant too).
  ``extend(iterations=..., evaluations=...)`` raises the budgets of a
  running or finished swarm and clears a stagnation stop (the stagnation
  count restarts); a move that a finished swarm skipped is made then, with
  the same draws it would have had, so extending early or late gives the
  same positions. Inertia rule: the linear schedule runs over the planned
  iterations, ``min(n_iterations, ceil(max_evaluations / n_particles))``;
  updates beyond it (after an extension) use ``inertia_end``. The weight of
  an update therefore never depends on when, or by how much, the budget was
  extended. Extensions are part of a run's record (``extensions``,
  ``snapshot()``) and ``replay`` re-applies them.

References
----------
[1] J. Kennedy and R. Eberhart, "Particle swarm optimization", Proc. IEEE
    International Conference on Neural Networks (ICNN'95), pp. 1942-1948, 1995.
[2] Y. Shi and R. Eberhart, "A modified particle swarm optimizer", Proc. IEEE
    International Conference on Evolutionary Computation, pp. 69-73, 1998.
[3] Y. Shi and R. C. Eberhart, "Empirical study of particle swarm
    optimization", Proc. Congress on Evolutionary Computation (CEC 1999),
    vol. 3, pp. 1945-1950, 1999.
[4] K. Deb, "An efficient constraint handling method for genetic algorithms",
    Computer Methods in Applied Mechanics and Engineering 186, pp. 311-338, 2000.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Iterable, Optional

import numpy as np

from .base import (
    FAILED,
    BestSoFar,
    Constraint,
    check_replayed_positions,
    deb_keys,
    flight_velocity,
    is_int as _is_int,
    is_real as _is_real,
    redraw_infeasible,
    validated_bounds,
    validated_initial_positions,
    violations,
)

__all__ = [
    'BOUNDARY_MODES',
    'INITIAL_VELOCITY_FRACTION',
    'PSOResult',
    'PSOSettings',
    'ParticleSwarm',
    'TOPOLOGIES',
    'DIRECTIONS',
    'STOP_REASONS',
    'minimize',
    'optimize',
]

TOPOLOGIES = ('gbest', 'lbest')
BOUNDARY_MODES = ('clip', 'reflect', 'random')
DIRECTIONS = ('maximise', 'minimise')
STOP_REASONS = ('max_iterations', 'max_evaluations', 'stagnation')

#: Initial velocity half-width, as a fraction of each range, when the velocity
#: clamp is disabled (equal to the default clamp, so disabling the clamp does
#: not change the initial swarm).
INITIAL_VELOCITY_FRACTION = 0.2

@dataclass(frozen=True)
class PSOSettings:
    """Parameters of the swarm; validated on construction (ValueError names field and value).

    Attributes:
        n_particles: swarm size (the paper uses 5).
        n_iterations: number of swarm evaluations, i.e. ``tell()`` calls (paper: 40).
            The run costs ``n_particles * n_iterations`` objective evaluations.
        topology: "gbest" (whole swarm) or "lbest" (ring).
        ring_radius: lbest neighbours on each side; the neighbourhood is
            ``2 * ring_radius + 1`` particles including the particle itself.
        inertia_start, inertia_end: inertia weight of the first and the last
            velocity update; linear in between [Shi & Eberhart 1999]. Equal
            values give a constant inertia weight.
        cognitive, social: acceleration coefficients c1, c2 (paper: 1.49 each).
        velocity_clamp: maximum speed per dimension as a fraction of that
            dimension's range (per iteration); ``None`` disables the clamp.
        boundary: "clip" (absorbing), "reflect" or "random"; see the module docstring.
        seed: seed of the PCG64 generator (non-negative int).
        direction: "maximise" (the robot's case, the default) or "minimise".
        maximize: the same as a bool (True: maximise). Give either; giving
            both requires them to agree. After construction both are set.
        init_attempts: maximum re-samples of an infeasible initial position.
        max_evaluations: optional cap on objective evaluations (int >= 1);
            the run ends at the first of the two caps, and the last
            iteration may ask fewer than n_particles positions.
        stagnation_iterations: optional; stop when best_value has not
            improved by more than ``stagnation_tolerance`` for this many
            consecutive tells (int >= 1; None disables the rule).
        stagnation_tolerance: improvement, in objective units (>= 0), that
            counts as progress for the stagnation rule.
    """

    n_particles: int = 5
    n_iterations: int = 40
    topology: str = 'gbest'
    ring_radius: int = 1
    inertia_start: float = 0.9
    inertia_end: float = 0.4
    cognitive: float = 1.49
    social: float = 1.49
    velocity_clamp: Optional[float] = 0.2
    boundary: str = 'clip'
    seed: int = 0
    maximize: Optional[bool] = None
    init_attempts: int = 100
    direction: Optional[str] = None
    max_evaluations: Optional[int] = None
    stagnation_iterations: Optional[int] = None
    stagnation_tolerance: float = 0.0

    def __post_init__(self):
        def fail(field, why):
            raise ValueError(f'PSOSettings.{field} = {getattr(self, field)!r}: {why}')

        if self.maximize is not None and not isinstance(self.maximize, bool):
            fail('maximize', 'must be a bool')
        if self.direction is not None and (not isinstance(self.direction, str)
                                           or self.direction not in DIRECTIONS):
            fail('direction', f'must be one of {DIRECTIONS}')
        if self.direction is None:
            maximize = True if self.maximize is None else self.maximize
            object.__setattr__(self, 'maximize', maximize)
            object.__setattr__(self, 'direction', DIRECTIONS[0] if maximize else DIRECTIONS[1])
        elif self.maximize is None:
            object.__setattr__(self, 'maximize', self.direction == 'maximise')
        elif self.maximize != (self.direction == 'maximise'):
            fail('direction', f'contradicts maximize = {self.maximize!r}')
        for field in ('max_evaluations', 'stagnation_iterations'):
            value = getattr(self, field)
            if value is not None and (not _is_int(value) or value < 1):
                fail(field, 'must be None or an integer >= 1')
        value = self.stagnation_tolerance
        if not _is_real(value) or not math.isfinite(value) or value < 0:
            fail('stagnation_tolerance', 'must be a finite number >= 0')

        for field in ('n_particles', 'n_iterations', 'ring_radius'):
            if not _is_int(getattr(self, field)) or getattr(self, field) < 1:
                fail(field, 'must be an integer >= 1')
        if not _is_int(self.init_attempts) or self.init_attempts < 0:
            fail('init_attempts', 'must be an integer >= 0')
        if not _is_int(self.seed) or self.seed < 0:
            fail('seed', 'must be a non-negative integer')
        if not isinstance(self.topology, str) or self.topology not in TOPOLOGIES:
            fail('topology', f'must be one of {TOPOLOGIES}')
        if not isinstance(self.boundary, str) or self.boundary not in BOUNDARY_MODES:
            fail('boundary', f'must be one of {BOUNDARY_MODES}')
        for field in ('inertia_start', 'inertia_end', 'cognitive', 'social'):
            value = getattr(self, field)
            if not _is_real(value) or not math.isfinite(value) or value < 0:
                fail(field, 'must be a finite number >= 0')
        if self.cognitive + self.social <= 0:
            fail('social', 'cognitive + social must be > 0 (no attraction at all)')
        if self.velocity_clamp is not None:
            value = self.velocity_clamp
            if not _is_real(value) or not math.isfinite(value) or value <= 0:
                fail('velocity_clamp', 'must be None or a finite number > 0 '
                     '(fraction of each range)')

    def replace(self, **changes) -> 'PSOSettings':
        """A copy with some fields changed (validated again).

        Changing one of ``direction`` and ``maximize`` changes the other with it.
        """
        if 'maximize' in changes and 'direction' not in changes:
            changes['direction'] = None
        elif 'direction' in changes and 'maximize' not in changes:
            changes['maximize'] = None
        return dataclasses.replace(self, **changes)

    @property
    def planned_iterations(self) -> int:
        """Iterations the budget allows: n_iterations, or fewer if max_evaluations ends the run first."""
        if self.max_evaluations is None:
            return self.n_iterations
        return min(self.n_iterations, -(-self.max_evaluations // self.n_particles))

    def inertia_weights(self) -> np.ndarray:
        """Inertia weight of each planned velocity update, shape (planned_iterations - 1,).

        Update ``k`` (0-based) follows the ``k + 1``-th ``tell()``; the weight
        falls linearly from ``inertia_start`` (first update) to ``inertia_end``
        (last planned update). Updates beyond the plan (after
        ``ParticleSwarm.extend``) use ``inertia_end``.
        """
        n_updates = self.planned_iterations - 1
        if n_updates <= 1:
            return np.full(n_updates, float(self.inertia_start))
        return np.linspace(float(self.inertia_start), float(self.inertia_end), n_updates)


class ParticleSwarm(BestSoFar):
    """Ask/tell particle swarm: ``ask()`` positions, evaluate them all, ``tell()`` the values.

    Args:
        lower, upper: bounds of the search box, arrays of shape (d,), in the
            units of the design variables; ``upper > lower`` everywhere.
        settings: PSOSettings (defaults: the paper's).
        constraint: optional callable, positions (n, d) -> violation (n,);
            0 means feasible, a positive number measures how infeasible
            (negative numbers are taken as 0, NaN as infinitely infeasible).
            It must be deterministic for replays to be exact.
        initial_positions: optional array of shape (k, d), k <= n_particles,
            design units: the starting positions of the first k particles
            (clipped onto the bounds); the others start at random.

    Typical use::

        swarm = ParticleSwarm(lower, upper, PSOSettings())
        while not swarm.done:
            x = swarm.ask()              # (n_particles, d)
            swarm.tell(evaluate(x))      # (n_particles,)
        swarm.best_position, swarm.best_value
    """

    def __init__(self, lower, upper, settings: Optional[PSOSettings] = None,
                 constraint: Optional[Constraint] = None, initial_positions=None):
        if settings is None:
            settings = PSOSettings()
        if not isinstance(settings, PSOSettings):
            raise TypeError(f'settings must be a PSOSettings, got {type(settings).__name__}')
        if constraint is not None and not callable(constraint):
            raise TypeError('constraint must be callable (positions (n, d) -> violation (n,))')
        self._settings = settings
        self._constraint = constraint
        self._lower, self._upper = validated_bounds(lower, upper)
        self._range = self._upper - self._lower
        n, d = settings.n_particles, self._lower.size
        self._rng = np.random.Generator(np.random.PCG64(settings.seed))
        self._start_best(settings.maximize)  # internal score sign * value is minimised
        self._weights = settings.inertia_weights()
        if settings.velocity_clamp is None:
            self._vmax = None
            v0 = INITIAL_VELOCITY_FRACTION * self._range
        else:
            self._vmax = settings.velocity_clamp * self._range
            v0 = self._vmax
        self._neighbours = self._neighbour_table(n, settings)

        given = validated_initial_positions(initial_positions, self._lower, self._upper, n)
        self._x = self._initial_positions(n, d, given)
        self._v = (2.0 * self._rng.random((n, d)) - 1.0) * v0

        self._pbest_x = self._x.copy()
        self._pbest_value = np.full(n, np.nan)
        self._pbest_violation = np.zeros(n)
        self._pbest_class = np.full(n, FAILED, dtype=np.int8)
        self._pbest_metric = np.zeros(n)
        self._max_iterations = settings.n_iterations
        self._max_evaluations = settings.max_evaluations
        self._extensions: list[dict] = []
        self._move_pending = False  # a finished swarm skips its move until extended
        self._stagnation_reference = math.inf  # internal score of the last real improvement
        self._stagnant_iterations = 0
        self._stagnated = False
        self._last: Optional[dict] = None

    # ------------------------------------------------------------------ set-up

    @staticmethod
    def _neighbour_table(n: int, settings: PSOSettings) -> Optional[np.ndarray]:
        """Ring neighbourhoods, shape (n, k), self first (ties go to the particle itself).

        ``k = min(2 * ring_radius + 1, n)``: a radius covering the whole ring
        lists every particle once.
        """
        if settings.topology == 'gbest':
            return None
        offsets, seen = [], set()
        for step in range(settings.ring_radius + 1):
            for offset in ((0,) if step == 0 else (-step, step)):
                if offset % n not in seen:
                    seen.add(offset % n)
                    offsets.append(offset)
        return (np.arange(n)[:, None] + np.array(offsets)[None, :]) % n

    def _initial_positions(self, n: int, d: int, given: np.ndarray) -> np.ndarray:
        # The whole (n, d) matrix is drawn whatever k is, so the random
        # particles do not depend on how many positions were given.
        x = self._lower + self._rng.random((n, d)) * self._range
        k = given.shape[0]
        x[:k] = given
        if self._constraint is None:
            return x
        return redraw_infeasible(x, self._violations, k, self._settings.init_attempts, self._rng,
                                 self._lower, self._range)

    def _violations(self, x: np.ndarray) -> np.ndarray:
        """Constraint violation of positions x (n, d) -> (n,) in [0, inf]."""
        return violations(self._constraint, x)

    # -------------------------------------------------------------- interface

    @property
    def settings(self) -> PSOSettings:
        return self._settings

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds, shape (d,)."""
        return self._lower.copy()

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds, shape (d,)."""
        return self._upper.copy()

    @property
    def dim(self) -> int:
        return int(self._lower.size)

    @property
    def max_iterations(self) -> int:
        """Current iteration budget: ``settings.n_iterations`` plus any extensions."""
        return self._max_iterations

    @property
    def max_evaluations(self) -> Optional[int]:
        """Current evaluation cap (``settings.max_evaluations`` plus extensions), or None."""
        return self._max_evaluations

    @property
    def extensions(self) -> list:
        """Budget extensions so far, in order: dicts with keys iteration (tells
        before the call), iterations and evaluations (the amounts added)."""
        return [dict(e) for e in self._extensions]

    @property
    def stop_reason(self) -> Optional[str]:
        """Why the swarm is done, one of STOP_REASONS, or None while it runs."""
        if self._iteration >= self._max_iterations:
            return 'max_iterations'
        if self._max_evaluations is not None and self._n_evaluations >= self._max_evaluations:
            return 'max_evaluations'
        if self._stagnated:
            return 'stagnation'
        return None

    @property
    def done(self) -> bool:
        return self.stop_reason is not None

    @property
    def stagnant_iterations(self) -> int:
        """Consecutive tells without an improvement of best_value by more than the tolerance."""
        return self._stagnant_iterations

    @property
    def velocities(self) -> np.ndarray:
        """Current velocities, shape (n_particles, d), design units per iteration."""
        return self._v.copy()

    @property
    def max_velocity(self) -> Optional[np.ndarray]:
        """Velocity clamp per dimension, shape (d,), or None when disabled."""
        return None if self._vmax is None else self._vmax.copy()

    @property
    def personal_best_positions(self) -> np.ndarray:
        """Personal best of each particle (Deb's rules), shape (n_particles, d)."""
        return self._pbest_x.copy()

    @property
    def personal_best_values(self) -> np.ndarray:
        """Objective value at each personal best, shape (n,); NaN while a particle has none."""
        return self._pbest_value.copy()

    @property
    def personal_best_violations(self) -> np.ndarray:
        """Constraint violation at each personal best, shape (n,)."""
        return self._pbest_violation.copy()

    def _batch_size(self) -> int:
        """Positions the next ask() returns: n_particles, fewer if max_evaluations cuts in."""
        n = self._settings.n_particles
        if self._max_evaluations is None:
            return n
        return max(0, min(n, self._max_evaluations - self._n_evaluations))

    def ask(self) -> np.ndarray:
        """Positions to evaluate next, a copy of shape (m, d), inside the bounds.

        ``m = n_particles`` except on an iteration cut short by
        ``max_evaluations``, where the first m particles are asked. Calling it
        again before ``tell()`` returns the same positions.
        """
        if self.done:
            raise RuntimeError(f'the swarm is done ({self.stop_reason}: {self._iteration} '
                               f'iterations, {self._n_evaluations} evaluations told)')
        return self._x[:self._batch_size()].copy()

    def tell(self, values) -> None:
        """Report the objective values of the positions of the last ``ask()``.

        Args:
            values: array-like of shape (n_particles,); NaN or +-inf marks a
                failed evaluation (worst possible, never a best).

        Updates personal bests, neighbourhood bests and the best-so-far, then
        moves the swarm (unless this was the last iteration).
        """
        if self.done:
            raise RuntimeError(f'tell() after the swarm is done ({self.stop_reason}, '
                               f'{self._iteration} iterations)')
        n, m = self._settings.n_particles, self._batch_size()
        try:
            told = np.array(values, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f'tell() values must be numbers: {exc}') from None
        if told.shape != (m,):
            raise ValueError(f'tell() expects values of shape ({m},) (one per particle asked), '
                             f'got shape {told.shape}')
        # Particles not asked (an iteration cut short) keep their state: they
        # get NaN values and are masked out of the personal-best update.
        f = np.full(n, np.nan)
        f[:m] = told
        asked = np.arange(n) < m
        x = self._x
        violation = self._violations(x)

        # ranking key of the new evaluations (see the module docstring)
        finite = np.isfinite(f)
        cls, metric = deb_keys(f, violation, self._sign)

        better = ((cls < self._pbest_class)
                  | ((cls == self._pbest_class) & (metric < self._pbest_metric))
                  | (self._pbest_class == FAILED))  # no experience yet: follow the particle
        better &= asked
        self._pbest_x[better] = x[better]
        self._pbest_value[better] = np.where(finite[better], f[better], np.nan)
        self._pbest_violation[better] = violation[better]
        self._pbest_class[better] = cls[better]
        self._pbest_metric[better] = metric[better]

        self._offer_best(x, f, cls, metric)  # only asked particles have finite values

        neighbourhood_best = self._neighbourhood_best()
        self._count_tell(m)
        self._update_stagnation()
        self._last = {
            'iteration': self._iteration,
            'positions': x[:m].copy(),
            'values': told.copy(),
            'violations': violation[:m].copy(),
            'personal_best_positions': self._pbest_x.copy(),
            'personal_best_values': self._pbest_value.copy(),
            'personal_best_violations': self._pbest_violation.copy(),
            'global_best_position': self.best_position,
            'global_best_value': self._best_value,
            'neighbourhood_best': neighbourhood_best.copy(),
            'n_evaluations': self.n_evaluations,
        }
        if self.done:
            self._move_pending = True
        else:
            self._move(self._inertia(self._iteration - 1), neighbourhood_best)

    def _inertia(self, update: int) -> float:
        """Weight of velocity update ``update`` (0-based): the plan, then inertia_end."""
        if update < self._weights.size:
            return float(self._weights[update])
        return float(self._settings.inertia_end)

    def _update_stagnation(self) -> None:
        score = math.inf if self._best_x is None else self._sign * self._best_value
        if score < self._stagnation_reference - self._settings.stagnation_tolerance:
            self._stagnation_reference = score
            self._stagnant_iterations = 0
        else:
            self._stagnant_iterations += 1
        limit = self._settings.stagnation_iterations
        if limit is not None and self._stagnant_iterations >= limit:
            self._stagnated = True

    def extend(self, iterations: int = 0, evaluations: int = 0) -> None:
        """Raise the budget of the swarm, running or done, and let it continue.

        Args:
            iterations: tells to add to ``max_iterations`` (int >= 0).
            evaluations: evaluations to add to ``max_evaluations`` (int >= 0;
                only when the swarm has an evaluation cap).

        A stagnation stop is cleared and its count restarts. If the swarm was
        done, the move it skipped after its last tell is made now (same draws,
        inertia by the rule of the module docstring). Raises ValueError if
        the swarm would still be done afterwards (e.g. extending iterations
        while the evaluation cap is the one reached).
        """
        for name, value in (('iterations', iterations), ('evaluations', evaluations)):
            if not _is_int(value) or value < 0:
                raise ValueError(f'extend({name}={value!r}): must be an integer >= 0')
        if evaluations and self._max_evaluations is None:
            raise ValueError('extend(evaluations=...): the swarm has no evaluation cap '
                             '(settings.max_evaluations is None)')
        if iterations == 0 and evaluations == 0:
            raise ValueError('extend(): give iterations and/or evaluations > 0')
        new_iterations = self._max_iterations + iterations
        new_evaluations = (None if self._max_evaluations is None
                           else self._max_evaluations + evaluations)
        if self._iteration >= new_iterations or (
                new_evaluations is not None and self._n_evaluations >= new_evaluations):
            raise ValueError(f'extend(iterations={iterations}, evaluations={evaluations}) '
                             f'leaves the swarm done ({self._iteration} iterations of '
                             f'{new_iterations}, {self._n_evaluations} evaluations of '
                             f'{new_evaluations})')
        self._extensions.append({'iteration': self._iteration, 'iterations': iterations,
                                 'evaluations': evaluations})
        self._max_iterations, self._max_evaluations = new_iterations, new_evaluations
        if self._stagnated:
            self._stagnated = False
            self._stagnant_iterations = 0
        if self._move_pending:
            self._move_pending = False
            self._move(self._inertia(self._iteration - 1), self._neighbourhood_best())

    def snapshot(self) -> dict:
        """The swarm after the last ``tell()``, as plain numpy arrays and Python numbers.

        Keys: iteration, positions (n, d) evaluated, values (n,) told,
        violations (n,), personal_best_positions (n, d), personal_best_values
        (n,), personal_best_violations (n,), global_best_position ((d,) or
        None), global_best_value, neighbourhood_best (n,) (index of the
        personal best each particle is attracted to), n_evaluations, and the state for the next
        step: next_positions ((n, d), None when done), velocities (n, d),
        inertia (weight of the update just made, None when done), stop_reason
        (None while running), stagnant_iterations, max_iterations,
        max_evaluations and extensions (see ``extensions``). On an iteration
        cut short by max_evaluations, positions, values and violations have
        the m rows asked.
        """
        if self._last is None:
            raise RuntimeError('snapshot() describes the swarm after a tell(); none yet')
        state = {key: (value.copy() if isinstance(value, np.ndarray) else value)
                 for key, value in self._last.items()}
        state['next_positions'] = None if self.done else self._x.copy()
        state['velocities'] = self._v.copy()
        state['inertia'] = None if self.done else self._inertia(self._iteration - 1)
        state['stop_reason'] = self.stop_reason
        state['stagnant_iterations'] = self._stagnant_iterations
        state['max_iterations'] = self._max_iterations
        state['max_evaluations'] = self._max_evaluations
        state['extensions'] = self.extensions
        return state

    @classmethod
    def replay(cls, lower, upper, settings: PSOSettings, values_sequence: Iterable,
               constraint: Optional[Constraint] = None,
               positions_sequence: Optional[Iterable] = None,
               initial_positions=None,
               extensions: Optional[Iterable] = None) -> 'ParticleSwarm':
        """Re-create a swarm and tell it recorded values, e.g. to resume a killed run.

        Args:
            values_sequence: recorded values, one array of shape (m,) per tell()
                (m = n_particles except on an iteration cut short).
            positions_sequence: optionally the recorded positions of each ask();
                if given, each is checked bit-for-bit against the replayed
                positions and a mismatch (different seed, settings, bounds or
                code) raises ValueError naming the iteration.
            initial_positions: the ones the recorded swarm was created with.
            extensions: the recorded swarm's ``extensions`` (dicts with keys
                iteration, iterations, evaluations), re-applied after the
                same number of tells.
        Returns:
            The swarm in the state it had after the last recorded tell() (and
            any extension recorded after it).
        """
        swarm = cls(lower, upper, settings, constraint, initial_positions)
        pending = sorted((dict(e) for e in (extensions or ())), key=lambda e: e['iteration'])
        pending.reverse()

        def apply_extensions(k):
            while pending and pending[-1]['iteration'] <= k:
                e = pending.pop()
                if e['iteration'] < k:
                    raise ValueError(f'replay: extension recorded at iteration '
                                     f'{e["iteration"]} was not reached in order')
                swarm.extend(e['iterations'], e['evaluations'])

        expected = None if positions_sequence is None else iter(positions_sequence)
        k = 0
        for k, values in enumerate(values_sequence):
            apply_extensions(k)
            check_replayed_positions(expected, swarm.ask(), k)
            swarm.tell(values)
        apply_extensions(swarm.iteration)
        if pending:
            raise ValueError(f'replay: extension recorded at iteration {pending[-1]["iteration"]} '
                             f'lies beyond the {swarm.iteration} recorded tells')
        return swarm

    # --------------------------------------------------------------- dynamics

    def _neighbourhood_best(self) -> np.ndarray:
        """Index of the best personal best in each particle's neighbourhood, shape (n,)."""
        if self._neighbours is None:  # gbest: lexicographic (class, metric) minimum
            best = int(np.lexsort((self._pbest_metric, self._pbest_class))[0])
            return np.full(self._settings.n_particles, best)
        cls = self._pbest_class[self._neighbours]
        metric = self._pbest_metric[self._neighbours]
        column = np.lexsort((metric, cls), axis=-1)[:, 0]
        return self._neighbours[np.arange(self._neighbours.shape[0]), column]

    def _move(self, w: float, neighbourhood_best: np.ndarray) -> None:
        s, x, v = self._settings, self._x, self._v
        n, d = x.shape
        r1 = self._rng.random((n, d))
        r2 = self._rng.random((n, d))
        v = flight_velocity(x, v, self._pbest_x, self._pbest_x[neighbourhood_best],
                            w, s.cognitive, r1, s.social, r2)
        if self._vmax is not None:
            v = np.clip(v, -self._vmax, self._vmax)
        x = x + v
        lo, hi = self._lower, self._upper
        out = (x < lo) | (x > hi)
        if s.boundary == 'random':
            fresh = lo + self._rng.random((n, d)) * self._range  # drawn every step
            x = np.where(out, fresh, x)
            v = np.where(out, 0.0, v)
        elif out.any():
            if s.boundary == 'clip':
                x = np.clip(x, lo, hi)
                v = np.where(out, 0.0, v)
            else:  # reflect, folding as often as needed (speeds above one range)
                t = (x - lo) / self._range
                k = np.floor(t)
                frac = t - k
                odd = np.mod(k, 2.0) == 1.0
                folded = lo + np.where(odd, 1.0 - frac, frac) * self._range
                x = np.where(out, folded, x)
                v = np.where(out & odd, -v, v)
        self._x = np.clip(x, lo, hi)  # guards against rounding at the walls
        self._v = v


@dataclass(frozen=True)
class PSOResult:
    """Outcome of ``optimize``/``minimize`` (scipy-like field names).

    Attributes:
        x: best feasible position (d,), or None if no feasible finite value was seen.
        fun: objective value at x, in the caller's sense (worst value, +-inf,
            if x is None).
        success: True when x is not None.
        message: human-readable summary.
        nfev: objective evaluations.
        nit: iterations (swarm evaluations).
        history: best-so-far value after each iteration, shape (nit,).
        swarm: the final ParticleSwarm, for inspection.
        stop_reason: one of STOP_REASONS, or "callback" when the callback stopped the run.
    """

    x: Optional[np.ndarray]
    fun: float
    success: bool
    message: str
    nfev: int
    nit: int
    history: np.ndarray
    swarm: ParticleSwarm = dataclasses.field(repr=False)
    stop_reason: Optional[str] = None


def optimize(function: Callable[[np.ndarray], np.ndarray], lower, upper,
             settings: Optional[PSOSettings] = None,
             constraint: Optional[Constraint] = None, *,
             initial_positions=None,
             callback: Optional[Callable[[ParticleSwarm], bool]] = None) -> PSOResult:
    """Run a swarm on any bounded, vectorised problem through ask/tell.

    Args:
        function: positions (m, d) -> values (m,), design units in, objective
            units out; NaN/inf marks a failed evaluation. m is n_particles
            except on an iteration cut short by ``settings.max_evaluations``.
        lower, upper: bounds, shape (d,).
        settings: PSOSettings; ``settings.direction`` says whether to maximise
            (the default) or minimise; budget and stopping rules as in the
            settings.
        constraint: as for ParticleSwarm.
        initial_positions: (k, d) starting positions of the first k particles.
        callback: optional, called with the swarm after every tell(); a true
            return value stops the run (stop_reason "callback").
    Returns:
        PSOResult.
    """
    swarm = ParticleSwarm(lower, upper, settings, constraint, initial_positions)
    stop_reason = None
    while not swarm.done:
        swarm.tell(function(swarm.ask()))
        if callback is not None and callback(swarm):
            stop_reason = 'callback'
            break
    stop_reason = stop_reason or swarm.stop_reason
    found = swarm.best_position is not None
    goal = 'maximum' if swarm.settings.maximize else 'minimum'
    message = (f'best {goal} {swarm.best_value:.6g} after {swarm.n_evaluations} evaluations'
               if found else 'no feasible position with a finite value was found')
    message += f' (stopped: {stop_reason})'
    return PSOResult(x=swarm.best_position, fun=swarm.best_value, success=found,
                     message=message, nfev=swarm.n_evaluations, nit=swarm.iteration,
                     history=np.array(swarm.history), swarm=swarm, stop_reason=stop_reason)


def minimize(function: Callable[[np.ndarray], np.ndarray], lower, upper,
             settings: Optional[PSOSettings] = None,
             constraint: Optional[Constraint] = None, **options) -> PSOResult:
    """Like ``optimize`` but always minimises (``settings.direction`` is overridden)."""
    settings = (settings or PSOSettings()).replace(direction='minimise')
    return optimize(function, lower, upper, settings, constraint, **options)
