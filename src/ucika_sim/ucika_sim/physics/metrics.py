"""Episode metrics (shared ``MODEL.md``, section 4.3 of the paper) from the
running integrals of :mod:`ucika_sim.physics.episode`, vectorised over a batch.

Every integrator hands over the same raw result: the state vector at the
start of the steady window and at the end, the body position x1 at every
whole tail cycle, and a status. This module turns that into numbers.
"""

from __future__ import annotations

import enum
import json
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from . import episode as ep
from .design import DESIGN_FIELDS, FixedConstants, as_full_designs, body_mass_kg, tail_mass_kg

#: Band around the final cycle-averaged speed that counts as steady.
STEADY_TOLERANCE = 0.05


class EpisodeStatus(enum.IntEnum):
    """Outcome of an episode; the values equal ``ucika_msgs/EpisodeOutcome`` STATUS_* constants."""

    OK = 0
    INVALID_DESIGN = 1
    DIVERGED = 2
    NON_FINITE = 3
    WORKER_FAILED = 4
    INVALID_REQUEST = 5
    #: The episode ran, but its metrics are ones physics forbids (an efficiency above 1, a
    #: non-finite electrical power): parameters that are no real motor's, never a result.
    UNPHYSICAL = 6


#: The planar model's metrics, the last columns of :data:`METRIC_NAMES`.
PLANAR_METRIC_NAMES = (
    "yaw_amplitude",  # rad, sqrt(2) RMS of the yaw rate about its mean / (2 pi f): the stroke's swing, a turn aside
    "mean_heading",  # rad, mean heading over the window
    "turn_rate",  # rad/s, change of heading over the window / its length; > 0 counter-clockwise
    "path_speed",  # m/s, mean of sqrt(u^2 + v^2): the speed along the path, turning or not
    "turning_radius",  # m, path_speed / |turn_rate| (inf for no turn)
    "head_excursion",  # m, 2 sqrt(2) RMS of the head's Y about its mean: peak to peak for a harmonic
    "tail_tip_excursion",  # m, the same for the fin's trailing edge, recoil included
    "tail_tip_excursion_body_lengths",  # tail_tip_excursion over the body length (fish: about 0.2)
)

#: Metric names, in the column order of :attr:`BatchMetrics.values`.
METRIC_NAMES = (
    "mean_speed",  # m/s, mean dx1 over the steady window
    "mean_thrust",  # N, mean FCx over the whole episode
    "eta_paper",  # the paper's eta with T = 1 N m
    "eta_froude",  # thrust power / net motor power, steady window
    "eta_froude_no_regen",  # thrust power / positive motor power, steady window
    "mean_motor_power",  # W, mean tau dtheta2 over the steady window
    "strouhal",  # 2 f h / U
    "speed_body_lengths",  # mean_speed / l1, body lengths per second
    "time_to_steady",  # s
    "y_offset",  # m, mean y1 over the steady window
    "y_fluctuation",  # m, standard deviation of y1 over the steady window
    # The physical model's metrics (NaN where the model has no motor):
    "mean_electrical_power",  # W, counted electrical power (positive part, plus regeneration and hotel load)
    "eta_electrical",  # thrust power / counted electrical power
    "cost_of_transport",  # P_el / (m g U), dimensionless
    "cost_of_transport_j_per_kg_m",  # P_el / (m U)
    "energy_per_metre",  # J/m, P_el / U: the battery's energy per metre swum
    "tail_amplitude",  # rad, achieved: sqrt(2) times the RMS of theta2 about its mean
    "tracking_error_rms",  # rad, RMS of theta_cmd - theta2
    "tracking_error_ratio",  # tracking_error_rms / commanded amplitude
    "voltage_saturation_fraction",  # share of the window with the voltage at the supply
    "current_saturation_fraction",  # share of the window with the current at the driver's limit
    "peak_current",  # A, largest |i| over the episode
    "rms_current",  # A, over the window
    "rms_current_ratio",  # rms_current / continuous rating
    "strouhal_trailing_edge",  # 2 f h_TE / U, h_TE = (l2 + 2 CC) sin(achieved amplitude)
    "power_balance_error",  # (mean thrust power - mean drag power) / mean drag power over the window
    # The planar model's metrics (NaN where the heading is held), :mod:`ucika_sim.physics.planar_metrics`:
    *PLANAR_METRIC_NAMES,
)

