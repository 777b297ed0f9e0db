#!/usr/bin/env python3
"""PSO against CMA-ES on the design problem, at 200 and 2 000 episodes over 10 seeds.

Run: ``python benchmarks/bench_strategies.py`` (after ``source scripts/env.sh``).

Both strategies go through the run loop the optimiser node uses
(:func:`ucika_optimiser.run.run_optimisation` with ``strategy`` "pso" or
"cma"), with the in-process batch evaluator instead of ROS workers (the
values are the same, ``tests/test_optimiser_node.py``): the same bounds,
the same eligibility rules (an episode that does not count tells NaN), the
same Deb-rule constraints and the same budget. Each run's result is its
best eligible objective value; a run that found no eligible design counts
as the worst possible.

Budgets (``--budgets``, "particles x iterations"; CMA-ES's population is the
particle count): 5 x 40 = 200 episodes (the paper's) and 20 x 100 = 2 000.
Problems (``--problems``): ``paper`` (the paper's model and seven-parameter
box, ``eta_froude`` maximised) and ``physical`` (``RunSettings.physical()``,
the main job's problem: eight parameters with the gear ratio, cost of
transport minimised, speed floor 0.3 body lengths/s, amplitude limit).

Prints, per problem, budget and strategy: the median, the quartiles and the
worst of the best values over the seeds, how many runs found no eligible
design, how many seeds each strategy won, and the wall time.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.run import STRATEGIES, RunSettings, in_process_evaluator, run_optimisation

PROBLEMS = {
    "paper": lambda **changes: RunSettings(objective="eta_froude", **changes),
    "physical": lambda **changes: RunSettings.physical(**changes),
}
DEFAULT_BUDGETS = ("5x40", "20x100")


def parse_budget(text: str) -> tuple:
    particles, _, iterations = text.partition("x")
    try:
        budget = int(particles), int(iterations)
    except ValueError:
        raise argparse.ArgumentTypeError(f"budget {text!r} is invalid: write particles x iterations, e.g. 5x40") from None
    if min(budget) < 1:
        raise argparse.ArgumentTypeError(f"budget {text!r} is invalid: both numbers must be >= 1")
    return budget


def best_values(problem: str, strategy: str, particles: int, iterations: int, seeds) -> tuple:
    """Best eligible objective value of each seed's run (NaN: none found), and the wall time [s]."""
    values = []
    started = time.perf_counter()
    for seed in seeds:
        settings = PROBLEMS[problem](strategy=strategy, pso=PSOSettings(n_particles=particles, n_iterations=iterations, seed=seed))
        result = run_optimisation(settings, in_process_evaluator(settings))
        values.append(result.best_value if result.best_record is not None and math.isfinite(result.best_value) else math.nan)
    return np.array(values), time.perf_counter() - started


def summary(values: np.ndarray, maximise: bool) -> dict:
    """Median, quartiles and worst of per-seed best values (NaN: none found, the worst of all), in the objective's units."""
    sign = 1.0 if maximise else -1.0
    gains = np.where(np.isnan(values), -np.inf, sign * values)  # larger is better
    # linear interpolation between quartile neighbours, unless a run found nothing (then the nearer one)
    method = "linear" if np.all(np.isfinite(gains)) else "nearest"
    lower, median, upper = np.percentile(gains, [25, 50, 75], method=method)
    return {"median": sign * median, "worse_quartile": sign * lower, "better_quartile": sign * upper,
            "worst": sign * gains.min(), "none": int(np.count_nonzero(np.isnan(values)))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--problems", nargs="+", choices=sorted(PROBLEMS), default=["paper"])
    parser.add_argument("--budgets", nargs="+", type=parse_budget, default=[parse_budget(b) for b in DEFAULT_BUDGETS],
                        metavar="NxI", help="particles x iterations (default 5x40 20x100)")
    parser.add_argument("--seeds", type=int, default=10, help="how many seeds (default 10)")
    parser.add_argument("--first-seed", type=int, default=0, help="the first seed (default 0)")
    parser.add_argument("--all", action="store_true", help="print every seed's best value")
    args = parser.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for problem in args.problems:
        reference = PROBLEMS[problem]()
        maximise = reference.direction == "maximise"
        print(f"{problem} model, {reference.objective} {reference.direction}d, seeds {seeds.start}..{seeds.stop - 1}, "
              "in-process evaluator, the optimiser's eligibility rules")
        print(f"{'budget':>14s} {'strategy':>8s} {'median':>8s} {'quartiles (worse, better)':>26s} {'worst':>8s} "
              f"{'no eligible':>11s} {'seeds won':>9s} {'time':>7s}")
        for particles, iterations in args.budgets:
            rows = {strategy: best_values(problem, strategy, particles, iterations, seeds) for strategy in STRATEGIES}
            gains = {s: np.where(np.isnan(v), -np.inf, v if maximise else -v) for s, (v, _) in rows.items()}
            pso, cma = gains["pso"], gains["cma"]
            won = {"pso": int(np.count_nonzero(pso > cma)), "cma": int(np.count_nonzero(cma > pso))}
            for strategy, (values, wall) in rows.items():
                s = summary(values, maximise)
                budget = f"{particles}x{iterations}={particles * iterations}"
                quartiles = f"{s['worse_quartile']:.4f}, {s['better_quartile']:.4f}"
                print(f"{budget:>14s} {strategy:>8s} {s['median']:8.4f} "
                      f"{quartiles:>26s} {s['worst']:8.4f} "
                      f"{s['none']:11d} {won[strategy]:9d} {wall:6.1f}s", flush=True)
                if args.all:
                    print("    " + " ".join(f"{v:.4f}" for v in values))
    return 0


if __name__ == "__main__":
    sys.exit(main())
