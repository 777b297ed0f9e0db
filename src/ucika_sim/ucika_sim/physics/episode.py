"""One swimming episode as an ODE: the body state plus the running integrals
from which every metric is computed.

Integrating the metrics' integrands alongside the motion makes every mean an
exact time average (no sampling), so the reference and the batch integrator
can be compared to their integration error alone.

State vector layout (length :data:`STATE_SIZE`), all integrals from t = 0:

====  ==========================  ============
 idx  quantity                    unit
====  ==========================  ============
  0   x1, body position X         m
  1   y1, body position Y         m
  2   dx1                         m/s
  3   dy1                         m/s
  4   int FCx dt                  N s
  5   int |dtheta2| dt            rad
  6   int FCx dx1 dt              J
  7   int tau dtheta2 dt          J
  8   int max(tau dtheta2, 0) dt  J
  9   int y1 dt                   m s
 10   int y1^2 dt                 m^2 s
====  ==========================  ============
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from .model import body_dynamics, fin_force, harmonic_tail, joint_torque, motor_drive, physical_dynamics_at

X, Y, VX, VY = 0, 1, 2, 3
THRUST_IMPULSE, TAIL_TRAVEL, THRUST_WORK, MOTOR_WORK, MOTOR_WORK_POSITIVE, Y_INTEGRAL, Y_SQUARED_INTEGRAL = range(4, 11)
STATE_SIZE = 11

#: Longest episode a request may ask for [s]; bounds the work one call can cause.
MAX_DURATION_S = 3600.0


#: The episode modes: ``window`` integrates from the launch and averages over the window's whole
#: cycles (the paper's episode, Figs. 7-9); ``periodic`` solves for the steady swim's cycle
#: (:mod:`ucika_sim.physics.periodic`).
EPISODE_MODES = ("window", "periodic")

#: A body speed above this [m/s] means the episode diverged.
DEFAULT_SPEED_LIMIT_MPS = 100.0


@dataclass(frozen=True)
class EpisodeSettings:
    """Timing and initial state of an episode (defaults: the paper's section 5).

    duration_s: episode length [s]; steady_start_s: start of the steady-state
    window [s]; initial_speed_mps: dx1 at t = 0 (x1 = y1 = dy1 = 0); episode_mode:
    one of :data:`EPISODE_MODES` (``periodic`` uses neither the duration nor the window,
    and takes the initial speed as its first guess).
    """

    duration_s: float = 30.0
    steady_start_s: float = 15.0
    initial_speed_mps: float = 0.05
    episode_mode: str = "window"

    def __post_init__(self):
        for name in ("duration_s", "steady_start_s", "initial_speed_mps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"{name} = {value!r} is invalid: must be a real number")
            if not math.isfinite(value):
                raise ValueError(f"{name} = {value!r} is invalid: must be finite")
            object.__setattr__(self, name, float(value))
        if not 0.0 < self.duration_s <= MAX_DURATION_S:
            raise ValueError(f"duration_s = {self.duration_s!r} is invalid: must be in (0, {MAX_DURATION_S:g}] s")
        if not 0.0 <= self.steady_start_s < self.duration_s:
            raise ValueError(
                f"steady_start_s = {self.steady_start_s!r} is invalid: must be in [0, duration_s = {self.duration_s:g}) s"
            )
        if self.episode_mode not in EPISODE_MODES:
            raise ValueError(f"episode_mode = {self.episode_mode!r} is invalid: must be one of {', '.join(EPISODE_MODES)}")
        if abs(self.initial_speed_mps) > 10.0:
            raise ValueError(f"initial_speed_mps = {self.initial_speed_mps!r} is invalid: must be within +/-10 m/s")


def initial_state(settings: EpisodeSettings) -> np.ndarray:
    """The state vector at t = 0, shape (STATE_SIZE,)."""
    state = np.zeros(STATE_SIZE)
    state[VX] = settings.initial_speed_mps
    return state


@register_jitable
def episode_derivative(t, state, c, out):
    """Write d(state)/dt at time t [s] into ``out`` (both shape (STATE_SIZE,)).

    ``c`` is one row of :func:`ucika_sim.physics.model.model_coefficients`; the tail
    follows eq. 1.
    """
    theta, dtheta, ddtheta = harmonic_tail(t, c[0], c[1])
    vx = state[VX]
    vy = state[VY]
    ax, ay, lift, inertial, drag_x, drag_y = body_dynamics(
        vx, vy, theta, dtheta, ddtheta, c[2], c[3], c[4], c[5], c[6], c[7]
    )
    thrust, _ = fin_force(theta, lift, inertial)
    motor_power = joint_torque(ddtheta, lift, inertial, c[2], c[8]) * dtheta
    y = state[Y]
    out[X] = vx
    out[Y] = vy
    out[VX] = ax
    out[VY] = ay
    out[THRUST_IMPULSE] = thrust
    out[TAIL_TRAVEL] = np.abs(dtheta)
    out[THRUST_WORK] = thrust * vx
    out[MOTOR_WORK] = motor_power
    out[MOTOR_WORK_POSITIVE] = max(motor_power, 0.0)
    out[Y_INTEGRAL] = y
    out[Y_SQUARED_INTEGRAL] = y * y


# ---------------------------------------------------------------------------
# The physical model's episode (ucika_sim.physics.model, "The physical model").
# ---------------------------------------------------------------------------

#: State of a physical-model episode; the integrals run from t = 0.
PHYSICAL_STATE_NAMES = (
    "x_m", "y_m", "vx_mps", "vy_mps",
    "tail_angle_rad",  # theta2 (motor-driven tail; 0 for the kinematic one, which follows eq. 1)
    "tail_rate_rad_s",  # dtheta2 (likewise)
    "thrust_impulse_n_s",  # int F_x dt, the whole tail's X force
    "tail_travel_rad",  # int |dtheta2| dt
    "thrust_work_j",  # int F_x dx1 dt
    "joint_work_j",  # int tau_j dtheta2 dt
    "joint_work_positive_j",  # int max(tau_j dtheta2, 0) dt
    "y_integral_m_s",  # int y1 dt
    "y_squared_integral_m2_s",  # int y1^2 dt
    "electrical_energy_j",  # int P_el dt, signed
    "electrical_energy_counted_j",  # int max(P_el, 0) + eta_regen min(P_el, 0) dt
    "copper_loss_j",  # int R i^2 dt
    "friction_loss_j",  # int k_t i0 tanh(omega_m / omega_f) omega_m dt
    "gearbox_loss_j",  # int (tau_m omega_m - tau_j dtheta2) dt
    "tail_work_out_j",  # int -(r_f N + M_p) dtheta2 dt: work the tail does on the fin's water and the body
    "current_squared_a2_s",  # int i^2 dt
    "tracking_error_squared_rad2_s",  # int (theta_cmd - theta2)^2 dt
    "tail_angle_integral_rad_s",  # int theta2 dt
    "tail_angle_squared_rad2_s",  # int theta2^2 dt
    "voltage_saturated_s",  # time with |V_raw| beyond the supply
    "current_saturated_s",  # time with the current at the driver's limit
    "drag_work_j",  # int FDx dx1 dt, the body's X drag power
)
PHYSICAL_STATE_SIZE = len(PHYSICAL_STATE_NAMES)
(
    P_X, P_Y, P_VX, P_VY, P_THETA, P_DTHETA, P_THRUST_IMPULSE, P_TAIL_TRAVEL, P_THRUST_WORK, P_JOINT_WORK,
    P_JOINT_WORK_POSITIVE, P_Y_INTEGRAL, P_Y_SQUARED_INTEGRAL, P_ELECTRICAL, P_ELECTRICAL_COUNTED, P_COPPER,
    P_FRICTION, P_GEARBOX, P_TAIL_WORK_OUT, P_CURRENT_SQUARED, P_TRACKING_SQUARED, P_THETA_INTEGRAL,
    P_THETA_SQUARED, P_VOLTAGE_SATURATED, P_CURRENT_SATURATED, P_DRAG_WORK,
) = range(PHYSICAL_STATE_SIZE)


def physical_initial_state(settings: EpisodeSettings) -> np.ndarray:
    """The physical state at t = 0, shape (PHYSICAL_STATE_SIZE,): the tail at rest at 0 rad (eq. 1 at t = 0)."""
    state = np.zeros(PHYSICAL_STATE_SIZE)
    state[P_VX] = settings.initial_speed_mps
    return state


# The physical model's functions compile with _nrt=False: no reference counting in the batch
# kernel's calls (ucika_sim.physics.physical_batch); they allocate nothing and return no arrays.
@register_jitable(_nrt=False)
def physical_derivative(t, state, c, modes, out, switches):
    """Write d(state)/dt of a physical-model episode into ``out``; returns |i| [A].

    ``c``: one row of :func:`ucika_sim.physics.model.physical_coefficients`; the tail
    command (or, kinematic, the tail itself) follows eq. 1. ``modes``
    (N_SWITCHES,) are held fixed by the caller; the switching functions'
    values are written to ``switches``.
    """
    theta_cmd, dtheta_cmd, ddtheta_cmd = harmonic_tail(t, c[0], c[1])
    return np.abs(physical_derivative_commanded(theta_cmd, dtheta_cmd, ddtheta_cmd, state, c, modes, out, switches))


#: Entries of the physical state that its derivative reads besides the tail's (theta2, dtheta2):
#: every other entry is an integral of the motion.
PHYSICAL_MOTION_STATES = (P_Y, P_VX, P_VY)


# Inlined where it is called (the physical batch calls it through one function of its own).
@register_jitable(_nrt=False, inline="always")
def physical_derivative_commanded(theta_cmd, dtheta_cmd, ddtheta_cmd, state, c, modes, out, switches):
    """:func:`physical_derivative` given eq. 1 at that instant (theta_cmd [rad], its rate and acceleration),
    for integrators that evaluate several stages at one time; returns the motor current i [A], signed."""
    theta = state[P_THETA] if c[13] > 0.0 else theta_cmd
    return physical_derivative_at(theta_cmd, dtheta_cmd, ddtheta_cmd, np.cos(theta), np.sin(theta), state, c, modes, out, switches)


@register_jitable(_nrt=False, inline="always")
def physical_derivative_at(theta_cmd, dtheta_cmd, ddtheta_cmd, cos_t, sin_t, state, c, modes, out, switches):
    """:func:`physical_derivative_commanded` given the cosine and sine of the tail angle it uses
    (theta2 motor-driven, theta_cmd kinematic): an integrator may carry them from step to step."""
    vx = state[P_VX]
    vy = state[P_VY]
    motor_driven = c[13] > 0.0
    if motor_driven:
        theta = state[P_THETA]
        dtheta = state[P_DTHETA]
        voltage, current, joint_torque, electrical, rotor_power, friction = motor_drive(
            theta, dtheta, theta_cmd, dtheta_cmd, c, modes, switches
        )
        drive = joint_torque
    else:
        theta = theta_cmd
        dtheta = dtheta_cmd
        drive = ddtheta_cmd
        # Every variable defined on both paths: numba cannot inline (inline="always") a function
        # that leaves one undefined on some path.
        voltage = 0.0
        joint_torque = 0.0
        current = 0.0
        electrical = 0.0
        rotor_power = 0.0
        friction = 0.0
    ax, ay, ddtheta, normal, profile, ped_force, ped_moment, drag_x, drag_y, thrust, _ = physical_dynamics_at(
        vx, vy, cos_t, sin_t, dtheta, drive, c
    )
    if not motor_driven:
        joint_torque = c[21] * ddtheta - c[3] * normal - ped_moment
        # Only the joint power switches for an imposed tail; the others stay put.
        switches[0] = -1.0
        switches[1] = 1.0
        switches[2] = -1.0
        switches[3] = 1.0
        switches[4] = 1.0
        switches[5] = 1.0
        switches[6] = joint_torque * dtheta
    joint_power = joint_torque * dtheta
    y = state[P_Y]
    out[P_X] = vx
    out[P_Y] = vy
    out[P_VX] = ax
    out[P_VY] = ay
    out[P_THETA] = dtheta if motor_driven else 0.0
    out[P_DTHETA] = ddtheta if motor_driven else 0.0
    out[P_THRUST_IMPULSE] = thrust
    out[P_TAIL_TRAVEL] = np.abs(dtheta)
    out[P_THRUST_WORK] = thrust * vx
    out[P_JOINT_WORK] = joint_power
    out[P_JOINT_WORK_POSITIVE] = joint_power if modes[6] > 0.0 else 0.0
    out[P_Y_INTEGRAL] = y
    out[P_Y_SQUARED_INTEGRAL] = y * y
    out[P_ELECTRICAL] = electrical
    out[P_ELECTRICAL_COUNTED] = electrical if modes[5] > 0.0 else c[28] * electrical
    out[P_COPPER] = c[16] * current * current
    out[P_FRICTION] = friction
    out[P_GEARBOX] = rotor_power - joint_power if motor_driven else 0.0
    out[P_TAIL_WORK_OUT] = -(c[3] * normal + ped_moment) * dtheta
    out[P_CURRENT_SQUARED] = current * current
    error = theta_cmd - theta
    out[P_TRACKING_SQUARED] = error * error
    out[P_THETA_INTEGRAL] = theta
    out[P_THETA_SQUARED] = theta * theta
    out[P_VOLTAGE_SATURATED] = 1.0 if motor_driven and (modes[0] > 0.0 or modes[1] < 0.0) else 0.0
    out[P_CURRENT_SATURATED] = 1.0 if motor_driven and (modes[2] > 0.0 or modes[3] < 0.0) else 0.0
    out[P_DRAG_WORK] = drag_x * vx
    return current
