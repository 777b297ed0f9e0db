"""Swim metrics estimated from recorded signals (a bag of a simulated or a real swim).

The estimators take plain arrays (times in seconds, SI units) and know nothing
of bags or ROS, so a motion-capture pose and a motor's joint angle are
analysed exactly like the simulator's topics. The definitions follow
:mod:`ucika_sim.physics.metrics` where a recording allows it:

* the steady window ends at the last pose and holds the largest whole number
  of tail cycles after ``steady_start_s`` (as the physical model's episodes);
* mean speed is the X distance covered over that window divided by its length;
* time to steady is :func:`ucika_sim.physics.metrics.time_to_steady` of the pose's X at
  whole tail cycles from the time origin;
* the Strouhal number is ``2 f h / U`` with ``h = l2 sin(A)`` (and
  ``(l2 + 2 CC) sin(A)`` at the trailing edge), here with the estimated A and f.

The tail's frequency and amplitude come from the joint angle: the peak of its
windowed, zero-padded spectrum, refined by a least-squares sine fit over the
steady window (the spectral peak alone is quantised to the padded bin width).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from .metrics import time_to_steady

#: Fewest samples a signal needs for a spectrum or a fit.
MIN_SAMPLES = 8
#: Most uniform-grid points per sample a spectrum may resample onto (a lone
#: far-off time stamp would otherwise ask for a grid of billions of points).
MAX_GRID_RATIO = 16
#: Zero-padding factor of the spectrum (bin width 1 / (ZERO_PADDING * record length)).
ZERO_PADDING = 8


class SignalError(ValueError):
    """A recorded signal cannot be analysed (too short, not finite, no time span)."""


def clean_series(time_s, *values, name: str = "signal"):
    """Sorted, finite samples with strictly increasing times.

    Parameters
    ----------
    time_s : array_like, shape (n,)
        Sample times [s], in any order.
    *values : array_like, each shape (n,)
        Signals sampled at ``time_s``.
    name : str
        What the signal is, for the error message.

    Returns
    -------
    tuple of ndarray
        ``(time_s, *values)``, each shape (m,), m <= n: samples with a
        non-finite time or value dropped, and of samples sharing a time stamp
        only the first (a re-sent message) kept.

    Raises
    ------
    SignalError
        Fewer than :data:`MIN_SAMPLES` samples remain, or they span no time.
    """
    time_s = np.asarray(time_s, dtype=float)
    arrays = [np.asarray(v, dtype=float) for v in values]
    for array in arrays:
        if array.shape != time_s.shape:
            raise SignalError(f"{name}: {array.shape[0] if array.ndim else 0} values for {time_s.shape[0]} times")
    keep = np.isfinite(time_s)
    for array in arrays:
        keep &= np.isfinite(array)
    order = np.argsort(time_s[keep], kind="stable")
    time_s = time_s[keep][order]
    arrays = [array[keep][order] for array in arrays]
    _, first = np.unique(time_s, return_index=True)
    time_s = time_s[first]
    arrays = [array[first] for array in arrays]
    if len(time_s) < MIN_SAMPLES:
        raise SignalError(f"{name}: {len(time_s)} usable samples, need at least {MIN_SAMPLES}")
    if time_s[-1] <= time_s[0]:
        raise SignalError(f"{name}: the samples span no time")
    return (time_s, *arrays)


@dataclass(frozen=True)
class Spectrum:
    """One-sided amplitude spectrum of a signal (a sine of amplitude A peaks near A)."""

    frequency_hz: np.ndarray  # (k,)
    amplitude: np.ndarray  # (k,), in the signal's unit


def amplitude_spectrum(time_s, values, zero_padding: int = ZERO_PADDING, name: str = "signal") -> Spectrum:
    """Hann-windowed amplitude spectrum of a (possibly unevenly) sampled signal.

    The samples are linearly interpolated onto a uniform grid of their median
    spacing, the mean is removed, and the record is zero-padded to
    ``zero_padding`` times its length.
    """
    time_s, values = clean_series(time_s, values, name=name)
    step = float(np.median(np.diff(time_s)))
    if (time_s[-1] - time_s[0]) / step > MAX_GRID_RATIO * len(time_s):
        raise SignalError(
            f"{name}: samples too unevenly spaced for a spectrum (median step {step:.3g} s over {time_s[-1] - time_s[0]:.6g} s,"
            f" {len(time_s)} samples)"
        )
    grid = np.arange(time_s[0], time_s[-1] + 0.5 * step, step)
    uniform = np.interp(grid, time_s, values)
    uniform -= uniform.mean()
    window = np.hanning(len(grid))
    n_fft = 1 << int(math.ceil(math.log2(len(grid) * max(int(zero_padding), 1))))
    spectrum = np.abs(np.fft.rfft(uniform * window, n_fft)) * 2.0 / window.sum()
    return Spectrum(np.fft.rfftfreq(n_fft, step), spectrum)


def spectral_peak_hz(spectrum: Spectrum) -> float:
    """Frequency of the highest non-DC peak [Hz], refined by a parabola through its three bins."""
    amplitude = spectrum.amplitude
    if len(amplitude) < 3:
        raise SignalError("spectrum: too few bins for a peak")
    k = int(np.argmax(amplitude[1:-1])) + 1
    left, centre, right = amplitude[k - 1 : k + 2]
    curvature = left - 2.0 * centre + right
    offset = 0.5 * (left - right) / curvature if curvature < 0 else 0.0
    bin_hz = spectrum.frequency_hz[1] - spectrum.frequency_hz[0]
    return float(spectrum.frequency_hz[k] + offset * bin_hz)


@dataclass(frozen=True)
class SineFit:
    """``offset + amplitude * sin(2 pi frequency t + phase)`` fitted to a signal."""

    frequency_hz: float
    amplitude: float
    phase_rad: float
    offset: float
    rms_residual: float  # same unit as the signal


def fit_sine(time_s, values, frequency_guess_hz: float) -> SineFit:
    """Least-squares sine fit with the frequency free, started at ``frequency_guess_hz``.

    Times are taken relative to their midpoint, which decouples the phase
    from the frequency and keeps the problem well conditioned.
    """
    time_s, values = clean_series(time_s, values)
    if not (math.isfinite(frequency_guess_hz) and frequency_guess_hz > 0):
        raise SignalError(f"sine fit: frequency guess {frequency_guess_hz!r} Hz is not positive")
    t = time_s - 0.5 * (time_s[0] + time_s[-1])

    def linear_fit(frequency):
        basis = np.column_stack([np.ones_like(t), np.sin(2 * np.pi * frequency * t), np.cos(2 * np.pi * frequency * t)])
        return np.linalg.lstsq(basis, values, rcond=None)[0]

    offset, s, c = linear_fit(frequency_guess_hz)

    def residual(p):
        return p[0] + p[1] * np.sin(2 * np.pi * p[3] * t) + p[2] * np.cos(2 * np.pi * p[3] * t) - values

    span = time_s[-1] - time_s[0]
    # one spectral bin either side: a fit that wanders further has locked onto noise
    low, high = max(frequency_guess_hz - 1.0 / span, 0.5 * frequency_guess_hz), frequency_guess_hz + 1.0 / span
    result = least_squares(residual, [offset, s, c, frequency_guess_hz], bounds=([-np.inf] * 3 + [low], [np.inf] * 3 + [high]), x_scale="jac")
    offset, s, c, frequency = result.x
    # s sin(w t') + c cos(w t') = A sin(w t' + atan2(c, s)) with t' = t - midpoint
    phase = math.atan2(c, s) - 2 * np.pi * frequency * 0.5 * (time_s[0] + time_s[-1])
    return SineFit(
        frequency_hz=float(frequency),
        amplitude=float(math.hypot(s, c)),
        phase_rad=float(math.remainder(phase, 2 * np.pi)),
        offset=float(offset),
        rms_residual=float(np.sqrt(np.mean(result.fun**2))),
    )


def tail_harmonic(time_s, angle_rad, fit_from_s: float | None = None) -> SineFit:
    """Frequency [Hz] and amplitude [rad] of a tail's joint angle.

    The spectral peak of the whole record seeds a sine fit over the samples
    from ``fit_from_s`` on (all of them when None), so a start-up transient
    does not bias the amplitude.
    """
    time_s, angle_rad = clean_series(time_s, angle_rad, name="tail angle")
    guess = spectral_peak_hz(amplitude_spectrum(time_s, angle_rad, name="tail angle"))
    if guess * (time_s[-1] - time_s[0]) < 2.0:
        raise SignalError(f"tail angle: does not oscillate over the record (strongest frequency {guess:.3g} Hz, under two cycles)")
    if fit_from_s is not None and np.count_nonzero(time_s >= fit_from_s) >= MIN_SAMPLES:
        keep = time_s >= fit_from_s
        time_s, angle_rad = time_s[keep], angle_rad[keep]
    return fit_sine(time_s, angle_rad, guess)


def steady_window(end_s: float, steady_start_s: float, frequency_hz: float) -> tuple:
    """(start, end) [s] of the steady window: whole tail cycles after ``steady_start_s`` up to ``end_s``.

    The same rule as :func:`ucika_sim.physics.metrics.whole_cycle_window_start`; with
    less than one cycle after ``steady_start_s`` the window is
    ``(steady_start_s, end_s)``.
    """
    cycles = math.floor((end_s - steady_start_s) * frequency_hz * (1 + 1e-12)) if frequency_hz > 0 else 0
    if cycles < 1:
        return steady_start_s, end_s
    return end_s - cycles / frequency_hz, end_s


def window_mean(time_s, values, start_s: float, end_s: float) -> float:
    """Time average of a sampled signal over [start_s, end_s] (trapezoidal, ends interpolated)."""
    time_s, values = clean_series(time_s, values)
    if not (time_s[0] <= start_s < end_s <= time_s[-1]):
        raise SignalError(f"window {start_s:g} to {end_s:g} s is not inside the record ({time_s[0]:g} to {time_s[-1]:g} s)")
    inside = (time_s > start_s) & (time_s < end_s)
    t = np.concatenate([[start_s], time_s[inside], [end_s]])
    v = np.concatenate([[np.interp(start_s, time_s, values)], values[inside], [np.interp(end_s, time_s, values)]])
    return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)) / (end_s - start_s))


def _overlap_mean(time_s, values, start_s: float, end_s: float) -> float:
    """:func:`window_mean` over the part of the window a signal covers (topics of one swim start
    and stop a sample apart); NaN if it covers less than half of it."""
    start, end = max(start_s, time_s[0]), min(end_s, time_s[-1])
    if end - start < 0.5 * (end_s - start_s):
        return math.nan
    return window_mean(time_s, values, start, end)


@dataclass(frozen=True)
class SwimEstimate:
    """What a recording says about a swim (SI units; NaN where it was not recorded)."""

    tail_frequency_hz: float
    tail_amplitude_rad: float
    tail_offset_rad: float
    mean_speed_mps: float
    speed_body_lengths: float
    time_to_steady_s: float
    y_offset_m: float
    y_fluctuation_m: float
    strouhal: float
    strouhal_trailing_edge: float
    mean_fin_force_x_n: float
    rms_fin_force_y_n: float
    mean_tail_power_w: float
    mean_electrical_power_w: float
    window_start_s: float
    window_end_s: float
    record_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def whole_cycle_times(time_s, origin_s: float, frequency_hz: float):
    """Whole tail cycles from ``origin_s``: (how many end before the first sample, the times of
    those from the first sample to the last, shape (k,)).

    The cycles before the first sample are only counted (an origin far before
    the record must not become a grid over the gap); ``k`` is at most
    :data:`MAX_GRID_RATIO` per sample, else :class:`SignalError` names the cap.
    """
    first, last = float(time_s[0]), float(time_s[-1])
    unseen = max(int(math.ceil((first - origin_s) * frequency_hz)), 0)
    total = int(math.floor((last - origin_s) * frequency_hz)) + 1
    if total - unseen > MAX_GRID_RATIO * len(time_s):
        raise SignalError(
            f"pose: {total - unseen} tail cycles at {frequency_hz:.3g} Hz over {len(time_s)} samples"
            f" (cap: MAX_GRID_RATIO = {MAX_GRID_RATIO} per sample)"
        )
    cycle_times = origin_s + np.arange(unseen, total) / frequency_hz
    early = cycle_times < first  # a cycle the rounding of the count above put on the wrong side
    return unseen + int(np.count_nonzero(early)), cycle_times[~early]


def estimate_swim(
    pose_time_s,
    x_m,
    y_m,
    joint_time_s,
    tail_angle_rad,
    *,
    steady_start_s: float | None = None,
    time_origin_s: float | None = None,
    peduncle_length_m: float | None = None,
    fin_half_chord_m: float | None = None,
    body_length_m: float | None = None,
    tail_velocity_rad_s=None,
    tail_effort_nm=None,
    fin_force=None,
    electrical_power=None,
) -> SwimEstimate:
    """The project's metrics estimated from a recorded swim.

    Parameters
    ----------
    pose_time_s, x_m, y_m : array_like, shape (n,)
        Body position in the world frame (X forward) [m] at its times [s].
    joint_time_s, tail_angle_rad : array_like, shape (m,)
        The tail joint's angle [rad] at its times [s].
    steady_start_s : float, optional
        Start of the steady window, relative to the time origin [s]; default
        half of the pose record (the paper's 15 s of 30).
    time_origin_s : float, optional
        Time of the swim's start (t = 0 of an episode) [s]; default the first pose.
    peduncle_length_m, fin_half_chord_m : float, optional
        l2 and CC of the design, for the Strouhal numbers (NaN without them).
    body_length_m : float, optional
        l1, for the speed in body lengths per second.
    tail_velocity_rad_s, tail_effort_nm : array_like, shape (m,), optional
        The joint's rate [rad/s] and torque [N m] at ``joint_time_s``: the mean
        tail power is their product's mean over the window.
    fin_force : tuple (time_s, force_x_n, force_y_n) of arrays, optional
        The fin's force on the body in the body frame [N].
    electrical_power : tuple (time_s, power_w) of arrays, optional
        The motor driver's electrical power [W].
    """
    pose_time_s, x_m, y_m = clean_series(pose_time_s, x_m, y_m, name="pose")
    origin = float(pose_time_s[0] if time_origin_s is None else time_origin_s)
    end = float(pose_time_s[-1])
    if not (math.isfinite(origin) and origin < end):
        raise SignalError(f"time origin {origin:g} s is not before the last pose ({end:g} s)")
    if steady_start_s is None:
        steady_start_s = 0.5 * (end - origin)
    if not (0.0 <= steady_start_s < end - origin):
        raise SignalError(f"steady start {steady_start_s:g} s is outside the pose record (0 to {end - origin:g} s)")
    tail = tail_harmonic(joint_time_s, tail_angle_rad, fit_from_s=origin + steady_start_s)
    frequency, amplitude = tail.frequency_hz, tail.amplitude
    start, end = steady_window(end, origin + steady_start_s, frequency)
    if start < pose_time_s[0]:
        # np.interp would hold the first pose's X over the gap: a speed from poses never recorded
        raise SignalError(
            f"time origin {origin:g} s and steady start {steady_start_s:g} s put the steady window's start at"
            f" {start:g} s, before the first pose ({pose_time_s[0]:g} s)"
        )
    mean_speed = (np.interp(end, pose_time_s, x_m) - np.interp(start, pose_time_s, x_m)) / (end - start)

    unseen, cycle_times = whole_cycle_times(pose_time_s, origin, frequency)
    cycle_x = np.interp(cycle_times, pose_time_s, x_m)
    # cycles before the first pose are not seen; count the steady time from the origin all the same
    steady_time = float(time_to_steady(cycle_x[None, :], np.array([frequency]))[0]) + unseen / frequency

    y_offset = window_mean(pose_time_s, y_m, start, end)
    y_square = window_mean(pose_time_s, y_m**2, start, end)
    nan = math.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        strouhal = 2 * frequency * peduncle_length_m * math.sin(amplitude) / mean_speed if peduncle_length_m and mean_speed > 0 else nan
        trailing = (
            2 * frequency * (peduncle_length_m + 2 * fin_half_chord_m) * math.sin(amplitude) / mean_speed
            if peduncle_length_m and fin_half_chord_m and mean_speed > 0
            else nan
        )

    tail_power = nan
    if tail_velocity_rad_s is not None and tail_effort_nm is not None:
        t, rate, effort = clean_series(joint_time_s, tail_velocity_rad_s, tail_effort_nm, name="tail rate and torque")
        tail_power = _overlap_mean(t, rate * effort, start, end)
    fin_x = fin_y_rms = nan
    if fin_force is not None:
        t, fx, fy = clean_series(*fin_force, name="fin force")
        fin_x = _overlap_mean(t, fx, start, end)
        fin_y_rms = math.sqrt(_overlap_mean(t, fy**2, start, end))
    electrical = nan
    if electrical_power is not None:
        electrical = _overlap_mean(*clean_series(*electrical_power, name="electrical power"), start, end)

    return SwimEstimate(
        tail_frequency_hz=frequency,
        tail_amplitude_rad=amplitude,
        tail_offset_rad=tail.offset,
        mean_speed_mps=float(mean_speed),
        speed_body_lengths=float(mean_speed / body_length_m) if body_length_m else nan,
        time_to_steady_s=steady_time,
        y_offset_m=y_offset,
        y_fluctuation_m=math.sqrt(max(y_square - y_offset**2, 0.0)),
        strouhal=float(strouhal),
        strouhal_trailing_edge=float(trailing),
        mean_fin_force_x_n=fin_x,
        rms_fin_force_y_n=fin_y_rms,
        mean_tail_power_w=tail_power,
        mean_electrical_power_w=electrical,
        window_start_s=start - origin,
        window_end_s=end - origin,
        record_s=float(pose_time_s[-1] - origin),
    )


def speed_series(time_s, x_m):
    """Forward speed [m/s] at the samples (central differences), shape (n,)."""
    time_s, x_m = clean_series(time_s, x_m, name="pose")
    return time_s, np.gradient(x_m, time_s)


def cycle_average_speed(time_s, x_m, frequency_hz: float, time_origin_s: float | None = None):
    """Speed averaged over each whole tail cycle: (cycle end times (k,) [s], speeds (k,) [m/s])."""
    time_s, x_m = clean_series(time_s, x_m, name="pose")
    origin = time_s[0] if time_origin_s is None else time_origin_s
    _unseen, ends = whole_cycle_times(time_s, origin, frequency_hz)
    x = np.interp(ends, time_s, x_m)
    return ends[1:], np.diff(x) * frequency_hz
