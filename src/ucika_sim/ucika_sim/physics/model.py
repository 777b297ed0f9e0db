"""The canonical UC-Ika 1 two-DOF model: every equation of shared ``MODEL.md``,
the paper's and, below them, the physical model's (fin and peduncle losses, a
tail driven by its DC gearmotor under a position servo; options in
:mod:`ucika_sim.physics.model_options`).

This is the one file that holds the physics. Its functions take and return
plain floats or numpy arrays (vectorised over any batch shape by
broadcasting), and are also compiled by numba when the batch integrator calls
them (``register_jitable``), so the reference integrator, the fast batch
integrator and the live simulator all run exactly these lines.

Conventions: X forward, Y to the left, angles counter-clockwise (REP 103);
in the paper's model the tail angle theta2 is a kinematic input, in the
physical model optionally a state. Equation numbers are the paper's.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba.extending import register_jitable

from .design import FixedConstants, body_mass_kg, tail_mass_kg

#: Columns of a model-coefficient array (see :func:`model_coefficients`).
COEFFICIENT_NAMES = (
    "amplitude_rad",  # A
    "angular_frequency_rad_s",  # omega = 2 pi f
    "peduncle_length_m",  # l2
    "lift_gain_kg_m",  # 2 pi rho L CC (eq. 8 without U^2 sin cos)
    "fin_added_mass_kg",  # m_a = pi rho L CC^2 (eq. 9)
    "total_mass_kg",  # m1 + m2
    "drag_gain_x_kg_m",  # CDx rho Abx / 2 (eq. 6)
    "drag_gain_y_kg_m",  # CDy rho Aby / 2 (eq. 7)
    "tail_inertia_kg_m2",  # m2 l2^2 / 3, the tail as a uniform bar about the joint
)

#: Everything the model says about one instant (telemetry), see :func:`instant_forces`.
Forces = namedtuple(
    "Forces",
    [
        "ax_mps2",  # body acceleration along X
        "ay_mps2",  # body acceleration along Y
        "lift_n",  # FL, eq. 8
        "inertial_n",  # FI, eq. 9
        "fin_force_x_n",  # FCx, eq. 10 (canonical)
        "fin_force_y_n",  # FCy, eq. 11 (canonical)
        "drag_x_n",  # FDx, eq. 6
        "drag_y_n",  # FDy, eq. 7
        "joint_torque_nm",  # motor torque that imposes theta2(t)
        "fin_speed_mps",  # U, eq. 4
        "angle_of_attack_rad",  # alpha, eq. 5 (canonical)
    ],
)


def model_coefficients(designs, constants: FixedConstants = FixedConstants()) -> np.ndarray:
    """Per-design coefficients of the equations of motion.

    Parameters
    ----------
    designs : array_like, shape (..., 8) or (..., 7)
        Designs in :data:`ucika_sim.physics.design.DESIGN_FIELDS` column order (SI
        units); the paper's model ignores the gear ratio.
    constants : FixedConstants
        The fixed constants of Table 1.

    Returns
    -------
    ndarray, shape (..., 9)
        Columns :data:`COEFFICIENT_NAMES`.
    """
    designs = np.asarray(designs, dtype=float)
    amplitude, frequency, a, b, l2, span, half_chord = np.moveaxis(designs, -1, 0)[:7]
    rho = constants.water_density_kg_m3
    body_frontal_area = np.pi * a * b  # Abx: ellipsoid seen along X
    body_lateral_area = np.pi * a * constants.body_length_m / 2.0  # Aby: seen along Y
    m2 = tail_mass_kg(designs, constants)
    columns = (
        amplitude,
        2.0 * np.pi * frequency,
        l2,
        2.0 * np.pi * rho * span * half_chord,
        np.pi * rho * span * half_chord**2,
        body_mass_kg(designs, constants) + m2,
        constants.body_drag_coefficient_x * rho * body_frontal_area / 2.0,
        constants.body_drag_coefficient_y * rho * body_lateral_area / 2.0,
        m2 * l2**2 / 3.0,
    )
    return np.stack(np.broadcast_arrays(*columns), axis=-1)


@register_jitable
def harmonic_tail(t, amplitude_rad, angular_frequency_rad_s):
    """Eq. 1: theta2 = -A sin(omega t) [rad] and its first two time derivatives."""
    phase = angular_frequency_rad_s * t
    sine = np.sin(phase)
    theta = -amplitude_rad * sine
    dtheta = -amplitude_rad * angular_frequency_rad_s * np.cos(phase)
    ddtheta = amplitude_rad * angular_frequency_rad_s**2 * sine
    return theta, dtheta, ddtheta


@register_jitable
def fin_velocity(vx, vy, theta, dtheta, peduncle_length):
    """Eq. 3, resolved in the fin frame of eq. 5.

    Returns the chordwise and normal components (v_t, v_n) [m/s] of the velocity
    of point 2, with e_t = (cos theta2, sin theta2), e_n = (-sin theta2, cos theta2).
    """
    cos_t = np.cos(theta)
    sin_t = np.sin(theta)
    v2x = vx + peduncle_length * dtheta * sin_t
    v2y = vy - peduncle_length * dtheta * cos_t
    v_t = v2x * cos_t + v2y * sin_t
    v_n = -v2x * sin_t + v2y * cos_t
    return v_t, v_n


@register_jitable
def body_dynamics(
    vx,
    vy,
    theta,
    dtheta,
    ddtheta,
    peduncle_length,
    lift_gain,
    fin_added_mass,
    total_mass,
    drag_gain_x,
    drag_gain_y,
):
    """Eqs. 6-13: body acceleration and the fin's normal force.

    FI = m_a d(v_n)/dt depends on the body acceleration, since
    d(v_n)/dt = a . e_n - l2 ddtheta2 - dtheta2 v_t. Moving it to the left of
    eqs. 12-13 gives the mass matrix M I + m_a e_n e_n^T, whose inverse is
    (I - m_a/(M + m_a) e_n e_n^T) / M: solved here in closed form.

    Returns
    -------
    ax, ay : body acceleration [m/s^2]
    lift, inertial : FL and FI [N]; the fin force is -(FL + FI) e_n
    drag_x, drag_y : FDx and FDy [N], opposing the body velocity
    """
    sin_t = np.sin(theta)
    cos_t = np.cos(theta)
    v_t, v_n = fin_velocity(vx, vy, theta, dtheta, peduncle_length)
    lift = lift_gain * v_n * v_t  # 2 pi rho L CC U^2 sin(alpha) cos(alpha)
    drag_x = drag_gain_x * vx * np.abs(vx)
    drag_y = drag_gain_y * vy * np.abs(vy)
    # Part of FL + FI that does not involve the unknown body acceleration.
    known_normal = lift - fin_added_mass * (peduncle_length * ddtheta + dtheta * v_t)
    normal_x = -sin_t
    normal_y = cos_t
    drag_normal = normal_x * drag_x + normal_y * drag_y
    coupled = (total_mass * known_normal - fin_added_mass * drag_normal) / (total_mass + fin_added_mass)
    ax = (-drag_x - normal_x * coupled) / total_mass
    ay = (-drag_y - normal_y * coupled) / total_mass
    inertial = fin_added_mass * (ax * normal_x + ay * normal_y - peduncle_length * ddtheta - dtheta * v_t)
    return ax, ay, lift, inertial, drag_x, drag_y


@register_jitable
def fin_force(theta, lift, inertial):
    """Eqs. 10-11 (canonical): F_C = -(FL + FI) e_n, returns (FCx, FCy) [N]."""
    normal_force = lift + inertial
    return normal_force * np.sin(theta), -normal_force * np.cos(theta)


@register_jitable
def joint_torque(ddtheta, lift, inertial, peduncle_length, tail_inertia):
    """Motor torque [N m] imposing theta2(t): tail bar inertia minus the fin's moment l2 (FL + FI)."""
    return tail_inertia * ddtheta - peduncle_length * (lift + inertial)


