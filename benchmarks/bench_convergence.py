#!/usr/bin/env python3
"""Does the search reach the optimum? Each method over ten seeds, against the best value any run has found.

Run: ``python benchmarks/bench_convergence.py`` (after ``source scripts/env.sh``); ``--objectives``,
``--methods``, ``--seeds`` narrow it, ``--front`` adds the default Pareto front, ``--main-job`` times
``ucika-main`` and ``ucika-main --pareto`` against the old defaults, ``--establish`` runs the long
searches behind :data:`BEST_KNOWN`, ``--episode-mode periodic`` evaluates every episode's steady
cycle instead of the 30 s window (``both``: each problem in both modes, one after the other).

Every run goes through the optimiser node's run loop (:func:`ucika_optimiser.run.run_optimisation`,
:func:`ucika_optimiser.pareto.run_pareto`) with the in-process batch evaluator instead of ROS workers
(the values are the same, tests/test_optimiser_node.py). Problems: the physical model's
``RunSettings.physical()`` with each of its objectives (``eta_electrical``, the default, ``speed`` and
``cost_of_transport``), and the paper's model with ``eta_froude``. Methods: ``multistart`` (the
default search of both), ``pso`` (5 x 40, the paper's and the old default) and ``cma`` (20 x 100).

Printed per objective and method: the median and the worst gap to the best known value (a share of
it), how many seeds came within 1% of it (the best basin), and the median episodes and wall time the
runs took and needed to come within 1%. A run that beats :data:`BEST_KNOWN` is printed as such: the
table is then to be updated.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from ucika_optimiser.strategies.pso import PSOSettings
from ucika_optimiser.run import GEAR, RunSettings, in_process_evaluator, objective_value, run_optimisation
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import OBJECTIVE_DIRECTIONS
from ucika_sim.physics.model_options import GEAR_RATIOS

#: The best value any run has found, per objective (the model and rules of the problem below). From
#: ``--establish`` (multi-start searches of 256 screened designs and up to 32 local searches, seeds
#: 0-4) and the ten-seed runs of the default search; cost of transport minimised, the rest maximised.
BEST_KNOWN = {
    "eta_electrical": 0.0342821,
    "speed": 0.766277,
    "cost_of_transport": 0.0407742,
    # A 0.31 kg body at the speed floor on the smallest gear: the objective's own defect (it rewards a robot
    # that barely moves), kept as an option; multi-start seeds 0-2 at 32 starts and the ten-seed runs
    # of the default search agree to 5 digits.
    "energy_per_metre": 0.370136,
    # The paper's model: its efficiency passes 1 (no losses), at A 0.1325 rad, f 0.510 Hz, a 0.020,
    # b 0.0703, l2 0.030, L 0.400, CC 0.150 m (multi-start, seeds 0-9). An artifact of the window:
    # its 15 s hold 7.65 tail cycles at 0.51 Hz; that design's steady cycle gives 0.966.
    "eta_froude": 1.00491,
}
#: The same in the periodic mode (every episode the design's steady cycle), from the ten-seed runs of the
#: default search, all ten seeds agreeing to 5 digits. eta_electrical and speed are the window's to 7
#: digits: their optima settle well within the 30 s. The others' optima are slow designs whose 30 s
#: episode had not settled: a heavier body (a = b = 0.13 m) for the cost of transport, and for the
#: paper's eta_froude a 5 Hz stroke of 0.0135 rad, below 1.
BEST_KNOWN_PERIODIC = {
    **BEST_KNOWN,
    "cost_of_transport": 0.0389146,
    "energy_per_metre": 0.367772,
    "eta_froude": 0.974606,
}

PROBLEMS = {
    "eta_electrical": lambda **changes: RunSettings.physical(objective="eta_electrical", **changes),
    "speed": lambda **changes: RunSettings.physical(objective="speed", **changes),
    "cost_of_transport": lambda **changes: RunSettings.physical(objective="cost_of_transport", **changes),
    "energy_per_metre": lambda **changes: RunSettings.physical(objective="energy_per_metre", **changes),
    "eta_froude": lambda **changes: RunSettings(objective="eta_froude", **changes),
}
METHODS = {
    "multistart": dict(strategy="multistart"),
    "pso": dict(strategy="pso", pso=dict(n_particles=5, n_iterations=40)),
    "cma": dict(strategy="cma", pso=dict(n_particles=20, n_iterations=100)),
}


def settings_for(objective: str, method: str, seed: int, episode_mode: str = "window", **multistart) -> RunSettings:
    spec = dict(METHODS[method])
    pso = PSOSettings(seed=seed, **spec.pop("pso", {}))
    settings = PROBLEMS[objective](pso=pso, episode=EpisodeSettings(episode_mode=episode_mode), **spec)
    if multistart:
        settings = RunSettings.from_dict({**settings.to_dict(), "multistart": {**settings.to_dict()["multistart"], **multistart}})
    return settings


def gap(value: float, objective: str, episode_mode: str = "window") -> float:
    """Shortfall from the best known value (of the episode mode) as a share of it (0: at it; negative: better)."""
    best = (BEST_KNOWN_PERIODIC if episode_mode == "periodic" else BEST_KNOWN)[objective]
    if value is None or not math.isfinite(value):
        return math.inf
    sign = -1.0 if OBJECTIVE_DIRECTIONS[objective] == "minimise" else 1.0
    return sign * (best - value) / abs(best)


def one_run(objective: str, method: str, seed: int, episode_mode: str = "window", **multistart) -> dict:
    """One seeded run: its best value, gap, episodes, wall time, and the episodes to come within 1%."""
    settings = settings_for(objective, method, seed, episode_mode, **multistart)
    started = time.perf_counter()
    stamps = []
    result = run_optimisation(settings, in_process_evaluator(settings), on_episode=lambda *_: stamps.append(time.perf_counter()))
    wall = time.perf_counter() - started
    to_within = None
    for index, record in enumerate(result.records):
        at_catalogue = settings.model.is_paper or record.design[GEAR] in GEAR_RATIOS
        if at_catalogue and gap(objective_value(record, settings), objective, episode_mode) <= 0.01:
            to_within = (index + 1, stamps[index] - started if index < len(stamps) else wall)
            break
    return {
        "value": result.best_value, "gap": gap(result.best_value, objective, episode_mode), "episodes": len(result.records), "wall_s": wall,
        "episodes_to_1pct": None if to_within is None else to_within[0], "wall_to_1pct_s": None if to_within is None else to_within[1],
        "agreeing": (result.search or {}).get("relaxed_agreeing"), "design": None if result.best_design is None else result.best_design.tolist(),
    }


def summarise(runs: list) -> str:
    gaps = np.array([run["gap"] for run in runs])
    within = [run for run in runs if run["gap"] <= 0.01]
    to_episodes = [run["episodes_to_1pct"] for run in within]
    to_wall = [run["wall_to_1pct_s"] for run in within]
    return (
        f"median gap {100 * np.median(gaps):+7.3f}%  worst {100 * np.max(gaps):+7.3f}%  within 1%: {len(within):2d}/{len(runs)}  "
        f"episodes median {np.median([r['episodes'] for r in runs]):7.0f}  wall median {np.median([r['wall_s'] for r in runs]):6.1f} s  "
        f"to 1%: {'n/a' if not within else f'{np.median(to_episodes):.0f} episodes, {np.median(to_wall):.1f} s'}"
    )


def hypervolume_2d(values: np.ndarray, reference) -> float:
    """The area a two-objective front (a, 2) dominates above ``reference`` (both maximised)."""
    points = np.asarray(values, dtype=float)
    points = points[np.all(points > reference, axis=1)]
    if not len(points):
        return 0.0
    points = points[np.argsort(-points[:, 0])]
    area, best_second = 0.0, reference[1]
    for first, second in points:
        if second > best_second:
            area += (first - reference[0]) * (second - best_second)
            best_second = second
    return area


def front_runs(seeds) -> None:
    from ucika_optimiser.pareto import DEFAULT_MOPSO, ParetoSettings, run_pareto

    print("\nfront: speed against eta_electrical (the default, epsilon-constraint), per seed")
    volumes, ends_ok = [], 0
    for seed in seeds:
        settings = ParetoSettings(mopso=DEFAULT_MOPSO.replace(seed=seed))
        started = time.perf_counter()
        result = run_pareto(settings, in_process_evaluator(settings.run))
        wall = time.perf_counter() - started
        fastest, most_efficient = result.front_values[:, 0].max(), result.front_values[:, 1].max()
        ok = gap(fastest, "speed") <= 0.01 and gap(most_efficient, "eta_electrical") <= 0.01
        ends_ok += ok
        # Reference point: the speed floor and no efficiency.
        volume = hypervolume_2d(result.front_values, (settings.run.min_mean_speed_mps, 0.0))
        volumes.append(volume)
        print(f"  seed {seed}: {len(result.front_values):3d} designs, speed end {fastest:.6g} m/s ({100 * gap(fastest, 'speed'):+.3f}%), "
              f"eta end {most_efficient:.6g} ({100 * gap(most_efficient, 'eta_electrical'):+.3f}%), hypervolume {volume:.6g}, "
              f"{len(result.records)} episodes, {wall:.1f} s")
    print(f"  both ends within 1%: {ends_ok}/{len(seeds)}; hypervolume median {np.median(volumes):.6g}, worst {np.min(volumes):.6g}")


def time_main_job() -> None:
    """ucika-main and ucika-main --pareto (defaults, replay included) beside the old defaults, wall time."""
    if shutil.which("ucika-main") is None:
        sys.exit("bench_convergence.py --main-job: ucika-main is not on PATH (source scripts/env.sh)")
    jobs = [
        ("ucika-main (default: eta_electrical, multistart, periodic episodes)", []),
        ("ucika-main --episode-mode window (the 30 s episode)", ["--episode-mode", "window"]),
        ("ucika-main, old default (cost_of_transport, PSO 5 x 40)", ["--objective", "cost_of_transport", "--strategy", "pso"]),
        ("ucika-main --pareto (default: speed, eta_electrical, epsilon)", ["--pareto"]),
        ("ucika-main --pareto, old default (speed, cost_of_transport, MOPSO 20 x 25)",
         ["--pareto", "--objectives", "speed", "cost_of_transport", "--front-strategy", "mopso"]),
    ]
    print("\nmain job wall time, live replay included (one worker)")
    for label, extra in jobs:
        with tempfile.TemporaryDirectory() as root:
            started = time.perf_counter()
            done = subprocess.run(["ucika-main", "--runs-root", root, *extra], capture_output=True, text=True)
            wall = time.perf_counter() - started
        best = [line for line in done.stdout.splitlines() if line.startswith("ucika-main: best") or "Pareto front of" in line]
        print(f"  {label}: {wall:.1f} s, exit {done.returncode}; {best[0] if best else done.stderr.strip()[-200:]}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objectives", nargs="+", default=list(PROBLEMS), choices=list(PROBLEMS))
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--front", action="store_true", help="also the default Pareto front over the seeds")
    parser.add_argument("--main-job", action="store_true", help="also time ucika-main and ucika-main --pareto")
    parser.add_argument("--establish", action="store_true", help="the long searches behind BEST_KNOWN instead")
    parser.add_argument("--episode-mode", choices=("window", "periodic", "both"), default="window")
    args = parser.parse_args(argv)
    modes = ("window", "periodic") if args.episode_mode == "both" else (args.episode_mode,)
    seeds = list(range(args.seeds))
    print(f"bench_convergence: {time.strftime('%Y-%m-%d')}, seeds {seeds[0]}-{seeds[-1]}; best known: "
          + ", ".join(f"{name} {value:.6g}" for name, value in BEST_KNOWN.items())
          + "; periodic: " + ", ".join(f"{name} {value:.6g}" for name, value in BEST_KNOWN_PERIODIC.items()))
    if args.establish:
        for objective in args.objectives:
            for seed in seeds[:5]:
                run = one_run(objective, "multistart", seed, modes[0], screen_size=256, max_starts=32, max_evaluations=60000)
                print(f"  {objective} seed {seed}: {run['value']:.7g} ({100 * run['gap']:+.4f}%), {run['episodes']} episodes, "
                      f"design {np.round(run['design'], 5).tolist()}", flush=True)
        return 0
    for objective in args.objectives:
        print(f"\n{objective} ({'paper' if objective == 'eta_froude' else 'physical'} model)")
        for method in args.methods:
            for mode in modes:
                runs = [one_run(objective, method, seed, mode) for seed in seeds]
                print(f"  {method:10s} {mode:8s} {summarise(runs)}", flush=True)
                better = [run for run in runs if run["gap"] < -1e-6]
                if better:
                    best = min(better, key=lambda run: run["gap"])
                    print(f"  {method:10s} {mode:8s} beat the best known: {best['value']:.7g} at {np.round(best['design'], 5).tolist()}")
    if args.front:
        front_runs(seeds)
    if args.main_job:
        time_main_job()
    return 0


if __name__ == "__main__":
    sys.exit(main())
