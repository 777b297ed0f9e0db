"""Multi-objective particle swarm (OMOPSO), an ask/tell swarm vectorised over particles.

The algorithm is OMOPSO of Sierra and Coello Coello [1], with four changes
made by default because they measurably improved it against NSGA-II (see
"Defaults" below; ``MOPSOSettings.omopso()`` gives the published
configuration), and the velocity constriction of SMPSO (Nebro et al. [2])
available as an option:

* An external archive of non-dominated feasible solutions (the leaders),
  bounded to ``archive_size``. When more solutions are non-dominated than
  fit, solutions are removed one at a time, recomputing after each removal
  (so that removing one of two close neighbours makes the other one count
  as less crowded): with ``archive_truncation="crowding"`` (OMOPSO [1]) the
  one with the smallest crowding distance [3]; with ``"nearest"`` the one
  closest to its nearest neighbour (ties: to its second nearest), in
  objectives scaled by their spread in the archive, never one that minimises
  some objective; this is the archive truncation of SPEA2 [8], which spreads
  three objectives much more evenly than crowding distance. With
  ``"hypervolume"`` (the default) and two objectives, the one whose removal
  loses the least hypervolume (its exclusive contribution, the rectangle
  between it and its two neighbours, so no reference point is needed; the
  two ends are never removed), SMS-EMOA's selection [10]; with three or more
  objectives, where exact contributions cost far more, as ``"nearest"``.
  On ZDT1-3 it lifts the median hypervolume of 100 archived points above
  what either spreading rule reaches (see "Defaults").
  Optionally with epsilon-dominance [1, 4]: a new solution is refused when an
  archive member epsilon-dominates it (``a - eps <= c`` in every objective);
  without ``epsilon`` the rule is plain weak dominance (``a <= c``), which
  also keeps duplicates out.
* Leader selection by binary tournament on crowding distance: each particle
  draws two archive members and follows the less crowded one [1].
* Flight: per particle and iteration, scalars ``W ~ U(inertia)``,
  ``C1 ~ U(cognitive)``, ``C2 ~ U(social)`` and ``r1, r2 ~ U(0, 1)``::

      v <- chi (W v + C1 r1 (p - x) + C2 r2 (g - x))
      v <- clip(v, -vmax, vmax)                 (if a velocity clamp is set)
      x <- x + v                                (then the walls)

  ``p`` is the particle's personal best, ``g`` its leader; ``chi = 1``
  (OMOPSO) or, with ``constriction``, the factor of Clerc and Kennedy [5]
  used by SMPSO [2], ``chi = 2 / |2 - phi - sqrt(phi^2 - 4 phi)|`` for
  ``phi = C1 + C2 > 4`` (1 otherwise). A coordinate that leaves the box is
  put on the wall and its velocity component multiplied by
  ``wall_velocity_factor``: 0 by default (absorbing: a variable whose
  optimum lies on a bound stays there), -1 reverses it as jMetal's OMOPSO
  and SMPSO do [6].
* Turbulence (mutation) after the flight, each variable with probability
  ``mutation_probability`` (default 1/d). ``mutation="omopso"`` [1]:
  particles ``i % 3 == 0`` get uniform mutation (``x += (u - 0.5) *
  uniform_perturbation * range``), particles ``i % 3 == 1`` non-uniform
  mutation (Michalewicz: a step towards a random wall, away from the wall
  if the variable sits on one, of size ``y (1 - u^((1 - t/T)^b))``, ``y``
  the distance to that wall, ``b =
  non_uniform_exponent``, ``t`` the iteration, ``T = n_iterations``), the
  rest none. ``mutation="polynomial"`` (SMPSO [2]): Deb's bounded polynomial
  mutation, distribution index ``mutation_distribution_index``, on particles
  ``i % polynomial_period == 0`` (SMPSO: 6). ``"none"`` disables it.
* ``turbulence_at_leader`` (default on; not in OMOPSO): the non-uniform
  third (the polynomial group for "polynomial") does not fly but restarts
  from a copy of its leader, velocity zeroed, before its mutation. Its
  mutation then searches around the archive, with steps shrinking over the
  run, like the offspring of an archive member; a child that improves some
  variables of its leader dominates it and takes its place. Such a particle
  always mutates at least one variable (if none was drawn, the one with the
  smallest mutation draw), since an unchanged copy would only re-evaluate
  its leader. This is what
  refines convergence on DTLZ2, where flights alone left the archive about
  four times further from the front than NSGA-II's population.
* Personal best: replaced by the new position unless the personal best
  dominates it [1].
* Anchors (``anchor_share``, default 0; not in OMOPSO): the last
  ``anchors * M`` particles (``anchors = floor(anchor_share * n) // M``) are
  split among the objectives, and each searches its objective
  alone, like the one-swarm-per-objective scheme of VEPSO (Parsopoulos and
  Vrahatis [9]) inside the multi-objective swarm: its leader is the archive
  member best in that objective, its personal best is replaced only by a
  position better in that objective (Deb's rules on that objective), and it
  flies without turbulence, with the single-objective flight of
  ``ucika_optimiser.strategies.pso``'s defaults (the paper's PSO: per-dimension
  ``r1, r2``, ``w`` falling linearly from 0.9 to 0.4 over the run,
  ``c1 = c2 = 1.49``, speed clamped to 20% of the range; ``ANCHOR_*``):
  OMOPSO's flight, with its low inertia and one ``r`` per particle, let a
  few anchors collapse onto their leader. Like that PSO's particles, the
  anchors start with random velocities, uniform within the clamp (the other
  particles at rest [6]). What it finds enters the archive like any other
  evaluation. The crowding tournament spreads the leaders over the whole
  front, so a front's ends are refined less than by a run aimed at one of
  them; anchors put part of the same budget on the ends.
* End refinement (``anchor_refinement``, default 0; not in OMOPSO): in the
  last ``anchor_refinement`` iterations the anchors stop flying and sample
  around their leader, the archive's best in their objective: each variable
  with probability ``refinement_probability`` (at least one) takes a normal
  step of ``refinement_step`` times its range (a step that leaves the box is
  turned back), velocity zeroed; with backtracking, from the leader. An
  improvement becomes the next iteration's leader, so each end gets a
  (1 + anchors) evolution strategy with a fixed step, a local search the
  swarm's flight, with its inertia still falling, does not make in the
  few iterations it has left.

Constraints and failures follow Deb's rules [7], as in ``ucika_optimiser.strategies.pso``:
a feasible point with finite objectives beats any infeasible one; among
infeasible points the lower violation wins whatever the objectives (so NaN
may be told for infeasible designs); a feasible point with any non-finite
objective (a failed evaluation) is the worst of all. Only feasible points
with finite objectives enter the archive. A particle whose evaluations have
all failed has no experience: its personal best follows it. While the
archive is empty, every particle follows the best personal best by (class,
violation).

Directions: ``directions`` holds "maximise" or "minimise" per objective;
internally ``sign * f`` is minimised and everything reported (told values,
archive, personal bests) is in the caller's sense.

Units and shapes: positions, bounds and velocities in design units (a
velocity is a displacement per iteration); objectives in their own units;
``n`` particles, ``d`` variables, ``M`` objectives (2 or more; tested with
2 and 3).

Backtracking (``backtracking``, default 0; not in OMOPSO): the constraint
is known before an evaluation, so a new position that breaks it, reached
from a feasible one (the particle's last position, or the leader a
restarted particle mutated), spends an evaluation to learn nothing about the
objectives. Such a step is halved, up to ``backtracking`` times, until the
position keeps the constraint (the velocity is left as it was). On the fish,
one episode in seven went to designs that break span > chord or the
amplitude limit, both known before simulating.

Initial positions: uniform in the box; with a constraint and
``init_attempts`` (default 0; not in OMOPSO), a random initial position that
breaks it is drawn again, up to ``init_attempts`` times, as in
``ucika_optimiser.strategies.pso``: where most of the box is infeasible (seven in eight
of the fish's designs break the amplitude limit or span > chord) a swarm
that starts uniformly spends its first iterations finding the feasible part.

Determinism: a single ``numpy.random.Generator(PCG64(seed))``; draws, in
order, initial positions ``(n, d)`` (then ``(k, d)`` for the k initial
positions re-drawn, per attempt), with anchors ``(n, d)`` for their initial
velocities, then per move: ``(n, 5)`` for
``W, C1, C2, r1, r2``, ``(n, 2)`` for the tournaments, and (unless mutation is
"none") three ``(n, d)`` matrices for the mutation (with mutation "none" and
anchors, two for the anchors' ``r1, r2``); the anchors' rows of the last two
are their ``r1, r2`` while they fly, the normal steps (Box-Muller) while they
refine, and the first picks the variables they refine (every one with
mutation "none"). The number of draws never depends
on the values told (the re-draws only on the constraint at the start), so
the same seed and values reproduce bit-identical runs, and a killed run is
resumed by replaying the recorded objectives (``MultiObjectiveSwarm.replay``).
Initial velocities are zero [6] but for the anchors'.

References
----------
[1] M. Reyes Sierra and C. A. Coello Coello, "Improving PSO-based
    multi-objective optimization using crowding, mutation and
    epsilon-dominance", Evolutionary Multi-Criterion Optimization (EMO 2005),
    LNCS 3410, pp. 505-519, 2005.
[2] A. J. Nebro, J. J. Durillo, J. Garcia-Nieto, C. A. Coello Coello,
    F. Luna and E. Alba, "SMPSO: A new PSO-based metaheuristic for
    multi-objective optimization", IEEE Symposium on Computational
    Intelligence in Multi-Criteria Decision-Making (MCDM 2009), pp. 66-73, 2009.
[3] K. Deb, A. Pratap, S. Agarwal and T. Meyarivan, "A fast and elitist
    multiobjective genetic algorithm: NSGA-II", IEEE Transactions on
    Evolutionary Computation 6(2), pp. 182-197, 2002.
[4] M. Laumanns, L. Thiele, K. Deb and E. Zitzler, "Combining convergence
    and diversity in evolutionary multiobjective optimization", Evolutionary
    Computation 10(3), pp. 263-282, 2002.
[5] M. Clerc and J. Kennedy, "The particle swarm - explosion, stability, and
    convergence in a multidimensional complex space", IEEE Transactions on
    Evolutionary Computation 6(1), pp. 58-73, 2002.
[6] J. J. Durillo and A. J. Nebro, "jMetal: a Java framework for
    multi-objective optimization", Advances in Engineering Software 42(10),
    pp. 760-771, 2011.
[7] K. Deb, "An efficient constraint handling method for genetic
    algorithms", Computer Methods in Applied Mechanics and Engineering 186,
    pp. 311-338, 2000.
[8] E. Zitzler, M. Laumanns and L. Thiele, "SPEA2: Improving the strength
    Pareto evolutionary algorithm", TIK-Report 103, ETH Zurich, 2001.
[9] K. E. Parsopoulos and M. N. Vrahatis, "Particle swarm optimization
    method in multiobjective problems", Proceedings of the 2002 ACM
    Symposium on Applied Computing (SAC 2002), pp. 603-607, 2002.
[10] N. Beume, B. Naujoks and M. Emmerich, "SMS-EMOA: Multiobjective
    selection based on dominated hypervolume", European Journal of
    Operational Research 181(3), pp. 1653-1669, 2007.

Defaults (``MOPSOSettings()``), chosen with benchmarks/bench_mopso.py on
ZDT1-3 and DTLZ2 at 5 000 and 25 000 evaluations against pymoo's NSGA-II:
OMOPSO's coefficients and turbulence, plus hypervolume-contribution archive
truncation for two objectives (nearest-neighbour for three), turbulence at
the leader, absorbing walls and a swarm of 25 (1000 iterations for 25 000
evaluations). At 25 000 evaluations and over seeds 0-9, published OMOPSO
(crowding truncation, reversing walls, 100 particles) reached 0.957 of
NSGA-II's median hypervolume on DTLZ2 and 0.998 on ZDT3; the defaults reach
1.019 and 1.002 (ZDT1 1.003, ZDT2 1.004; with nearest-neighbour truncation
for two objectives too, ZDT3 was 1.000, a hair below); the full table is in
the benchmark's docstring.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Iterable, Optional

import numpy as np

from . import base as strategy
from .front import _truncate, _truncate_hypervolume, _truncate_nearest, crowding_distance, non_dominated

__all__ = [
    'DIRECTIONS',
    'MOPSOSettings',
    'MUTATIONS',
    'TRUNCATIONS',
    'MultiObjectiveSwarm',
]

DIRECTIONS = ('maximise', 'minimise')
MUTATIONS = ('omopso', 'polynomial', 'none')
TRUNCATIONS = ('crowding', 'nearest', 'hypervolume')
#: The anchors' flight, ucika_optimiser.strategies.pso's defaults (the paper's PSO): inertia falling
#: linearly from 0.9 to 0.4 over the run, c1 = c2 = 1.49, speed clamped to 20% of the range.
ANCHOR_INERTIA = (0.9, 0.4)
ANCHOR_ACCELERATION = 1.49
ANCHOR_VELOCITY_CLAMP = 0.2


@dataclass(frozen=True)
class MOPSOSettings:
    """Parameters of the multi-objective swarm; validated on construction.

    Defaults: OMOPSO's coefficients as implemented in jMetal [6] (archive of
    100, ``W ~ U(0.1, 0.5)``, ``C1, C2 ~ U(1.5, 2.0)``, uniform and non-uniform
    turbulence with 0.5 and probability 1/d), with the changes described in
    the module docstring (25 particles, hypervolume-contribution truncation,
    nearest-neighbour for three or more objectives, turbulence at the leader,
    absorbing walls), for 1000 iterations (25 000 evaluations). ``MOPSOSettings.omopso()`` is the published configuration.

    Attributes:
        n_particles: swarm size n.
        n_iterations: tell() calls; the run costs n_particles * n_iterations evaluations.
        archive_size: the most non-dominated solutions kept.
        directions: "maximise" or "minimise" per objective; its length is M (>= 2).
        inertia, cognitive, social: (low, high) ranges of W, C1, C2, drawn
            uniformly per particle and iteration (equal ends give a constant).
        constriction: multiply the velocity by Clerc and Kennedy's factor (SMPSO).
        velocity_clamp: largest speed per dimension as a fraction of the
            range, or None (no clamp; SMPSO uses 0.5).
        mutation: one of MUTATIONS.
        mutation_probability: per variable, None for 1/d.
        uniform_perturbation: width of the uniform mutation step, as a
            fraction of the range.
        non_uniform_exponent: the exponent b of non-uniform mutation.
        mutation_distribution_index: of polynomial mutation.
        polynomial_period: polynomial mutation hits particles i % period == 0.
        turbulence_at_leader: the non-uniform (or polynomial) group mutates
            a copy of its leader instead of flying (off in OMOPSO).
        archive_truncation: one of TRUNCATIONS ("crowding" in OMOPSO;
            "hypervolume" acts as "nearest" for three or more objectives).
        wall_velocity_factor: multiplies a velocity component whose
            coordinate hit a wall, in [-1, 1] (-1 in jMetal's OMOPSO).
        epsilon: None, or the epsilon of epsilon-dominance for archive
            admission, in objective units, a number or one per objective (>= 0).
        anchor_share: the share of the particles that anchor the objectives,
            ``floor(anchor_share * n) // M`` per objective, the last ones (see
            "Anchors" in the module docstring); 0 (the default, OMOPSO) for none.
        init_attempts: re-draws of a random initial position that breaks the
            constraint (the least violating draw is kept); 0 (the default,
            OMOPSO) keeps the first draw.
        backtracking: halvings of a step from a feasible position onto one that
            breaks the constraint (see "Backtracking" in the module docstring);
            0 (the default, OMOPSO) for none.
        anchor_refinement: last iterations in which the anchors sample around
            their leader instead of flying (see "End refinement"); 0 (the
            default, OMOPSO) for none.
        refinement_step: standard deviation of a refinement step, as a
            fraction of the variable's range (> 0).
        refinement_probability: chance that a variable takes a refinement
            step, in (0, 1] (at least one does).
        seed: of the PCG64 generator.
    """

    n_particles: int = 25
    n_iterations: int = 1000
    archive_size: int = 100
    directions: tuple = ('minimise', 'minimise')
    inertia: tuple = (0.1, 0.5)
    cognitive: tuple = (1.5, 2.0)
    social: tuple = (1.5, 2.0)
    constriction: bool = False
    velocity_clamp: Optional[float] = None
    mutation: str = 'omopso'
    mutation_probability: Optional[float] = None
    uniform_perturbation: float = 0.5
    non_uniform_exponent: float = 0.5
    mutation_distribution_index: float = 20.0
    polynomial_period: int = 6
    turbulence_at_leader: bool = True
    archive_truncation: str = 'hypervolume'
    wall_velocity_factor: float = 0.0
    epsilon: Optional[float | tuple] = None
    anchor_share: float = 0.0
    init_attempts: int = 0
    backtracking: int = 0
    anchor_refinement: int = 0
    refinement_step: float = 0.1
    refinement_probability: float = 0.5
    seed: int = 0

    def __post_init__(self):
        def fail(field, why):
            raise ValueError(f'MOPSOSettings.{field} = {getattr(self, field)!r}: {why}')

        for field in ('n_particles', 'n_iterations', 'archive_size', 'polynomial_period'):
            if not strategy.is_int(getattr(self, field)) or getattr(self, field) < 1:
                fail(field, 'must be an integer >= 1')
        for field in ('init_attempts', 'backtracking', 'anchor_refinement'):
            if not strategy.is_int(getattr(self, field)) or getattr(self, field) < 0:
                fail(field, 'must be an integer >= 0')
        if not strategy.is_real(self.refinement_step) or not math.isfinite(self.refinement_step) \
                or self.refinement_step <= 0:
            fail('refinement_step', 'must be a finite number > 0')
        if not strategy.is_real(self.refinement_probability) \
                or not 0.0 < self.refinement_probability <= 1.0:
            fail('refinement_probability', 'must be a number in (0, 1]')
        if not strategy.is_real(self.anchor_share) or not 0.0 <= self.anchor_share <= 1.0:
            fail('anchor_share', 'must be a number in [0, 1]')
        if not strategy.is_int(self.seed) or self.seed < 0:
            fail('seed', 'must be a non-negative integer')
        try:
            directions = tuple(self.directions)
        except TypeError:
            fail('directions', 'must be a sequence of "maximise"/"minimise"')
        if len(directions) < 2 or any(not isinstance(d, str) or d not in DIRECTIONS
                                      for d in directions):
            fail('directions', f'needs two or more entries, each one of {DIRECTIONS}')
        object.__setattr__(self, 'directions', directions)
        for field in ('inertia', 'cognitive', 'social'):
            value = getattr(self, field)
            try:
                low, high = value
            except (TypeError, ValueError):
                fail(field, 'must be a (low, high) pair')
            if not all(strategy.is_real(v) and math.isfinite(v) and v >= 0 for v in (low, high)) \
                    or low > high:
                fail(field, 'must be finite numbers 0 <= low <= high')
            object.__setattr__(self, field, (float(low), float(high)))
        if self.cognitive[1] + self.social[1] <= 0:
            fail('social', 'cognitive + social must be > 0 (no attraction at all)')
        for field in ('constriction', 'turbulence_at_leader'):
            if not isinstance(getattr(self, field), bool):
                fail(field, 'must be a bool')
        if self.velocity_clamp is not None and not (
                strategy.is_real(self.velocity_clamp) and math.isfinite(self.velocity_clamp)
                and self.velocity_clamp > 0):
            fail('velocity_clamp', 'must be None or a finite number > 0')
        value = self.wall_velocity_factor
        if not strategy.is_real(value) or not -1.0 <= value <= 1.0:
            fail('wall_velocity_factor', 'must be a number in [-1, 1]')
        if not isinstance(self.archive_truncation, str) \
                or self.archive_truncation not in TRUNCATIONS:
            fail('archive_truncation', f'must be one of {TRUNCATIONS}')
        if not isinstance(self.mutation, str) or self.mutation not in MUTATIONS:
            fail('mutation', f'must be one of {MUTATIONS}')
        p = self.mutation_probability
        if p is not None and not (strategy.is_real(p) and 0 <= p <= 1):
            fail('mutation_probability', 'must be None or a number in [0, 1]')
        for field in ('uniform_perturbation', 'non_uniform_exponent',
                      'mutation_distribution_index'):
            value = getattr(self, field)
            if not strategy.is_real(value) or not math.isfinite(value) or value < 0:
                fail(field, 'must be a finite number >= 0')
        if self.epsilon is not None:
            values = self.epsilon if isinstance(self.epsilon, (tuple, list)) else [self.epsilon]
            if len(values) not in (1, len(directions)) or not all(
                    strategy.is_real(e) and math.isfinite(e) and e >= 0 for e in values):
                fail('epsilon', f'must be None, a number >= 0 or {len(directions)} of them')
            object.__setattr__(self, 'epsilon', tuple(float(e) for e in values)
                               if len(values) > 1 else float(values[0]))

    @classmethod
    def omopso(cls, **changes) -> 'MOPSOSettings':
        """OMOPSO as published [1] and implemented in jMetal [6]: 100 particles for
        250 iterations, crowding truncation, reversing walls, turbulence where
        the particles flew; ``changes`` override fields."""
        published = dict(n_particles=100, n_iterations=250, archive_truncation='crowding',
                         wall_velocity_factor=-1.0, turbulence_at_leader=False)
        published.update(changes)
        return cls(**published)

    @property
    def n_objectives(self) -> int:
        return len(self.directions)

    @property
    def anchors(self) -> int:
        """Anchors per objective."""
        return int(self.anchor_share * self.n_particles + 1e-9) // self.n_objectives

    def replace(self, **changes) -> 'MOPSOSettings':
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


class MultiObjectiveSwarm:
    """Ask/tell OMOPSO: ``ask()`` positions, evaluate all objectives, ``tell()`` them.

    Args:
        lower, upper: bounds of the search box, shape (d,), design units.
        settings: MOPSOSettings.
        constraint: optional callable, positions (n, d) -> violation (n,);
            0 feasible, > 0 how infeasible (negative taken as 0, NaN as
            infinitely infeasible). Must be deterministic for replays.
        initial_positions: optional (k, d), k <= n_particles: starting
            positions of the first k particles (clipped onto the bounds); the
            full random matrix is drawn all the same.

    Typical use::

        swarm = MultiObjectiveSwarm(lower, upper, MOPSOSettings(directions=('minimise',) * 2))
        while not swarm.done:
            x = swarm.ask()              # (n, d)
            swarm.tell(evaluate(x))      # (n, M)
        swarm.archive_positions, swarm.archive_objectives
    """

    def __init__(self, lower, upper, settings: Optional[MOPSOSettings] = None,
                 constraint: Optional[strategy.Constraint] = None, initial_positions=None):
        if settings is None:
            settings = MOPSOSettings()
        if not isinstance(settings, MOPSOSettings):
            raise TypeError(f'settings must be a MOPSOSettings, got {type(settings).__name__}')
        if constraint is not None and not callable(constraint):
            raise TypeError('constraint must be callable (positions (n, d) -> violation (n,))')
        self._settings = settings
        self._constraint = constraint
        self._lower, self._upper = strategy.validated_bounds(lower, upper)
        self._range = self._upper - self._lower
        n, d, m = settings.n_particles, self._lower.size, settings.n_objectives
        self._sign = np.array([-1.0 if s == 'maximise' else 1.0 for s in settings.directions])
        self._mutation_probability = (1.0 / d if settings.mutation_probability is None
                                      else float(settings.mutation_probability))
        self._vmax = (None if settings.velocity_clamp is None
                      else settings.velocity_clamp * self._range)
        self._epsilon = (np.zeros(m) if settings.epsilon is None
                         else np.broadcast_to(np.asarray(settings.epsilon, dtype=float), (m,)))
        self._rng = np.random.Generator(np.random.PCG64(settings.seed))

        self._x = self._lower + self._rng.random((n, d)) * self._range
        given = strategy.validated_initial_positions(initial_positions, self._lower, self._upper, n)
        self._x[:given.shape[0]] = given
        if self._constraint is not None and settings.init_attempts:
            self._x = strategy.redraw_infeasible(self._x, self._violations, given.shape[0],
                                             settings.init_attempts, self._rng, self._lower,
                                             self._range)
        self._v = np.zeros((n, d))
        # objective each particle anchors, -1 for the rest
        self._anchor_objective = np.full(n, -1)
        first_anchor = n - settings.anchors * m
        self._anchor_objective[first_anchor:] = np.arange(n - first_anchor) % m
        if settings.anchors:
            # as ucika_optimiser.strategies.pso starts its particles: a swarm at rest collapses onto its leader
            start = (2.0 * self._rng.random((n, d)) - 1.0) * ANCHOR_VELOCITY_CLAMP * self._range
            anchored = self._anchor_objective >= 0
            self._v[anchored] = start[anchored]

        self._pbest_x = self._x.copy()
        self._pbest_score = np.full((n, m), np.nan)  # sign * objectives (minimised)
        self._pbest_violation = np.zeros(n)
        self._pbest_class = np.full(n, strategy.FAILED, dtype=np.int8)
        self._archive_x = np.empty((0, d))
        self._archive_score = np.empty((0, m))
        self._archive_crowding = np.empty(0)
        self._leaders = np.full(n, -1)
        self._iteration = 0
        self._last: Optional[dict] = None

    def _violations(self, x: np.ndarray) -> np.ndarray:
        return strategy.violations(self._constraint, x)

    # -------------------------------------------------------------- interface

    @property
    def settings(self) -> MOPSOSettings:
        return self._settings

    @property
    def dim(self) -> int:
        return int(self._lower.size)

    @property
    def iteration(self) -> int:
        """Completed tell() calls."""
        return self._iteration

    @property
    def n_evaluations(self) -> int:
        return self._iteration * self._settings.n_particles

    @property
    def done(self) -> bool:
        return self._iteration >= self._settings.n_iterations

    @property
    def velocities(self) -> np.ndarray:
        """Current velocities, shape (n, d), design units per iteration."""
        return self._v.copy()

    @property
    def archive_positions(self) -> np.ndarray:
        """Positions of the archived non-dominated feasible solutions, shape (a, d)."""
        return self._archive_x.copy()

    @property
    def archive_objectives(self) -> np.ndarray:
        """Their objectives in the caller's sense, shape (a, M)."""
        return self._archive_score * self._sign

    @property
    def archive_crowding(self) -> np.ndarray:
        """Crowding distance of each archive member, shape (a,) (+inf at the extremes)."""
        return self._archive_crowding.copy()

    @property
    def personal_best_positions(self) -> np.ndarray:
        """Shape (n, d)."""
        return self._pbest_x.copy()

    @property
    def personal_best_objectives(self) -> np.ndarray:
        """Objectives at the personal bests in the caller's sense, shape (n, M); NaN rows
        while a particle has no valid evaluation."""
        return self._pbest_score * self._sign

    @property
    def personal_best_violations(self) -> np.ndarray:
        """Shape (n,)."""
        return self._pbest_violation.copy()

    def ask(self) -> np.ndarray:
        """Positions to evaluate next, a copy of shape (n, d), inside the bounds."""
        if self.done:
            raise RuntimeError(f'the swarm is done ({self._iteration} of '
                               f'{self._settings.n_iterations} iterations told)')
        return self._x.copy()

    def tell(self, objectives) -> None:
        """Report the objectives of the positions of the last ``ask()``.

        Args:
            objectives: array-like of shape (n, M) in the caller's units and
                sense; a row with NaN or +-inf marks a failed evaluation.
        """
        if self.done:
            raise RuntimeError(f'tell() after the last iteration ({self._settings.n_iterations})')
        n, m = self._settings.n_particles, self._settings.n_objectives
        try:
            f = np.array(objectives, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f'tell() objectives must be numbers: {exc}') from None
        if f.shape != (n, m):
            raise ValueError(f'tell() expects objectives of shape ({n}, {m}) (particles, '
                             f'objectives), got shape {f.shape}')
        x = self._x
        violation = self._violations(x)
        finite = np.all(np.isfinite(f), axis=1)
        cls = np.where(violation > 0, strategy.INFEASIBLE,
                       np.where(finite, strategy.FEASIBLE, strategy.FAILED)).astype(np.int8)
        score = np.where(finite[:, None], f * self._sign, np.nan)

        self._update_archive(x[cls == strategy.FEASIBLE], score[cls == strategy.FEASIBLE])
        # OMOPSO: the new position replaces the personal best unless dominated by it.
        keep = self._dominates(self._pbest_class, self._pbest_violation, self._pbest_score,
                               cls, violation, score)
        anchored = self._anchor_objective >= 0
        if anchored.any():  # an anchor keeps the better one in its own objective
            j = self._anchor_objective[anchored]
            rows = np.flatnonzero(anchored)
            keep[anchored] = self._dominates(
                self._pbest_class[anchored], self._pbest_violation[anchored],
                self._pbest_score[rows, j][:, None], cls[anchored], violation[anchored],
                score[rows, j][:, None])
        replace = ~keep
        self._pbest_x[replace] = x[replace]
        self._pbest_score[replace] = score[replace]
        self._pbest_violation[replace] = violation[replace]
        self._pbest_class[replace] = cls[replace]

        self._iteration += 1
        self._last = {
            'iteration': self._iteration,
            'n_evaluations': self.n_evaluations,
            'positions': x.copy(),
            'objectives': f.copy(),
            'violations': violation.copy(),
        }
        if not self.done:
            self._move()

    def close(self) -> None:
        """The run loops' interface: a swarm has no threads to end."""

    def report(self) -> dict:
        """The run loops' interface: a swarm reports nothing beyond its archive."""
        return {}

    def snapshot(self) -> dict:
        """The swarm after the last ``tell()``, as numpy arrays and Python numbers.

        Keys: iteration, n_evaluations, positions (n, d) evaluated, objectives
        (n, M) told, violations (n,), personal_best_positions (n, d),
        personal_best_objectives (n, M), personal_best_violations (n,),
        archive_positions (a, d), archive_objectives (a, M),
        archive_crowding (a,), and for the next step: leaders (n,) (archive
        index each particle flew towards, -1 for the best personal best while
        the archive was empty; None when done), next_positions ((n, d), None
        when done), velocities (n, d).
        """
        if self._last is None:
            raise RuntimeError('snapshot() describes the swarm after a tell(); none yet')
        state = {key: (value.copy() if isinstance(value, np.ndarray) else value)
                 for key, value in self._last.items()}
        state.update({
            'personal_best_positions': self.personal_best_positions,
            'personal_best_objectives': self.personal_best_objectives,
            'personal_best_violations': self.personal_best_violations,
            'archive_positions': self.archive_positions,
            'archive_objectives': self.archive_objectives,
            'archive_crowding': self.archive_crowding,
            'leaders': None if self.done else self._leaders.copy(),
            'next_positions': None if self.done else self._x.copy(),
            'velocities': self._v.copy(),
        })
        return state

    @classmethod
    def replay(cls, lower, upper, settings: MOPSOSettings, objectives_sequence: Iterable,
               constraint: Optional[strategy.Constraint] = None,
               positions_sequence: Optional[Iterable] = None,
               initial_positions=None) -> 'MultiObjectiveSwarm':
        """Re-create a swarm and tell it recorded objectives, e.g. to resume a killed run.

        Args:
            objectives_sequence: one (n, M) array per recorded tell().
            positions_sequence: optionally the recorded positions of each ask(),
                checked bit-for-bit; a mismatch raises ValueError naming the iteration.
            initial_positions: those the recorded swarm was created with.
        Returns:
            The swarm in the state it had after the last recorded tell().
        """
        swarm = cls(lower, upper, settings, constraint, initial_positions)
        expected = None if positions_sequence is None else iter(positions_sequence)
        for k, objectives in enumerate(objectives_sequence):
            strategy.check_replayed_positions(expected, swarm.ask(), k)
            swarm.tell(objectives)
        return swarm

    # --------------------------------------------------------------- dynamics

    @staticmethod
    def _dominates(cls_a, viol_a, score_a, cls_b, viol_b, score_b) -> np.ndarray:
        """Deb's constrained dominance of a over b, row by row, shape (n,)."""
        both_feasible = (cls_a == strategy.FEASIBLE) & (cls_b == strategy.FEASIBLE)
        with np.errstate(invalid='ignore'):
            pareto = (np.all(score_a <= score_b, axis=1) & np.any(score_a < score_b, axis=1))
        return ((cls_a < cls_b)
                | ((cls_a == strategy.INFEASIBLE) & (cls_b == strategy.INFEASIBLE)
                   & (viol_a < viol_b))
                | (both_feasible & pareto))

    def _update_archive(self, x: np.ndarray, score: np.ndarray) -> None:
        """Admit the non-dominated new feasible solutions, then truncate by crowding."""
        if x.shape[0] == 0:
            return
        fresh = non_dominated(score)  # among the newcomers (first of duplicates)
        x, score = x[fresh], score[fresh]
        archive_x, archive_score = self._archive_x, self._archive_score
        if archive_score.shape[0]:
            # refused when an archive member (epsilon-)weakly dominates the newcomer
            covered = np.all(archive_score[:, None, :] - self._epsilon
                             <= score[None, :, :], axis=2)
            admitted = ~np.any(covered, axis=0)
            x, score = x[admitted], score[admitted]
            if x.shape[0] == 0:
                return
            beaten = np.any(np.all(score[:, None, :] <= archive_score[None, :, :], axis=2)
                            & np.any(score[:, None, :] < archive_score[None, :, :], axis=2),
                            axis=0)
            archive_x, archive_score = archive_x[~beaten], archive_score[~beaten]
        pool_x = np.concatenate([archive_x, x])
        pool_score = np.concatenate([archive_score, score])
        truncation = self._settings.archive_truncation
        if truncation == 'crowding':
            kept = _truncate(pool_score, self._settings.archive_size)
        elif truncation == 'hypervolume' and pool_score.shape[1] == 2:
            kept = _truncate_hypervolume(pool_score, self._settings.archive_size)
        else:
            kept = _truncate_nearest(pool_score, self._settings.archive_size)
        self._archive_x, self._archive_score = pool_x[kept], pool_score[kept]
        self._archive_crowding = crowding_distance(self._archive_score)

    def _select_leaders(self, draws: np.ndarray) -> np.ndarray:
        """Archive index per particle by binary tournament on crowding; draws (n, 2) in [0, 1)."""
        size = self._archive_score.shape[0]
        if size == 0:
            return np.full(draws.shape[0], -1)
        pair = np.minimum((draws * size).astype(np.int64), size - 1)
        a, b = pair[:, 0], pair[:, 1]
        crowd = self._archive_crowding
        leaders = np.where(crowd[b] > crowd[a], b, a)
        anchored = self._anchor_objective >= 0
        # an anchor follows the archive's best member in its objective
        best = np.argmin(self._archive_score, axis=0)
        leaders[anchored] = best[self._anchor_objective[anchored]]
        return leaders

    def _move(self) -> None:
        s, x, v = self._settings, self._x, self._v
        n, d = x.shape
        coefficients = self._rng.random((n, 5))
        tournament = self._rng.random((n, 2))
        # the mutation's three (n, d) draws; an anchor never mutates, so its rows of the last
        # two serve as its per-dimension r1, r2
        if s.mutation != 'none':
            draws = [self._rng.random((n, d)) for _ in range(3)]
        elif s.anchors:
            draws = [None] + [self._rng.random((n, d)) for _ in range(2)]
        else:
            draws = None
        v_old = v

        def spread(pair, u):
            return pair[0] + (pair[1] - pair[0]) * u

        w = spread(s.inertia, coefficients[:, 0])[:, None]
        c1 = spread(s.cognitive, coefficients[:, 1])[:, None]
        c2 = spread(s.social, coefficients[:, 2])[:, None]
        r1, r2 = coefficients[:, 3:4], coefficients[:, 4:5]

        self._leaders = self._select_leaders(tournament)
        if self._archive_score.shape[0]:
            guide = self._archive_x[self._leaders]
        else:  # no feasible solution yet: the best personal best by (class, violation)
            best = int(np.lexsort((self._pbest_violation, self._pbest_class))[0])
            guide = np.broadcast_to(self._pbest_x[best], (n, d))
        v = strategy.flight_velocity(x, v, self._pbest_x, guide, w, c1, r1, c2, r2)
        if s.constriction:
            phi = c1 + c2
            with np.errstate(invalid='ignore'):
                chi = np.where(phi > 4.0,
                               2.0 / np.abs(2.0 - phi - np.sqrt(np.maximum(phi * phi - 4.0 * phi,
                                                                           0.0))),
                               1.0)
            v = chi * v
        if self._vmax is not None:
            v = np.clip(v, -self._vmax, self._vmax)
        anchored = (self._anchor_objective >= 0)[:, None]
        if s.anchors:
            v = np.where(anchored, self._anchor_velocity(x, v_old, guide, draws[1], draws[2]), v)
        x = x + v
        out = (x < self._lower) | (x > self._upper)
        x = np.clip(x, self._lower, self._upper)
        v = np.where(out, s.wall_velocity_factor * v, v)
        if s.mutation != 'none' and s.turbulence_at_leader:
            restart = self._restart_group(n)[:, None]
            x = np.where(restart, guide, x)
            v = np.where(restart, 0.0, v)
        if s.mutation != 'none':
            x = self._mutate(x, *draws)
        refine = np.zeros(n, dtype=bool)
        if s.anchors and self._iteration >= s.n_iterations - s.anchor_refinement \
                and self._archive_score.shape[0]:
            refine = self._anchor_objective >= 0
            x = np.where(refine[:, None], self._refined(guide, draws), x)
            v = np.where(refine[:, None], 0.0, v)  # a refining anchor samples, it does not fly
        if s.backtracking and self._constraint is not None:
            start = self._x
            if s.mutation != 'none' and s.turbulence_at_leader:
                start = np.where(restart, guide, start)
            start = np.where(refine[:, None], guide, start)
            x = self._backtrack(start, x)
        self._x, self._v = x, v

    def _backtrack(self, start: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Halve the step from a feasible start (n, d) to a new position x (n, d) that breaks
        the constraint, up to ``backtracking`` times; shape (n, d).

        The constraint is known before evaluating, so a position that breaks it would spend an
        evaluation to learn nothing about the objectives."""
        feasible_start = self._violations(start) == 0
        for _ in range(self._settings.backtracking):
            back = feasible_start & (self._violations(x) > 0)
            if not back.any():
                break
            x = np.where(back[:, None], start + 0.5 * (x - start), x)
        return x

    def _refined(self, guide, draws) -> np.ndarray:
        """Samples around the leaders guide (n, d) (see "Anchors"), shape (n, d): a normal step
        of refinement_step times the range on each variable with probability
        refinement_probability (at least one, the smallest draw's), turned back where it leaves
        the box, from the mutation's draws (an anchor's rows are free: it neither mutates nor,
        while refining, flies)."""
        s = self._settings
        hit_draw = draws[0] if draws[0] is not None else np.zeros_like(draws[1])
        hit = hit_draw < s.refinement_probability
        idle = ~hit.any(axis=1)
        hit[idle, np.argmin(hit_draw[idle], axis=1)] = True
        z = np.sqrt(-2.0 * np.log1p(-draws[1])) * np.cos(2.0 * np.pi * draws[2])
        step = np.where(hit, s.refinement_step * self._range * z, 0.0)
        x = guide + step
        # a step out of the box turns back: clipped onto the wall the leader sits on, it would
        # spend an evaluation on the leader again
        x = np.where((x < self._lower) | (x > self._upper), guide - step, x)
        return np.clip(x, self._lower, self._upper)

    def _anchor_velocity(self, x, v, guide, r1, r2) -> np.ndarray:
        """The single-objective flight of ucika_optimiser.strategies.pso's defaults (see "Anchors"), shape (n, d)."""
        start, end = ANCHOR_INERTIA
        updates = self._settings.n_iterations - 1  # this move follows tell number self._iteration
        w = start if updates <= 1 else start + (end - start) * (self._iteration - 1) / (updates - 1)
        v = strategy.flight_velocity(x, v, self._pbest_x, guide, w, ANCHOR_ACCELERATION, r1,
                                 ANCHOR_ACCELERATION, r2)
        vmax = ANCHOR_VELOCITY_CLAMP * self._range
        return np.clip(v, -vmax, vmax)

    def _restart_group(self, n: int) -> np.ndarray:
        """Particles that turbulence_at_leader moves onto their leader, shape (n,) bool:
        the non-uniform third for "omopso", the polynomial group otherwise."""
        if self._settings.mutation == 'omopso':
            return (np.arange(n) % 3 == 1) & (self._anchor_objective < 0)
        return self._mutation_group(n)

    def _mutation_group(self, n: int) -> np.ndarray:
        """Particles subject to turbulence, shape (n,) bool."""
        index = np.arange(n)
        free = self._anchor_objective < 0  # anchors only fly
        if self._settings.mutation == 'omopso':
            return (index % 3 != 2) & free
        if self._settings.mutation == 'polynomial':
            return (index % self._settings.polynomial_period == 0) & free
        return np.zeros(n, dtype=bool)

    def _mutate(self, x: np.ndarray, draw: np.ndarray, u: np.ndarray,
                side: np.ndarray) -> np.ndarray:
        """Turbulence of positions x (n, d), from three (n, d) uniform draws."""
        s = self._settings
        n, d = x.shape
        hit = draw < self._mutation_probability
        index = np.arange(n)[:, None]
        lo, hi, span = self._lower, self._upper, self._range
        if s.mutation == 'omopso':
            uniform = x + (u - 0.5) * s.uniform_perturbation * span
            progress = min(self._iteration / s.n_iterations, 1.0)
            exponent = (1.0 - progress) ** s.non_uniform_exponent
            step = 1.0 - u ** exponent  # fraction of the way to the wall
            # a step into the wall a variable sits on would change nothing
            up = np.where(x <= lo, True, np.where(x >= hi, False, side <= 0.5))
            non_uniform = np.where(up, x + step * (hi - x), x - step * (x - lo))
            mutated = np.where(index % 3 == 0, uniform, non_uniform)
        else:  # polynomial, Deb's bounded form
            eta = s.mutation_distribution_index
            d1, d2 = (x - lo) / span, (hi - x) / span
            power = 1.0 / (eta + 1.0)
            low_side = u < 0.5
            xy = np.where(low_side, 1.0 - d1, 1.0 - d2)
            val = np.where(low_side, 2.0 * u + (1.0 - 2.0 * u) * xy ** (eta + 1.0),
                           2.0 * (1.0 - u) + 2.0 * (u - 0.5) * xy ** (eta + 1.0))
            deltaq = np.where(low_side, val ** power - 1.0, 1.0 - val ** power)
            mutated = x + deltaq * span
        hit &= self._mutation_group(n)[:, None]
        if s.turbulence_at_leader:
            # a restarted particle that mutated nothing would re-evaluate its leader
            idle = self._restart_group(n) & ~hit.any(axis=1)
            hit[idle, np.argmin(draw[idle], axis=1)] = True
        return np.clip(np.where(hit, mutated, x), lo, hi)
