"""The planar model (shared ``MODEL.md``, "The planar model"): the body yaws.

Coordinates q = (X, Y, psi, theta2); the equations use the body-frame
generalized speeds w = (u, v, r, dtheta2) (surge, sway, yaw rate, tail rate),
so the mass matrix depends on theta2 alone. They are Kane's equations
sum_i (dv_i/dw)^T (F_i - m_i a_i) = 0 over the mass elements:

- the body: m1 at G, yaw inertia I1 = m1 (b1^2 + b^2) / 5, and (option) the
  ellipsoid's added mass by Lamb's coefficients in Kirchhoff's form, whose
  velocity terms give the Munk moment (m_y - m_x) u v;
- the tail rod: m2 at its centre with m2 l2^2 / 12 about it (or, to reproduce
  the 2-DOF models, m2 moving with the body and m2 l2^2 / 3 about the joint),
  plus the reflected rotor N_g^2 J_m on theta2;
- the fin's added mass m_a on its normal velocity v_n, the force
  -m_a dv_n/dt e_n at r_f as in the physical model (its energy is 1/2 m_a v_n^2).

Every fluid force of the physical model is reused from
:func:`ucika_sim.physics.model.tail_loads_at` with the joint's lateral
velocity v - r b1 and the tail's absolute rate r + dtheta2; the body's sway
and yaw drag are cross-flow strips, integrated in closed form
(:func:`crossflow_strips`). :mod:`tests.test_planar_model` checks the mass
matrix and forces against ``sympy.physics.mechanics`` (Lagrange's method),
and the reductions of MODEL.md.

The state extends the physical model's (same first columns, with u, v in
place of dx1, dy1; :data:`PLANAR_STATE_NAMES`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.extending import register_jitable

from . import episode as ep
from .design import FixedConstants, as_full_designs, body_mass_kg, tail_mass_kg
from .model_options import PlanarOptions
from .model import (
    N_PHYSICAL_COEFFICIENTS,
    PHYSICAL_COEFFICIENT_NAMES,
    harmonic_tail,
    motor_drive,
    physical_coefficients,
    tail_loads_at,
)

#: Columns of a planar coefficient array: the physical model's, then these.
PLANAR_COEFFICIENT_NAMES = PHYSICAL_COEFFICIENT_NAMES + (
    "half_body_length_m",  # 36: b1 = l1 / 2, from G to the joint
    "body_mass_kg",  # 37: m1
    "tail_mass_kg",  # 38: m2
    "body_yaw_inertia_kg_m2",  # 39: I1 = m1 (b1^2 + b^2) / 5
    "surge_added_mass_kg",  # 40: m_x
    "sway_added_mass_kg",  # 41: m_y
    "yaw_added_inertia_kg_m2",  # 42: J_z
    "strip_drag_gain_kg",  # 43: 1/2 rho C_Dy 2 a b1, the cross-flow strips' scale
    "rigid_tail_rod",  # 44: 1.0 the rod's mass at its centre; 0.0 lumped as the 2-DOF models take it
    "yaw_free",  # 45: 1.0 the heading is a degree of freedom; 0.0 held at 0
    "tail_bias_rad",  # 46: theta0 of theta_cmd = theta0 - A sin(omega t)
    "joint_effective_inertia_kg_m2",  # 47: 1 / (M^-1)_theta2 at rest: the servo's linear part in the batch
)
N_PLANAR_COEFFICIENTS = len(PLANAR_COEFFICIENT_NAMES)
(
    B1, M1, M2, I1, MX, MY, JZ, STRIP, RIGID_ROD, YAW_FREE, BIAS, EFFECTIVE_INERTIA,
) = range(N_PHYSICAL_COEFFICIENTS, N_PLANAR_COEFFICIENTS)

#: State of a planar episode: the physical model's, then these (integrals from t = 0).
PLANAR_STATE_NAMES = ep.PHYSICAL_STATE_NAMES + (
    "heading_rad",  # psi
    "yaw_rate_rad_s",  # r
    "heading_integral_rad_s",  # int psi dt
    "heading_squared_rad2_s",  # int psi^2 dt
    "head_y_integral_m_s",  # int Y_head dt, Y_head = Y + b1 sin psi
    "head_y_squared_m2_s",  # int Y_head^2 dt
    "tip_y_integral_m_s",  # int Y_tip dt, the fin's trailing edge
    "tip_y_squared_m2_s",  # int Y_tip^2 dt
    "path_length_m",  # int sqrt(u^2 + v^2) dt
    "fluid_work_j",  # int of the power of every fluid force but the added masses' (energy balance)
    "surge_distance_m",  # int u dt: the way swum along the body's own axis, turning or not
    "yaw_rate_squared_rad2_s",  # int r^2 dt: the stroke's yaw, free of a steady turn
)
PLANAR_STATE_SIZE = len(PLANAR_STATE_NAMES)
(
    PSI, YAW_RATE, PSI_INTEGRAL, PSI_SQUARED, HEAD_Y_INTEGRAL, HEAD_Y_SQUARED, TIP_Y_INTEGRAL, TIP_Y_SQUARED,
    PATH_LENGTH, FLUID_WORK, SURGE_DISTANCE, YAW_RATE_SQUARED,
) = range(ep.PHYSICAL_STATE_SIZE, PLANAR_STATE_SIZE)
#: The generalized speeds' rows in the 4x4 system.
U, V, R, W = range(4)


PLANAR = PlanarOptions()


def lamb_coefficients(x_semi_axis, y_semi_axis, z_semi_axis):
    """Lamb's inertia coefficients (alpha0, beta0) of an ellipsoid for motion along x and y.

    alpha0 = (2/3) b1 b a R_D(b^2, a^2, b1^2), beta0 = (2/3) b1 b a R_D(a^2, b1^2, b^2)
    with Carlson's symmetric integral R_D (Lamb, "Hydrodynamics", sec. 114 and 373);
    a sphere gives 2/3 for both. Arrays broadcast; semi-axes in any one unit.
    """
    from scipy.special import elliprd

    b1, b, a = (np.asarray(value, dtype=float) for value in (x_semi_axis, y_semi_axis, z_semi_axis))
    volume_factor = (2.0 / 3.0) * b1 * b * a
    return volume_factor * elliprd(b * b, a * a, b1 * b1), volume_factor * elliprd(a * a, b1 * b1, b * b)


def body_added_mass(x_semi_axis, y_semi_axis, z_semi_axis, water_density_kg_m3):
    """Surge and sway added mass [kg] and yaw added inertia [kg m^2] of an ellipsoid (MODEL.md).

    m_x = alpha0 / (2 - alpha0) m_f, m_y = beta0 / (2 - beta0) m_f, m_f = rho (4/3) pi b1 b a, and
    J_z = (1/5) m_f (b1^2 - b^2)^2 (beta0 - alpha0) / (2 (b1^2 - b^2) + (b1^2 + b^2)(alpha0 - beta0)),
    whose limit b -> b1 (a body of revolution about z) is 0.
    """
    b1, b, a = (np.asarray(value, dtype=float) for value in (x_semi_axis, y_semi_axis, z_semi_axis))
    alpha0, beta0 = lamb_coefficients(b1, b, a)
    displaced = water_density_kg_m3 * (4.0 / 3.0) * np.pi * b1 * b * a
    difference = b1 * b1 - b * b
    denominator = 2.0 * difference + (b1 * b1 + b * b) * (alpha0 - beta0)
    with np.errstate(divide="ignore", invalid="ignore"):
        yaw = np.where(
            np.abs(difference) > 1e-12 * b1 * b1,
            0.2 * displaced * difference**2 * (beta0 - alpha0) / denominator,
            0.0,
        )
    return alpha0 / (2.0 - alpha0) * displaced, beta0 / (2.0 - beta0) * displaced, yaw


def planar_coefficients(designs, options, motor, planar: PlanarOptions = PLANAR,
                        constants: FixedConstants = FixedConstants()) -> np.ndarray:
    """Per-design coefficients of the planar model, shape (..., N_PLANAR_COEFFICIENTS).

    ``options`` and ``motor`` are the physical model's
    (:class:`ucika_sim.physics.model_options.ModelOptions`, ``MotorParameters``);
    the first N_PHYSICAL_COEFFICIENTS columns are :func:`physical_coefficients`.
    """
    designs = as_full_designs(designs)
    physical = physical_coefficients(designs, options, motor, constants)
    a, b = designs[..., 2], designs[..., 3]
    b1 = np.full_like(a, constants.body_length_m / 2.0)
    m1 = body_mass_kg(designs, constants)
    m2 = tail_mass_kg(designs, constants)
    rho = constants.water_density_kg_m3
    if planar.body_added_mass:
        surge, sway, yaw = body_added_mass(b1, b, a, rho)
    else:
        surge = sway = yaw = np.zeros_like(a)
    columns = (
        b1,
        m1,
        m2,
        m1 * (b1 * b1 + b * b) / 5.0,
        surge,
        sway,
        yaw,
        0.5 * rho * constants.body_drag_coefficient_y * 2.0 * a * b1,
        1.0 if planar.rigid_tail_rod else 0.0,
        1.0 if planar.yaw_free else 0.0,
        planar.tail_bias_rad,
        np.nan,
    )
    extra = np.stack(np.broadcast_arrays(*[np.asarray(column, dtype=float) for column in columns]), axis=-1)
    coefficients = np.concatenate([physical, extra], axis=-1)
    flat = coefficients.reshape(-1, N_PLANAR_COEFFICIENTS)
    for row in flat:
        row[EFFECTIVE_INERTIA] = joint_effective_inertia(row)
    return flat.reshape(coefficients.shape)


def joint_effective_inertia(c) -> float:
    """The inertia [kg m^2] a joint torque meets at rest with the tail straight: 1 / (M^-1)_theta2 of
    the planar mass matrix over the free speeds (the 2-DOF models' J + m_a r_f^2 M / (M + m_a) with the
    yaw held and the rod lumped)."""
    system = np.empty(SYSTEM_SIZE)
    planar_system(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, c, system)
    matrix = system[:_RHS].reshape(4, 4)
    free = [U, V, R, W] if c[YAW_FREE] > 0.0 else [U, V, W]
    return float(1.0 / np.linalg.inv(matrix[np.ix_(free, free)])[-1, -1])


@register_jitable(_nrt=False, inline="always")
def _strip_antiderivatives(x):
    """Antiderivatives of sqrt(1 - x^2) x^k, k = 0..3, at x in [-1, 1]."""
    root = math.sqrt(max(1.0 - x * x, 0.0))
    arc = math.asin(min(max(x, -1.0), 1.0))
    cube = root * root * root
    return (
        0.5 * (x * root + arc),
        -cube / 3.0,
        0.125 * (x * (2.0 * x * x - 1.0) * root + arc),
        -cube * (3.0 * x * x + 2.0) / 15.0,
    )


@register_jitable(_nrt=False, inline="always")
def crossflow_strips(v, r, c):
    """Side force [N] and yaw moment about G [N m] of the body's cross-flow strips.

    f(x') = -1/2 rho C_Dy h(x') |v + r x'| (v + r x'), h(x') = 2 a sqrt(1 - (x'/b1)^2),
    integrated over x' in [-b1, b1] exactly: with x' = b1 xi and w = v + r b1 xi, the
    integrals of sqrt(1 - xi^2) xi^k w^2 are polynomial in xi times sqrt(1 - xi^2)
    plus arcsines, split where w changes sign. At r = 0 the force is the
    2-DOF sway drag -CDy rho Aby / 2 |v| v (the integral of h is pi a b1).
    """
    beta = r * c[B1]
    gain = c[STRIP]
    if beta == 0.0 or abs(v) >= abs(beta):
        # One sign along the whole body: the integrals over [-1, 1] are pi/2, 0, pi/8, 0.
        sign = 1.0 if v >= 0.0 else -1.0
        zeroth = sign * (v * v * 0.5 * math.pi + beta * beta * 0.125 * math.pi)
        first = sign * v * beta * 0.25 * math.pi
    else:
        root = -v / beta
        low = _strip_antiderivatives(-1.0)
        mid = _strip_antiderivatives(root)
        high = _strip_antiderivatives(1.0)
        # w > 0 above the root when beta > 0: (high - mid) - (mid - low), times sign(beta).
        sign = 1.0 if beta > 0.0 else -1.0
        s0 = sign * (high[0] - 2.0 * mid[0] + low[0])
        s1 = sign * (high[1] - 2.0 * mid[1] + low[1])
        s2 = sign * (high[2] - 2.0 * mid[2] + low[2])
        s3 = sign * (high[3] - 2.0 * mid[3] + low[3])
        zeroth = v * v * s0 + 2.0 * v * beta * s1 + beta * beta * s2
        first = v * v * s1 + 2.0 * v * beta * s2 + beta * beta * s3
    return -gain * zeroth, -gain * c[B1] * first


#: Length of the scratch array of one 4x4 system: the matrix row by row, then the right-hand side.
SYSTEM_SIZE = 20
_RHS = 16


@register_jitable(_nrt=False, inline="always")
def _add_outer(system, scale, a0, a1, a2, a3):
    """M += scale a a^T for a = (a0, a1, a2, a3), the rows and columns (u, v, r, dtheta2)."""
    a = (a0, a1, a2, a3)
    for i in range(4):
        for j in range(4):
            system[4 * i + j] += scale * a[i] * a[j]


@register_jitable(_nrt=False, inline="always")
def _solve4(system):
    """Solve the symmetric positive definite 4x4 system M x = f in place (Gaussian elimination); f becomes x."""
    for k in range(4):
        pivot = system[5 * k]
        for i in range(k + 1, 4):
            factor = system[4 * i + k] / pivot
            if factor != 0.0:
                for j in range(k, 4):
                    system[4 * i + j] -= factor * system[4 * k + j]
                system[_RHS + i] -= factor * system[_RHS + k]
    for k in range(3, -1, -1):
        total = system[_RHS + k]
        for j in range(k + 1, 4):
            total -= system[4 * k + j] * system[_RHS + j]
        system[_RHS + k] = total / system[5 * k]


@register_jitable(_nrt=False)
def planar_system(u, v, r, omega, cos_t, sin_t, joint_torque, c, system):
    """Assemble Kane's equations M(theta2) dw/dt = f of the planar model at one instant.

    Parameters: the generalized speeds (u, v [m/s], r, omega = dtheta2 [rad/s]), the
    tail angle's cosine and sine, the joint torque [N m] (0 for a kinematic tail:
    its row is then the torque's residual), the coefficients ``c``
    (:data:`PLANAR_COEFFICIENT_NAMES`); ``system`` (SYSTEM_SIZE,) is overwritten with M row by row and f.

    Returns the fluid loads that the outputs need: (v_t, v_n [m/s], the fin's normal
    force without its acceleration part N_known [N] (N = m_a g . dw/dt + N_known),
    profile drag D [N], peduncle force [N] and moment [N m], body X drag [N],
    strip side force [N] and yaw moment [N m]).
    """
    b1 = c[B1]
    phi_rate = r + omega
    v_joint = v - r * b1
    v_t, v_n, n0, profile, ped_force, ped_moment = tail_loads_at(u, v_joint, cos_t, sin_t, phi_rate, c)
    # tail_loads_at's -m_a dtheta v_t is dv_n/dt's velocity term in a non-rotating frame; in the
    # body frame's speeds that term is -m_a dtheta2 v_t (MODEL.md: dv_n/dt = g . dw/dt - dtheta2 v_t).
    added = c[5]
    n_known = n0 + added * r * v_t
    drag_x = c[7] * u * abs(u)
    strip_force, strip_moment = crossflow_strips(v, r, c)
    for i in range(SYSTEM_SIZE):
        system[i] = 0.0
    # Body: rigid, plus Kirchhoff's added mass.
    m1 = c[M1]
    mx = c[MX]
    my = c[MY]
    system[0] += m1 + mx
    system[5] += m1 + my
    system[10] += c[I1] + c[JZ]
    system[_RHS + U] += (m1 + my) * r * v - drag_x
    system[_RHS + V] += -(m1 + mx) * r * u + strip_force
    system[_RHS + R] += -(my - mx) * u * v + strip_moment
    # The tail rod.
    m2 = c[M2]
    if c[RIGID_ROD] > 0.0:
        d = 0.5 * c[2]
        ax2 = d * sin_t
        ay2 = -b1 - d * cos_t
        ay3 = -d * cos_t
        vcx = u + d * sin_t * phi_rate
        vcy = v_joint - d * cos_t * phi_rate
        bias_x = d * cos_t * omega * phi_rate - r * vcy
        bias_y = d * sin_t * omega * phi_rate + r * vcx
        _add_outer(system, m2, 1.0, 0.0, ax2, ax2)
        _add_outer(system, m2, 0.0, 1.0, ay2, ay3)
        system[_RHS + U] -= m2 * bias_x
        system[_RHS + V] -= m2 * bias_y
        system[_RHS + R] -= m2 * (ax2 * bias_x + ay2 * bias_y)
        system[_RHS + W] -= m2 * (ax2 * bias_x + ay3 * bias_y)
        rod_inertia = m2 * c[2] * c[2] / 12.0
    else:
        system[0] += m2
        system[5] += m2
        system[_RHS + U] += m2 * r * v
        system[_RHS + V] -= m2 * r * u
        rod_inertia = c[9]
    _add_outer(system, rod_inertia, 0.0, 0.0, 1.0, 1.0)
    system[15] += c[21] - c[9]  # the reflected rotor, N_g^2 J_m
    # The fin: added mass on v_n, whose partial velocities are g.
    g0 = -sin_t
    g1 = cos_t
    g2 = -b1 * cos_t - c[3]
    g3 = -c[3]
    _add_outer(system, added, g0, g1, g2, g3)
    system[_RHS + U] += -n_known * g0 - profile * cos_t - ped_force * sin_t
    system[_RHS + V] += -n_known * g1 - profile * sin_t + ped_force * cos_t
    system[_RHS + R] += -n_known * g2 + profile * b1 * sin_t - ped_force * b1 * cos_t + ped_moment
    system[_RHS + W] += -n_known * g3 + ped_moment + joint_torque
    return v_t, v_n, n_known, profile, ped_force, ped_moment, drag_x, strip_force, strip_moment


@register_jitable(_nrt=False)
def planar_derivative(t, state, c, modes, out, switches, system):
    """Write d(state)/dt of a planar episode into ``out`` (PLANAR_STATE_SIZE,); returns the current i [A], signed.

    As :func:`ucika_sim.physics.episode.physical_derivative`, with the tail command
    theta0 - A sin(omega t) and the scratch array ``system`` (SYSTEM_SIZE,).
    """
    theta_cmd, dtheta_cmd, ddtheta_cmd = harmonic_tail(t, c[0], c[1])
    theta_cmd += c[BIAS]
    theta = state[ep.P_THETA] if c[13] > 0.0 else theta_cmd
    return planar_derivative_at(
        theta_cmd, dtheta_cmd, ddtheta_cmd, math.cos(theta), math.sin(theta), state, c, modes, out, switches, system
    )


@register_jitable(_nrt=False)
def planar_derivative_at(theta_cmd, dtheta_cmd, ddtheta_cmd, cos_t, sin_t, state, c, modes, out, switches, system):
    """:func:`planar_derivative` given the tail command at that instant (bias included) and the cosine
    and sine of the tail angle it uses (theta2 motor-driven, theta_cmd kinematic), as the batch
    integrator carries them (:func:`ucika_sim.physics.episode.physical_derivative_at`)."""
    u = state[ep.P_VX]
    v = state[ep.P_VY]
    yaw_free = c[YAW_FREE] > 0.0
    r = state[YAW_RATE] if yaw_free else 0.0
    motor_driven = c[13] > 0.0
    if motor_driven:
        theta = state[ep.P_THETA]
        omega = state[ep.P_DTHETA]
        _, current, joint_torque, electrical, rotor_power, friction = motor_drive(
            theta, omega, theta_cmd, dtheta_cmd, c, modes, switches
        )
    else:
        theta = theta_cmd
        omega = dtheta_cmd
        current = 0.0
        joint_torque = 0.0
        electrical = 0.0
        rotor_power = 0.0
        friction = 0.0
    v_t, v_n, n_known, profile, ped_force, ped_moment, drag_x, strip_force, strip_moment = planar_system(
        u, v, r, omega, cos_t, sin_t, joint_torque, c, system
    )
    joint_row0 = system[12]
    joint_row1 = system[13]
    joint_row2 = system[14]
    joint_row3 = system[15]
    joint_rhs = system[_RHS + W]
    # Known accelerations (an imposed tail, a held heading): their columns move to the right.
    if not motor_driven:
        for i in range(4):
            system[_RHS + i] -= system[4 * i + W] * ddtheta_cmd
            system[4 * i + W] = 0.0
            system[4 * W + i] = 0.0
        system[15] = 1.0
        system[_RHS + W] = ddtheta_cmd
    if not yaw_free:
        for i in range(4):
            system[4 * i + R] = 0.0
            system[4 * R + i] = 0.0
        system[10] = 1.0
        system[_RHS + R] = 0.0
    _solve4(system)
    du = system[_RHS + U]
    dv = system[_RHS + V]
    dr = system[_RHS + R]
    domega = system[_RHS + W]
    if not motor_driven:
        joint_torque = joint_row0 * du + joint_row1 * dv + joint_row2 * dr + joint_row3 * domega - joint_rhs
        switches[0] = -1.0
        switches[1] = 1.0
        switches[2] = -1.0
        switches[3] = 1.0
        switches[4] = 1.0
        switches[5] = 1.0
        switches[6] = joint_torque * omega
    b1 = c[B1]
    g_dot = -sin_t * du + cos_t * dv + (-b1 * cos_t - c[3]) * dr - c[3] * domega
    normal_force = c[5] * g_dot + n_known
    tail_normal = ped_force - normal_force
    psi = state[PSI]
    cos_psi = math.cos(psi)
    sin_psi = math.sin(psi)
    # Thrust is the tail's force along the world's X (the straight swimmer's mean heading), its
    # power that force times dX/dt: in the body's axes the rotating frame's terms would count too.
    thrust = cos_psi * (-tail_normal * sin_t - profile * cos_t) - sin_psi * (tail_normal * cos_t - profile * sin_t)
    joint_power = joint_torque * omega
    y = state[ep.P_Y]
    velocity_x = u * cos_psi - v * sin_psi
    out[ep.P_X] = velocity_x
    out[ep.P_Y] = u * sin_psi + v * cos_psi
    out[ep.P_VX] = du
    out[ep.P_VY] = dv
    out[ep.P_THETA] = omega if motor_driven else 0.0
    out[ep.P_DTHETA] = domega if motor_driven else 0.0
    out[ep.P_THRUST_IMPULSE] = thrust
    out[ep.P_TAIL_TRAVEL] = abs(omega)
    out[ep.P_THRUST_WORK] = thrust * velocity_x
    out[ep.P_JOINT_WORK] = joint_power
    out[ep.P_JOINT_WORK_POSITIVE] = joint_power if modes[6] > 0.0 else 0.0
    out[ep.P_Y_INTEGRAL] = y
    out[ep.P_Y_SQUARED_INTEGRAL] = y * y
    out[ep.P_ELECTRICAL] = electrical
    out[ep.P_ELECTRICAL_COUNTED] = electrical if modes[5] > 0.0 else c[28] * electrical
    out[ep.P_COPPER] = c[16] * current * current
    out[ep.P_FRICTION] = friction
    out[ep.P_GEARBOX] = rotor_power - joint_power if motor_driven else 0.0
    out[ep.P_TAIL_WORK_OUT] = -(c[3] * normal_force + ped_moment) * omega
    out[ep.P_CURRENT_SQUARED] = current * current
    error = theta_cmd - theta
    out[ep.P_TRACKING_SQUARED] = error * error
    out[ep.P_THETA_INTEGRAL] = theta
    out[ep.P_THETA_SQUARED] = theta * theta
    out[ep.P_VOLTAGE_SATURATED] = 1.0 if motor_driven and (modes[0] > 0.0 or modes[1] < 0.0) else 0.0
    out[ep.P_CURRENT_SATURATED] = 1.0 if motor_driven and (modes[2] > 0.0 or modes[3] < 0.0) else 0.0
    out[ep.P_DRAG_WORK] = drag_x * u
    out[PSI] = r
    out[YAW_RATE] = dr
    out[PSI_INTEGRAL] = psi
    out[PSI_SQUARED] = psi * psi
    head_y = y + b1 * sin_psi
    out[HEAD_Y_INTEGRAL] = head_y
    out[HEAD_Y_SQUARED] = head_y * head_y
    tip_y = y - b1 * sin_psi - c[29] * (sin_psi * cos_t + cos_psi * sin_t)
    out[TIP_Y_INTEGRAL] = tip_y
    out[TIP_Y_SQUARED] = tip_y * tip_y
    out[PATH_LENGTH] = math.sqrt(u * u + v * v)
    out[SURGE_DISTANCE] = u
    out[YAW_RATE_SQUARED] = r * r
    # The power of the fluid forces that are not added mass: the fin's N_known + m_a dtheta2 v_t
    # (lift and cross-flow) on v_n, its profile drag on v_t, the peduncle's strips, the body's drags.
    lift_crossflow = n_known + c[5] * omega * v_t
    body_normal = -u * sin_t + (v - r * b1) * cos_t
    out[FLUID_WORK] = (
        -lift_crossflow * v_n - profile * v_t + ped_force * body_normal + ped_moment * (r + omega)
        - drag_x * u + strip_force * v + strip_moment * r
    )
    return current


# Compiled here, beside the code it runs: numba's cache sees changes of its own file only.
@numba.njit(cache=True)
def compiled_planar_derivative(t, state, c, modes, out, switches):
    """:func:`planar_derivative` compiled, with its scratch array made here (the reference integrator's)."""
    return planar_derivative(t, state, c, modes, out, switches, np.empty(SYSTEM_SIZE))


def planar_initial_state(settings: ep.EpisodeSettings, c) -> np.ndarray:
    """The planar state at t = 0, shape (PLANAR_STATE_SIZE,): heading 0, the tail at its command."""
    state = np.zeros(PLANAR_STATE_SIZE)
    state[ep.P_VX] = settings.initial_speed_mps
    state[ep.P_THETA] = c[BIAS] if c[13] > 0.0 else 0.0
    return state


def kinetic_energy(state, t, c) -> float:
    """Kinetic energy [J] of body, tail, rotor and the added masses at one state (energy balance checks)."""
    theta_cmd, dtheta_cmd, _ = harmonic_tail(t, c[0], c[1])
    if c[13] > 0.0:
        theta, omega = state[ep.P_THETA], state[ep.P_DTHETA]
    else:
        theta, omega = theta_cmd + c[BIAS], dtheta_cmd
    r = state[YAW_RATE] if c[YAW_FREE] > 0.0 else 0.0
    speeds = np.array([state[ep.P_VX], state[ep.P_VY], r, omega])
    system = np.empty(SYSTEM_SIZE)
    planar_system(speeds[0], speeds[1], r, omega, math.cos(theta), math.sin(theta), 0.0, c, system)
    return 0.5 * float(speeds @ system[:_RHS].reshape(4, 4) @ speeds)
