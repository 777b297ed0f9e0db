"""Batch evaluator against a per-design solve_ivp(DOP853) loop at the same accuracy.

Run: ``python benchmarks/bench_batch.py`` (after ``source scripts/env.sh``).

1. 64 random valid designs (seeded) inside the design bounds.
2. Accuracy: the batch evaluator's worst relative error in mean speed against
   a very tight DOP853 run (rtol 1e-13) on the first 16 designs; the loosest
   DOP853 tolerance whose worst error on those designs is no larger.
3. Throughput, side by side in this run: the batch evaluator on all 64
   designs (best of 3) and the solve_ivp loop at that tolerance on all 64.
4. The physical model (losses, motor-driven tail): its batch throughput on
   the same 64 designs beside the paper model's, the two timed alternately,
   best of 5 (target: at least half), its
   worst relative error in mean speed and electrical power against a tight
   DOP853 reference (rtol 1e-11, every motor switch an end point) on a few
   designs, at the default and at 512 steps per cycle, and the DOP853 loop
   at the loosest tolerance that is no less accurate than the default.
5. The same two batches on one thread in CPU seconds (best of 5, alternated),
   which the other jobs on a shared machine disturb less than wall time; the
   load average is printed at the start and the end.
6. The planar model (the physical model with the body's yaw): its batch
   throughput on the same 64 designs beside the physical model's (alternated,
   best of 3), and its worst and median relative errors in mean speed,
   electrical power and eta_electrical against the planar DOP853 reference on
   Table 1 and the first designs, at 128, 512 and 1024 steps per cycle.
7. The periodic mode (``--periodic-only`` runs this alone): episodes/s of
   the periodic and the window mode on the same 64 designs, for the paper's,
   the physical and the planar model (alternated, best of 5; target: at
   least 4x), and their worst and median relative differences from the
   long-time reference (300 s from the launch, doubled until its mean speed
   changes by less than 1e-7) in mean speed, power and efficiency, over all
   designs and over the slower half, where the 30 s window has had the least
   time to settle; with the periods per design and the fallbacks counted.
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from ucika_sim.physics.batch import DEFAULT_STEPS_PER_CYCLE, evaluate_batch
from ucika_sim.physics.design import Design, random_designs
from ucika_sim.physics.model_options import PAPER, PHYSICAL, PLANAR_MODEL
from ucika_sim.physics.reference import evaluate_physical_reference, evaluate_reference

LADDER = (1e-7, 1e-8, 1e-9, 1e-10, 1e-11)


def reference_speeds(designs, rtol):
    return np.array([evaluate_reference(Design.from_array(row), rtol=rtol, atol=rtol * 1e-2).mean_speed for row in designs])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", type=int, default=64)
    parser.add_argument("--accuracy-designs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--steps-per-cycle", type=int, default=DEFAULT_STEPS_PER_CYCLE)
    parser.add_argument("--physical-designs", type=int, default=6, help="designs of the physical model's accuracy check")
    parser.add_argument("--planar-designs", type=int, default=8, help="designs of the planar model's accuracy check")
    parser.add_argument("--periodic-only", action="store_true", help="only section 7, the periodic mode against the window")
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")

    designs = random_designs(args.designs, np.random.default_rng(args.seed))
    if args.periodic_only:
        periodic_section(designs, args)
        return
    subset = designs[: args.accuracy_designs]
    evaluate_batch(designs[:2], steps_per_cycle=args.steps_per_cycle)  # JIT warm-up (or cache load)

    truth = reference_speeds(subset, 1e-13)
    batch_subset = evaluate_batch(subset, steps_per_cycle=args.steps_per_cycle)["mean_speed"]
    batch_error = float(np.max(np.abs(batch_subset - truth) / truth))
    print(f"batch RK4 ({args.steps_per_cycle} steps/cycle): worst relative mean-speed error {batch_error:.2e}")
    matched = None
    for rtol in LADDER:
        error = float(np.max(np.abs(reference_speeds(subset, rtol) - truth) / truth))
        print(f"  solve_ivp DOP853 rtol={rtol:.0e}: worst relative error {error:.2e}")
        if error <= batch_error:
            matched = rtol
            break
    if matched is None:
        matched = LADDER[-1]
    print(f"loop tolerance at the same accuracy: rtol={matched:.0e}")

    batch_times = []
    for _ in range(3):
        start = time.perf_counter()
        result = evaluate_batch(designs, steps_per_cycle=args.steps_per_cycle)
        batch_times.append(time.perf_counter() - start)
    assert np.all(result.status == 0)
    batch_time = min(batch_times)

    start = time.perf_counter()
    loop_speeds = reference_speeds(designs, matched)
    loop_time = time.perf_counter() - start
    agreement = float(np.max(np.abs(loop_speeds - result["mean_speed"]) / loop_speeds))

    n = len(designs)
    print(f"designs: {n} (30 s episodes, steady window from 15 s)")
    print(f"batch evaluator : {batch_time:8.3f} s  {n / batch_time:9.1f} episodes/s")
    print(f"solve_ivp loop  : {loop_time:8.3f} s  {n / loop_time:9.2f} episodes/s")
    print(f"throughput ratio: {loop_time / batch_time:.0f}x (target >= 100x)")
    print(f"batch vs loop mean-speed agreement: {agreement:.1e} relative")
    physical_section(designs, batch_time, args)
    planar_section(designs, args)
    periodic_section(designs, args)


def physical_errors(candidates, references):
    """Worst relative error in mean speed and electrical power; candidates: EpisodeMetrics or a BatchMetrics."""
    if hasattr(candidates, "episode"):
        candidates = [candidates.episode(index) for index in range(len(candidates))]
    worst = 0.0
    for candidate, reference in zip(candidates, references):
        for name in ("mean_speed", "mean_electrical_power"):
            worst = max(worst, abs(getattr(candidate, name) / getattr(reference, name) - 1.0))
    return worst


def single_thread_cpu_seconds(designs, steps_per_cycle, repeats=5):
    """CPU seconds of the paper and the physical batch on one thread, best of ``repeats``, alternated."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        paper, physical = [], []
        for _ in range(repeats):
            start = time.process_time()
            evaluate_batch(designs, steps_per_cycle=steps_per_cycle)
            paper.append(time.process_time() - start)
            start = time.process_time()
            evaluate_batch(designs, options=PHYSICAL, steps_per_cycle=steps_per_cycle)
            physical.append(time.process_time() - start)
    finally:
        numba.set_num_threads(threads)
    return min(paper), min(physical)