def instant_forces(t, vx, vy, coefficients, tail=None) -> Forces:
    """Every force of the model at given instants (telemetry, plots), vectorised.

    Parameters
    ----------
    t, vx, vy : array_like, broadcastable
        Time [s] and body velocity [m/s].
    coefficients : ndarray, shape (..., 9)
        From :func:`model_coefficients`; broadcast against ``t``.
    tail : tuple of array_like, optional
        (theta2, dtheta2, ddtheta2) when the tail follows a measured or
        commanded motion; by default eq. 1 at time ``t``.
    """
    c = np.moveaxis(np.asarray(coefficients, dtype=float), -1, 0)
    if tail is None:
        tail = harmonic_tail(np.asarray(t, dtype=float), c[0], c[1])
    theta, dtheta, ddtheta = (np.asarray(value, dtype=float) for value in tail)
    ax, ay, lift, inertial, drag_x, drag_y = body_dynamics(
        vx, vy, theta, dtheta, ddtheta, c[2], c[3], c[4], c[5], c[6], c[7]
    )
    force_x, force_y = fin_force(theta, lift, inertial)
    v_t, v_n = fin_velocity(vx, vy, theta, dtheta, c[2])
    return Forces(
        ax,
        ay,
        lift,
        inertial,
        force_x,
        force_y,
        drag_x,
        drag_y,
        joint_torque(ddtheta, lift, inertial, c[2], c[8]),
        np.hypot(v_t, v_n),
        np.arctan2(v_n, v_t),
    )


