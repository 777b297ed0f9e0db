#!/usr/bin/env python3
"""OMOPSO (ucika_optimiser.strategies.mopso) against pymoo's NSGA-II at the same evaluation budget.

For each problem (ZDT1, ZDT2, ZDT3 with 30 variables; DTLZ2 with 3
objectives and 12 variables) and seed, both algorithms get the same number
of objective evaluations; NSGA-II runs with pymoo's defaults (population
100, SBX and polynomial mutation), ours with ``MOPSOSettings()`` defaults
(25 particles, archive of 100), or ``MOPSOSettings.omopso()`` (published
OMOPSO, 100 particles) with ``--omopso``; ``--set`` overrides fields. The final
sets (our archive; NSGA-II's non-dominated final population, ``res.F``) are
normalised by the true front's ideal and nadir points and scored by pymoo's
hypervolume with the reference point 1.1 in every objective (so the best
attainable value is a little below 1.21 for two objectives, 1.331 for three).

    python benchmarks/bench_mopso.py            # 25 000 evaluations, 10 seeds
    python benchmarks/bench_mopso.py --quick    # 5 000 evaluations, 3 seeds
    python benchmarks/bench_mopso.py --problems zdt1 dtlz2 --seeds 5 --budget 10000
    python benchmarks/bench_mopso.py --first-seed 10   # seeds 10..19 (not used in tuning)

Prints one row per problem: problem, budget, seeds, median hypervolume of
ours and of NSGA-II, their ratio, and the wall time of each.

Measured (pymoo 0.6.2, numpy 2.4.6; seeds 0..9 were also the seeds the
defaults were chosen on, seeds 10..19 were not):

    defaults, 25 000 evaluations    seeds 0..9            seeds 10..19
                                    ours/NSGA-II          ours/NSGA-II
    zdt1                            0.8720/0.8697 1.0027  0.8720/0.8697 1.0026
    zdt2                            0.5388/0.5364 1.0044  0.5388/0.5364 1.0045
    zdt3                            0.7259/0.7247 1.0016  0.7258/0.7247 1.0015
    dtlz2                           0.7200/0.7068 1.0187  0.7144/0.7013 1.0186

  (zdt3, seeds 0..9: 0.725923 against 0.724745; ours is above NSGA-II's median on 9 of
  the 10 seeds; seed 8's 0.7235, in the range of seeds that lose a piece of the
  disconnected front, is below it.)

  The defaults' archive truncation for two objectives is by least hypervolume contribution
  (archive_truncation="hypervolume"); DTLZ2's three objectives use nearest-neighbour
  truncation as before, so its row is unchanged. With nearest-neighbour truncation for two
  objectives as well (--set archive_truncation="'nearest'", the previous defaults):

    zdt1                            0.8711/0.8697 1.0016  0.8711/0.8697 1.0015
    zdt2                            0.5380/0.5364 1.0030  0.5380/0.5364 1.0029
    zdt3                            0.7247/0.7247 1.0000  0.7252/0.7247 1.0006

  (zdt3, seeds 0..9: 0.724743 against 0.724745, a ratio of 0.999997, a hair below: 100
  points spread evenly by distance enclose less hypervolume than 100 chosen for it, so
  the converged seeds only tied NSGA-II's and the seeds that lost a piece of the front
  decided the median.) Single changes of those previous defaults on zdt3, seeds 0..9
  (ours only, against NSGA-II's 0.724745): n_particles=20 1.0002, 50 1.0000,
  non_uniform_exponent=1.0 1.0001, 0.25 1.0004, uniform_perturbation=0.3 1.0003, 0.8
  1.0005, inertia=(0.1, 0.4) 1.0003, (0.2, 0.6) 1.0002; the two best gave 1.0000 and
  0.9997 over seeds 10..19 and dtlz2 0.9955 and 0.9984 at 5 000 evaluations, seeds 0..4.

    published OMOPSO (--omopso), 25 000 evaluations, seeds 0..9:
    zdt1 1.0000, zdt2 1.0010, zdt3 0.9975, dtlz2 0.9566

    defaults, 5 000 evaluations, seeds 0..4 (the budget of tests/test_mopso.py):
    zdt1 1.2508, zdt2 2.7991, zdt3 1.1562, dtlz2 1.0076
    (with nearest-neighbour truncation for two objectives: 1.2482, 2.8226, 1.1554)
"""

import argparse
import dataclasses
import statistics
import sys
import time

import numpy as np

from ucika_optimiser.strategies.mopso import MOPSOSettings, MultiObjectiveSwarm
from ucika_optimiser.strategies.test_problems import get_problem

PROBLEMS = ('zdt1', 'zdt2', 'zdt3', 'dtlz2')
REFERENCE = 1.1


