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

Measured (optima covered within 1%; seeds 0-19 were used in choosing, 20-99 were not):

    DEFAULT_MOPSO                          seeds 0-19 (0-9, 10-19)  20-59  60-99  all      mean shortfall 0-19 / 20-59
    the default (end refinement)           26/40 (14, 12)           44/80  43/80  113/200  0.059 / 0.095
    without it (anchor_refinement=0)       23/40 (13, 10)           42/80  -      65/120   0.093 / 0.102
    the default, --mopso-seed-offset 1000  21/40                    45/80  39/80  105/200
    the default, --mopso-seed-offset 2000  18/40                    37/80  37/80  92/200

  Of the default's 87 misses over seeds 0-99, 40 are at the fast end and 47 at the slow one; at
  the slow end 45 of the 47 are the front's lowest cost of transport falling short (by 2% to 146%,
  the median 25%), at the fast end 23 of 40 the front's top speed and 17 the cost of transport at
  that speed. Both searches are far from converged at this budget: single-objective PSO runs of 20
  x 100 = 2 000 episodes (seeds 0-3) reach a cost of transport of 0.042-0.046 and 0.46-0.74 m/s,
  where the 250-episode runs' medians over seeds 0-99 are 0.064 and 0.37 m/s (the fronts' 0.069
  and 0.41 m/s), and the median best cost of transport over seeds 0-19 still falls by 10% (front)
  and 20% (single) over the last six iterations. With the front on other seeds than the optima
  (the offset rows; with the same seed both generators' first matrix of random starts coincides,
  so those of the front's first ten particles that keep the constraint start where the single
  runs' do: 0, 1 and 4 of 10 at seeds 0, 1 and 2) the default covers 105 and 92 of 200 (106 and
  92 before the physical batch's seventh pass): the two controls differ by 13, and the same-seed
  figure is 8 above the better one.

  What the missed optima are (the default, seeds 0-19, 14 misses, each single-objective optimum
  against the front's end in its objective): at the fast end every missed optimum has the RMS
  current at 0.97-1.00 of the rating and the tail-tip excursion at 0.18-0.20 body lengths (the
  limits 1 and 0.2), and in 6 of the 7 a slim body (a semi-axis of at most 0.026 m, the lower
  bound 0.02 m); at the slow end the power balance at 0.018-0.020 (the limit 0.02), the excursion
  at 0.17-0.20 and the speed at 0.080-0.091 m/s (the floor 0.078); the 2 000-episode
  cost-of-transport optima sit on the floor, the power-balance limit and the excursion limit at
  once, with the peduncle on its lower bound (and in 3 of 4 the span on its upper one). In 10 of
  the 14 the optimum is on another gear ratio than the front's end (most often 50:1 against the
  front's 30:1 or 70:1 at the slow end), but the rest of the design differs as well: in 6 of those
  10 the front's swarm had spent 60 or more episodes on that ratio (seed 1: 159 at 50:1, the best
  cost of transport there 0.101 against the single run's 0.060), in the other 4 10 to 22 (seed
  18's fast end: the single run's 0.61 m/s at 30:1, where the front's swarm spent 10). The swarm
  moves in the continuous ratio, rounded to the catalogue at evaluation, and like the single runs
  it spends most episodes at 50:1-100:1.

  Single changes of the default, seeds 0-19, optima covered of 40 (the default: 26):
  anchor_refinement=5 with refinement_step=0.05 24, with 0.02 24; 8 with 0.05 21; 3 with 0.03 and
  refinement_probability=0.15 22; 10 with 0.1 and 0.3 25; 12 with 0.15 and 0.3 26 (mean shortfall
  0.070); 15 with 0.1 22; 10 with 0.2 24. Without the refinement: anchor_share=0 15, 0.3 25, 0.7
  21 (0.7 with the refinement 22); every particle an anchor for the first 10 iterations 20, the
  first 15 18, the last 5 24; each anchor group led by its own best personal best (VEPSO) instead
  of the archive's best in its objective 14.

  Later changes, tried in code that was not kept (so --set has no field for them), optima covered
  over seeds 0-19 / 0-59 / 0-99 (the default: 26 / 70 / 113):
  the refinement step adapted per end by success (x1.5 after an iteration that improved the end,
  x1.5^-1/4 otherwise: the 1/5 rule) - / 70 / -, with x2 25 / - / -; refinement around each
  anchor's own best instead of the end's best 21; a refinement step that leaves the box clipped
  onto the wall unless the end's best sits on it - / 72 / -; 3 speed and 7 cost-of-transport
  anchors - / 71 / - (slow-end misses 27 to 20, fast-end 23 to 29), 4 and 8 22, the default's 5
  and 5 with their places in the swarm regrouped 21 (the spread of a mere reshuffle); the step
  adaptation, the clipping and 3 and 7 anchors together - / 74 / 114; anchor_share=0.7 with the
  refinement - / 73 / 108, 0.3 - / - / 101; the best design of every gear ratio kept per objective
  and two of each end's five refining anchors sampling around the bests of the second and third
  gear ratios - / 73 / 112; the gear ratio searched in log ratio (each catalogue ratio's share of
  the range about equal; in the ratio itself 50:1 to 100:1 hold 58% of it, 18.75:1 and 30:1 17%)
  23 / - / -; backtracking judged by the part of the constraint known before simulating only 22,
  and as a bisection onto the constraint's boundary (3 or 8 steps) 19 and 18; each refining anchor
  taking the first of 4 candidate steps that keeps the known constraint (one refinement sample in
  five broke the amplitude limit) - / - / 104; the amplitude searched as a share of the largest
  the amplitude limit allows for the fin's l2 + 2 CC (the limit becomes a bound, no episode breaks
  it; the fast end's median rose from 0.41 to 0.45 m/s) - / - / 106, with 3 speed and 7
  cost-of-transport anchors - / - / 84; the anchors' inertia falling to 0.4 by the start of the
  refinement - / - / 102; an anchor whose best had not improved for 5 iterations restarted at a
  random position - / - / 99; the budget moving between the ends while the anchors fly (after an
  iteration in which one end improved and the other had not for 3 iterations, one anchor of the
  stagnant end, keeping at least 2, goes over to the improving one) - / - / 106. CMA-ES (strategy
  "cma") on the cost of transport alone at 10 x 25 reaches a median of 0.174 over seeds 0-19,
  where PSO reaches 0.066. Near-eligible designs at the ends (ineligible episodes told their
  objectives, the best in each objective among those breaking the rules by at most 0.02 kept, and
  every second refining anchor of an end sampling around it while it beats the end's eligible
  best) - / - / 114 (26/40, 47/80, 41/80). Each refining anchor's sample chosen among 17 candidates
  (its own and 16 more from the same distribution, drawn from a second generator so that the flight
  is the default's) by a surrogate: scipy's RBFInterpolator (thin-plate spline, the 40 nearest
  eligible episodes, positions scaled to the box) predicting its objective, candidates that break
  the known constraint or whose 5 nearest episodes are mostly ineligible left out (surrogate
  pre-screening, as in Emmerich, Giannakoglou and Naujoks 2006) 29 / 73 / 110 (29/40, 44/80,
  37/80): a better sample near the end's best does not move the end into a better basin. None
  beats the default by more than the spread of the offset controls, so the default stays.

  At four times the budget (--set n_iterations=100 --single 10x100: a front of 2 000 episodes
  against two single runs of 1 000, seeds 0-9) the default covers 9 of 20 (4 speed and 7
  cost-of-transport misses; 14 of 20 at the default budget on those seeds): the single runs'
  fastest designs range from 0.39 to 0.68 m/s, their lowest cost of transport from 0.044 to 0.118.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, covers, run_pareto
from ucika_optimiser.strategies.pso import PSOSettings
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