#: The objectives an optimiser may use: the metric and the direction it is
#: naturally optimised in (the user may say otherwise).
OBJECTIVES = {
    "eta_paper": "eta_paper",
    "eta_froude": "eta_froude",
    "eta_froude_no_regen": "eta_froude_no_regen",
    "speed": "mean_speed",
    "eta_electrical": "eta_electrical",
    "cost_of_transport": "cost_of_transport",
    "energy_per_metre": "energy_per_metre",
}
OBJECTIVE_DIRECTIONS = {name: "maximise" for name in OBJECTIVES} | {"cost_of_transport": "minimise", "energy_per_metre": "minimise"}
#: Objectives that need the motor-driven tail (NaN in the paper's model).
MOTOR_OBJECTIVES = ("eta_electrical", "cost_of_transport", "energy_per_metre")
#: Standard gravity [m/s^2], for the dimensionless cost of transport.
GRAVITY_MPS2 = 9.80665


@dataclass
class EpisodeMetrics:
    """Metrics of one episode (SI units, names as in :data:`METRIC_NAMES`)."""

    mean_speed: float = math.nan
    mean_thrust: float = math.nan
    eta_paper: float = math.nan
    eta_froude: float = math.nan
    eta_froude_no_regen: float = math.nan
    mean_motor_power: float = math.nan
    strouhal: float = math.nan
    speed_body_lengths: float = math.nan
    time_to_steady: float = math.nan
    y_offset: float = math.nan
    y_fluctuation: float = math.nan
    mean_electrical_power: float = math.nan
    eta_electrical: float = math.nan
    cost_of_transport: float = math.nan
    cost_of_transport_j_per_kg_m: float = math.nan
    energy_per_metre: float = math.nan
    tail_amplitude: float = math.nan
    tracking_error_rms: float = math.nan
    tracking_error_ratio: float = math.nan
    voltage_saturation_fraction: float = math.nan
    current_saturation_fraction: float = math.nan
    peak_current: float = math.nan
    rms_current: float = math.nan
    rms_current_ratio: float = math.nan
    strouhal_trailing_edge: float = math.nan
    power_balance_error: float = math.nan
    yaw_amplitude: float = math.nan
    mean_heading: float = math.nan
    turn_rate: float = math.nan
    path_speed: float = math.nan
    turning_radius: float = math.nan
    head_excursion: float = math.nan
    tail_tip_excursion: float = math.nan
    tail_tip_excursion_body_lengths: float = math.nan
    status: str = "OK"
    message: str = ""
    design: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == EpisodeStatus.OK.name

    def objective(self, objective: str) -> float:
        """The value of an objective of :data:`OBJECTIVES` (NaN unless OK)."""
        return getattr(self, OBJECTIVES[objective]) if self.ok else math.nan

    def to_json(self) -> str:
        """One JSON object; non-finite numbers become null."""

        def clean(value):
            if isinstance(value, float) and not math.isfinite(value):
                return None
            if isinstance(value, dict):
                return {key: clean(item) for key, item in value.items()}
            return value

        return json.dumps(clean(asdict(self)), sort_keys=False)


@dataclass
class BatchMetrics:
    """Metrics of a batch of n episodes.

    values: shape (n, len(METRIC_NAMES)), NaN where an episode failed;
    status: shape (n,) of :class:`EpisodeStatus` values; messages: n strings
    ('' for OK); designs: shape (n, 8); periodic: how the periodic mode found each
    swim (:class:`ucika_sim.physics.periodic.PeriodicSolve`), None in the window mode.
    """

    values: np.ndarray
    status: np.ndarray
    messages: list
    designs: np.ndarray
    periodic: object = None

    def __len__(self) -> int:
        return len(self.status)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, METRIC_NAMES.index(name)]

    def objective(self, objective: str) -> np.ndarray:
        """Objective values, shape (n,); NaN for failed episodes."""
        return np.where(self.status == EpisodeStatus.OK, self[OBJECTIVES[objective]], np.nan)

    def episode(self, index: int) -> EpisodeMetrics:
        return EpisodeMetrics(
            **{name: float(self.values[index, k]) for k, name in enumerate(METRIC_NAMES)},
            status=EpisodeStatus(int(self.status[index])).name,
            message=self.messages[index],
            design=dict(zip(DESIGN_FIELDS, self.designs[index].tolist())),
        )


