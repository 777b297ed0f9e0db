"""How far the 30 s episode's window is from the steady swim: the same designs integrated for 300 s.

    python benchmarks/bench_window.py [--designs 64] [--seed 7]

Both with the batch evaluator: the window mode (30 s, means over whole tail
cycles after 15 s) against the long-time reference
(:func:`ucika_sim.physics.long_time.long_time_reference`: 300 s, every mean
over the whole cycles of the last 30 s; its own settling is checked against
600 s), for the paper's
and the physical model, on bench_batch's 64 designs. Relative differences of
the mean speed, the electrical power and eta_electrical (physical model),
median and worst, over all designs and over the slower half, where the 30 s
episode has had the least time to settle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ucika_sim.physics.batch import evaluate_batch
from ucika_sim.physics.design import random_designs
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.model_options import PAPER, PHYSICAL
from ucika_sim.physics.long_time import long_time_reference

WINDOW = EpisodeSettings(duration_s=30.0, steady_start_s=15.0)


def relative(a, b):
    return np.abs(a - b) / np.abs(b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--designs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    designs = random_designs(args.designs, np.random.default_rng(args.seed))
    for name, options, metrics in (("paper", PAPER, ("mean_speed",)),
                                   ("physical", PHYSICAL, ("mean_speed", "mean_electrical_power", "eta_electrical"))):
        evaluate_batch(designs[:2], WINDOW, options=options)  # compile or load the kernels
        started = time.perf_counter()
        window = evaluate_batch(designs, WINDOW, options=options)
        window_s = time.perf_counter() - started
        started = time.perf_counter()
        long = long_time_reference(designs, options=options)
        long_s = time.perf_counter() - started
        longer = long_time_reference(designs, options=options, duration_s=600.0)  # the reference's own check
        ok = np.isfinite(window["mean_speed"]) & np.isfinite(long["mean_speed"]) & (long["mean_speed"] > 0)
        slow = ok & (long["mean_speed"] <= np.median(long["mean_speed"][ok]))
        print(f"{name} model: {ok.sum()} of {len(designs)} designs finite; window {window_s:.2f} s, 300 s reference {long_s:.2f} s")
        for metric in metrics:
            own = relative(long[metric], longer[metric])
            print(f"  {metric:22s} 300 s vs 600 s (the reference's own settling): worst {np.max(own[ok]):.2e}")
            diff = relative(window[metric], long[metric])
            print(f"  {metric:22s} window vs 300 s: median {np.median(diff[ok]):.2e}, worst {np.max(diff[ok]):.2e}; "
                  f"slower half median {np.median(diff[slow]):.2e}, worst {np.max(diff[slow]):.2e}")


if __name__ == "__main__":
    main()
