"""The plots of ``ucika-bag analyse``: trajectory, speed, tail angle and spectra, beside the model's when compared."""

from __future__ import annotations

import pathlib

from ucika_sim.physics import analysis


def write_plots(folder, record, estimate_: analysis.SwimEstimate, comparison=None) -> list:
    """trajectory.png, speed.png, tail_angle.png and spectra.png in ``folder``; returns their paths.

    ``record`` is a :class:`ucika_sim.bag.analyse.SwimRecord`, ``comparison``
    a :class:`ucika_sim.bag.analyse.ModelComparison` or None.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pose_t, x, y = analysis.clean_series(record.pose_time_s, record.x_m, record.y_m, name="pose")
    joint_t, theta = analysis.clean_series(record.joint_time_s, record.tail_angle_rad, name="tail angle")
    origin = pose_t[0]
    model = comparison.trajectory if comparison else None
    paths = []

    def save(fig, name):
        fig.tight_layout()
        path = folder / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(x, y, label="bag")
    if model is not None:
        ax.plot(model.x_m, model.y_m, "--", label="model")
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="trajectory")
    ax.legend()
    save(fig, "trajectory.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    t, speed = analysis.speed_series(pose_t, x)
    ax.plot(t - origin, speed, lw=0.6, alpha=0.5, label="bag, instantaneous")
    ends, cycle_speed = analysis.cycle_average_speed(pose_t, x, estimate_.tail_frequency_hz)
    ax.plot(ends - origin, cycle_speed, "o-", ms=3, label="bag, per tail cycle")
    if model is not None:
        ax.plot(model.time_s, model.vx_mps, "--", lw=0.8, label="model")
    ax.axhline(estimate_.mean_speed_mps, color="k", lw=0.8, label=f"steady mean {estimate_.mean_speed_mps:.4g} m/s")
    ax.axvspan(estimate_.window_start_s, estimate_.window_end_s, color="0.9", zorder=0)
    ax.set(xlabel="time [s]", ylabel="forward speed [m/s]", title="speed")
    ax.legend(fontsize="small")
    save(fig, "speed.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(joint_t - origin, theta, lw=0.8, label="bag")
    if model is not None:
        ax.plot(model.time_s, model.tail[0], "--", lw=0.8, label="model")
    ax.set(xlabel="time [s]", ylabel="tail angle [rad]", title="tail angle")
    ax.legend()
    save(fig, "tail_angle.png")

    fig, ax = plt.subplots(figsize=(7, 3.5))
    spectrum = analysis.amplitude_spectrum(joint_t, theta)
    ax.plot(spectrum.frequency_hz, spectrum.amplitude, label="tail angle [rad]")
    speed_spectrum = analysis.amplitude_spectrum(t, speed)
    ax.plot(speed_spectrum.frequency_hz, speed_spectrum.amplitude, label="forward speed [m/s]")
    ax.axvline(estimate_.tail_frequency_hz, color="k", lw=0.6, ls=":", label=f"tail {estimate_.tail_frequency_hz:.4g} Hz")
    ax.set(xlabel="frequency [Hz]", ylabel="amplitude", title="spectra", xlim=(0, min(spectrum.frequency_hz[-1], 6 * estimate_.tail_frequency_hz)))
    ax.set_yscale("log")
    ax.legend(fontsize="small")
    save(fig, "spectra.png")
    return paths