def cycle_x_length(frequency_hz, duration_s: float) -> int:
    """Columns needed to hold x1 at every whole tail cycle (t = k / f, k = 0, 1, ...)."""
    highest = np.max(np.asarray(frequency_hz, dtype=float), initial=0.0)
    return int(np.floor(duration_s * highest * (1 + 1e-12))) + 1


def time_to_steady(cycle_x, frequency_hz) -> np.ndarray:
    """When the cycle-averaged speed first stays within 5% of its final value [s].

    Parameters
    ----------
    cycle_x : ndarray, shape (n, K)
        x1 [m] at t = k / f for k = 0, 1, ...; NaN past the episode's last whole cycle.
    frequency_hz : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
        The end time of the first cycle from which every cycle average is within
        :data:`STEADY_TOLERANCE` of the last whole cycle's; NaN with fewer than
        two whole cycles.
    """
    cycle_x = np.atleast_2d(np.asarray(cycle_x, dtype=float))
    frequency_hz = np.asarray(frequency_hz, dtype=float)
    speeds = np.diff(cycle_x, axis=1) * frequency_hz[:, None]  # (n, K-1), NaN past the end
    n_cycles = np.sum(np.isfinite(speeds), axis=1)
    result = np.full(len(speeds), np.nan)
    for row in np.flatnonzero(n_cycles >= 2):
        cycle_speeds = speeds[row, : n_cycles[row]]
        final = cycle_speeds[-1]
        outside = np.flatnonzero(np.abs(cycle_speeds - final) > STEADY_TOLERANCE * abs(final))
        first_steady = outside[-1] + 1 if len(outside) else 0
        result[row] = (first_steady + 1) / frequency_hz[row]
    return result


def _window_means(designs, settings: ep.EpisodeSettings, window_start_s, window_state, end_state, status, messages,
                  duration_s=None, steady_means=False):
    """The inputs both metric functions share, as arrays, and the means of every integrand.

    ``window_start_s`` and ``duration_s`` (default ``settings.duration_s``) are scalars or shape (n,);
    the states are shape (n, state size). Returns the full designs (n, 8), the two states, the window
    means (the state's change over the window divided by its length), the whole-episode means (end
    state over the duration; the window's with ``steady_means``, for a swim whose launch is not
    part of it), the window's length (n,) [s], a copy of the status as int64 and the messages as a
    list, empty strings where missing.
    """
    designs = as_full_designs(np.atleast_2d(np.asarray(designs, dtype=float)))
    start = np.atleast_2d(np.asarray(window_state, dtype=float))
    end = np.atleast_2d(np.asarray(end_state, dtype=float))
    status = np.asarray(status, dtype=np.int64).copy()
    messages = list(messages) if messages is not None else [""] * len(designs)
    duration = np.broadcast_to(np.asarray(settings.duration_s if duration_s is None else duration_s, dtype=float), (len(designs),))
    window = duration - np.broadcast_to(np.asarray(window_start_s, dtype=float), (len(designs),))
    steady = (end - start) / window[:, None]
    whole = steady if steady_means else end / duration[:, None]
    return designs, start, end, steady, whole, window, status, messages


