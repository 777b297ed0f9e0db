"""The live simulation behind the ``simulator`` node, free of ROS.

- :class:`LiveSimulation` advances one body in time with RK4 at a fixed
  physics step, the tail following whatever motion it is given (a command
  with its derivatives, or a held angle). The physics is :mod:`ucika_sim.physics.model`.
- :class:`TailInput` turns incoming tail samples (a TailCommand, or a
  measured joint state from a real motor's encoder) into the tail motion:
  it rejects non-finite, out-of-range, stale and out-of-order samples
  (counting each reason), keeps samples stamped ahead of now until their
  time comes (a command stream sent ahead, see ``tail_driver``'s
  ``lookahead_s``), extrapolates the latest due sample to the current time,
  and holds the tail still when samples stop for longer than a timeout (the watchdog).

Times are seconds on the simulator's clock (ROS time or simulated time).
"""

from __future__ import annotations

import math
from collections import deque, namedtuple
from dataclasses import dataclass, field

import numba
import numpy as np
from numba.extending import register_jitable

from . import episode as ep
from .design import Design, FixedConstants
from .model import (
    N_SWITCHES,
    Forces,
    body_dynamics,
    consistent_modes,
    instant_forces,
    model_coefficients,
    motor_drive,
    physical_coefficients,
    physical_dynamics,
    tail_loads,
)
from .model_options import PAPER, STAND_IN_MOTOR, ModelOptions, MotorParameters
from .planar import PLANAR_STATE_SIZE, PSI, SYSTEM_SIZE, YAW_RATE, planar_coefficients, planar_derivative_at

X, Y, VX, VY = range(4)


#: Longest a tail sample is extrapolated [s]; past it the tail holds where the
#: extrapolation got to (a Taylor series of a 1.5 Hz stroke is good for tens of ms, not more).
MAX_EXTRAPOLATION_S = 0.05


@register_jitable
def tail_at(t, tail):
    """Tail (theta2, dtheta2, ddtheta2) at time t from a sample tail = (t0, theta, dtheta, ddtheta[, max_angle]).

    Second-order Taylor extrapolation from the sample's time, for at most
    MAX_EXTRAPOLATION_S; later the tail is held still there. A held tail has
    zero rate and acceleration, so it stays put. With a fifth element the
    angle never leaves +/-max_angle: a legal sample at the limit with a legal
    rate outwards would otherwise be extrapolated past what the tail can
    reach; there it stops (zero rate and acceleration), as at an end stop.
    """
    lag = max(t - tail[0], 0.0)
    held = lag > MAX_EXTRAPOLATION_S
    if held:
        lag = MAX_EXTRAPOLATION_S
    theta = tail[1] + tail[2] * lag + 0.5 * tail[3] * lag * lag
    if tail.shape[0] > 4 and abs(theta) > tail[4]:
        return math.copysign(tail[4], theta), 0.0, 0.0
    if held:
        return theta, 0.0, 0.0
    return theta, tail[2] + tail[3] * lag, tail[3]


@register_jitable
def _body_derivative(t, state, c, tail, out):
    theta, dtheta, ddtheta = tail_at(t, tail)
    ax, ay, _, _, _, _ = body_dynamics(state[VX], state[VY], theta, dtheta, ddtheta, c[2], c[3], c[4], c[5], c[6], c[7])
    out[X] = state[VX]
    out[Y] = state[VY]
    out[VX] = ax
    out[VY] = ay


@numba.njit(cache=True, nogil=True, error_model="numpy")
def advance_body(state, t0, dt, n_steps, c, tail):
    """RK4 over n_steps steps of dt [s] from t0, in place on state (4,); False if it became non-finite."""
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    stage = np.empty(4)
    for i in range(n_steps):
        t = t0 + i * dt
        _body_derivative(t, state, c, tail, k1)
        for q in range(4):
            stage[q] = state[q] + 0.5 * dt * k1[q]
        _body_derivative(t + 0.5 * dt, stage, c, tail, k2)
        for q in range(4):
            stage[q] = state[q] + 0.5 * dt * k2[q]
        _body_derivative(t + 0.5 * dt, stage, c, tail, k3)
        for q in range(4):
            stage[q] = state[q] + dt * k3[q]
        _body_derivative(t + dt, stage, c, tail, k4)
        for q in range(4):
            state[q] += dt / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q])
            if not math.isfinite(state[q]):
                return False
    return True


