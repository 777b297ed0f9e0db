"""CMA-ES (the ``cma`` package, ask/tell) behind the swarm interface the run loop uses.

The run loop (:func:`ucika_optimiser.run.run_optimisation`) asks for a
population, evaluates it and tells the values; :class:`CMAESStrategy` has the
ask/tell, best-so-far and snapshot of :class:`ucika_optimiser.strategies.pso.ParticleSwarm`,
so the same loop, bags and resume serve both.

CMA-ES searches the box scaled to [0, 1] per variable (its step size is one
number, so the variables need comparable ranges), starting at the centre
with step size 0.3, the bounds enforced by ``cma``'s bound transformation.
CMA-ES uses only the ranking of a population, so constraints and failures
enter as Deb's rules ranked within the population: feasible designs by
objective, then infeasible ones by violation, then failed evaluations; the
rank is what ``cma`` is told. The population size is ``n_particles``, the
generations ``n_iterations``; ``cma``'s own stopping rules are ignored so the
budget is exact. ``cma`` draws its samples from the strategy's own
``numpy.random.RandomState(seed + 1)`` (the stream ``cma``'s own ``seed`` option
would give, without seeding numpy's global generator), so the same seed and
values reproduce a run bit for bit, two strategies alive at once do not
change each other's draws, and a killed run
resumes by replaying the recorded episodes like a swarm.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .pso import PSOSettings
from .base import BestSoFar, Constraint, deb_keys, validated_bounds, violations

#: Step size at the start, in the box scaled to [0, 1].
INITIAL_SIGMA = 0.3


def check_settings(settings) -> PSOSettings:
    """The settings of a CMA-ES run: a PSOSettings whose fields CMA-ES honours; ValueError names the field.

    PSOSettings has validated every field; CMA-ES also needs a population of at least
    two, and runs whole generations to ``n_iterations``, so the evaluation cap and the
    stagnation rule of the swarm are refused rather than ignored.
    """
    if not isinstance(settings, PSOSettings):
        raise TypeError(f'settings must be a PSOSettings, got {type(settings).__name__}')
    if settings.n_particles < 2:
        raise ValueError(f'PSOSettings.n_particles = {settings.n_particles!r}: CMA-ES needs a population of at least 2')
    for field in ('max_evaluations', 'stagnation_iterations'):
        if getattr(settings, field) is not None:
            raise ValueError(f'PSOSettings.{field} = {getattr(settings, field)!r}: CMA-ES runs whole generations; must be None')
    return settings


class CMAESStrategy(BestSoFar):
    """Ask/tell CMA-ES with Deb's rules, maximising or minimising like ParticleSwarm (see the module docstring).

    lower, upper: the search box (d,), checked as ParticleSwarm checks it; settings: see
    :func:`check_settings`; constraint: as for ParticleSwarm.
    """

    def __init__(self, lower, upper, settings, constraint: Optional[Constraint] = None):
        import cma

        self._settings = check_settings(settings)
        if constraint is not None and not callable(constraint):
            raise TypeError('constraint must be callable (positions (n, d) -> violation (n,))')
        self._lower, self._upper = validated_bounds(lower, upper)
        self._span = self._upper - self._lower
        self._constraint = constraint
        self._start_best(settings.maximize)
        dim = self._lower.size
        # The shift by one keeps the draws of runs recorded when cma's seed option (where 0 means "from the
        # clock") was given seed + 1.
        self._random = np.random.RandomState(settings.seed + 1)
        options = {
            "popsize": settings.n_particles,
            "bounds": [0.0, 1.0],
            # cma's "seed" option seeds numpy's global generator; NaN leaves it alone and "randn" draws from our own.
            "seed": np.nan,
            "randn": self._standard_normal,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "CMA_diagonal": False,
        }
        self._es = cma.CMAEvolutionStrategy(np.full(dim, 0.5), INITIAL_SIGMA, options)
        self._asked = None
        self._last = None

    def _standard_normal(self, *shape) -> np.ndarray:
        return self._random.standard_normal(shape)

    @property
    def done(self) -> bool:
        return self._iteration >= self._settings.n_iterations

    def ask(self) -> np.ndarray:
        """A population (n_particles, d) inside the bounds, in design units."""
        if self.done:
            raise RuntimeError(f"CMA-ES is done ({self._iteration} of {self._settings.n_iterations} generations told)")
        if self._asked is None:
            self._asked = [np.asarray(x, dtype=float) for x in self._es.ask()]
        unit = np.clip(np.array(self._asked), 0.0, 1.0)
        return self._lower + unit * self._span

    def tell(self, values) -> None:
        """Values (n,) of the last ask(), in the caller's sense; NaN for a failed or ineligible one."""
        if self._asked is None:
            raise RuntimeError("tell() without ask()")
        positions = self.ask()
        values = np.asarray(values, dtype=float)
        if values.shape != (len(positions),):
            raise ValueError(f"tell() expects {len(positions)} values, got shape {values.shape}")
        violation = violations(self._constraint, positions)
        klass, metric = deb_keys(values, violation, self._sign)
        ranks = np.empty(len(positions))
        ranks[np.lexsort((metric, klass))] = np.arange(len(positions), dtype=float)
        self._es.tell(self._asked, ranks.tolist())
        self._asked = None
        self._offer_best(positions, values, klass, metric)
        self._count_tell(len(positions))
        self._last = {"positions": positions, "values": values.copy(), "violations": violation}

    def snapshot(self) -> dict:
        """:meth:`BestSoFar._population_snapshot` (CMA-ES has no personal bests) and the step size sigma."""
        return {**self._population_snapshot(), "sigma": float(self._es.sigma)}