def compute_metrics(
    designs,
    settings: ep.EpisodeSettings,
    state_at_steady_start,
    state_at_end,
    cycle_x,
    status,
    messages=None,
    constants: FixedConstants = FixedConstants(),
    window_start_s=None,
    duration_s=None,
    steady_means: bool = False,
) -> BatchMetrics:
    """Metrics of n episodes from their raw integration results.

    Parameters
    ----------
    designs : ndarray, shape (n, 8)
    settings : EpisodeSettings
    state_at_steady_start, state_at_end : ndarray, shape (n, STATE_SIZE)
        The episode state (:mod:`ucika_sim.physics.episode`) at t = steady_start_s and t = duration_s.
    cycle_x : ndarray, shape (n, K)
        x1 at whole tail cycles, see :func:`time_to_steady`.
    status : ndarray of int, shape (n,)
    messages : list of str, optional
        Failure reasons; generated from the status where missing.
    window_start_s, duration_s : float or ndarray of shape (n,), optional
        The window's start and end [s] (default: the settings'); a periodic swim's is its one period.
    steady_means : bool
        Take the whole-episode means (mean_thrust, eta_paper's tail travel) over the window too.
    """
    window_start_s = settings.steady_start_s if window_start_s is None else window_start_s
    designs, start, end, steady, whole, window, status, messages = _window_means(
        designs, settings, window_start_s, state_at_steady_start, state_at_end, status, messages, duration_s, steady_means
    )
    amplitude, frequency, l2 = designs[:, 0], designs[:, 1], designs[:, 4]

    with np.errstate(divide="ignore", invalid="ignore"):
        mean_speed = steady[:, ep.X]
        mean_thrust = whole[:, ep.THRUST_IMPULSE]
        eta_paper = mean_thrust * mean_speed / whole[:, ep.TAIL_TRAVEL]
        mean_motor_power = steady[:, ep.MOTOR_WORK]
        eta_froude = steady[:, ep.THRUST_WORK] / mean_motor_power
        eta_froude_no_regen = steady[:, ep.THRUST_WORK] / steady[:, ep.MOTOR_WORK_POSITIVE]
        # h: lateral half-excursion of point 2, where the model places the fin
        # (its velocity alone sets U and alpha in eqs. 4-9).
        half_excursion = l2 * np.sin(amplitude)
        strouhal = np.where(mean_speed > 0, 2.0 * frequency * half_excursion / mean_speed, np.nan)
        y_offset = steady[:, ep.Y_INTEGRAL]
        y_variance = steady[:, ep.Y_SQUARED_INTEGRAL] - y_offset**2
        # The variance is a difference of two close integrals; clip rounding below zero.
        y_fluctuation = np.sqrt(np.maximum(y_variance, 0.0))
        # Body X drag power from the thrust work and the change of X kinetic energy.
        mass = body_mass_kg(designs, constants) + tail_mass_kg(designs, constants)
        drag_power = steady[:, ep.THRUST_WORK] - 0.5 * mass * (end[:, ep.VX] ** 2 - start[:, ep.VX] ** 2) / window
        trailing_edge = (l2 + 2.0 * designs[:, 6]) * np.sin(amplitude)
        strouhal_te = np.where(mean_speed > 0, 2.0 * frequency * trailing_edge / mean_speed, np.nan)
        values = np.stack(
            [
                mean_speed,
                mean_thrust,
                eta_paper,
                eta_froude,
                eta_froude_no_regen,
                mean_motor_power,
                strouhal,
                mean_speed / constants.body_length_m,
                time_to_steady(cycle_x, frequency),
                y_offset,
                y_fluctuation,
                *_columns_without_motor(amplitude),
                strouhal_te,
                (steady[:, ep.THRUST_WORK] - drag_power) / drag_power,
            ],
            axis=1,
        )

    return _finish(designs, settings, values, status, messages)


def _columns_without_motor(tail_amplitude: np.ndarray) -> list:
    """The columns from mean_electrical_power to rms_current_ratio of episodes with a kinematic tail:
    NaN where a metric needs the motor, the tail's amplitude, and no tracking error."""
    nan, zero = np.full_like(tail_amplitude, np.nan), np.zeros_like(tail_amplitude)
    return [nan, nan, nan, nan, nan, tail_amplitude, zero, zero, nan, nan, nan, nan, nan]


