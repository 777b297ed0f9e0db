#!/usr/bin/env python3
"""The planar model's optimum: the physical model's default search (multi-start SQP on ``eta_electrical``)
with the body's yaw free, the fish-like tail-tip limit off and on, over seeds.

Run: ``python benchmarks/bench_planar.py`` (after ``source scripts/env.sh``); ``--seeds`` and ``--limits``
narrow it. Every run is :func:`ucika_optimiser.run.run_optimisation` with the in-process planar batch
(:func:`ucika_sim.physics.planar_batch.evaluate_planar_batch`, 128 steps per cycle). Printed per limit:
each seed's best value, episodes and wall time, how many seeds agree with the best within 1%, the best
design, and its swim re-evaluated at 1024 steps per cycle: speed, power, yaw amplitude, the tail tip's
excursion in the water (recoil included) and relative to the body (what the limit measures).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ucika_optimiser.rules import tail_tip_excursion_body_lengths
from ucika_optimiser.run import RunSettings, in_process_evaluator, run_optimisation
from ucika_optimiser.strategies.pso import PSOSettings
from ucika_sim.physics.design import DESIGN_FIELDS, PAPER_SYMBOLS, TABLE1
from ucika_sim.physics.planar_batch import evaluate_planar_batch


def one_run(limit: float, seed: int) -> dict:
    settings = RunSettings.planar(objective="eta_electrical", pso=PSOSettings(seed=seed),
                                  max_tail_tip_excursion_body_lengths=limit)
    started = time.perf_counter()
    result = run_optimisation(settings, in_process_evaluator(settings))
    return {"value": result.best_value, "design": result.best_design, "episodes": len(result.records),
            "wall_s": time.perf_counter() - started, "settings": settings}


def describe(design, settings) -> str:
    episode = evaluate_planar_batch([design], settings.episode, steps_per_cycle=1024, options=settings.model,
                                    motor=settings.motor).episode(0)
    symbols = ", ".join(f"{PAPER_SYMBOLS[name]} {value:.4g}" for name, value in zip(DESIGN_FIELDS, design))
    return (f"  design: {symbols}\n"
            f"  at 1024 steps/cycle: {episode.mean_speed:.4f} m/s ({episode.speed_body_lengths:.2f} BL/s) on "
            f"{episode.mean_electrical_power:.3f} W, eta_electrical {100 * episode.eta_electrical:.3f}%, "
            f"yaw amplitude {episode.yaw_amplitude:.4f} rad, head excursion {1000 * episode.head_excursion:.1f} mm\n"
            f"  tail tip: {episode.tail_tip_excursion_body_lengths:.3f} BL in the water (recoil included), "
            f"{tail_tip_excursion_body_lengths(np.asarray(design)[None, :])[0]:.3f} BL relative to the body (the limit's measure)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--limits", type=float, nargs="+", default=[0.0, 0.2],
                        help="tail-tip limits in body lengths (0: off)")
    args = parser.parse_args(argv)
    evaluate_planar_batch([TABLE1])  # compile (or load) the kernel before timing
    for limit in args.limits:
        runs = [one_run(limit, seed) for seed in args.seeds]
        values = np.array([run["value"] for run in runs])
        best = runs[int(np.nanargmax(values))]
        agreeing = int(np.sum(values >= best["value"] * 0.99))
        print(f"tail-tip limit {'off' if limit == 0 else f'{limit:g} body lengths'}: best eta_electrical "
              f"{best['value']:.6g}; {agreeing} of {len(runs)} seeds within 1%; median {np.median(values):.6g}, worst {values.min():.6g}")
        for seed, run in zip(args.seeds, runs):
            print(f"  seed {seed}: {run['value']:.6g} in {run['episodes']} episodes, {run['wall_s']:.1f} s")
        print(describe(best["design"], best["settings"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