# ---------------------------------------------------------------------------
# The physical model (MODEL.md, "The physical model"): fin and peduncle losses
# and, optionally, a tail driven by a brushed DC gearmotor under a position
# servo. With every option off it is the paper's physics written out again;
# the paper's model above stays the one that runs then (bit-identical).
# ---------------------------------------------------------------------------

#: Columns of a physical-model coefficient array (see :func:`physical_coefficients`).
PHYSICAL_COEFFICIENT_NAMES = (
    "amplitude_rad",  # 0: A of the commanded (or imposed) tail angle
    "angular_frequency_rad_s",  # 1: omega = 2 pi f
    "peduncle_length_m",  # 2: l2
    "fin_force_arm_m",  # 3: r_f, l2 (paper) or l2 + CC (mid-chord)
    "normal_lift_gain_kg_m",  # 4: 1/2 rho S C_La
    "fin_added_mass_kg",  # 5: m_a = pi rho L CC^2
    "total_mass_kg",  # 6: M = m1 + m2
    "drag_gain_x_kg_m",  # 7: k_B CDx rho Abx / 2
    "drag_gain_y_kg_m",  # 8: CDy rho Aby / 2
    "tail_inertia_kg_m2",  # 9: m2 l2^2 / 3
    "crossflow_gain_kg_m",  # 10: 1/2 rho S C_Dn
    "profile_gain_kg_m",  # 11: 1/2 rho S C_D0
    "peduncle_gain_kg_m2",  # 12: 1/2 rho C_Dp h_p (per metre of peduncle)
    "motor_driven",  # 13: 1.0 for the motor-driven tail, 0.0 for the kinematic one
    "gear_ratio",  # 14: N_g
    "gearbox_efficiency",  # 15: eta_g
    "resistance_ohm",  # 16: R
    "torque_constant_nm_per_a",  # 17: k_t
    "back_emf_constant_v_s_per_rad",  # 18: k_e
    "friction_torque_nm",  # 19: k_t i0, at the rotor
    "friction_speed_rad_s",  # 20: rotor speed scale of the friction's tanh
    "joint_inertia_kg_m2",  # 21: J = m2 l2^2 / 3 + N_g^2 J_m
    "supply_voltage_v",  # 22: V_s
    "peak_current_a",  # 23: i_max
    "servo_current_kp_a_per_rad",  # 24: current per rad of error, unsaturated voltage
    "servo_current_kd_a_s_per_rad",  # 25: current per rad/s of error rate, back-EMF damping included
    "servo_voltage_kp_v_per_rad",  # 26: K_p
    "servo_voltage_kd_v_s_per_rad",  # 27: K_d
    "regeneration_efficiency",  # 28
    "trailing_edge_arm_m",  # 29: l2 + 2 CC, joint to the fin's trailing edge
    # Reciprocals of constants the derivative divides by: a division costs several multiplications.
    "inverse_total_mass_per_kg",  # 30: 1 / M
    "inverse_coupled_mass_per_kg",  # 31: 1 / (M + m_a), the kinematic tail's a_n
    "inverse_tail_determinant",  # 32: 1 / ((M + m_a)(J + m_a r_f^2) - m_a^2 r_f^2), the motor-driven tail's 2x2 system
    "inverse_friction_speed_s_per_rad",  # 33: 1 / omega_f
    "inverse_gearbox_efficiency",  # 34: 1 / eta_g
    "coupled_tail_inertia_kg_m2",  # 35: J + m_a r_f^2, the tail's row of the 2x2 system
)
N_PHYSICAL_COEFFICIENTS = len(PHYSICAL_COEFFICIENT_NAMES)

