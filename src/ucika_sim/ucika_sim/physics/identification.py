"""Fitting the physical model's fluid coefficients to recorded swims (output-error least squares).

The recorded tail angle is the input; the model (the physical model with the
tail following that angle, heading held) is integrated over each segment of
the record and its positions are compared with the recorded ones. The
segments are the multiple shooting of the identification literature: each
starts from its own state (position and velocity, fitted with the
coefficients), so a long record never has to be followed from one start and
an error early in it does not spoil the rest. ``scipy.optimize.least_squares``
solves the problem (trust region reflective, bounds, a robust ``soft_l1``
loss), its finite-difference Jacobian grouped by segment (a segment's start
moves that segment's residuals only). The standard errors and correlations
come from the Jacobian at the optimum (Gauss-Newton covariance scaled by the
residual variance); coefficients that cannot be told apart are named.

Units are SI; times in seconds; angles in radians. Nothing here imports ROS:
:mod:`ucika_sim.bag.fit` reads bags into :class:`Swim` records.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from .design import Design, FixedConstants
from .model import physical_coefficients, physical_dynamics
from .model_options import PHYSICAL, ModelOptions, MotorParameters, STAND_IN_MOTOR

#: The coefficients a fit may estimate: ModelOptions field -> (symbol, lower, upper). The bounds
#: hold MODEL.md's bands (C_D0 0.02-0.05, C_Dn about 1.2, k_B 1-1.5, C_Dp about 1.2) with room
#: on both sides: a value on a bound is named, as the band may be wrong for a robot.
FIT_PARAMETERS = {
    "fin_profile_drag_coefficient": ("C_D0", 0.0, 0.2),
    "fin_crossflow_drag_coefficient": ("C_Dn", 0.0, 3.0),
    "body_drag_factor": ("k_B", 0.5, 3.0),
    "peduncle_drag_coefficient": ("C_Dp", 0.0, 3.0),
}
#: What ``ucika-bag fit`` estimates unless told otherwise.
DEFAULT_FIT = ("fin_profile_drag_coefficient", "fin_crossflow_drag_coefficient", "body_drag_factor")
#: Integration step [s]: 1/400 of a 1.5 Hz stroke; halving it moves a fitted coefficient by < 1e-4.
DEFAULT_STEP_S = 0.0025
#: Default segment length [s] of the multiple shooting.
DEFAULT_SEGMENT_S = 6.0
#: |correlation| above which two coefficients are named as not told apart.
CORRELATION_LIMIT = 0.95
#: Reduced chi-square above which the residuals say the model does not explain the swim.
MISMATCH_CHI2 = 4.0
#: Most segments one fit takes: the Jacobian holds 4 columns per segment (400 segments: 40 min of record at 6 s).
MAX_SEGMENTS = 400


class FitError(ValueError):
    """A record or request the fit cannot use; the message names what is wrong."""


@dataclass
class Swim:
    """One recorded swim: body positions and the tail angle, each with its own times (sorted).

    ``pose_time_s`` (n,), ``x_m`` (n,), ``y_m`` (n,); ``joint_time_s`` (k,), ``tail_angle_rad`` (k,).
    """

    name: str
    pose_time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    joint_time_s: np.ndarray
    tail_angle_rad: np.ndarray

    def __post_init__(self):
        for key in ("pose_time_s", "x_m", "y_m", "joint_time_s", "tail_angle_rad"):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.ndim != 1 or not np.all(np.isfinite(value)):
                raise FitError(f"{self.name}: {key} must be a finite 1-D array")
            setattr(self, key, value)
        if not (len(self.pose_time_s) == len(self.x_m) == len(self.y_m)) or len(self.joint_time_s) != len(self.tail_angle_rad):
            raise FitError(f"{self.name}: a stream's times and values differ in length")
        for key in ("pose_time_s", "joint_time_s"):
            if len(getattr(self, key)) < 20 or np.any(np.diff(getattr(self, key)) <= 0):
                raise FitError(f"{self.name}: {key} needs at least 20 increasing times")


@dataclass
class Segment:
    """A stretch of one swim integrated from its own start: the tail on the step grid, the poses inside it."""

    swim: str
    start_s: float
    step_s: float
    n_steps: int
    tail: np.ndarray  # (2 n_steps + 1, 3): theta, dtheta, ddtheta at every half step
    pose_time_s: np.ndarray  # (m,) within [start, start + n_steps step]
    x_m: np.ndarray
    y_m: np.ndarray
    initial: np.ndarray  # (4,) x0, y0, vx0, vy0 from the poses: the first guess


@numba.njit(cache=True, nogil=True, error_model="numpy")
def integrate_segment(state0, step, n_steps, tail, c, side_force_n):
    """RK4 of the kinematic-tail physical model; positions and velocities at every step, shape (n_steps + 1, 4).

    ``tail`` (2 n_steps + 1, 3) is theta, dtheta, ddtheta at every half step; ``side_force_n``
    adds a steady force along Y on the body that the model does not have (0 for the model itself;
    a test uses it to make a swim the model cannot represent: a cross-current's push). Non-finite
    from where it diverged.
    """
    out = np.full((n_steps + 1, 4), np.nan)
    s = state0.copy()
    out[0] = s
    k = np.empty((4, 4))
    stage = np.empty(4)
    mass = c[6]
    for i in range(n_steps):
        for q in range(4):
            if q == 0:
                stage[:] = s
            elif q < 3:
                stage[:] = s + 0.5 * step * k[q - 1]
            else:
                stage[:] = s + step * k[2]
            j = 2 * i + (0 if q == 0 else (1 if q < 3 else 2))
            ax, ay = physical_dynamics(stage[2], stage[3], tail[j, 0], tail[j, 1], tail[j, 2], c)[:2]
            k[q, 0] = stage[2]
            k[q, 1] = stage[3]
            k[q, 2] = ax
            k[q, 3] = ay + side_force_n / mass
        for q in range(4):
            s[q] += step / 6.0 * (k[0, q] + 2.0 * (k[1, q] + k[2, q]) + k[3, q])
        if not (math.isfinite(s[0]) and math.isfinite(s[2]) and abs(s[2]) < 100.0 and abs(s[3]) < 100.0):
            return out
        out[i + 1] = s
    return out


def discrepancy_spline(time_s, values, noise):
    """A smoothing spline (``scipy.interpolate.make_smoothing_spline``) through ``values``, as smooth
    as their stated noise allows: the largest weight whose residual RMS stays within ``noise`` (the
    discrepancy principle; the spline's own cross-validation smoothed a clean 1.5 Hz stroke flat)."""
    best = None
    for lam in np.logspace(-14, 2, 33):
        spline = make_smoothing_spline(time_s, values, lam=lam)
        if np.sqrt(np.mean((spline(time_s) - values) ** 2)) > noise and best is not None:
            break
        best = spline
    return best


def tail_spline(swim: Swim, angle_noise_rad: float):
    """The tail angles' :func:`discrepancy_spline`: an encoder's noise differentiated twice would
    swamp the fin's added-mass force."""
    return discrepancy_spline(swim.joint_time_s, swim.tail_angle_rad, angle_noise_rad)


def tail_motion(spline, times_s: np.ndarray) -> np.ndarray:
    """theta, dtheta, ddtheta [rad, rad/s, rad/s^2] of a tail spline or :class:`HarmonicTail` at ``times_s`` (p,), shape (p, 3)."""
    return np.stack([spline(times_s), spline.derivative(1)(times_s), spline.derivative(2)(times_s)], axis=-1)


#: Harmonics of a periodic tail fitted to the recorded angles, at most.
TAIL_HARMONICS = 5
#: A harmonic is kept when its amplitude is this many standard errors (the residual's, per harmonic).
SIGNIFICANT_HARMONIC = 5.0


@dataclass
class HarmonicTail:
    """theta(t) = c0 + sum_k a_k cos(k w t) + b_k sin(k w t): a periodic gait, differentiated exactly."""

    angular_frequency_rad_s: float
    coefficients: np.ndarray  # (1 + 2 K,): c0, a_1, b_1, ..., a_K, b_K
    order: int = 0

    def _basis(self, t):
        t = np.asarray(t, dtype=float)
        columns = [np.full(t.shape, 1.0 if self.order == 0 else 0.0)]
        for k in range(1, (len(self.coefficients) - 1) // 2 + 1):
            w = k * self.angular_frequency_rad_s
            # the order-th derivative of cos and sin: a quarter turn of phase per order, times w^order
            columns += [w**self.order * np.cos(w * t + self.order * np.pi / 2), w**self.order * np.sin(w * t + self.order * np.pi / 2)]
        return np.stack(columns, axis=-1)

    def __call__(self, t):
        return self._basis(t) @ self.coefficients

    def derivative(self, order: int = 1):
        return HarmonicTail(self.angular_frequency_rad_s, self.coefficients, self.order + order)


def harmonic_tail(time_s: np.ndarray, angle_rad: np.ndarray, harmonics: int = TAIL_HARMONICS):
    """The periodic tail closest to the samples (frequency refined from the spectrum's peak), and its residual RMS [rad]."""
    from scipy.optimize import minimize_scalar

    t = time_s - time_s[0]
    spacing = np.median(np.diff(t))
    grid = np.arange(0.0, t[-1], spacing)
    spectrum = np.abs(np.fft.rfft(np.interp(grid, t, angle_rad) - np.mean(angle_rad)))
    frequencies = np.fft.rfftfreq(len(grid), spacing)
    peak = frequencies[1 + np.argmax(spectrum[1:])]

    def fitted(w):
        model = HarmonicTail(w, np.zeros(1 + 2 * harmonics))
        basis = model._basis(t)
        coefficients = np.linalg.lstsq(basis, angle_rad, rcond=None)[0]
        return HarmonicTail(w, coefficients), float(np.sqrt(np.mean((basis @ coefficients - angle_rad) ** 2)))

    resolution = 2.0 * np.pi * (frequencies[1] if len(frequencies) > 1 else 1.0)
    best = minimize_scalar(lambda w: fitted(w)[1], bounds=(2 * np.pi * peak - resolution, 2 * np.pi * peak + resolution),
                           method="bounded", options={"xatol": 1e-9})
    tail, rms = fitted(best.x)
    # A harmonic within its noise only adds noise, k^2 times amplified in the acceleration the fin's
    # added mass feels: kept are the ones above SIGNIFICANT_HARMONIC standard errors (and all below them).
    standard_error = rms * np.sqrt(2.0 / len(t))
    amplitudes = np.hypot(tail.coefficients[1::2], tail.coefficients[2::2])
    significant = np.flatnonzero(amplitudes > SIGNIFICANT_HARMONIC * standard_error)
    keep = int(significant[-1]) + 1 if len(significant) else 1
    if keep < harmonics:
        tail, rms = harmonic_tail(time_s, angle_rad, keep)[0].tail, None
        rms = float(np.sqrt(np.mean((tail(t) - angle_rad) ** 2)))
    return _Shifted(tail, time_s[0]), rms


@dataclass
class _Shifted:
    """A tail model in time since ``origin_s``."""

    tail: HarmonicTail
    origin_s: float

    def __call__(self, t):
        return self.tail(np.asarray(t, dtype=float) - self.origin_s)

    def derivative(self, order: int = 1):
        return _Shifted(self.tail.derivative(order), self.origin_s)


def tail_model(swim: Swim, angle_noise_rad: float):
    """The tail motion of a swim: its periodic gait where the harmonics explain the angles to within
    twice the stated noise (no smoothing bias in the rates), else :func:`tail_spline`; and which."""
    periodic, rms = harmonic_tail(swim.joint_time_s, swim.tail_angle_rad)
    if rms <= 2.0 * angle_noise_rad:
        return periodic, "harmonic"
    return tail_spline(swim, angle_noise_rad), "spline"


def _initial_state(time_s, x, y, start):
    """x, y, vx, vy at ``start`` from a line through the poses of its first 0.2 s."""
    near = (time_s >= start) & (time_s <= start + 0.2)
    if near.sum() < 3:
        near = np.argsort(np.abs(time_s - start))[:3]
    t = time_s[near] - start
    vx, x0 = np.polyfit(t, x[near], 1)
    vy, y0 = np.polyfit(t, y[near], 1)
    return np.array([x0, y0, vx, vy])


def make_segments(swim: Swim, segment_s: float = DEFAULT_SEGMENT_S, step_s: float = DEFAULT_STEP_S, skip_s: float = 0.0,
                  angle_noise_rad: float = 0.002) -> list:
    """The swim cut into segments of about ``segment_s`` (the last may be longer), from ``skip_s``
    after its first pose to the end of both streams; each needs 1 s and 20 poses."""
    if not (math.isfinite(segment_s) and segment_s >= 1.0):
        raise FitError(f"segment_s = {segment_s!r} is invalid: must be at least 1 s")
    start = max(swim.pose_time_s[0], swim.joint_time_s[0]) + skip_s
    end = min(swim.pose_time_s[-1], swim.joint_time_s[-1])
    if end - start < 1.0:
        raise FitError(f"{swim.name}: the pose and tail streams overlap for {max(end - start, 0.0):.2f} s, need at least 1 s")
    n_segments = max(1, int((end - start) // segment_s))
    spline, _kind = tail_model(swim, angle_noise_rad)
    bounds = np.linspace(start, end, n_segments + 1)
    segments = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        n_steps = max(1, int((b - a) / step_s))
        inside = (swim.pose_time_s >= a) & (swim.pose_time_s <= a + n_steps * step_s)
        if inside.sum() < 20:
            raise FitError(f"{swim.name}: {inside.sum()} poses between {a:.2f} s and {b:.2f} s, need at least 20 per segment")
        tail = tail_motion(spline, a + 0.5 * step_s * np.arange(2 * n_steps + 1))
        segments.append(Segment(swim.name, a, step_s, n_steps, tail, swim.pose_time_s[inside], swim.x_m[inside], swim.y_m[inside],
                                _initial_state(swim.pose_time_s, swim.x_m, swim.y_m, a)))
    return segments


def simulate_segment(segment: Segment, c: np.ndarray, state0):
    """Positions and velocities at the segment's pose times, shape (m, 4)."""
    states = integrate_segment(np.asarray(state0, dtype=float), segment.step_s, segment.n_steps, segment.tail, c, 0.0)
    grid = segment.start_s + segment.step_s * np.arange(segment.n_steps + 1)
    return np.stack([np.interp(segment.pose_time_s, grid, states[:, q]) for q in range(4)], axis=-1)


@dataclass
class FitProblem:
    """What is fitted and to what: the design, the model around the fitted coefficients, the noise."""

    design: Design
    names: tuple = DEFAULT_FIT
    options: ModelOptions = PHYSICAL.replace(tail_model="kinematic")
    motor: MotorParameters = STAND_IN_MOTOR
    constants: FixedConstants = FixedConstants()
    position_noise_m: float = 0.001

    def __post_init__(self):
        unknown = [name for name in self.names if name not in FIT_PARAMETERS]
        if unknown or not self.names or len(set(self.names)) != len(self.names):
            raise FitError(f"coefficients to fit {list(self.names)} are invalid: choose some of {', '.join(FIT_PARAMETERS)}")
        if not (math.isfinite(self.position_noise_m) and self.position_noise_m > 0):
            raise FitError(f"position_noise_m = {self.position_noise_m!r} is invalid: must be finite and > 0")
        self.options = self.options.replace(tail_model="kinematic", body_yaw=False)

    @property
    def lower(self):
        return np.array([FIT_PARAMETERS[name][1] for name in self.names])

    @property
    def upper(self):
        return np.array([FIT_PARAMETERS[name][2] for name in self.names])

    def coefficients(self, values) -> np.ndarray:
        options = self.options.replace(**{name: float(v) for name, v in zip(self.names, values)})
        return physical_coefficients(self.design.as_array(), options, self.motor, self.constants)

    def start(self):
        return np.array([getattr(self.options, name) for name in self.names], dtype=float)


@dataclass
class FitResult:
    """The fitted coefficients and how well they are known.

    ``values``, ``standard_errors`` by field name; ``correlation`` (n, n) in ``names`` order;
    ``segment_states`` (segments, 4); ``residual_rms_m`` per swim; ``reduced_chi2`` (1 for
    residuals at the stated noise); ``on_bounds`` and ``not_told_apart`` name what limits the answer.
    """

    names: tuple
    values: dict
    standard_errors: dict
    correlation: np.ndarray
    segment_states: np.ndarray
    residual_rms_m: dict
    reduced_chi2: float
    on_bounds: list
    not_told_apart: list
    evaluations: int
    message: str
    validation: dict = field(default_factory=dict)

    @property
    def model_mismatch(self) -> bool:
        return self.reduced_chi2 > MISMATCH_CHI2

    def interval_95(self, name):
        se = self.standard_errors[name]
        return self.values[name] - 1.96 * se, self.values[name] + 1.96 * se


def _residuals(problem: FitProblem, segments, theta, n):
    c = problem.coefficients(theta[:n])
    parts = []
    for k, segment in enumerate(segments):
        simulated = simulate_segment(segment, c, theta[n + 4 * k: n + 4 * k + 4])
        error = np.concatenate([simulated[:, 0] - segment.x_m, simulated[:, 1] - segment.y_m]) / problem.position_noise_m
        parts.append(np.where(np.isfinite(error), error, 1e6))  # a diverged candidate: far off, not NaN
    return np.concatenate(parts)


def _sparsity(segments, n):
    rows = sum(2 * len(s.pose_time_s) for s in segments)
    pattern = lil_matrix((rows, n + 4 * len(segments)), dtype=int)
    pattern[:, :n] = 1
    row = 0
    for k, segment in enumerate(segments):
        m = 2 * len(segment.pose_time_s)
        pattern[row:row + m, n + 4 * k: n + 4 * k + 4] = 1
        row += m
    return pattern


def fit(problem: FitProblem, segments: list, max_evaluations: int = 400, start=None) -> FitResult:
    """Least squares of the segments' positions over the coefficients and each segment's start.

    ``start``: a FitResult to start from (its values and segment states), else the model's defaults
    and the states the poses suggest. The standard errors are those of the position noise alone;
    :func:`input_uncertainty` adds the tail input's."""
    if not segments:
        raise FitError("no segment to fit")
    n = len(problem.names)
    if start is not None:
        theta0 = np.concatenate([[start.values[name] for name in problem.names], start.segment_states.ravel()])
    else:
        theta0 = np.concatenate([np.clip(problem.start(), problem.lower, problem.upper)] + [s.initial for s in segments])
    lower = np.concatenate([problem.lower] + [np.full(4, -np.inf)] * len(segments))
    upper = np.concatenate([problem.upper] + [np.full(4, np.inf)] * len(segments))
    solution = least_squares(
        lambda theta: _residuals(problem, segments, theta, n), theta0, bounds=(lower, upper), method="trf",
        loss="soft_l1", f_scale=3.0, x_scale="jac", jac_sparsity=_sparsity(segments, n), max_nfev=max_evaluations,
    )
    residual = _residuals(problem, segments, solution.x, n)
    jacobian = solution.jac.toarray() if hasattr(solution.jac, "toarray") else np.asarray(solution.jac)
    dof = max(len(residual) - len(solution.x), 1)
    reduced_chi2 = float(residual @ residual / dof)
    # Covariance of the coefficients, the segments' starts profiled out (Gauss-Newton, scaled by the residuals).
    with np.errstate(all="ignore"):
        covariance = np.linalg.pinv(jacobian.T @ jacobian) * max(reduced_chi2, 1e-12)
    cov = covariance[:n, :n]
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    values = {name: float(v) for name, v in zip(problem.names, solution.x[:n])}
    errors = {name: float(s) for name, s in zip(problem.names, se)}
    span = problem.upper - problem.lower
    on_bounds = [name for name, v, lo, hi, w in zip(problem.names, solution.x[:n], problem.lower, problem.upper, span)
                 if v - lo < 1e-3 * w or hi - v < 1e-3 * w]
    apart = []
    for i in range(n):
        for j in range(i + 1, n):
            if not np.isfinite(corr[i, j]) or abs(corr[i, j]) > CORRELATION_LIMIT:
                apart.append((problem.names[i], problem.names[j], float(corr[i, j])))
    rms = {}
    row = 0
    for segment in segments:
        m = 2 * len(segment.pose_time_s)
        rms.setdefault(segment.swim, []).append(residual[row:row + m])
        row += m
    rms = {swim: float(np.sqrt(np.mean(np.concatenate(parts) ** 2)) * problem.position_noise_m) for swim, parts in rms.items()}
    return FitResult(problem.names, values, errors, corr, solution.x[n:].reshape(-1, 4), rms, reduced_chi2, on_bounds, apart,
                     int(solution.nfev), str(solution.message))


def speeds(segment: Segment, simulated: np.ndarray, position_noise_m: float = 0.001):
    """(recorded, simulated) forward speed [m/s] at the segment's pose times: the recorded from a
    smoothing spline through the poses as smooth as their noise allows (differences of noisy
    positions would be noise)."""
    spline_x = discrepancy_spline(segment.pose_time_s, segment.x_m, position_noise_m)
    return spline_x.derivative(1)(segment.pose_time_s), simulated[:, 2]


def score(problem: FitProblem, values: dict, segments: list) -> dict:
    """Held-out segments with the coefficients fixed at ``values`` (their starts fitted): the speed's
    RMS error and the mean-speed error [m/s], and the position residual [m]."""
    fixed = FitProblem(problem.design, problem.names, problem.options.replace(**values), problem.motor, problem.constants,
                       problem.position_noise_m)
    c = fixed.coefficients([values[name] for name in problem.names])
    speed_errors, mean_errors, position = [], [], []
    for segment in segments:
        def position_error(state, segment=segment):
            simulated = simulate_segment(segment, c, state)
            return np.concatenate([simulated[:, 0] - segment.x_m, simulated[:, 1] - segment.y_m])

        start = least_squares(position_error, segment.initial, method="lm", x_scale=np.array([1e-3, 1e-3, 1e-2, 1e-2])).x
        simulated = simulate_segment(segment, c, start)
        recorded, model = speeds(segment, simulated, problem.position_noise_m)
        speed_errors.append(model - recorded)
        mean_errors.append(float(np.mean(model) - np.mean(recorded)))
        position.append(np.concatenate([simulated[:, 0] - segment.x_m, simulated[:, 1] - segment.y_m]))
    return {
        "segments": len(segments),
        "speed_rms_error_mps": float(np.sqrt(np.mean(np.concatenate(speed_errors) ** 2))),
        "mean_speed_error_mps": float(np.max(np.abs(mean_errors))),
        "position_rms_m": float(np.sqrt(np.mean(np.concatenate(position) ** 2))),
    }


def input_uncertainty(problem: FitProblem, swims: list, make, result: FitResult, angle_noise_rad: float,
                      replicates: int = 8, seed: int = 0) -> dict:
    """Standard deviation of each coefficient over fits to tail inputs drawn again (a parametric bootstrap).

    The positions' noise is in the Jacobian's standard errors; the tail angle is the model's input,
    and its noise moves the answer too (errors in variables): each replicate adds fresh noise at the
    tail model's residual (at least ``angle_noise_rad``) to the tail model's angles, rebuilds the
    segments with ``make(swims)`` and fits again from ``result``. Deterministic given ``seed``."""
    if replicates < 2:
        return {name: 0.0 for name in problem.names}
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(replicates):
        redrawn = []
        for swim in swims:
            tail, rms = tail_model(swim, angle_noise_rad)
            noise = max(float(np.sqrt(np.mean((tail(swim.joint_time_s) - swim.tail_angle_rad) ** 2))), angle_noise_rad)
            redrawn.append(Swim(swim.name, swim.pose_time_s, swim.x_m, swim.y_m, swim.joint_time_s,
                                tail(swim.joint_time_s) + rng.normal(0.0, noise, len(swim.joint_time_s))))
        again = fit(problem, make(redrawn), max_evaluations=200, start=result)
        draws.append([again.values[name] for name in problem.names])
    spread = np.std(np.asarray(draws), axis=0, ddof=1) if replicates > 1 else np.zeros(len(problem.names))
    return {name: float(v) for name, v in zip(problem.names, spread)}


def with_input_uncertainty(result: FitResult, spread: dict) -> FitResult:
    """``result`` with each standard error combined with the input's spread (in quadrature)."""
    combined = {name: float(np.hypot(result.standard_errors[name], spread.get(name, 0.0))) for name in result.names}
    return FitResult(result.names, result.values, combined, result.correlation, result.segment_states, result.residual_rms_m,
                     result.reduced_chi2, result.on_bounds, result.not_told_apart, result.evaluations, result.message,
                     dict(result.validation))


#: The motor coefficients a motor fit estimates: MotorParameters field -> (symbol, lower, upper).
MOTOR_FIT_PARAMETERS = {
    "resistance_ohm": ("R", 0.0, 100.0),
    "torque_constant_nm_per_a": ("k_t = k_e", 1e-4, 1.0),
    "gearbox_efficiency": ("eta_g", 0.05, 1.0),
    "no_load_current_a": ("i0", 0.0, 10.0),
}


@dataclass
class MotorFit:
    """The motor's coefficients from its driver's record: ``values``, ``standard_errors`` by field;
    ``residual_rms`` of the voltage [V] and the joint torque [N m] (NaN where not recorded);
    ``not_identified``: fields the record cannot give, with why."""

    values: dict
    standard_errors: dict
    residual_rms: dict
    samples: int
    not_identified: dict

    def interval_95(self, name):
        se = self.standard_errors[name]
        return self.values[name] - 1.96 * se, self.values[name] + 1.96 * se


def fit_motor(voltage_v, current_a, joint_torque_nm, joint_rate_rad_s, gear_ratio: float, friction_speed_rad_s: float) -> MotorFit:
    """R and k_t = k_e from the voltage, then eta_g and i0 from the joint torque (where recorded).

    The model's motor (:func:`ucika_sim.physics.model.motor_drive`, inductance neglected):
    V = R i + k_e N_g dtheta2, and the torque out of the gearbox tau_j = N_g eta_g^(+/-1) tau_m
    with tau_m = k_t (i - i0 tanh(N_g dtheta2 / omega_f)), eta_g when the motor drives, 1/eta_g when
    it is back-driven. ``joint_rate_rad_s`` is dtheta2 at the driver's samples (from a tail model
    of the joint's angles); all arrays (n,); ``friction_speed_rad_s`` (omega_f) is taken as given. The voltage equation is linear
    (ordinary least squares, its covariance); the torque's is solved by ``scipy.optimize.least_squares``
    within bounds. J_m is not identified: the rotor's inertia acts inside the joint, behind tau_j,
    and only the fluid's torque on the tail (a model) would show it.
    """
    rate = np.asarray(joint_rate_rad_s, dtype=float)
    volts, amps = np.asarray(voltage_v, dtype=float), np.asarray(current_a, dtype=float)
    torque = np.asarray(joint_torque_nm, dtype=float) if joint_torque_nm is not None and len(joint_torque_nm) else None
    keep = np.isfinite(volts) & np.isfinite(amps) & np.isfinite(rate)
    if keep.sum() < 20:
        raise FitError(f"{int(keep.sum())} finite motor samples, need at least 20")
    rate, volts, amps = rate[keep], volts[keep], amps[keep]
    torque = torque[keep] if torque is not None else None
    rotor_speed = gear_ratio * rate
    design = np.stack([amps, rotor_speed], axis=-1)
    if np.linalg.matrix_rank(design) < 2:
        raise FitError("the motor record has no current or no rotor motion: R and k_e cannot be told apart")
    (resistance, constant), *_ = np.linalg.lstsq(design, volts, rcond=None)
    residual = volts - design @ np.array([resistance, constant])
    variance = residual @ residual / max(len(volts) - 2, 1)
    covariance = variance * np.linalg.inv(design.T @ design)
    values = {"resistance_ohm": float(resistance), "torque_constant_nm_per_a": float(constant)}
    errors = {"resistance_ohm": float(np.sqrt(covariance[0, 0])), "torque_constant_nm_per_a": float(np.sqrt(covariance[1, 1]))}
    rms = {"voltage_v": float(np.sqrt(np.mean(residual**2))), "joint_torque_nm": math.nan}
    missing = {"rotor_inertia_kg_m2": "acts inside the joint, behind the recorded torque: only a model of the fluid's torque on the tail would show it"}
    if torque is None or not np.all(np.isfinite(torque)):
        missing |= {"gearbox_efficiency": "needs the joint torque (MotorState.joint_torque_nm)", "no_load_current_a": "needs the joint torque"}
    else:
        friction_shape = np.tanh(rotor_speed / friction_speed_rad_s)

        def torque_residual(p):
            efficiency, idle = p
            rotor_torque = constant * (amps - idle * friction_shape)
            driving = rotor_torque * rotor_speed >= 0.0
            return gear_ratio * rotor_torque * np.where(driving, efficiency, 1.0 / efficiency) - torque

        solution = least_squares(torque_residual, [0.7, 0.1], bounds=([0.05, 0.0], [1.0, 10.0]), method="trf")
        jacobian = solution.jac
        dof = max(len(torque) - 2, 1)
        torque_variance = 2.0 * solution.cost / dof
        with np.errstate(all="ignore"):
            cov = np.linalg.pinv(jacobian.T @ jacobian) * torque_variance
        values |= {"gearbox_efficiency": float(solution.x[0]), "no_load_current_a": float(solution.x[1])}
        errors |= {"gearbox_efficiency": float(np.sqrt(max(cov[0, 0], 0.0))), "no_load_current_a": float(np.sqrt(max(cov[1, 1], 0.0)))}
        rms["joint_torque_nm"] = float(np.sqrt(torque_variance))
    return MotorFit(values, errors, rms, int(len(volts)), missing)