@register_jitable
def _physical_derivative(t, state, c, tail, modes, out):
    """Body (and motor-driven tail) of the physical model; the tail command follows ``tail``."""
    command, command_rate, command_acceleration = tail_at(t, tail)
    if c[13] > 0.0:
        theta, dtheta = state[4], state[5]
        switches = np.empty(N_SWITCHES)
        drive = motor_drive(theta, dtheta, command, command_rate, c, modes, switches)[2]
    else:
        theta, dtheta, drive = command, command_rate, command_acceleration
    ax, ay, ddtheta = physical_dynamics(state[VX], state[VY], theta, dtheta, drive, c)[:3]
    out[X] = state[VX]
    out[Y] = state[VY]
    out[VX] = ax
    out[VY] = ay
    out[4] = dtheta if c[13] > 0.0 else 0.0
    out[5] = ddtheta if c[13] > 0.0 else 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def advance_physical(state, t0, dt, n_steps, c, tail):
    """RK4 of the physical model over n_steps of dt [s], in place on state (6,); False if non-finite.

    The motor's modes (saturations, gearbox direction) are settled at each
    step's start and held through it: the live loop is not an accuracy
    reference (the episode integrators locate every switch).
    """
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    stage = np.empty(6)
    modes = np.ones(N_SWITCHES)
    for i in range(n_steps):
        t = t0 + i * dt
        if c[13] > 0.0:
            command, command_rate, _ = tail_at(t, tail)
            consistent_modes(state[4], state[5], command, command_rate, c, modes)
        _physical_derivative(t, state, c, tail, modes, k1)
        for q in range(6):
            stage[q] = state[q] + 0.5 * dt * k1[q]
        _physical_derivative(t + 0.5 * dt, stage, c, tail, modes, k2)
        for q in range(6):
            stage[q] = state[q] + 0.5 * dt * k2[q]
        _physical_derivative(t + 0.5 * dt, stage, c, tail, modes, k3)
        for q in range(6):
            stage[q] = state[q] + dt * k3[q]
        _physical_derivative(t + dt, stage, c, tail, modes, k4)
        for q in range(6):
            state[q] += dt / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q])
            if not math.isfinite(state[q]):
                return False
    return True


@register_jitable
def _planar_derivative(t, state, c, tail, modes, out, switches, system):
    """The planar model's d(state)/dt (PLANAR_STATE_SIZE,); the tail command follows ``tail``."""
    command, command_rate, command_acceleration = tail_at(t, tail)
    theta = state[ep.P_THETA] if c[13] > 0.0 else command
    planar_derivative_at(
        command, command_rate, command_acceleration, math.cos(theta), math.sin(theta), state, c, modes, out, switches, system
    )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def advance_planar(state, t0, dt, n_steps, c, tail):
    """RK4 of the planar model over n_steps of dt [s], in place on state (PLANAR_STATE_SIZE,); False if
    non-finite. The motor's modes are held through each step, as in :func:`advance_physical`."""
    n = state.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    stage = np.empty(n)
    switches = np.empty(N_SWITCHES)
    system = np.empty(SYSTEM_SIZE)
    modes = np.ones(N_SWITCHES)
    for i in range(n_steps):
        t = t0 + i * dt
        if c[13] > 0.0:
            command, command_rate, _ = tail_at(t, tail)
            consistent_modes(state[ep.P_THETA], state[ep.P_DTHETA], command, command_rate, c, modes)
        _planar_derivative(t, state, c, tail, modes, k1, switches, system)
        for q in range(n):
            stage[q] = state[q] + 0.5 * dt * k1[q]
        _planar_derivative(t + 0.5 * dt, stage, c, tail, modes, k2, switches, system)
        for q in range(n):
            stage[q] = state[q] + 0.5 * dt * k2[q]
        _planar_derivative(t + 0.5 * dt, stage, c, tail, modes, k3, switches, system)
        for q in range(n):
            stage[q] = state[q] + dt * k3[q]
        _planar_derivative(t + dt, stage, c, tail, modes, k4, switches, system)
        for q in range(n):
            state[q] += dt / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q])
            if not math.isfinite(state[q]):
                return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def planar_rates(state, c, command):
    """d(state)/dt of the planar model now for a tail command (theta, dtheta, ddtheta) (telemetry)."""
    modes = np.ones(N_SWITCHES)
    if c[13] > 0.0:
        consistent_modes(state[ep.P_THETA], state[ep.P_DTHETA], command[0], command[1], c, modes)
    out = np.empty(state.shape[0])
    tail = np.array([0.0, command[0], command[1], command[2]])
    _planar_derivative(0.0, state, c, tail, modes, out, np.empty(N_SWITCHES), np.empty(SYSTEM_SIZE))
    return out