#: Gauss-Legendre nodes and weights on [-1, 1] for the peduncle's cross-flow drag integral.
_GAUSS_NODES = np.polynomial.legendre.leggauss(4)[0]
_GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(4)[1]

#: Switching functions of the motor-driven tail (see :func:`motor_drive`); their
#: signs are the discrete modes that the integrators hold fixed within a step.
SWITCH_NAMES = (
    "voltage_above_supply",  # V_raw - V_s
    "voltage_above_minus_supply",  # V_raw + V_s
    "current_above_limit",  # i_raw - i_max
    "current_above_minus_limit",  # i_raw + i_max
    "rotor_power",  # tau_m omega_m: the gearbox drives (>= 0) or is back-driven
    "electrical_power",  # P_el
    "joint_power",  # tau_j dtheta2
)
N_SWITCHES = len(SWITCH_NAMES)


def lift_slope_per_rad(aspect_ratio, helmbold: bool):
    """C_La [1/rad]: 2 pi (paper), or Helmbold's 2 pi AR / (2 + sqrt(AR^2 + 4))."""
    aspect_ratio = np.asarray(aspect_ratio, dtype=float)
    if not helmbold:
        return np.full_like(aspect_ratio, 2.0 * np.pi)
    return 2.0 * np.pi * aspect_ratio / (2.0 + np.sqrt(aspect_ratio**2 + 4.0))


