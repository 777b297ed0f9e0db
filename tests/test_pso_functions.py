"""Validation of the PSO core on standard benchmark functions (minimised), 10 and 30 dimensions.

Configuration (one for all functions), the inertia-weight gbest PSO of
Shi & Eberhart (1999, "Empirical study of particle swarm optimization",
Proc. CEC 1999): c1 = c2 = 2, inertia 0.9 -> 0.4 linearly over the run,
Vmax = Xmax (half the range, i.e. ``velocity_clamp = 0.5``), 20 particles,
1000 iterations (20 000 evaluations; their budget for 10 dimensions, and the
budget of the published 30-dimensional figures used below). Deviations, on
purpose: symmetric initialisation over the whole standard domain instead of
their asymmetric ranges, and positions kept in the box by reflection (they
only limited the speed; reflection keeps the speed of a particle that leaves,
so it perturbs an unconfined swarm least of our three rules).

Domains are the usual ones (e.g. Yao, Liu & Lin 1999, "Evolutionary
programming made faster", IEEE Trans. Evol. Comput. 3(2)): Sphere
[-100, 100]^d, Rosenbrock [-30, 30]^d, Rastrigin [-5.12, 5.12]^d, Ackley
[-32, 32]^d, Griewank [-600, 600]^d.

Published figures. The mean-best-fitness tables of Shi & Eberhart (1999),
Bratton & Kennedy (2007) and Trelea (2003) could not be retrieved with the
literature search available when this file was written, so none of their
numbers are used here (none are quoted from memory either). The one
published table found is

    Meissner M, Schmuker M, Schneider G (2006), "Optimized Particle Swarm
    Optimization (OPSO) and its application to artificial neural network
    training", BMC Bioinformatics 7:125, doi:10.1186/1471-2105-7-125,
    Table 4: "standard type PSO", 20 particles, 1,000 epochs, D = 30:
        Griewangk  mean 0.827  sd 0.361  median 0.914
        Rastrigin  mean 99.5   sd 27.0   median 98.2
        Rosenbrock mean 91.5   sd 47.2   median 85.1
        Sphere     mean 4.14   sd 6.56   median 1.89

Same population and iterations as ours, but the inertia schedule, Vmax and
domains of that "standard type PSO" could not be checked, so it is a
same-budget comparison only. Rosenbrock is not asserted against it: its
outcome depends on the box far more than the others (with this configuration
the 30-D mean moves by more than an order of magnitude between
[-2.048, 2.048]^30 and [-100, 100]^30), and the box used there is unknown.
No published figure at all was found for 10 dimensions or for Ackley; there
the derived bounds of ``DERIVED_BOUNDS`` are the reference.

Each configuration is run for ``SEEDS`` (10) seeds; the runs are shared by the
tests below (computed once per session, about 10 s in total).
"""

import functools
import math

import numpy as np
import pytest

from ucika_optimiser.strategies.pso import BOUNDARY_MODES, PSOSettings, minimize

pytestmark = pytest.mark.timeout(120)

SEEDS = tuple(range(10))
SE99 = PSOSettings(n_particles=20, n_iterations=1000, cognitive=2.0, social=2.0,
                   inertia_start=0.9, inertia_end=0.4, velocity_clamp=0.5,
                   boundary='reflect', maximize=False)
BUDGET = SE99.n_particles * SE99.n_iterations


def sphere(x):
    return np.sum(x ** 2, axis=1)


def rosenbrock(x):
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def rastrigin(x):
    return np.sum(x ** 2 - 10.0 * np.cos(2.0 * np.pi * x) + 10.0, axis=1)


def ackley(x):
    d = x.shape[1]
    return (-20.0 * np.exp(-0.2 * np.sqrt(np.sum(x ** 2, axis=1) / d))
            - np.exp(np.sum(np.cos(2.0 * np.pi * x), axis=1) / d) + 20.0 + math.e)


def griewank(x):
    i = np.sqrt(np.arange(1, x.shape[1] + 1))
    return np.sum(x ** 2, axis=1) / 4000.0 - np.prod(np.cos(x / i), axis=1) + 1.0


FUNCTIONS = {  # name: (function, half-width of the domain [-R, R]^d)
    'sphere': (sphere, 100.0),
    'rosenbrock': (rosenbrock, 30.0),
    'rastrigin': (rastrigin, 5.12),
    'ackley': (ackley, 32.0),
    'griewank': (griewank, 600.0),
}
CASES = [(name, d) for name in FUNCTIONS for d in (10, 30)]

# Meissner et al. (2006), BMC Bioinformatics 7:125, Table 4, "standard type PSO",
# 20 particles, 1000 epochs, D = 30: (mean, standard deviation) of the final error.
MEISSNER_2006_TABLE4 = {
    'sphere': (4.14, 6.56),
    'rastrigin': (99.5, 27.0),
    'griewank': (0.827, 0.361),
    # 'rosenbrock': (91.5, 47.2) -- not asserted, see the module docstring.
}