#: Body speed [m/s] beyond which the live state counts as diverged. UC-Ika 1
#: swims at about 0.1 m/s and the fastest design of the bounds at under 7; 10 m/s
#: is out of the model's reach, not a fast fish.
DEFAULT_MAX_BODY_SPEED_MPS = 10.0


class DivergedError(FloatingPointError):
    """The body state left what the model describes (non-finite, or faster than the speed limit)."""


#: What the motor driver reports at one instant (the ``motor_state`` topic).
MotorReading = namedtuple(
    "MotorReading", ["voltage_v", "current_a", "electrical_power_w", "duty", "joint_torque_nm", "voltage_saturated", "current_saturated"]
)


class LiveSimulation:
    """One UC-Ika 1 body integrated forward in time, step by step.

    Parameters
    ----------
    design : Design
    constants : FixedConstants
    physics_rate_hz : float
        The largest step is 1 / physics_rate_hz; each advance uses equal steps
        that land exactly on the requested time.
    initial_speed_mps : float
        dx1 at start and after :meth:`reset` (the paper's 0.05 m/s).
    start_time_s : float
    max_body_speed_mps : float
        A body speed above this ends an advance with :class:`DivergedError`.
    """

    def __init__(
        self,
        design: Design,
        constants: FixedConstants = FixedConstants(),
        physics_rate_hz: float = 1000.0,
        initial_speed_mps: float = 0.05,
        start_time_s: float = 0.0,
        options: ModelOptions = PAPER,
        motor: MotorParameters = STAND_IN_MOTOR,
        max_body_speed_mps: float = DEFAULT_MAX_BODY_SPEED_MPS,
    ):
        if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0):
            raise ValueError(f"physics_rate_hz = {physics_rate_hz!r} is invalid: must be finite and > 0")
        if not (math.isfinite(max_body_speed_mps) and max_body_speed_mps > 0):
            raise ValueError(f"max_body_speed_mps = {max_body_speed_mps!r} is invalid: must be finite and > 0")
        self.physics_rate_hz = float(physics_rate_hz)
        self.max_body_speed_mps = float(max_body_speed_mps)
        self.initial_speed_mps = float(initial_speed_mps)
        self.options = options
        self.motor = motor
        self.time_s = float(start_time_s)
        self.state = np.zeros(0)
        self.set_model(design, constants)
        self.reset()

    @property
    def physical(self) -> bool:
        return not self.options.is_paper

    @property
    def planar(self) -> bool:
        """The planar model: the body yaws; the state is :data:`ucika_sim.physics.planar.PLANAR_STATE_NAMES`
        (x, y, then the body-frame velocities u, v, ...), the heading and yaw rate in it."""
        return self.options.body_yaw

    @property
    def heading_rad(self) -> float:
        """psi [rad], counter-clockwise from the world X axis (0 where the model holds it)."""
        return float(self.state[PSI]) if self.planar else 0.0

    @property
    def yaw_rate_rad_s(self) -> float:
        return float(self.state[YAW_RATE]) if self.planar else 0.0

    def set_model(self, design: Design, constants: FixedConstants = FixedConstants(), options=None, motor=None) -> None:
        """Change the design, constants, model options or motor; the body state carries over."""
        self.design = design
        self.constants = constants
        self.options = options if options is not None else self.options
        self.motor = motor if motor is not None else self.motor
        self.coefficients = model_coefficients(design.as_array(), constants)
        if self.planar:
            # The planar row starts with the physical one: the telemetry below reads its first columns.
            self.physical_coefficients = planar_coefficients(design.as_array()[None, :], self.options, self.motor,
                                                             self.options.planar, constants)[0]
        else:
            self.physical_coefficients = physical_coefficients(design.as_array(), self.options, self.motor, constants)
        size = PLANAR_STATE_SIZE if self.planar else 6
        if len(self.state) != size:  # another model's state: the body carries over, the rest starts at rest
            state = np.zeros(size)
            state[:4] = self.state[:4] if len(self.state) else (0.0, 0.0, self.initial_speed_mps, 0.0)
            self.state = state

    def reset(self) -> None:
        """Back to the initial state (x1 = y1 = dy1 = 0, dx1 = initial speed, the tail at rest); time runs on.

        A motor-driven planar tail rests at the model's bias, as its episodes start (the tail
        driver's command starts there too)."""
        self.state[:] = 0.0
        self.state[VX] = self.initial_speed_mps
        if self.planar and self.options.motor:
            self.state[ep.P_THETA] = self.options.tail_bias_rad

    def advance_to(self, time_s: float, tail) -> None:
        """Integrate up to ``time_s`` with the tail sample ``tail`` = (t0, theta, dtheta, ddtheta).

        Raises :class:`DivergedError` (a FloatingPointError; state and time unchanged)
        if the body state would become non-finite or faster than ``max_body_speed_mps``.
        """
        span = time_s - self.time_s
        if span <= 0:
            return
        n_steps = max(1, math.ceil(span * self.physics_rate_hz - 1e-9))
        state = self.state.copy()
        tail = np.asarray(tail, dtype=float)
        if self.planar:
            advanced = advance_planar(state, self.time_s, span / n_steps, n_steps, self.physical_coefficients, tail)
        elif self.physical:
            advanced = advance_physical(state, self.time_s, span / n_steps, n_steps, self.physical_coefficients, tail)
        else:
            advanced = advance_body(state[:4], self.time_s, span / n_steps, n_steps, self.coefficients, tail)
        if not advanced:
            raise DivergedError(f"the body state became non-finite between t = {self.time_s:.6f} s and {time_s:.6f} s")
        speed = math.hypot(state[VX], state[VY])
        if speed > self.max_body_speed_mps:
            raise DivergedError(
                f"the body state diverged between t = {self.time_s:.6f} s and {time_s:.6f} s: "
                f"speed {speed:.3g} m/s beyond max_body_speed_mps = {self.max_body_speed_mps:g}"
            )
        self.state = state
        self.time_s = float(time_s)

    def tail_motion(self, command, reading=None):
        """The tail's (theta2, dtheta2, ddtheta2) now: the command's, or the motor-driven tail's own state
        (``reading``: the :meth:`motor_reading` of ``command``, if the caller has it already)."""
        if not self.options.motor:
            return command
        c = self.physical_coefficients
        if self.planar:
            rates = planar_rates(self.state, c, np.asarray(command, dtype=float))
            return float(self.state[4]), float(self.state[5]), float(rates[5])
        reading = reading or self.motor_reading(command)
        ddtheta = physical_dynamics(
            self.state[VX], self.state[VY], self.state[4], self.state[5], reading.joint_torque_nm, c
        )[2]
        return float(self.state[4]), float(self.state[5]), float(ddtheta)

    def motor_reading(self, command) -> MotorReading:
        """The motor driver's state now for a tail command (theta, dtheta, ddtheta); motor-driven tail only."""
        c = self.physical_coefficients
        modes = np.ones(N_SWITCHES)
        consistent_modes(self.state[4], self.state[5], command[0], command[1], c, modes)
        voltage, current, joint_torque, power, _, _ = motor_drive(
            self.state[4], self.state[5], command[0], command[1], c, modes, np.empty(N_SWITCHES)
        )
        return MotorReading(
            float(voltage),
            float(current),
            float(power),
            float(voltage / c[22]),
            float(joint_torque),
            bool(modes[0] > 0 or modes[1] < 0),
            bool(modes[2] > 0 or modes[3] < 0),
        )

    def forces(self, motion, command=None, reading=None) -> Forces:
        """All model forces at the current state for a tail motion (theta2, dtheta2, ddtheta2) (telemetry).

        For the physical model ``motion`` is the tail's actual motion (:meth:`tail_motion`)
        and, motor-driven, ``command`` the tail command the servo follows;
        fin_force_* is then the whole tail's force and joint_torque_nm the joint torque.
        In the planar model they are in the body frame and leave out the yaw rate's share of the
        flow (telemetry; the integration has it).
        """
        if not self.physical:
            return instant_forces(self.time_s, self.state[VX], self.state[VY], self.coefficients, tail=motion)
        c = self.physical_coefficients
        theta, dtheta, ddtheta = motion
        vx, vy = self.state[VX], self.state[VY]
        drive = (reading or self.motor_reading(command)).joint_torque_nm if self.options.motor else ddtheta
        ax, ay, ddtheta, normal, profile, ped_force, ped_moment, drag_x, drag_y, force_x, force_y = physical_dynamics(
            vx, vy, theta, dtheta, drive, c
        )
        v_t, v_n, _, _, _, _ = tail_loads(vx, vy, theta, dtheta, c)
        joint = drive if self.options.motor else c[21] * ddtheta - c[3] * normal - ped_moment
        return Forces(ax, ay, normal, 0.0, force_x, force_y, drag_x, drag_y, joint, math.hypot(v_t, v_n), math.atan2(v_n, v_t))