def physical_coefficients(designs, options, motor, constants: FixedConstants = FixedConstants()) -> np.ndarray:
    """Per-design coefficients of the physical model.

    Parameters
    ----------
    designs : array_like, shape (..., 8)
        Designs in :data:`ucika_sim.physics.design.DESIGN_FIELDS` order (the gear ratio last).
    options : ucika_sim.physics.model_options.ModelOptions
    motor : ucika_sim.physics.model_options.MotorParameters
    constants : FixedConstants

    Returns
    -------
    ndarray, shape (..., N_PHYSICAL_COEFFICIENTS)
        Columns :data:`PHYSICAL_COEFFICIENT_NAMES`. The servo gains come from
        pole placement on J_eff = J + m_a r_f^2 M / (M + m_a) (the tail's
        inertia with the body free to recoil) at omega_n = 2 pi max(ratio f,
        min bandwidth), damping ratio zeta.
    """
    from .design import as_full_designs
    from .model_options import catalogue_gearbox_efficiency

    designs = as_full_designs(designs)
    amplitude, frequency, a, b, l2, span, half_chord, gear_ratio = np.moveaxis(designs, -1, 0)
    rho = constants.water_density_kg_m3
    fin_area = 2.0 * span * half_chord
    aspect_ratio = span / (2.0 * half_chord)
    lift_slope = lift_slope_per_rad(aspect_ratio, options.helmbold_lift_slope)
    m2 = tail_mass_kg(designs, constants)
    total_mass = body_mass_kg(designs, constants) + m2
    added_mass = np.pi * rho * span * half_chord**2
    arm = l2 + half_chord if options.fin_force_at_mid_chord else l2
    tail_inertia = m2 * l2**2 / 3.0
    joint_inertia = tail_inertia + gear_ratio**2 * motor.rotor_inertia_kg_m2
    efficiency = motor.gearbox_efficiency if motor.gearbox_efficiency > 0 else catalogue_gearbox_efficiency(gear_ratio)
    efficiency = np.broadcast_to(efficiency, gear_ratio.shape)
    effective_inertia = joint_inertia + added_mass * arm**2 * total_mass / (total_mass + added_mass)
    natural = 2.0 * np.pi * np.maximum(motor.servo_bandwidth_ratio * frequency, motor.servo_min_bandwidth_hz)
    torque_per_amp = gear_ratio * efficiency * motor.torque_constant_nm_per_a
    current_kp = effective_inertia * natural**2 / torque_per_amp
    current_kd = 2.0 * motor.servo_damping_ratio * natural * effective_inertia / torque_per_amp
    back_emf = motor.back_emf_constant_v_s_per_rad * gear_ratio  # V per rad/s of the joint
    resistance = motor.resistance_ohm
    with np.errstate(divide="ignore", invalid="ignore"):
        emf_damping = np.where(back_emf > 0, back_emf / resistance, 0.0) if resistance > 0 else np.zeros_like(back_emf)
    voltage_kp = resistance * current_kp
    # A PD servo cannot remove damping the back-EMF already gives: K_d stays >= 0.
    voltage_kd = np.maximum(resistance * current_kd - back_emf, 0.0)
    columns = (
        amplitude,
        2.0 * np.pi * frequency,
        l2,
        arm,
        0.5 * rho * fin_area * lift_slope,
        added_mass,
        total_mass,
        options.body_drag_factor * constants.body_drag_coefficient_x * rho * np.pi * a * b / 2.0,
        constants.body_drag_coefficient_y * rho * np.pi * a * constants.body_length_m / 4.0,
        tail_inertia,
        0.5 * rho * fin_area * options.fin_crossflow_drag_coefficient,
        0.5 * rho * fin_area * options.fin_profile_drag_coefficient,
        0.5 * rho * options.peduncle_drag_coefficient * options.peduncle_height_m,
        1.0 if options.motor else 0.0,
        gear_ratio,
        efficiency,
        resistance,
        motor.torque_constant_nm_per_a,
        motor.back_emf_constant_v_s_per_rad,
        motor.torque_constant_nm_per_a * motor.no_load_current_a,
        motor.friction_speed_rad_s,
        joint_inertia,
        motor.supply_voltage_v,
        motor.peak_current_a,
        current_kp,
        np.maximum(current_kd, emf_damping),
        voltage_kp,
        voltage_kd,
        motor.regeneration_efficiency,
        l2 + 2.0 * half_chord,
        1.0 / total_mass,
        1.0 / (total_mass + added_mass),
        1.0 / ((total_mass + added_mass) * (joint_inertia + added_mass * arm**2) - added_mass**2 * arm**2),
        np.inf if motor.friction_speed_rad_s == 0 else 1.0 / motor.friction_speed_rad_s,
        1.0 / efficiency,
        joint_inertia + added_mass * arm * arm,
    )
    return np.stack(np.broadcast_arrays(*[np.asarray(column, dtype=float) for column in columns]), axis=-1)


# The physical model's functions compile with _nrt=False: no reference counting in the batch
# kernel's calls (ucika_sim.physics.physical_batch); they allocate nothing and return no arrays.
@register_jitable(_nrt=False)
def tail_loads(vx, vy, theta, dtheta, c):
    """:func:`tail_loads_at` for a tail angle [rad]."""
    return tail_loads_at(vx, vy, np.cos(theta), np.sin(theta), dtheta, c)


@register_jitable(_nrt=False, inline="always")
def tail_loads_at(vx, vy, cos_t, sin_t, dtheta, c):
    """Fluid loads on the tail of the physical model, apart from the fin's added-mass acceleration term.

    Parameters: body velocity (vx, vy) [m/s], the tail angle's cosine and
    sine, its rate dtheta2 [rad/s], coefficients ``c`` (:data:`PHYSICAL_COEFFICIENT_NAMES`).

    Returns
    -------
    v_t, v_n : the fin's chordwise and normal velocity at r_f [m/s]
    normal_known : N0 [N], the fin normal force without its acceleration terms,
        1/2 rho S (C_La v_t v_n + C_Dn |v_n| v_n) - m_a dtheta2 v_t
    profile_drag : D [N], 1/2 rho S C_D0 U v_t, along -e_t
    peduncle_force : [N] along e_n, the integral of -1/2 rho C_Dp h_p |u_n| u_n
    peduncle_moment : [N m] its moment about the joint
    """
    v_t = vx * cos_t + vy * sin_t
    body_normal = -vx * sin_t + vy * cos_t
    v_n = body_normal - c[3] * dtheta
    speed = np.sqrt(v_t * v_t + v_n * v_n)
    normal_known = c[4] * v_t * v_n + c[10] * np.abs(v_n) * v_n - c[5] * dtheta * v_t
    profile_drag = c[11] * speed * v_t
    peduncle_force = 0.0
    peduncle_moment = 0.0
    if c[12] > 0.0:
        half = 0.5 * c[2]
        for k in range(4):
            s = half * (1.0 + _GAUSS_NODES[k])
            u_n = body_normal - s * dtheta
            per_length = -c[12] * np.abs(u_n) * u_n
            peduncle_force += half * _GAUSS_WEIGHTS[k] * per_length
            # A force f e_n at distance s behind the joint has the moment -s f about it.
            peduncle_moment -= half * _GAUSS_WEIGHTS[k] * s * per_length
    return v_t, v_n, normal_known, profile_drag, peduncle_force, peduncle_moment


