"""``ucika-figures``: draw the paper's Figures 7, 8 and 9 from the canonical model as PNG."""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

from ucika_sim.physics.batch import simulate_trajectory
from ucika_sim.physics.design import TABLE1, Design
from ucika_sim.physics.episode import EpisodeSettings

#: The paper's steady-state speed for Table 1 [m/s], drawn as a reference line.
PAPER_SPEED_MPS = 0.14

AMPLITUDES_RAD = (math.pi / 90, math.pi / 60, math.pi / 45, math.pi / 36)
FREQUENCIES_HZ = (1.0, 1.502, 2.0, 2.5)


def figure7(ax_x, ax_y, design: Design, settings: EpisodeSettings):
    """x1 and y1 against time (the paper's Figure 7)."""
    trajectory = simulate_trajectory(design, settings, sample_period_s=0.01)
    ax_x.plot(trajectory.time_s, trajectory.x_m, color="tab:blue")
    ax_x.set_ylabel("x1 [m]")
    ax_x.set_title("Figure 7: displacement, Table 1 design")
    ax_y.plot(trajectory.time_s, trajectory.y_m * 1000.0, color="tab:orange")
    ax_y.set_ylabel("y1 [mm]")
    ax_y.set_xlabel("time [s]")
    for axis in (ax_x, ax_y):
        axis.axvline(settings.steady_start_s, color="grey", linestyle=":", linewidth=1)
        axis.grid(alpha=0.3)


def speed_figure(axis, designs, labels, settings: EpisodeSettings, title: str):
    """dx1 against time for several designs, with the paper's 0.14 m/s line."""
    for design, label in zip(designs, labels):
        trajectory = simulate_trajectory(design, settings, sample_period_s=0.01)
        axis.plot(trajectory.time_s, trajectory.vx_mps, label=label, linewidth=1)
    axis.axhline(PAPER_SPEED_MPS, color="black", linestyle="--", linewidth=1, label="paper: 0.14 m/s")
    axis.set_xlabel("time [s]")
    axis.set_ylabel("dx1 [m/s]")
    axis.set_title(title)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)


def draw_figures(out_dir, settings: EpisodeSettings = EpisodeSettings()) -> list:
    """Write fig7.png, fig8.png, fig9.png into ``out_dir``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path

    fig, (ax_x, ax_y) = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
    figure7(ax_x, ax_y, TABLE1, settings)
    paths = [save(fig, "fig7.png")]
    for name, field, values, label, title in (
        ("fig8.png", "amplitude_rad", AMPLITUDES_RAD, lambda v: f"A = {math.degrees(v):.0f} deg", "Figure 8: speed for several tail amplitudes"),
        ("fig9.png", "frequency_hz", FREQUENCIES_HZ, lambda v: f"f = {v:g} Hz", "Figure 9: speed for several tail frequencies"),
    ):
        fig, axis = plt.subplots(figsize=(7, 4))
        speed_figure(axis, [TABLE1.replace(**{field: v}) for v in values], [label(v) for v in values], settings, title)
        paths.append(save(fig, name))
    return paths


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ucika-figures", description=__doc__)
    parser.add_argument("--out", default="figures", help="output folder (default: ./figures)")
    parser.add_argument("--duration", type=float, default=30.0, help="episode length [s]")
    args = parser.parse_args(argv)
    try:
        settings = EpisodeSettings(duration_s=args.duration, steady_start_s=min(15.0, args.duration / 2))
    except ValueError as error:
        print(f"ucika-figures: error: {error}", file=sys.stderr)
        return 2
    for path in draw_figures(args.out, settings):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