def physical_section(designs, paper_batch_time, args) -> None:
    print()
    print("physical model (PHYSICAL preset: losses on, motor-driven tail)")
    evaluate_batch(designs[:2], options=PHYSICAL)  # JIT warm-up (or cache load)
    # Alternated, best of 5: a 0.1 s paper batch timed once beside the loop varies by half on a shared machine.
    paper_times, times = [], []
    for _ in range(5):
        start = time.perf_counter()
        evaluate_batch(designs, steps_per_cycle=args.steps_per_cycle)
        paper_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        result = evaluate_batch(designs, options=PHYSICAL, steps_per_cycle=args.steps_per_cycle)
        times.append(time.perf_counter() - start)
    physical_time = min(times)
    paper_batch_time = min(paper_batch_time, min(paper_times))
    n = len(designs)
    print(f"paper batch     : {paper_batch_time:8.3f} s  {n / paper_batch_time:9.1f} episodes/s (alternated with the next, best of 5)")
    ratio = paper_batch_time / physical_time
    print(f"physical batch  : {physical_time:8.3f} s  {n / physical_time:9.1f} episodes/s "
          f"({ratio:.3f} of the paper model's {n / paper_batch_time:.1f}; target >= 0.5: {'met' if ratio >= 0.5 else 'not met'})")
    paper_cpu, physical_cpu = single_thread_cpu_seconds(designs, args.steps_per_cycle)
    print(f"one thread, CPU time: paper {paper_cpu:.3f} s, physical {physical_cpu:.3f} s "
          f"({paper_cpu / physical_cpu:.3f} of the paper model's episodes per CPU second)")
    subset = [Design.from_array(row) for row in designs[: args.physical_designs]]
    truth = [evaluate_physical_reference(design) for design in subset]
    default_error = physical_errors(evaluate_batch(subset, options=PHYSICAL, steps_per_cycle=args.steps_per_cycle), truth)
    fine_error = physical_errors(evaluate_batch(subset, options=PHYSICAL, steps_per_cycle=512), truth)
    print(f"worst relative error in mean speed and electrical power on {len(subset)} designs: "
          f"{default_error:.1e} at {args.steps_per_cycle} steps/cycle, {fine_error:.1e} at 512")
    matched, loop_time = None, None
    for rtol in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
        start = time.perf_counter()
        loose = [evaluate_physical_reference(design, rtol=rtol, atol=rtol * 1e-2) for design in subset]
        elapsed = time.perf_counter() - start
        error = physical_errors(loose, truth)
        print(f"  physical DOP853 rtol={rtol:.0e}: worst relative error {error:.2e}, {len(subset) / elapsed:.2f} episodes/s")
        if error <= default_error:
            matched, loop_time = rtol, elapsed
            break
    if matched is not None:
        batch_rate = n / physical_time
        loop_rate = len(subset) / loop_time
        print(f"physical loop at the same accuracy (rtol={matched:.0e}): {loop_rate:.2f} episodes/s; "
              f"batch/loop throughput ratio {batch_rate / loop_rate:.0f}x")