@register_jitable(_nrt=False, inline="always")
def physical_dynamics(vx, vy, theta, dtheta, tail_drive, c):
    """:func:`physical_dynamics_at` for a tail angle theta2 [rad]."""
    return physical_dynamics_at(vx, vy, np.cos(theta), np.sin(theta), dtheta, tail_drive, c)


@register_jitable(_nrt=False, inline="always")
def physical_dynamics_at(vx, vy, cos_t, sin_t, dtheta, tail_drive, c):
    """Body (and, motor-driven, tail) accelerations of the physical model.

    ``tail_drive`` is the imposed ddtheta2 [rad/s^2] for the kinematic tail
    (c[13] = 0), the joint torque tau_j [N m] for the motor-driven one. The
    fin's added mass couples the body's acceleration along e_n, a_n, with
    ddtheta2 (MODEL.md):

        (M + m_a) a_n - m_a r_f ddtheta2 = -N0 + G_n
        -m_a r_f a_n + (J + m_a r_f^2) ddtheta2 = tau_j + r_f N0 + M_p

    solved in closed form (kinematic: the first line alone with ddtheta2 known).

    Returns
    -------
    ax, ay : body acceleration [m/s^2]
    ddtheta : tail angular acceleration [rad/s^2]
    normal_force : N [N], the fin force on the body is -N e_n - D e_t
    profile_drag : D [N]
    peduncle_force, peduncle_moment : along e_n [N] and about the joint [N m]
    drag_x, drag_y : body drag [N], opposing the body velocity
    """
    v_t, v_n, n0, profile_drag, ped_force, ped_moment = tail_loads_at(vx, vy, cos_t, sin_t, dtheta, c)
    drag_x = c[7] * vx * np.abs(vx)
    drag_y = c[8] * vy * np.abs(vy)
    mass = c[6]
    added = c[5]
    arm = c[3]
    other_normal = sin_t * drag_x - cos_t * drag_y + ped_force  # G_n: e_n . (-drag) + peduncle
    other_chordwise = -cos_t * drag_x - sin_t * drag_y - profile_drag  # e_t . (-drag) - D
    if c[13] > 0.0:
        rhs_body = -n0 + other_normal
        rhs_tail = tail_drive + arm * n0 + ped_moment
        a_n = (c[35] * rhs_body + added * arm * rhs_tail) * c[32]
        ddtheta = (added * arm * rhs_body + (mass + added) * rhs_tail) * c[32]
    else:
        ddtheta = tail_drive
        a_n = (-n0 + other_normal + added * arm * ddtheta) * c[31]
    a_t = other_chordwise * c[30]
    normal_force = added * (a_n - arm * ddtheta) + n0
    ax = a_t * cos_t - a_n * sin_t
    ay = a_t * sin_t + a_n * cos_t
    tail_normal = ped_force - normal_force  # along e_n
    force_x = -tail_normal * sin_t - profile_drag * cos_t
    force_y = tail_normal * cos_t - profile_drag * sin_t
    return ax, ay, ddtheta, normal_force, profile_drag, ped_force, ped_moment, drag_x, drag_y, force_x, force_y