def _finish(designs, settings, values, status, messages) -> BatchMetrics:
    if values.shape[1] < len(METRIC_NAMES):  # the planar columns, NaN until the planar model fills them
        values = np.hstack([values, np.full((len(values), len(METRIC_NAMES) - values.shape[1]), np.nan)])
    # An integration that looked fine can still yield non-finite means (for
    # example a zero motor power); only the efficiencies may legitimately be
    # undefined, so check the quantities every episode must have.
    essential = np.isfinite(values[:, [0, 1, 9, 10]]).all(axis=1)
    newly_bad = (status == EpisodeStatus.OK) & ~essential
    status[newly_bad] = EpisodeStatus.NON_FINITE
    failed = status != EpisodeStatus.OK
    values[failed] = np.nan
    for row in np.flatnonzero(failed):
        if not messages[row]:
            messages[row] = default_message(EpisodeStatus(int(status[row])), settings)
    return BatchMetrics(values=values, status=status, messages=messages, designs=designs)


#: Slack on an efficiency's bound of 1: the rounding of the power integrals, not physics.
EFFICIENCY_SLACK = 1e-9


def flag_unphysical(values: np.ndarray, status: np.ndarray, messages: list) -> None:
    """Mark the OK episodes of a motor-driven batch whose electrical metrics physics forbids UNPHYSICAL, in place.

    A real motor draws at least the power it passes on to the fin, so its electrical power is finite and
    eta_electrical at most 1. Numbers beyond that (3e297 and inf were seen, from a motor without
    back-EMF) come from parameters no real motor has and must never count as a result; the message
    names the metric. ``values`` is (n, len(METRIC_NAMES)), ``status`` int64 (n,), ``messages`` n strings.
    """
    power = values[:, METRIC_NAMES.index("mean_electrical_power")]
    eta = values[:, METRIC_NAMES.index("eta_electrical")]
    with np.errstate(invalid="ignore"):
        bad = (status == EpisodeStatus.OK) & ~(np.isfinite(power) & np.isfinite(eta) & (eta <= 1.0 + EFFICIENCY_SLACK))
    for row in np.flatnonzero(bad):
        if not math.isfinite(power[row]):
            reason = f"mean_electrical_power = {power[row]:.6g} W is not finite"
        elif not math.isfinite(eta[row]):
            reason = f"eta_electrical = {eta[row]:.6g} is not finite"
        else:
            reason = f"eta_electrical = {eta[row]:.6g} is more than 1"
        status[row] = EpisodeStatus.UNPHYSICAL
        messages[row] = f"physically impossible metrics: {reason}; the motor parameters are no real motor's"


def whole_cycle_window_start(frequency_hz, settings: ep.EpisodeSettings) -> np.ndarray:
    """Start [s] of the averaging window of the physical model, shape like ``frequency_hz``.

    The window ends at the episode's end and holds the largest whole number of
    tail cycles that fits after ``steady_start_s`` (at least one, when the
    episode is that long), so that no stored energy of a part cycle counts as
    propulsion and no efficiency can exceed 1.
    """
    frequency_hz = np.asarray(frequency_hz, dtype=float)
    cycles = np.floor((settings.duration_s - settings.steady_start_s) * frequency_hz * (1 + 1e-12))
    cycles = np.minimum(np.maximum(cycles, 1.0), np.floor(settings.duration_s * frequency_hz * (1 + 1e-12)))
    start = settings.duration_s - cycles / frequency_hz
    return np.where(cycles >= 1.0, np.maximum(start, 0.0), settings.steady_start_s)