def hypervolume(objectives: np.ndarray, problem) -> float:
    """Hypervolume of minimised objectives (k, M) after normalising by the true front."""
    from pymoo.indicators.hv import HV
    f = problem.normalise(objectives)
    return float(HV(ref_point=np.full(problem.n_objectives, REFERENCE))(f))


def run_ours(name: str, budget: int, seed: int, settings: MOPSOSettings) -> np.ndarray:
    problem = get_problem(name)
    iterations = budget // settings.n_particles
    if iterations * settings.n_particles != budget:
        raise ValueError(f'budget {budget} is not a multiple of {settings.n_particles} particles')
    settings = settings.replace(n_iterations=iterations, seed=seed,
                                directions=('minimise',) * problem.n_objectives)
    swarm = MultiObjectiveSwarm(problem.lower, problem.upper, settings)
    while not swarm.done:
        swarm.tell(problem(swarm.ask()))
    return swarm.archive_objectives


def run_nsga2(name: str, budget: int, seed: int) -> np.ndarray:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem as pymoo_problem
    problem = get_problem(name)
    if name == 'dtlz2':
        target = pymoo_problem('dtlz2', n_var=problem.n_variables, n_obj=problem.n_objectives)
    else:
        target = pymoo_problem(name, n_var=problem.n_variables)
    result = minimize(target, NSGA2(), ('n_eval', budget), seed=seed, verbose=False)
    return result.F


def compare(name: str, budget: int, seeds, settings: MOPSOSettings) -> dict:
    problem = get_problem(name)
    ours, theirs, t_ours, t_theirs = [], [], 0.0, 0.0
    for seed in seeds:
        start = time.perf_counter()
        ours.append(hypervolume(run_ours(name, budget, seed, settings), problem))
        t_ours += time.perf_counter() - start
        start = time.perf_counter()
        theirs.append(hypervolume(run_nsga2(name, budget, seed), problem))
        t_theirs += time.perf_counter() - start
    a, b = statistics.median(ours), statistics.median(theirs)
    return {'problem': name, 'budget': budget, 'seeds': len(seeds), 'ours': a, 'nsga2': b,
            'ratio': a / b if b > 0 else float('inf'), 'ours_all': ours, 'nsga2_all': theirs,
            'time_ours': t_ours, 'time_nsga2': t_theirs}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true', help='5 000 evaluations, 3 seeds')
    parser.add_argument('--budget', type=int, help='evaluations per run (default 25 000)')
    parser.add_argument('--seeds', type=int, help='number of seeds (default 10)')
    parser.add_argument('--first-seed', type=int, default=0, help='first seed (default 0)')
    parser.add_argument('--omopso', action='store_true',
                        help='start from the published OMOPSO settings instead of the defaults')
    parser.add_argument('--problems', nargs='+', choices=PROBLEMS, default=list(PROBLEMS))
    parser.add_argument('--set', nargs='*', default=[], metavar='FIELD=VALUE',
                        help='override MOPSOSettings fields, e.g. mutation=polynomial')
    parser.add_argument('--all', action='store_true', help='print every seed\'s hypervolume')
    args = parser.parse_args(argv)
    budget = args.budget or (5000 if args.quick else 25000)
    count = args.seeds or (3 if args.quick else 10)
    seeds = range(args.first_seed, args.first_seed + count)
    overrides = {}
    for item in args.set:
        field, _, text = item.partition('=')
        overrides[field] = eval(text, {})  # numbers, tuples, strings, bools
    settings = (MOPSOSettings.omopso if args.omopso else MOPSOSettings)(**overrides)
    changed = {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)
               if getattr(settings, f.name) != f.default}
    print(f'settings: defaults{" with " + str(changed) if changed else ""}; seeds '
          f'{seeds.start}..{seeds.stop - 1}; hypervolume reference {REFERENCE} after '
          'normalising by the true front')
    print(f'{"problem":8s} {"budget":>7s} {"seeds":>5s} {"HV ours":>9s} {"HV NSGA-II":>10s} '
          f'{"ratio":>7s} {"t ours":>7s} {"t NSGA-II":>9s}')
    for name in args.problems:
        row = compare(name, budget, seeds, settings)
        print(f'{name:8s} {budget:7d} {row["seeds"]:5d} {row["ours"]:9.4f} {row["nsga2"]:10.4f} '
              f'{row["ratio"]:7.4f} {row["time_ours"]:6.1f}s {row["time_nsga2"]:8.1f}s',
              flush=True)
        if args.all:
            print('    ours  ', ' '.join(f'{v:.4f}' for v in row['ours_all']))
            print('    NSGA-II', ' '.join(f'{v:.4f}' for v in row['nsga2_all']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