def derived_bound(name, d):
    """Upper bound on the mean best value; each follows from a lower bound f(x) >= g(x).

    * sphere: f = |x|^2, so f <= d (1e-3 R)^2 <=> rms distance to the optimum
      <= 0.1 % of the half-width R.
    * rosenbrock: f >= 100 sum (x_{i+1} - x_i^2)^2, so f <= 100 (d - 1) =>
      rms distance from the curved valley floor |x_{i+1} - x_i^2| <= 1 (the
      swarm is inside the valley; a random point scores ~1e7 per term).
    * rastrigin: 10 (1 - cos 2 pi x) >= 0 gives f >= |x|^2, so f <= 2 d =>
      rms distance to the optimum <= sqrt(2): within the central lattice cells
      (a random point scores 18.7 d on average).
    * ackley: f >= 20 (1 - exp(-0.2 r)) with r the rms distance (the cosine
      term is <= e), so f <= 20 (1 - exp(-0.2)) => r <= 1: inside the central
      funnel (a random point scores ~21).
    * griewank: f >= |x|^2 / 4000 (the product is <= 1), so f <= 0.25 =>
      |x| <= sqrt(1000) = 31.6, i.e. within 1/19 of the half-width 600 of the
      optimum in every direction (a random point scores ~1 + 30 d).
    """
    R = FUNCTIONS[name][1]
    return {
        'sphere': d * (1e-3 * R) ** 2,
        'rosenbrock': 100.0 * (d - 1),
        'rastrigin': 2.0 * d,
        'ackley': 20.0 * (1.0 - math.exp(-0.2)),
        'griewank': 0.25,
    }[name]


@functools.lru_cache(maxsize=None)
def pso_results(name, d, boundary='reflect', seeds=SEEDS):
    """Best values of the PSO runs, one per seed, shape (len(seeds),)."""
    function, R = FUNCTIONS[name]
    lower, upper = -R * np.ones(d), R * np.ones(d)
    settings = SE99.replace(boundary=boundary)
    return np.array([minimize(function, lower, upper, settings.replace(seed=s)).fun
                     for s in seeds])


@functools.lru_cache(maxsize=None)
def random_search_results(name, d, seeds=SEEDS):
    """Best of BUDGET uniform samples in the domain, one per seed."""
    function, R = FUNCTIONS[name]
    best = []
    for s in seeds:
        rng = np.random.default_rng(1000 + s)
        best.append(function(rng.uniform(-R, R, size=(BUDGET, d))).min())
    return np.array(best)


@pytest.mark.parametrize('name', sorted(MEISSNER_2006_TABLE4))
def test_not_worse_than_the_published_same_budget_pso(name):
    """Mean of our 10 runs <= published mean x (1 + 3 CV / sqrt(10)).

    The tolerance is three standard errors of a 10-run mean, if our runs had
    the spread (coefficient of variation CV = sd / mean) of the published ones:
    a 10-run mean of the published algorithm would exceed it with probability
    ~0.1 %. Sphere 2.50, Rastrigin 1.26, Griewank 1.41.
    """
    published_mean, published_sd = MEISSNER_2006_TABLE4[name]
    tolerance = 1.0 + 3.0 * (published_sd / published_mean) / math.sqrt(len(SEEDS))
    ours = pso_results(name, 30)
    assert np.all(np.isfinite(ours))
    assert ours.mean() <= tolerance * published_mean, (
        f'{name} 30-D: mean {ours.mean():.4g} over {len(SEEDS)} runs vs published '
        f'{published_mean} (tolerance x{tolerance:.2f})')


@pytest.mark.parametrize('name, d', CASES)
def test_mean_best_is_below_the_derived_bound(name, d):
    ours = pso_results(name, d)
    bound = derived_bound(name, d)
    assert ours.mean() <= bound, (f'{name} {d}-D: mean {ours.mean():.4g} (median '
                                  f'{np.median(ours):.4g}) above the derived bound {bound:.4g}')


@pytest.mark.parametrize('name, d', CASES)
def test_far_better_than_random_search_with_the_same_budget(name, d):
    """Mean PSO result below a quarter of the mean best of 20 000 uniform samples.

    The closest case is Rastrigin in 30-D (random search reaches ~340, the
    swarm ~40); on the others the swarm is orders of magnitude better.
    """
    ours, baseline = pso_results(name, d), random_search_results(name, d)
    assert ours.mean() < 0.25 * baseline.mean(), (
        f'{name} {d}-D: PSO {ours.mean():.4g} vs random search {baseline.mean():.4g}')


@pytest.mark.parametrize('boundary', BOUNDARY_MODES)
def test_every_boundary_rule_beats_random_search(boundary):
    """The wall rule changes the dynamics (absorbing walls cost momentum) but not the verdict."""
    seeds = SEEDS[:4]
    ours = pso_results('rastrigin', 30, boundary, seeds)
    baseline = random_search_results('rastrigin', 30, seeds)
    assert ours.mean() < 0.25 * baseline.mean()