#: Longest frame_id a tail sample may carry; the tail's is ``tail_joint``, and an
#: unbounded string would be copied and logged with every rejection.
MAX_FRAME_ID_LENGTH = 256
#: Most samples kept ahead of their time: a stream sent max_age_s (0.5 s) ahead at the
#: tail driver's top rate (1000 Hz) fits, a flood of future stamps does not grow memory.
MAX_PENDING_SAMPLES = 1000
#: A sample stamped within this of now is due now: ROS stamps are whole nanoseconds and
#: simulated time is a sum of steps, so the two land a rounding error apart [s].
DUE_TOLERANCE_S = 1e-6


@dataclass(frozen=True)
class TailLimits:
    """What a tail sample may hold; beyond these it is rejected as out of range.

    The defaults are what the tail can do, with margin: the fastest harmonic
    stroke inside the design bounds (A = 30 deg at f = 5 Hz) peaks at
    A 2 pi f = 16.4 rad/s and A (2 pi f)^2 = 517 rad/s^2, so 20 rad/s leaves a
    fifth in hand and 2000 rad/s^2 room for the noise of an acceleration
    differenced from encoder readings; the angle stops at +/-90 deg, where
    the peduncle would fold against the body. Larger values let a sequence of
    individually legal samples (full-scale steps at 100 Hz) drive the model
    far outside anything it describes.
    """

    max_angle_rad: float = math.pi / 2
    max_velocity_rad_s: float = 20.0
    max_acceleration_rad_s2: float = 2000.0
    max_age_s: float = 0.5  # older (or this far in the future) counts as stale


