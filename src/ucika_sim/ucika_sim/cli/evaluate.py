"""``ucika-evaluate``: run one episode of one design and print its metrics as JSON.

Example::

    ucika-evaluate --A 0.0524 --f 1.502 --duration 30 --steady-start 15
    ucika-evaluate --model physical --gear-ratio 100   # Table 1 with losses and the motor-driven tail
    ucika-evaluate --model planar --tail-bias 0.1      # the body yaws; a biased tail turns it
"""

from __future__ import annotations

import argparse
import sys

from ucika_sim.physics.batch import DEFAULT_STEPS_PER_CYCLE, MAX_STEPS_PER_CYCLE, evaluate_batch
from ucika_sim.physics.design import DesignError
from .design_arguments import add_design_arguments, design_from_arguments
from ucika_sim.physics.episode import EPISODE_MODES, EpisodeSettings
from ucika_sim.physics.model_options import PRESETS
from ucika_sim.physics.reference import evaluate_physical_reference, evaluate_planar_reference, evaluate_reference

#: The models: the paper's, the physical one, and the planar one (the physical model with the body's yaw).
MODELS = tuple(PRESETS)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ucika-evaluate",
        description="Simulate one UC-Ika 1 episode and print its metrics as one JSON object.",
    )
    add_design_arguments(parser)
    parser.add_argument(
        "--model", choices=MODELS, default="paper",
        help="paper (default), physical (losses, motor-driven tail, stand-in motor) or planar (physical, the body yaws)",
    )
    parser.add_argument(
        "--tail-bias", type=float, default=0.0,
        help="planar model: tail bias theta0 [rad], theta_cmd = theta0 - A sin(2 pi f t); > 0 turns clockwise",
    )
    parser.add_argument("--duration", type=float, default=30.0, help="episode length [s] (default 30)")
    parser.add_argument("--steady-start", type=float, default=15.0, help="start of the steady window [s] (default 15)")
    parser.add_argument(
        "--episode-mode",
        choices=EPISODE_MODES,
        default="window",
        help="window: --duration from the launch, means over the window (the paper's episode; default); "
        "periodic: the steady swim's tail cycle solved for (batch only; --duration is the longest fallback march)",
    )
    parser.add_argument(
        "--integrator",
        choices=("batch", "reference"),
        default=None,
        help="batch: compiled RK4 (fast; default); reference: scipy DOP853 at tight tolerance",
    )
    parser.add_argument(
        "--steps-per-cycle",
        type=int,
        default=DEFAULT_STEPS_PER_CYCLE,
        help=f"RK4 steps per tail cycle, 4 to {MAX_STEPS_PER_CYCLE} (batch only; default {DEFAULT_STEPS_PER_CYCLE})",
    )
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        design = design_from_arguments(args)
        settings = EpisodeSettings(duration_s=args.duration, steady_start_s=args.steady_start, episode_mode=args.episode_mode)
        if args.episode_mode == "periodic" and args.integrator == "reference":
            raise ValueError("--episode-mode periodic needs the batch integrator")
        if not 4 <= args.steps_per_cycle <= MAX_STEPS_PER_CYCLE:
            raise ValueError(f"--steps-per-cycle = {args.steps_per_cycle} is invalid: must be in [4, {MAX_STEPS_PER_CYCLE}]")
        options = PRESETS[args.model]
        if args.tail_bias != 0.0:
            if not options.body_yaw:
                raise ValueError("--tail-bias needs --model planar")
            options = options.replace(tail_bias_rad=args.tail_bias)
    except (DesignError, ValueError) as error:
        print(f"ucika-evaluate: error: {error}", file=sys.stderr)
        return 2
    if args.integrator == "reference":
        if options.is_paper:
            metrics = evaluate_reference(design, settings)
        elif options.body_yaw:
            metrics = evaluate_planar_reference(design, settings, options=options, planar=options.planar)[0]
        else:
            metrics = evaluate_physical_reference(design, settings, options=options)
    else:
        metrics = evaluate_batch([design], settings, steps_per_cycle=args.steps_per_cycle, options=options).episode(0)
    print(metrics.to_json())
    return 0 if metrics.ok else 1


if __name__ == "__main__":
    sys.exit(main())
