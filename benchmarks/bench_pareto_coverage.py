#!/usr/bin/env python3
"""Does one multi-objective run's front cover the single-objective optima of the same total budget?

Run: ``python benchmarks/bench_pareto_coverage.py`` (after ``source scripts/env.sh``).

Per seed, on the physical model (``RunSettings.physical()``, speed against
cost of transport, the optimiser's eligibility rules, in-process evaluator):
one multi-objective run of ``pareto.DEFAULT_MOPSO`` (20 particles x 25
iterations = 500 episodes) against one single-objective PSO run per
objective with half the budget each (10 x 25 = 250 episodes, speed
maximised, cost of transport minimised; the same seed; ``--single`` sets
their shape, which must keep the total). An optimum is
covered when some front design is within 1% of it in both objectives, or
better (:func:`ucika_optimiser.pareto.covers`). Prints per seed and
optimum the shortfall (the smallest tolerance that would cover it; 0 when
the front reaches or dominates it) and the covered count over all seeds.

    python benchmarks/bench_pareto_coverage.py --seeds 5
    python benchmarks/bench_pareto_coverage.py --first-seed 5 --seeds 5 --set archive_size=30

Measured (optima covered within 1%; seeds 0-19 were used in choosing, 20-59 were not):

    DEFAULT_MOPSO                         seeds 0-9  10-19  20-59   all     mean shortfall 0-19 / 20-59
    with the end refinement (default)     14/20      12/20  44/80   70/120  0.059 / 0.095
    without (anchor_refinement=0)         13/20      10/20  42/80   65/120  0.093 / 0.102

  Single changes of the default, seeds 0-19, optima covered of 40 (the default: 26):
  anchor_refinement=5 with refinement_step=0.05 24, with 0.02 24; 8 with 0.05 21; 3 with 0.03
  and refinement_probability=0.15 22; 10 with 0.1 and 0.3 25; 12 with 0.15 and 0.3 26 (mean
  shortfall 0.070); 15 with 0.1 22; 10 with 0.2 24. Without the refinement: anchor_share=0 15,
  0.3 25, 0.7 21 (0.7 with the refinement 22); every particle an anchor for the first 10
  iterations 20, the first 15 18, the last 5 24; each anchor group led by its own best
  personal best (VEPSO) instead of the archive's best in its objective 14 (these last four
  were tried in code that was not kept, so --set has no field for them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, covers, run_pareto
from ucika_optimiser.pso import PSOSettings
from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation

OBJECTIVES = ("speed", "cost_of_transport")
TOLERANCE = 0.01


def single_objective_optimum(objective: str, seed: int, particles: int, iterations: int) -> list:
    """[mean speed, cost of transport] of the best design of a single-objective PSO run."""
    settings = RunSettings.physical(objective=objective, pso=PSOSettings(n_particles=particles, n_iterations=iterations, seed=seed))
    metrics = run_optimisation(settings, in_process_evaluator(settings)).best_record.metrics
    return [metrics["mean_speed"], metrics["cost_of_transport"]]


def shortfall(front: np.ndarray, point, directions) -> float:
    """The smallest relative tolerance at which the front covers the point (0: reached or beaten)."""
    signs = np.array([1.0 if d == "maximise" else -1.0 for d in directions])
    point = np.asarray(point, dtype=float)
    gap = (point * signs - front * signs) / np.abs(point)  # > 0 where a front row falls short
    return float(np.min(np.max(np.maximum(gap, 0.0), axis=1))) if len(front) else float("inf")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="override DEFAULT_MOPSO fields")
    parser.add_argument("--single", metavar="NxI", help="the single-objective runs' particles x iterations "
                        "(default: half the particles, the same iterations)")
    parser.add_argument("--optima-cache", type=Path, help="JSON file keeping the single-objective optima between runs")
    parser.add_argument("--mopso-seed-offset", type=int, default=0, metavar="K",
                        help="run the front with seed + K against the optima of seed (a control: with K = 0 both "
                        "generators start from the same seed, so their first random draws coincide)")
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.set:
        field, _, text = item.partition("=")
        overrides[field] = eval(text, {})  # numbers, tuples, strings, bools
    mopso = DEFAULT_MOPSO.replace(**overrides)
    if args.single:
        particles, iterations = (int(v) for v in args.single.split("x"))
    else:
        particles, iterations = mopso.n_particles // 2, mopso.n_iterations
    if 2 * particles * iterations != mopso.n_particles * mopso.n_iterations:
        parser.error(f"the single-objective runs ({particles} x {iterations} each) must share the "
                     f"multi-objective run's budget ({mopso.n_particles} x {mopso.n_iterations})")
    cache = json.loads(args.optima_cache.read_text()) if args.optima_cache and args.optima_cache.exists() else {}
    covered = total = 0
    missed = dict.fromkeys(OBJECTIVES, 0)
    print(f"MOPSO {mopso.n_particles} x {mopso.n_iterations} against PSO {particles} x {iterations} per objective; "
          f"overrides {overrides or 'none'}; front seeds offset by {args.mopso_seed_offset}")
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        started = time.perf_counter()
        settings = ParetoSettings(mopso=mopso.replace(seed=seed + args.mopso_seed_offset))
        front = run_pareto(settings, in_process_evaluator(settings.run)).front_values
        cells = []
        for objective in OBJECTIVES:
            key = f"{objective}/{seed}/{particles}x{iterations}"
            if key not in cache:
                cache[key] = single_objective_optimum(objective, seed, particles, iterations)
            point = cache[key]
            hit = covers(front, point, settings.directions, tolerance=TOLERANCE)
            covered += hit
            missed[objective] += not hit
            total += 1
            cells.append(f"{objective} ({point[0]:.4f} m/s, COT {point[1]:.4f}): "
                         f"{'covered' if hit else 'MISSED'}, shortfall {shortfall(front, point, settings.directions):.4f}")
        print(f"seed {seed}: front of {len(front)}, speed {front[:, 0].min():.4f}-{front[:, 0].max():.4f} m/s, "
              f"COT {front[:, 1].min():.4f}-{front[:, 1].max():.4f}; " + "; ".join(cells)
              + f" ({time.perf_counter() - started:.0f} s)", flush=True)
        if args.optima_cache:
            args.optima_cache.write_text(json.dumps(cache, indent=1))
    print(f"covered {covered} of {total} optima within {TOLERANCE:.0%} (missed: "
          + ", ".join(f"{count} {objective} optima" for objective, count in missed.items()) + ")")
    return 0


if __name__ == "__main__":
    sys.exit(main())