@dataclass
class TailInput:
    """Latest valid tail sample, its validation counters and the watchdog.

    ``timeout_s``: with no accepted sample for longer than this, the tail is
    held still at its last angle until samples return.
    """

    timeout_s: float = 0.2
    limits: TailLimits = TailLimits()
    counts: dict = field(
        default_factory=lambda: {"accepted": 0, "non_finite": 0, "out_of_range": 0, "stale": 0, "bad_frame_id": 0, "buffer_full": 0}
    )
    #: (t0, theta, dtheta, ddtheta, max_angle) of the latest accepted sample that is due (see :func:`tail_at`)
    sample: np.ndarray | None = None
    #: accepted samples stamped ahead of now, oldest first; each becomes ``sample`` when its time comes
    pending: deque = field(default_factory=deque)
    last_accepted_at: float | None = None
    holding: bool = False
    held_angle_rad: float = 0.0
    _previous_measurement: tuple | None = None
    #: the rule that refused the latest rejected sample ("non_finite", "out_of_order", "far_from_now", ...)
    last_rejected_rule: str | None = None

    @property
    def newest_stamp_s(self) -> float | None:
        """Stamp of the newest accepted sample, due or not [s] (None before the first)."""
        if self.pending:
            return float(self.pending[-1][0])
        return None if self.sample is None else float(self.sample[0])

    def offer(self, stamp_s: float, theta: float, dtheta: float, ddtheta: float, now_s: float) -> str | None:
        """Validate and take a sample; returns None if accepted, else the reason it was rejected.

        A sample stamped ahead of now (by at most ``limits.max_age_s``) waits in
        :attr:`pending` until :meth:`tail` reaches its stamp; stamps must not go back."""
        self.take_due(now_s)
        values = (stamp_s, theta, dtheta, ddtheta)
        if not all(math.isfinite(value) for value in values):
            return self._reject("non_finite", f"non-finite value in tail sample {values}")
        limits = self.limits
        for name, value, limit in (
            ("angle", theta, limits.max_angle_rad),
            ("velocity", dtheta, limits.max_velocity_rad_s),
            ("acceleration", ddtheta, limits.max_acceleration_rad_s2),
        ):
            if abs(value) > limit:
                return self._reject("out_of_range", f"tail {name} {value:.6g} beyond +/-{limit:.6g}", rule=f"{name}_range")
        if abs(now_s - stamp_s) > limits.max_age_s:
            return self._reject(
                "stale", f"tail sample stamped {stamp_s:.3f} s is {now_s - stamp_s:+.3f} s away from now ({now_s:.3f} s)",
                rule="far_from_now",
            )
        newest = self.newest_stamp_s
        if newest is not None and stamp_s < newest:
            return self._reject(
                "stale", f"tail sample stamped {stamp_s:.6f} s is older than the last one ({newest:.6f} s)", rule="out_of_order"
            )
        sample = np.array((*values, limits.max_angle_rad), dtype=float)
        if stamp_s <= now_s + DUE_TOLERANCE_S:
            self.sample = sample
        elif self.pending and stamp_s == self.pending[-1][0]:
            self.pending[-1] = sample  # the same stamp said again: the newer word wins, as for a due sample
        elif len(self.pending) >= MAX_PENDING_SAMPLES:
            return self._reject("buffer_full", f"{MAX_PENDING_SAMPLES} tail samples are already waiting for their time")
        else:
            self.pending.append(sample)
        self.last_accepted_at = now_s
        self.counts["accepted"] += 1
        return None

    def offer_measurement(self, stamp_s: float, position: float, velocity: float | None, now_s: float) -> str | None:
        """Take a measured joint state (encoder): the acceleration, and the velocity if
        missing, are finite differences over successive measurements."""
        if not (math.isfinite(stamp_s) and math.isfinite(position) and (velocity is None or math.isfinite(velocity))):
            return self._reject("non_finite", f"non-finite value in joint state ({stamp_s}, {position}, {velocity})")
        previous = self._previous_measurement
        acceleration = 0.0
        if previous is not None and stamp_s > previous[0]:
            interval = stamp_s - previous[0]
            if velocity is None:
                velocity = (position - previous[1]) / interval
            acceleration = (velocity - previous[2]) / interval
        if velocity is None:
            velocity = 0.0
        reason = self.offer(stamp_s, position, velocity, acceleration, now_s)
        if reason is None:
            self._previous_measurement = (stamp_s, position, velocity)
        return reason

    def take_due(self, now_s: float) -> None:
        """The newest pending sample whose stamp has come becomes the sample; older ones are passed over."""
        pending = self.pending
        while pending and pending[0][0] <= now_s + DUE_TOLERANCE_S:
            self.sample = pending.popleft()

    def check_frame_id(self, frame_id: str) -> str | None:
        """None if a sample's frame_id is acceptable, else the reason (counted)."""
        if len(frame_id) > MAX_FRAME_ID_LENGTH:
            return self._reject("bad_frame_id", f"frame_id of {len(frame_id)} characters is longer than {MAX_FRAME_ID_LENGTH}")
        return None

    def _reject(self, kind: str, reason: str, rule: str | None = None) -> str:
        """Count a rejection under ``kind`` (a diagnostics counter) and remember the rule that refused it
        (finer than ``kind``), so that a log throttled per rule never hides one rule behind another."""
        self.counts[kind] += 1
        self.last_rejected_rule = rule or kind
        return reason

    def tail(self, now_s: float):
        """The tail motion to integrate with from now on, and whether the watchdog changed state.

        Returns (tail sample (4,), event) where event is None, "waiting" (held before any sample has
        been due: the input has not started), "stopped" (samples stopped coming) or "resumed".
        """
        self.take_due(now_s)
        # Samples only waiting for a later stamp give nothing to follow yet: the tail stays held.
        stale = self.sample is None or self.last_accepted_at is None or now_s - self.last_accepted_at > self.timeout_s
        event = None
        if stale and not self.holding:
            # Hold wherever the tail was when commands stopped, within the limits
            # in force now (they may have been narrowed since the sample came).
            angle = float(tail_at(now_s, self.sample)[0]) if self.sample is not None else 0.0
            limit = self.limits.max_angle_rad
            self.held_angle_rad = min(max(angle, -limit), limit)
            self.holding = True
            event = "waiting" if self.sample is None else "stopped"
        elif not stale and self.holding:
            self.holding = False
            event = "resumed"
        if self.holding:
            return np.array([now_s, self.held_angle_rad, 0.0, 0.0, self.limits.max_angle_rad]), event
        return self.sample, event