def compute_physical_metrics(
    designs,
    settings: ep.EpisodeSettings,
    window_start_s,
    window_state,
    end_state,
    cycle_x,
    status,
    extras,
    options,
    motor,
    messages=None,
    constants: FixedConstants = FixedConstants(),
    duration_s=None,
    steady_means: bool = False,
) -> BatchMetrics:
    """Metrics of n physical-model episodes (:mod:`ucika_sim.physics.physical_batch` results).

    The parameters are those of :func:`compute_metrics` with a window of its own per episode, and:

    window_start_s : ndarray, shape (n,)
        Start of each averaging window (:func:`whole_cycle_window_start`).
    window_state, end_state : ndarray, shape (n, PHYSICAL_STATE_SIZE)
    extras : ndarray, shape (n, N_EXTRAS); column 0 the peak current [A]
    options, motor : ModelOptions and MotorParameters of the episodes
    duration_s, steady_means : as for :func:`compute_metrics`
    """
    designs, _, _, steady, whole, _, status, messages = _window_means(
        designs, settings, window_start_s, window_state, end_state, status, messages, duration_s, steady_means
    )
    amplitude, frequency, l2, half_chord = designs[:, 0], designs[:, 1], designs[:, 4], designs[:, 6]
    mass = body_mass_kg(designs, constants) + tail_mass_kg(designs, constants)
    motor_driven = options.motor
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_speed = steady[:, ep.P_X]
        mean_thrust = whole[:, ep.P_THRUST_IMPULSE]
        thrust_power = steady[:, ep.P_THRUST_WORK]
        joint_power = steady[:, ep.P_JOINT_WORK]
        mean_angle = steady[:, ep.P_THETA_INTEGRAL]
        tail_amplitude = np.sqrt(2.0 * np.maximum(steady[:, ep.P_THETA_SQUARED] - mean_angle**2, 0.0))
        trailing_edge = (l2 + 2.0 * half_chord) * np.sin(tail_amplitude)
        y_offset = steady[:, ep.P_Y_INTEGRAL]
        if motor_driven:
            electrical = steady[:, ep.P_ELECTRICAL_COUNTED] + motor.hotel_power_w
            tracking = np.sqrt(np.maximum(steady[:, ep.P_TRACKING_SQUARED], 0.0))
            rms_current = np.sqrt(np.maximum(steady[:, ep.P_CURRENT_SQUARED], 0.0))
            electrical_columns = [
                electrical,
                thrust_power / electrical,
                electrical / (mass * GRAVITY_MPS2 * mean_speed),
                electrical / (mass * mean_speed),
                electrical / mean_speed,
                tail_amplitude,
                tracking,
                tracking / amplitude,
                steady[:, ep.P_VOLTAGE_SATURATED],
                steady[:, ep.P_CURRENT_SATURATED],
                np.asarray(extras, dtype=float)[:, 0],
                rms_current,
                rms_current / motor.continuous_current_a,
            ]
        else:
            electrical_columns = _columns_without_motor(tail_amplitude)
        values = np.stack(
            [
                mean_speed,
                mean_thrust,
                mean_thrust * mean_speed / whole[:, ep.P_TAIL_TRAVEL],
                thrust_power / joint_power,
                thrust_power / steady[:, ep.P_JOINT_WORK_POSITIVE],
                joint_power,
                np.where(mean_speed > 0, 2.0 * frequency * l2 * np.sin(tail_amplitude) / mean_speed, np.nan),
                mean_speed / constants.body_length_m,
                time_to_steady(cycle_x, frequency),
                y_offset,
                np.sqrt(np.maximum(steady[:, ep.P_Y_SQUARED_INTEGRAL] - y_offset**2, 0.0)),
                *electrical_columns,
                np.where(mean_speed > 0, 2.0 * frequency * trailing_edge / mean_speed, np.nan),
                (thrust_power - steady[:, ep.P_DRAG_WORK]) / steady[:, ep.P_DRAG_WORK],
            ],
            axis=1,
        )
    if motor_driven and not motor.ideal:  # the ideal test drive draws no power of its own: its eta_electrical is undefined
        flag_unphysical(values, status, messages)
    return _finish(designs, settings, values, status, messages)


def default_message(status: EpisodeStatus, settings: ep.EpisodeSettings) -> str:
    """A human-readable reason for a failed status."""
    return {
        EpisodeStatus.OK: "",
        EpisodeStatus.INVALID_DESIGN: "invalid design",
        EpisodeStatus.DIVERGED: f"the episode diverged (body speed beyond the limit) within {settings.duration_s:g} s",
        EpisodeStatus.NON_FINITE: "the episode produced non-finite values",
        EpisodeStatus.WORKER_FAILED: "the worker evaluating the episode failed",
        EpisodeStatus.INVALID_REQUEST: "invalid episode request",
        EpisodeStatus.UNPHYSICAL: "the episode's metrics are physically impossible",
    }[status]