def planar_section(designs, args) -> None:
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.planar_batch import evaluate_planar_batch
    from ucika_sim.physics.reference import evaluate_planar_reference

    print()
    print("planar model (PHYSICAL preset, the body yaws)")
    evaluate_planar_batch(designs[:2])  # JIT warm-up (or cache load)
    physical_times, planar_times = [], []
    for _ in range(3):
        start = time.perf_counter()
        evaluate_batch(designs, options=PHYSICAL, steps_per_cycle=args.steps_per_cycle)
        physical_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        metrics = evaluate_planar_batch(designs, steps_per_cycle=args.steps_per_cycle)
        planar_times.append(time.perf_counter() - start)
    n = len(designs)
    physical_time, planar_time = min(physical_times), min(planar_times)
    print(f"physical batch  : {physical_time:8.3f} s  {n / physical_time:9.1f} episodes/s (alternated with the next, best of 3)")
    print(f"planar batch    : {planar_time:8.3f} s  {n / planar_time:9.1f} episodes/s "
          f"({physical_time / planar_time:.3f} of the physical model's), {int(np.sum(metrics.status == 0))} of {n} OK")
    subset = [TABLE1] + [Design.from_array(row) for row in designs[: args.planar_designs - 1]]
    truth = [evaluate_planar_reference(design)[0] for design in subset]
    for steps in (128, 512, 1024):
        batch = evaluate_planar_batch(subset, steps_per_cycle=steps)
        errors = {name: [abs(batch[name][k] / getattr(reference, name) - 1.0) for k, reference in enumerate(truth)]
                  for name in ("mean_speed", "mean_electrical_power", "eta_electrical")}
        print(f"  {steps:5d} steps/cycle, {len(subset)} designs (Table 1 first), worst / median relative error: "
              + ", ".join(f"{name} {max(values):.1e} / {np.median(values):.1e}" for name, values in errors.items()))



#: Per model: its options and the (speed, power, efficiency) metrics scored against the reference.
PERIODIC_MODELS = {
    "paper": (PAPER, ("mean_speed", "mean_motor_power", "eta_froude")),
    "physical": (PHYSICAL, ("mean_speed", "mean_electrical_power", "eta_electrical")),
    "planar": (PLANAR_MODEL, ("mean_speed", "mean_electrical_power", "eta_electrical")),
}


def periodic_section(designs, args) -> None:
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.long_time import settled_reference

    periodic_settings = EpisodeSettings(episode_mode="periodic")
    n = len(designs)
    print()
    print(f"periodic mode against the 30 s window, {n} designs, {args.steps_per_cycle} steps/cycle")
    for name, (options, names) in PERIODIC_MODELS.items():
        evaluate_batch(designs[:2], periodic_settings, options=options)  # JIT warm-up (or cache load)
        window_times, periodic_times = [], []
        for _ in range(5):
            start = time.perf_counter()
            window = evaluate_batch(designs, options=options, steps_per_cycle=args.steps_per_cycle)
            window_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            periodic = evaluate_batch(designs, periodic_settings, options=options, steps_per_cycle=args.steps_per_cycle)
            periodic_times.append(time.perf_counter() - start)
        window_rate, periodic_rate = n / min(window_times), n / min(periodic_times)
        ratio = periodic_rate / window_rate
        solve = periodic.periodic
        print(f"{name} model: window {window_rate:8.1f} episodes/s, periodic {periodic_rate:8.1f} episodes/s, "
              f"{ratio:.2f}x (target >= 4x: {'met' if ratio >= 4 else 'not met'}); "
              f"{np.median(solve.periods):.0f} periods per design (median; worst {solve.periods.max()}), "
              f"{solve.fallback_count} fallbacks, {solve.unconverged_count} not converged; "
              f"the window integrates {np.median(30.0 * designs[:, 1]):.0f} cycles (median)")
        reference, duration = settled_reference(designs, options=options, steps_per_cycle=args.steps_per_cycle)
        ok = (reference.status == 0) & (periodic.status == 0) & (window.status == 0)
        slow = ok & (reference["mean_speed"] <= np.median(reference["mean_speed"][ok]))
        print(f"  reference: {ok.sum()} of {n} OK, settled after {np.nanmedian(duration):.0f} s (median), "
              f"{np.nanmax(duration):.0f} s (longest), {int(np.sum(np.isnan(duration)))} not settled by 3600 s")
        for metric in names:
            for mode, result in (("periodic", periodic), ("window", window)):
                diff = np.abs(result[metric] / reference[metric] - 1.0)
                print(f"  {metric:22s} {mode:8s} vs reference: median {np.median(diff[ok]):.1e}, worst {np.max(diff[ok]):.1e}; "
                      f"slower half median {np.median(diff[slow]):.1e}, worst {np.max(diff[slow]):.1e}")
    print(f"load average at the end: {os.getloadavg()[0]:.2f} (1 min)")


if __name__ == "__main__":
    main()
