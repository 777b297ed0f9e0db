"""Compile every cached numba kernel of the live loop and the episode services, or load it from numba's cache.

numba keeps its compiled kernels beside the installed sources
(``__pycache__``); a rebuilt install space starts with none, and the first
simulator to start would then compile them all (tens of seconds on a shared
2-core machine, longer than the optimiser waits for a worker). ``scripts/setup.sh``
runs ``python -m ucika_sim.physics.warm_up`` after building this package, so the
first start loads them; the simulator calls :func:`warm_kernels` at start-up
so no request pays for a compilation either.
"""

from __future__ import annotations

import sys
import time

from .batch import evaluate_batch, simulate_trajectory
from .design import TABLE1, Design, FixedConstants
from .episode import EpisodeSettings
from .live import LiveSimulation
from .model_options import PHYSICAL, PLANAR_MODEL, ModelOptions


def warm_kernels(design: Design = TABLE1, constants: FixedConstants = FixedConstants()) -> float:
    """Run each kernel once on a 1 s episode of ``design`` in every model variant; returns the wall time [s]."""
    started = time.monotonic()
    short = EpisodeSettings(duration_s=1.0, steady_start_s=0.5)
    variants = (ModelOptions(), PHYSICAL, PHYSICAL.replace(tail_model="kinematic"), PLANAR_MODEL, PLANAR_MODEL.replace(tail_model="kinematic"))
    for options in variants:
        evaluate_batch([design], short, constants, options=options)
        simulate_trajectory(design, short, 0.5, constants, options=options)
        live = LiveSimulation(design, constants, options=options)
        live.advance_to(0.01, (0.0, 0.0, 0.0, 0.0))
        live.tail_motion((0.0, 0.0, 0.0))
    return time.monotonic() - started


def main() -> int:
    print(f"ucika_sim.physics.warm_up: numerical kernels ready in {warm_kernels():.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