@register_jitable(_nrt=False, inline="always")
def friction_tanh(x):
    """tanh(x) within 4e-16 absolute of libm's (two ulps of 1).

    Written out because glibc's tanh goes through expm1 up to |x| = 22, twice
    the cost of one exp: in double precision tanh is +/-1 beyond |x| = 19.1
    (1 - tanh x < 2^-54), and below it (1 - e^-2|x|) / (1 + e^-2|x|) is exact
    to e^-2|x|'s rounding, an absolute error of an ulp of 1 near 0 (relative
    to tanh x it grows as |x| falls, but the friction torque needs it absolute).
    """
    magnitude = abs(x)
    if magnitude >= 19.1:
        return math.copysign(1.0, x)
    decay = math.exp(-2.0 * magnitude)
    return math.copysign((1.0 - decay) / (1.0 + decay), x)


@register_jitable(_nrt=False, inline="always")
def motor_drive(theta, dtheta, theta_cmd, dtheta_cmd, c, modes, switches):
    """The servo, driver, motor and gearbox at one instant.

    The servo sets V_raw = K_p e + K_d de/dt + k_e N_g dtheta_cmd (e = theta_cmd
    - theta2), saturated at +/-V_s; the current i = (V - k_e N_g dtheta2) / R
    is limited at +/-i_max (inductance neglected); the rotor torque
    tau_m = k_t i - k_t i0 tanh(omega_m / omega_f) reaches the joint as
    N_g tau_m eta_g when the motor drives, N_g tau_m / eta_g when back-driven.

    ``modes`` (N_SWITCHES,) holds +/-1: the signs of the switching functions
    that the caller holds fixed over a step, so every branch below is smooth
    within it; the functions' values under those modes are written to
    ``switches`` (N_SWITCHES,), from which the caller finds where a mode flips.

    Returns
    -------
    voltage : V [V] applied by the driver
    current : i [A]
    joint_torque : tau_j [N m]
    electrical_power : P_el = (R i + k_e omega_m) i [W]
    rotor_power : tau_m omega_m [W], what enters the gearbox
    friction_power : k_t i0 tanh(omega_m / omega_f) omega_m [W]
    """
    ratio = c[14]
    error = theta_cmd - theta
    error_rate = dtheta_cmd - dtheta
    rotor_speed = ratio * dtheta
    back_emf = c[18] * rotor_speed
    voltage_raw = c[26] * error + c[27] * error_rate + c[18] * ratio * dtheta_cmd
    switches[0] = voltage_raw - c[22]
    switches[1] = voltage_raw + c[22]
    if modes[0] > 0.0:
        voltage = c[22]
        current_raw = (voltage - back_emf) / c[16]
    elif modes[1] < 0.0:
        voltage = -c[22]
        current_raw = (voltage - back_emf) / c[16]
    else:
        voltage = voltage_raw
        # (V_raw - k_e omega_m) / R written so that an ideal motor (R = k_e = 0) is defined.
        current_raw = c[24] * error + c[25] * error_rate
    switches[2] = current_raw - c[23]
    switches[3] = current_raw + c[23]
    if modes[2] > 0.0:
        current = c[23]
    elif modes[3] < 0.0:
        current = -c[23]
    else:
        current = current_raw
    friction_torque = c[19] * friction_tanh(rotor_speed * c[33])
    rotor_torque = c[17] * current - friction_torque
    rotor_power = rotor_torque * rotor_speed
    switches[4] = rotor_power
    if modes[4] > 0.0:
        joint_torque = ratio * rotor_torque * c[15]
    else:
        joint_torque = ratio * rotor_torque * c[34]
    # The applied voltage under current limiting is what the motor's terminals see.
    electrical_power = (c[16] * current + back_emf) * current
    switches[5] = electrical_power
    switches[6] = joint_torque * dtheta
    return voltage, current, joint_torque, electrical_power, rotor_power, friction_torque * rotor_speed


@register_jitable(_nrt=False, inline="always")
def servo_effective_inertia(c):
    """J_eff = J + m_a r_f^2 M / (M + m_a) [kg m^2]: the 2-DOF model's inertia against a joint torque."""
    mass = c[6] + c[5]
    added_arm = c[5] * c[3]
    return c[35] - added_arm * added_arm / mass


@register_jitable(_nrt=False, inline="always")
def servo_linear_part(c, modes, effective_inertia):
    """The part of the motor-driven tail's ddtheta2 that is linear in (theta2, dtheta2) under ``modes``.

    Returns (stiffness [1/s^2], damping [1/s]): the servo's current (PD on
    the error unsaturated; -k_e N_g dtheta2 / R at a voltage limit; constant
    at a current limit) through the gearbox (eta_g or 1/eta_g) over
    ``effective_inertia`` [kg m^2], the inertia the fluid-loaded system gives a
    joint torque (:func:`servo_effective_inertia` for the 2-DOF models, the
    planar model's own). ddtheta2 = -stiffness
    theta2 - damping dtheta2 + terms that vary on the tail's own time scale
    (the command, the fluid loads, the motor friction).
    """
    if modes[2] > 0.0 or modes[3] < 0.0:
        return 0.0, 0.0
    if modes[0] > 0.0 or modes[1] < 0.0:
        current_per_angle = 0.0
        current_per_rate = c[18] * c[14] / c[16]
    else:
        current_per_angle = c[24]
        current_per_rate = c[25]
    efficiency = c[15] if modes[4] > 0.0 else 1.0 / c[15]
    torque_per_amp = c[14] * efficiency * c[17]
    return torque_per_amp * current_per_angle / effective_inertia, torque_per_amp * current_per_rate / effective_inertia


@register_jitable
def consistent_modes(theta, dtheta, theta_cmd, dtheta_cmd, c, modes):
    """Set ``modes`` (N_SWITCHES,) to the signs the switching functions have at this instant.

    The current depends on whether the voltage saturates and the rotor power on
    whether the current does, so the modes are settled in that order.
    """
    switches = np.empty(N_SWITCHES)
    modes[0] = -1.0
    modes[1] = 1.0
    modes[2] = -1.0
    modes[3] = 1.0
    for k in range(4, N_SWITCHES):
        modes[k] = 1.0
    # One call site in a loop: numba's inliner (motor_drive is inline="always") mis-scopes the
    # variables of a function inlined more than once into one caller.
    for first, end in ((0, 2), (2, 4), (4, N_SWITCHES)):
        motor_drive(theta, dtheta, theta_cmd, dtheta_cmd, c, modes, switches)
        for k in range(first, end):
            modes[k] = 1.0 if switches[k] >= 0.0 else -1.0


def physical_instant_forces(t, vx, vy, theta, dtheta, coefficients):
    """Forces of the physical model at given instants (telemetry, plots), vectorised.

    For the kinematic tail ``theta``/``dtheta`` are ignored in favour of eq. 1;
    for the motor-driven one they are the tail's states, and the joint torque
    comes from the motor with its modes taken from the state itself.

    Returns a :class:`Forces` (fin_force_* is the whole tail's force on the body).
    """
    c = np.asarray(coefficients, dtype=float)
    t, vx, vy, theta, dtheta = np.broadcast_arrays(*(np.asarray(value, dtype=float) for value in (t, vx, vy, theta, dtheta)))
    out = [np.empty(t.shape) for _ in Forces._fields]
    for index in np.ndindex(t.shape):
        row = c if c.ndim == 1 else c[index]
        command, command_rate, command_acceleration = harmonic_tail(t[index], row[0], row[1])
        if row[13] > 0.0:
            angle, rate = theta[index], dtheta[index]
            modes = np.empty(N_SWITCHES)
            consistent_modes(angle, rate, command, command_rate, row, modes)
            drive = motor_drive(angle, rate, command, command_rate, row, modes, np.empty(N_SWITCHES))[2]
        else:
            angle, rate, drive = command, command_rate, command_acceleration
        ax, ay, ddtheta, normal, profile, ped_force, ped_moment, drag_x, drag_y, force_x, force_y = physical_dynamics(
            vx[index], vy[index], angle, rate, drive, row
        )
        v_t, v_n, _, _, _, _ = tail_loads(vx[index], vy[index], angle, rate, row)
        joint = row[21] * ddtheta - row[3] * normal - ped_moment if row[13] <= 0.0 else drive
        values = (ax, ay, normal, 0.0, force_x, force_y, drag_x, drag_y, joint, np.hypot(v_t, v_n), np.arctan2(v_n, v_t))
        for column, value in zip(out, values):
            column[index] = value
    return Forces(*out)
