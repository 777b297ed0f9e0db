"""Batch integration of the physical model: an exponential Runge-Kutta step across the motor's switches.

The motor-driven tail is a stiff servo: its natural frequency is 5 to 9
times the tail's. Krogstad's exponential RK4 (ETDRK4-B) integrates the
servo's linear part exactly (2x2 phi-functions, cached per mode) and the
rest as classical RK4, so the step follows the tail's cycle, not the servo.

The tail has discontinuities: the voltage and current limits (kinks), the
gearbox's driving/back-driven switch (a jump in the joint torque as the
rotor reverses), and the positive part of the joint power in the integrals.
A fixed step across them loses its order (errors of 1e-4 relative, not
1e-8), so each is a switching function whose sign, the mode, is held fixed
within a step: when a trial step ends with a mode changed, the crossing is
found on the step's cubic Hermite interpolant (Anderson-Bjorck's regula falsi), the
step is redone up to it, the mode flips and the step goes on from there.
Every piece is then smooth and the method keeps its 4th order. The
electrical power's positive part is the exception: its dips below zero last
a fraction of a millisecond, so they are integrated within the piece
between the located sign changes of the power's two factors (current and
terminal voltage) instead. The motor friction's tanh is smooth but turns
within a millisecond or two at every rotor reversal: steps there are cut
into pieces short against that turn (:func:`_friction_pieces`). The nominal
grid (whole tail cycles on step boundaries) is kept. Eq. 1's phase is
carried from stage to stage by rotations (:func:`_advance`), reset from
libm once a cycle.

The kernels that allocate nothing run without reference counting
(``_nrt=False``): the atomic reference-count updates at every call of a
function with array arguments took more than half the time. They return no
arrays (a returned array would be released by its caller).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import episode as ep
from .hermite import hermite_weights
from .metrics import EpisodeStatus
from .model import (
    N_PHYSICAL_COEFFICIENTS, N_SWITCHES, SWITCH_NAMES, consistent_modes, motor_drive, servo_effective_inertia,
    servo_linear_part,
)
from .planar import BIAS, EFFECTIVE_INERTIA, PSI, SURGE_DISTANCE, YAW_FREE, YAW_RATE, planar_derivative, planar_derivative_at

_OK = int(EpisodeStatus.OK)
_DIVERGED = int(EpisodeStatus.DIVERGED)
_NON_FINITE = int(EpisodeStatus.NON_FINITE)

#: Most mode changes located within one nominal step; past it (a chattering
#: switch, e.g. a rotor stuck at zero speed) the rest of the step is taken as it is.
MAX_EVENTS_PER_STEP = 8
#: The electrical power's switch: the batch holds its mode at +1 and subtracts the dips
#: below 0 (:func:`_negative_electrical_energy`) instead of stepping to them.
ELECTRICAL = SWITCH_NAMES.index("electrical_power")
#: A switch's crossing is bracketed to this fraction of its step (2e-10 s at 128 steps per cycle
#: of 4 Hz). The test's 21 designs keep their worst and median errors against the DOP853 reference
#: to three digits at 1e-7, 1e-8 and 1e-9; 1e-7 takes 4.3 evaluations per crossing, 1e-9 4.6 (2 designs).
CROSSING_TOLERANCE = 1e-7
#: Switches located within this fraction of a step of the first flip with it: each is known to that.
SIMULTANEOUS = CROSSING_TOLERANCE
#: The rotor power's and the joint power's switches: of one sign for the motor-driven tail.
ROTOR = SWITCH_NAMES.index("rotor_power")
JOINT = SWITCH_NAMES.index("joint_power")
#: Codes of :func:`_switch_at` beyond the switches: the electrical power's two factors.
CURRENT = N_SWITCHES
TERMINAL_VOLTAGE = N_SWITCHES + 1
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(4)
#: Entries of one step's coefficients (:func:`exponential_coefficients`): nine 2x2 matrices and
#: eq. 1's phase advance over half and the whole step as (cos, sin).
N_PACK = 40
#: Linear parts whose nominal-step matrices are kept (5 occur: unsaturated, voltage-limited,
#: each driving or back-driven, and current-limited); one row more holds a step's up to a switch.
CACHE_ROWS = 24
#: The friction's turn at a rotor reversal (:func:`_friction_pieces`): steps whose rotor speed comes
#: within FRICTION_BAND omega_f of 0 are cut into up to MAX_FRICTION_PIECES pieces, each with a
#: rotor-speed change of at most FRICTION_RESOLUTION omega_f at 512 steps per cycle, coarser as the
#: steps lengthen (:func:`friction_resolution`). Measured against the DOP853 reference
#: on 12 designs at 128 steps per cycle: 6.3e-5 worst relative error uncut, 2.1e-5 cut (band 3);
#: on the test's 21 designs the band of 2.5 keeps band 3's worst errors (2.37e-5 at 128 steps per
#: cycle, 7.18e-7 at 512), 2 and 1.5 let an interpolant touch the voltage limit on Table 1 at 150:1.
FRICTION_BAND = 2.5
FRICTION_RESOLUTION = 0.5
MAX_FRICTION_PIECES = 8
#: Fewest steps per simulated second of the motor-driven tail at the default 128 per cycle.
MIN_STEPS_PER_SECOND = 100.0
#: Rows of an episode's state work array (N_STATE_ROWS, PHYSICAL_STATE_SIZE): a piece's start and
#: its derivative, its end and its derivative, a located switch and the derivative on its near side,
#: the stages. The kernels take the work arrays and row numbers instead of one array per vector:
#: numba passes every array argument as seven words, and those pushes were a third of the episode
#: loop's own time in a perf profile.
S0, K1, S1, K_END, S_EVENT, K_LEFT, STAGE, SCRATCH, K2, K3, K4, SYSTEM = range(12)
N_STATE_ROWS = 12
#: Rows of its switch work array (N_SWITCH_ROWS, N_SWITCHES): the switching functions' latest
#: values, at the piece's start, mid-step and end, each switch's crossing, the stages' flags
#: (1.0 where a stage saw the switch flipped) and the modes held over the piece.
SWITCHES, SWITCHES_START, SWITCHES_MID, SWITCHES_END, FRACTIONS, STAGE_FLAGS, MODES = range(7)
N_SWITCH_ROWS = 7
#: Columns of the per-episode extras array.
EXTRA_NAMES = ("peak_current_a", "mode_changes", "unlocated_mode_changes")
N_EXTRAS = len(EXTRA_NAMES)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _mul(a, b):
    """Product of two 2x2 matrices stored row by row as 4-tuples."""
    return (a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3], a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _lin(p, a, q, b, r, c):
    """p a + q b + r c for 2x2 matrices a, b, c (4-tuples)."""
    return (
        p * a[0] + q * b[0] + r * c[0],
        p * a[1] + q * b[1] + r * c[1],
        p * a[2] + q * b[2] + r * c[2],
        p * a[3] + q * b[3] + r * c[3],
    )


#: Largest phase advance [rad] whose cosine and sine :func:`_turn` sums as series (truncation below 1e-22).
SERIES_ANGLE = 0.1
_SIN = tuple(1.0 / math.factorial(2 * k + 3) for k in range(5))  # 1/3!, 1/5!, ..., 1/11!
_COS = tuple(1.0 / math.factorial(2 * k + 2) for k in range(5))  # 1/2!, 1/4!, ..., 1/10!


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _turn(x):
    """(cos x, sin x) for a phase advance x [rad]: Taylor series up to SERIES_ANGLE, libm beyond.

    A step advances eq. 1's phase by 2 pi / steps_per_cycle or less (0.05 rad
    at 128): the series replaces two libm calls per command evaluation.
    """
    if abs(x) > SERIES_ANGLE:
        return math.cos(x), math.sin(x)
    x2 = x * x
    # Horner in x^2 with the inverse factorials as constants: without fast-math a division by a
    # constant stays a division, ten per call on the step's path.
    sine = x * (1.0 - x2 * (_SIN[0] - x2 * (_SIN[1] - x2 * (_SIN[2] - x2 * (_SIN[3] - x2 * _SIN[4])))))
    cosine = 1.0 - x2 * (_COS[0] - x2 * (_COS[1] - x2 * (_COS[2] - x2 * (_COS[3] - x2 * _COS[4]))))
    return cosine, sine


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _advance(phase, x):
    """(sin, cos) of eq. 1's phase omega t advanced by x [rad] from ``phase`` = (sin, cos)."""
    cosine, sine = _turn(x)
    return _rotate(phase, cosine, sine)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _rotate(phase, cosine, sine):
    """(sin, cos) of eq. 1's phase advanced by the angle whose (cos, sin) are given."""
    return (phase[0] * cosine + phase[1] * sine, phase[1] * cosine - phase[0] * sine)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _command(phase, c):
    """Eq. 1 (theta_cmd [rad], its rate, its acceleration) from ``phase`` = (sin, cos) of omega t
    (:func:`ucika_sim.physics.model.harmonic_tail`'s formulas), plus the planar model's bias."""
    if _is_planar(c):
        return -c[0] * phase[0] + c[BIAS], -c[0] * c[1] * phase[1], c[0] * c[1] ** 2 * phase[0]
    return -c[0] * phase[0], -c[0] * c[1] * phase[1], c[0] * c[1] ** 2 * phase[0]


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _is_planar(c):
    """Whether a coefficient row is the planar model's (it has more columns than the physical model's):
    the one kernel integrates both, the planar model's state being the physical one's extended."""
    return c.shape[0] > N_PHYSICAL_COEFFICIENTS


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _phi_functions(z):
    """phi_0..phi_3 of a 2x2 matrix z (4-tuple) and of z / 2, phi_k(z) = sum_j z^j / (j + k)!.

    Taylor series on z / 2^s (norm <= 1/2, 10 terms: truncated below 2e-13; within 4e-14 of
    scipy's expm on the nominal steps' matrices), then s doublings
    phi_k(2z) = 2^-k (phi_0(z) phi_k(z) + sum_{j=1..k} phi_j(z) / (k - j)!)
    (Skaflestad & Wright 2009); the last but one doubling gives phi_k(z / 2).
    """
    norm = max(abs(z[0]) + abs(z[1]), abs(z[2]) + abs(z[3]))
    s = 1
    while norm > 0.5 * 2.0**s:
        s += 1
    scale = 0.5**s
    zs = (z[0] * scale, z[1] * scale, z[2] * scale, z[3] * scale)
    identity = (1.0, 0.0, 0.0, 1.0)
    n_terms = 10
    factorial = 1.0
    for j in range(1, n_terms + 3):
        factorial *= j
    p3 = (1.0 / factorial, 0.0, 0.0, 1.0 / factorial)
    for j in range(n_terms - 1, 0, -1):
        factorial /= j + 3
        p3 = _lin(1.0 / factorial, identity, 1.0, _mul(zs, p3), 0.0, identity)
    p2 = _lin(0.5, identity, 1.0, _mul(zs, p3), 0.0, identity)
    p1 = _lin(1.0, identity, 1.0, _mul(zs, p2), 0.0, identity)
    p0 = _lin(1.0, identity, 1.0, _mul(zs, p1), 0.0, identity)
    h0, h1, h2, h3 = p0, p1, p2, p3
    for _ in range(s):
        h0, h1, h2, h3 = p0, p1, p2, p3
        p3 = _lin(0.125, _mul(h0, h3), 0.0625, h1, 0.125, _lin(1.0, h2, 1.0, h3, 0.0, h3))
        p2 = _lin(0.25, _mul(h0, h2), 0.25, h1, 0.25, h2)
        p1 = _lin(0.5, _mul(h0, h1), 0.5, h1, 0.0, h1)
        p0 = _mul(h0, h0)
    return p0, p1, p2, p3, h0, h1, h2


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _unbalance(m, scale):
    """D m D^-1 for D = diag(1, scale), m a 2x2 matrix (4-tuple)."""
    return (m[0], m[1] / scale, m[2] * scale, m[3])


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def exponential_coefficients(stiffness, damping, h, angular_frequency, out):
    """The 2x2 matrices of one exponential step of length h [s] for the tail's linear part
    L = [[0, 1], [-stiffness, -damping]], row by row into ``out`` (N_PACK,), then (cos, sin)
    of eq. 1's phase advance over h / 2 and h (``angular_frequency`` [rad/s]; :func:`_turn`).

    The phi-functions are taken of the balanced D^-1 hL D, D = diag(1, sqrt(stiffness)),
    and scaled back (f(D z D^-1) = D f(z) D^-1): hL's norm is h stiffness (10 to 40
    at a nominal step), the balanced one's h (omega + damping) (below 1), so the
    series needs 1 or 2 doublings instead of 5 to 7.
    """
    scale = math.sqrt(stiffness) if stiffness > 0.0 else 1.0
    p0, p1, p2, p3, half0, half1, half2 = _phi_functions((0.0, h * scale, -h * stiffness / scale, -h * damping))
    p0, p1, p2, p3 = _unbalance(p0, scale), _unbalance(p1, scale), _unbalance(p2, scale), _unbalance(p3, scale)
    half0, half1, half2 = _unbalance(half0, scale), _unbalance(half1, scale), _unbalance(half2, scale)
    matrices = (
        half0,  # e^(hL/2)
        _lin(0.5 * h, half1, 0.0, half1, 0.0, half1),  # h/2 phi1(hL/2)
        _lin(h, half2, 0.0, half2, 0.0, half2),  # h phi2(hL/2)
        p0,  # e^(hL)
        _lin(h, p1, 0.0, p1, 0.0, p1),  # h phi1(hL)
        _lin(2.0 * h, p2, 0.0, p2, 0.0, p2),  # 2h phi2(hL)
        _lin(h, p1, -3.0 * h, p2, 4.0 * h, p3),  # h (phi1 - 3 phi2 + 4 phi3)
        _lin(2.0 * h, p2, -4.0 * h, p3, 0.0, p3),  # h (2 phi2 - 4 phi3)
        _lin(-h, p2, 4.0 * h, p3, 0.0, p3),  # h (4 phi3 - phi2)
    )
    for m in range(9):
        for e in range(4):
            out[4 * m + e] = matrices[m][e]
    out[36], out[37] = _turn(angular_frequency * 0.5 * h)
    out[38], out[39] = _turn(angular_frequency * h)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _note_stage(modes, switches, stage_flags):
    for k in range(modes.shape[0]):
        if (switches[k] >= 0.0) != (modes[k] > 0.0):
            stage_flags[k] = 1.0


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _linear_part(c, modes):
    """(stiffness, damping) of the tail's linear part: the servo's, none for the kinematic tail."""
    if c[13] <= 0.0:
        return 0.0, 0.0
    # One call site: numba's inliner mis-scopes a function inlined twice into one caller.
    effective_inertia = c[EFFECTIVE_INERTIA] if _is_planar(c) else servo_effective_inertia(c)
    return servo_linear_part(c, modes, effective_inertia)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _step_coefficients(c, modes, h, cache, keep):
    """The linear part and the row of ``cache`` that holds :func:`exponential_coefficients` for these modes and step.

    ``cache`` (CACHE_ROWS + 1, 3 + N_PACK) holds the coefficients per linear
    part (stiffness, damping, h in its first columns; NaN rows free) for the
    nominal step (``keep``); others (up to a switch) are computed into its
    last row. Returns (stiffness, damping, row). (No array is returned: these
    kernels run without reference counting.)
    The nominal steps t_(i+1) - t_i differ from each other by rounding
    (1e-12 relative at 30 s); within 1e-9 they share the cached matrices, an
    error of that order in the step's propagator, far below the method's.
    """
    stiffness, damping = _linear_part(c, modes)
    spare = cache.shape[0] - 1
    for row in range(spare):
        if cache[row, 0] == stiffness and cache[row, 1] == damping and abs(cache[row, 2] - h) <= 1e-9 * h:
            return stiffness, damping, row
        if keep and math.isnan(cache[row, 0]):
            _fill_row(cache, row, stiffness, damping, h, c[1])
            return stiffness, damping, row
    _fill_row(cache, spare, stiffness, damping, h, c[1])
    return stiffness, damping, spare


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _fill_row(cache, row, stiffness, damping, h, angular_frequency):
    cache[row, 0] = stiffness
    cache[row, 1] = damping
    cache[row, 2] = h
    exponential_coefficients(stiffness, damping, h, angular_frequency, cache[row, 3:])


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _derivative(theta_cmd, dtheta_cmd, ddtheta_cmd, c, work, state, out, switch_work, switches, tail):
    """:func:`ucika_sim.physics.episode.physical_derivative_at` of ``work``'s row ``state`` into its row ``out``,
    the switches into ``switch_work``'s row ``switches`` under its MODES; returns the current [A]
    and the tail angle's (sin, cos).

    ``tail`` is (sin, cos, angle) of the tail angle at the piece's start: a stage's differs from it
    by a step's rotation at most, so its sine and cosine are that one's advanced (:func:`_advance`,
    as eq. 1's phase is), instead of libm's sincos at every stage.
    """
    if c[13] > 0.0:
        sin_t, cos_t = _advance((tail[0], tail[1]), work[state, ep.P_THETA] - tail[2])
    else:
        cos_t, sin_t = math.cos(theta_cmd), math.sin(theta_cmd)
    if _is_planar(c):
        current = planar_derivative_at(
            theta_cmd, dtheta_cmd, ddtheta_cmd, cos_t, sin_t, work[state], c, switch_work[MODES], work[out],
            switch_work[switches], work[SYSTEM],
        )
    else:
        current = ep.physical_derivative_at(
            theta_cmd, dtheta_cmd, ddtheta_cmd, cos_t, sin_t, work[state], c, switch_work[MODES], work[out], switch_work[switches]
        )
    return current, sin_t, cos_t


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _derivative_at_time(t, c, work, state, out, modes, switches):
    """The model's derivative at time t from eq. 1 itself (the kinematic tail's start and its switch searches)."""
    if _is_planar(c):
        return planar_derivative(t, work[state], c, modes, work[out], switches, work[SYSTEM])
    return ep.physical_derivative(t, work[state], c, modes, work[out], switches)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _tail_trig(angle):
    """(sin, cos, angle) of a tail angle [rad] from libm: the start of :func:`_derivative`'s rotations."""
    return math.sin(angle), math.cos(angle), angle


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _exponential_step(t0, h, phase0, c, stiffness, damping, w, row, work, end, switch_work, tail):
    """One step of Krogstad's exponential Runge-Kutta method (ETDRK4-B, J. Comput. Phys. 203, 2005) with frozen modes.

    The linear part L (:func:`_linear_part`, the servo's) acts on the tracking
    error, so the method is applied to v = (theta2, dtheta2) - (theta_cmd, dtheta_cmd):
    v' = L v + N, L = [[0, 1], [-stiffness, -damping]] integrated exactly
    through the coefficients in row ``row`` of ``w`` (:func:`_step_coefficients`; entry e of
    :func:`exponential_coefficients` in column 3 + e), N = f - L v - (dtheta_cmd, ddtheta_cmd)
    what drives the error (the fluid loads, the command's acceleration, the
    friction), smooth on the tail's time scale. N's first entry is 0 (the
    angle's rate is a state), so only its second, n, is formed. Every other
    component (L = 0) takes the classical RK4 step the method reduces to.

    ``phase0`` is (sin, cos) of eq. 1's phase at t0; the step starts from
    ``work``'s rows S0 and K1 (the state and its derivative) and ends in row
    ``end``; returns the phase at t0 + h (rotated by the row's phase advance: no
    libm call). ``switch_work``'s STAGE_FLAGS[k] is set to 1.0 where a stage saw
    switch k flipped, its SWITCHES_MID gets the switches at the third (mid-step) stage.
    """
    s0, k1, s1, k2, k3, k4, stage = work[S0], work[K1], work[end], work[K2], work[K3], work[K4], work[STAGE]
    modes, switches = switch_work[MODES], switch_work[SWITCHES]
    stage_flags, switches_mid = switch_work[STAGE_FLAGS], switch_work[SWITCHES_MID]
    half = 0.5 * h
    command0 = _command(phase0, c)
    phase_half = _rotate(phase0, w[row, 39], w[row, 40])
    phase1 = _rotate(phase0, w[row, 41], w[row, 42])
    command_half = _command(phase_half, c)
    command1 = _command(phase1, c)
    # The kinematic tail's states stay 0: it follows eq. 1 through the derivative.
    shift = 1.0 if c[13] > 0.0 else 0.0
    angle = s0[ep.P_THETA] - shift * command0[0]
    rate = s0[ep.P_DTHETA] - shift * command0[1]
    # e^(hL/2) v0 and e^(hL) v0
    half_angle = w[row, 3] * angle + w[row, 4] * rate
    half_rate = w[row, 5] * angle + w[row, 6] * rate
    full_angle = w[row, 15] * angle + w[row, 16] * rate
    full_rate = w[row, 17] * angle + w[row, 18] * rate
    n1 = k1[ep.P_DTHETA] - shift * command0[2] + stiffness * angle + damping * rate
    stage_flags[:] = 0.0
    planar = _is_planar(c)
    for q in ep.PHYSICAL_MOTION_STATES:
        stage[q] = s0[q] + half * k1[q]
    if planar:
        stage[PSI] = s0[PSI] + half * k1[PSI]
        stage[YAW_RATE] = s0[YAW_RATE] + half * k1[YAW_RATE]
    angle = half_angle + w[row, 8] * n1
    rate = half_rate + w[row, 10] * n1
    stage[ep.P_THETA] = angle + shift * command_half[0]
    stage[ep.P_DTHETA] = rate + shift * command_half[1]
    _derivative(command_half[0], command_half[1], command_half[2], c, work, STAGE, K2, switch_work, SWITCHES, tail)
    _note_stage(modes, switches, stage_flags)
    n2 = k2[ep.P_DTHETA] - shift * command_half[2] + stiffness * angle + damping * rate
    for q in ep.PHYSICAL_MOTION_STATES:
        stage[q] = s0[q] + half * k2[q]
    if planar:
        stage[PSI] = s0[PSI] + half * k2[PSI]
        stage[YAW_RATE] = s0[YAW_RATE] + half * k2[YAW_RATE]
    angle = half_angle + w[row, 8] * n1 + w[row, 12] * (n2 - n1)
    rate = half_rate + w[row, 10] * n1 + w[row, 14] * (n2 - n1)
    stage[ep.P_THETA] = angle + shift * command_half[0]
    stage[ep.P_DTHETA] = rate + shift * command_half[1]
    _derivative(command_half[0], command_half[1], command_half[2], c, work, STAGE, K3, switch_work, SWITCHES, tail)
    _note_stage(modes, switches, stage_flags)
    for k in range(switches.shape[0]):
        switches_mid[k] = switches[k]
    n3 = k3[ep.P_DTHETA] - shift * command_half[2] + stiffness * angle + damping * rate
    for q in ep.PHYSICAL_MOTION_STATES:
        stage[q] = s0[q] + h * k3[q]
    if planar:
        stage[PSI] = s0[PSI] + h * k3[PSI]
        stage[YAW_RATE] = s0[YAW_RATE] + h * k3[YAW_RATE]
    angle = full_angle + w[row, 20] * n1 + w[row, 24] * (n3 - n1)
    rate = full_rate + w[row, 22] * n1 + w[row, 26] * (n3 - n1)
    stage[ep.P_THETA] = angle + shift * command1[0]
    stage[ep.P_DTHETA] = rate + shift * command1[1]
    _derivative(command1[0], command1[1], command1[2], c, work, STAGE, K4, switch_work, SWITCHES, tail)
    n4 = k4[ep.P_DTHETA] - shift * command1[2] + stiffness * angle + damping * rate
    for q in range(s0.shape[0]):
        s1[q] = s0[q] + h / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q])
    s1[ep.P_THETA] = full_angle + w[row, 28] * n1 + w[row, 32] * (n2 + n3) + w[row, 36] * n4 + shift * command1[0]
    s1[ep.P_DTHETA] = full_rate + w[row, 30] * n1 + w[row, 34] * (n2 + n3) + w[row, 38] * n4 + shift * command1[1]
    return phase1


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _suspect_extremum(g0, g_mid, g1, mode, flagged):
    """Fraction in (0, 1) where a switch that starts and ends on its mode's side may cross
    and come back (0.0: no suspicion), from the parabola through g(0), g(1/2), g(1)."""
    a = 2.0 * g0 - 4.0 * g_mid + 2.0 * g1
    b = -3.0 * g0 + 4.0 * g_mid - g1
    # x = -b / (2a) in (0, 1), tested without dividing: most steps' switches are monotone.
    if not 0.0 < -b * a < 2.0 * a * a:
        return 0.5 if flagged else 0.0
    x = -b / (2.0 * a)
    extreme = g0 + b * x + a * x * x
    depth = abs(g0 - extreme) + abs(g1 - extreme)
    wrong_side = (extreme >= 0.0) != (mode > 0.0)
    if flagged or wrong_side or abs(extreme) < 0.05 * depth:
        return x
    return 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _interpolate(theta, h, s0, d0, s1, d1, out):
    """Cubic Hermite interpolation at fraction theta of a piece of length h, written
    s0 + h01 (s1 - s0) + h (h10 d0 + h11 d1) (h00 = 1 - h01): :func:`ucika_sim.physics.hermite._hermite`'s
    cubic, which the paper batch keeps as it is (its results stay bit-identical).

    A component constant over the piece (the saturated time's integral once a launch
    transient has left the limits, say) then comes back exactly, and a window's difference
    of it is exactly 0: h00 s0 + h01 s0 is s0 only to an ulp.
    """
    _, h10, h01, h11 = hermite_weights(theta)
    for q in range(s0.shape[0]):
        out[q] = s0[q] + h01 * (s1[q] - s0[q]) + h * (h10 * d0[q] + h11 * d1[q])


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _switch_at(theta, h, t0, phase0, c, work, end, end_rate, switch_work, k):
    """Switching function k at fraction theta of a step, on its Hermite interpolant from ``work``'s
    rows S0, K1 to rows ``end``, ``end_rate`` (k = CURRENT, TERMINAL_VOLTAGE: the two factors of
    the electrical power)."""
    s0, d0, s1, d1 = work[S0], work[K1], work[end], work[end_rate]
    modes, switches = switch_work[MODES], switch_work[SWITCHES]
    if c[13] > 0.0:
        # Every switch of the motor-driven tail depends on the tail's angle and rate alone.
        h00, h10, h01, h11 = hermite_weights(theta)
        angle = h00 * s0[ep.P_THETA] + h10 * h * d0[ep.P_THETA] + h01 * s1[ep.P_THETA] + h11 * h * d1[ep.P_THETA]
        rate = h00 * s0[ep.P_DTHETA] + h10 * h * d0[ep.P_DTHETA] + h01 * s1[ep.P_DTHETA] + h11 * h * d1[ep.P_DTHETA]
        command, command_rate, _ = _command(_advance(phase0, c[1] * theta * h), c)
        current = motor_drive(angle, rate, command, command_rate, c, modes, switches)[1]
        if k == CURRENT:
            return current
        if k == TERMINAL_VOLTAGE:
            return _terminal_voltage(current, rate, c)
        return switches[k]
    _interpolate(theta, h, s0, d0, s1, d1, work[STAGE])
    _derivative_at_time(t0 + theta * h, c, work, STAGE, SCRATCH, modes, switches)
    return switches[k]


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _terminal_voltage(current, rate, c):
    """R i + k_e N_g dtheta2 [V]: with the current, the factors of the electrical power."""
    return c[16] * current + c[18] * c[14] * rate


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _crossing(h, t0, phase0, c, work, end, end_rate, switch_work, k, start_positive, low_value, high_value, b):
    """Fraction of the step in (0, b] where function k of :func:`_switch_at`, of sign
    ``start_positive`` at 0, changes sign.

    Regula falsi with Anderson and Bjorck's scaling (BIT 13, 1973): where the
    same end is kept twice, the other end's value is scaled by 1 - f(x) / f(old
    end) instead of Illinois' 1/2, which overshot by as much as it had missed
    (6.5 evaluations per crossing; 4.3 now, on 2 designs). Each point stays half
    a tolerance inside the bracket (Brent's device), so the bracket closes at the
    point after the estimate has converged, and a point where f is exactly 0
    (it counts as the start's side) is followed by one just past it, not bisection.
    """
    a = 0.0
    fa, fb = low_value, high_value
    side = 0
    margin = 0.5 * CROSSING_TOLERANCE
    for _ in range(60):
        # Tested first: a bracket already this short (a switch's parabola turning just after the
        # start) has no room for the margins, and b is known past the switch.
        if b - a <= CROSSING_TOLERANCE:
            break
        if fb == fa:
            x = 0.5 * (a + b)
        else:
            x = (a * fb - b * fa) / (fb - fa)
            if not (a <= x <= b):
                x = 0.5 * (a + b)
        x = min(max(x, a + margin), b - margin)
        fx = _switch_at(x, h, t0, phase0, c, work, end, end_rate, switch_work, k)
        if (fx >= 0.0) == start_positive:
            if side == -1:
                scale = 1.0 - fx / fa
                fb *= scale if scale > 0.0 else 0.5
            a, fa = x, fx
            side = -1
        else:
            if side == 1:
                scale = 1.0 - fx / fb
                fa *= scale if scale > 0.0 else 0.5
            b, fb = x, fx
            side = 1
    return b  # the first point known to be past the switch


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _power_may_dip(s0, s1, c, current0, current1):
    """Whether P_el may dip below 0 within a piece: it starts negative or one of its factors
    (current, terminal voltage) changes sign (tested before the call, which most pieces skip)."""
    if c[13] <= 0.0:
        return False
    voltage0 = _terminal_voltage(current0, s0[ep.P_DTHETA], c)
    voltage1 = _terminal_voltage(current1, s1[ep.P_DTHETA], c)
    current_flips = (current0 >= 0.0) != (current1 >= 0.0)
    voltage_flips = (voltage0 >= 0.0) != (voltage1 >= 0.0)
    return current_flips or voltage_flips or current0 * voltage0 < 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _negative_electrical_energy(h, t0, phase0, c, work, end, end_rate, switch_work, current0, current1):
    """int min(P_el, 0) dt [J] over a piece of a step, on its Hermite interpolant.

    P_el = i (R i + k_e N_g dtheta2) dips below 0 for a fraction of a
    millisecond where the current and the terminal voltage change sign close
    together; such dips are too short to be seen from a step's ends as a mode
    of their own. Each factor changes sign at most once within a piece, so the
    dips lie between the factors' sign changes, located here; P_el is smooth
    between them and integrates with Gauss-Legendre. Its callers call it only where
    :func:`_power_may_dip` holds.
    """
    s0, s1 = work[S0], work[end]
    voltage0 = _terminal_voltage(current0, s0[ep.P_DTHETA], c)
    voltage1 = _terminal_voltage(current1, s1[ep.P_DTHETA], c)
    current_flips = (current0 >= 0.0) != (current1 >= 0.0)
    voltage_flips = (voltage0 >= 0.0) != (voltage1 >= 0.0)
    first = _crossing(h, t0, phase0, c, work, end, end_rate, switch_work, CURRENT, current0 >= 0.0, current0, current1, 1.0) if current_flips else 1.0
    second = _crossing(h, t0, phase0, c, work, end, end_rate, switch_work, TERMINAL_VOLTAGE, voltage0 >= 0.0, voltage0, voltage1, 1.0) if voltage_flips else 1.0
    if second < first:
        first, second = second, first
    negative = 0.0
    for low, high in ((0.0, first), (first, second), (second, 1.0)):
        if high <= low:
            continue
        width = high - low
        if _switch_at(low + 0.5 * width, h, t0, phase0, c, work, end, end_rate, switch_work, ELECTRICAL) >= 0.0:
            continue
        for g in range(_GAUSS_NODES.shape[0]):
            power = _switch_at(low + 0.5 * width * (1.0 + _GAUSS_NODES[g]), h, t0, phase0, c, work, end, end_rate, switch_work, ELECTRICAL)
            negative += 0.5 * width * h * _GAUSS_WEIGHTS[g] * min(power, 0.0)
    return negative


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _outputs_fall_in(tb, last, window_start, window_done, sample_times, next_sample):
    """Whether :func:`_emit` has anything to write for a piece that ends at tb (``last``: the episode's last)."""
    return last or (not window_done and tb >= window_start) or (next_sample < sample_times.shape[0] and sample_times[next_sample] <= tb)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _emit(ta, tb, sa, da, sb, db, last, window_start, duration, sample_times, samples, next_sample, window_state, window_done, end_state, stage):
    """Write the outputs that fall in [ta, tb] from the piece's interpolant; returns (next_sample, window_done)."""
    h = tb - ta
    if not window_done and (tb >= window_start or last):
        _interpolate(min(max((window_start - ta) / h, 0.0), 1.0), h, sa, da, sb, db, window_state)
        window_done = True
    if last:
        _interpolate(min(max((duration - ta) / h, 0.0), 1.0), h, sa, da, sb, db, end_state)
    n_samples = sample_times.shape[0]
    while next_sample < n_samples and (sample_times[next_sample] <= tb or last):
        _interpolate(min(max((sample_times[next_sample] - ta) / h, 0.0), 1.0), h, sa, da, sb, db, stage)
        for q in range(stage.shape[0]):
            samples[next_sample, q] = stage[q]
        next_sample += 1
    return next_sample, window_done


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _unlocated_switches(switches_end, modes):
    """How many switches (the electrical power's aside, integrated within the step) end the step
    on the other side of their mode."""
    count = 0
    for k in range(N_SWITCHES):
        if k != ELECTRICAL and (switches_end[k] >= 0.0) != (modes[k] > 0.0):
            count += 1
    return count


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _crossing_before(x, h, t, phase, c, work, switch_work, k, start_value):
    """The fraction where switch k crosses before fraction x of the step (rows S0 to S1), or 2.0 if it
    is still on its mode's side at x."""
    mode = switch_work[MODES, k]
    value = _switch_at(x, h, t, phase, c, work, S1, K_END, switch_work, k)
    if (value >= 0.0) == (mode > 0.0):
        return 2.0
    return _crossing(h, t, phase, c, work, S1, K_END, switch_work, k, mode > 0.0, start_value, value, x)


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, inline="always")
def _all_quiet(switch_work):
    """Whether no switch can cross within the piece: none ends on the other side of its mode, none was
    seen flipped by a stage, none turns (its parabola's vertex within the piece). One pass without
    branches: most pieces are quiet, and the search's branches per switch mispredicted."""
    modes, flags = switch_work[MODES], switch_work[STAGE_FLAGS]
    g_start, g_mid, g_end = switch_work[SWITCHES_START], switch_work[SWITCHES_MID], switch_work[SWITCHES_END]
    loud = False
    for k in range(N_SWITCHES):
        a = 2.0 * g_start[k] - 4.0 * g_mid[k] + 2.0 * g_end[k]
        b = -3.0 * g_start[k] + 4.0 * g_mid[k] - g_end[k]
        turning = (0.0 < -b * a) & (-b * a < 2.0 * a * a)
        flipped = (g_end[k] >= 0.0) != (modes[k] > 0.0)
        loud |= (turning | flipped | (flags[k] > 0.0)) & (k != ELECTRICAL)
    return not loud


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _first_switch(h, t, phase, c, work, switch_work):
    """(switch, fraction) of the first switch to cross within the step from t of length h (``work``'s
    rows S0 to S1), or (-1, 2.0).

    ``switch_work``'s FRACTIONS receives each switch's crossing (2.0: none found before the first).
    """
    modes, fractions = switch_work[MODES], switch_work[FRACTIONS]
    switches_start, switches_mid, switches_end = switch_work[SWITCHES_START], switch_work[SWITCHES_MID], switch_work[SWITCHES_END]
    first = -1
    first_fraction = 2.0
    if _all_quiet(switch_work):
        for k in range(N_SWITCHES):
            fractions[k] = 2.0
        return first, first_fraction
    for k in range(N_SWITCHES):
        fractions[k] = 2.0
        if k == ELECTRICAL:
            continue
        if k == JOINT and c[13] > 0.0 and modes[JOINT] == modes[ROTOR]:
            # tau_j dtheta2 = N_g eta tau_m dtheta2 has the rotor power's sign: the same crossing.
            fractions[k] = fractions[ROTOR]
        elif (switches_end[k] >= 0.0) != (modes[k] > 0.0):
            # Only the first crossing is stepped to: a switch still on its mode's side just past
            # the first one found crosses after it, and is looked for again in the rest of the step.
            upper = first_fraction + SIMULTANEOUS
            if upper >= 1.0:
                fractions[k] = _crossing(h, t, phase, c, work, S1, K_END, switch_work, k, modes[k] > 0.0, switches_start[k], switches_end[k], 1.0)
            else:
                fractions[k] = _crossing_before(upper, h, t, phase, c, work, switch_work, k, switches_start[k])
        else:
            # Out and back within the step (a limit touched briefly): look where the switch
            # comes nearest, from a parabola through its start, mid-step and end values.
            nearest = _suspect_extremum(switches_start[k], switches_mid[k], switches_end[k], modes[k], switch_work[STAGE_FLAGS, k] > 0.0)
            if nearest > 0.0:
                fractions[k] = _crossing_before(nearest, h, t, phase, c, work, switch_work, k, switches_start[k])
        if fractions[k] < first_fraction:
            first, first_fraction = k, fractions[k]
    return first, first_fraction


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _flip(modes, fractions, first_fraction):
    """Flip the modes of the switches that cross with the first one (the rotor power and the joint
    power at a tail reversal cross together); a second call flips them back."""
    for k in range(modes.shape[0]):
        if fractions[k] <= first_fraction + SIMULTANEOUS:
            modes[k] = -modes[k]


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _all_finite(state):
    """Whether every entry is finite (x - x is NaN for inf and NaN): a loop without a branch per entry."""
    finite = True
    for q in range(state.shape[0]):
        finite &= state[q] - state[q] == 0.0
    return finite


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def friction_resolution(c, steps_per_cycle):
    """Largest rotor-speed change [rad/s] of one piece of a step cut at the friction's turn.

    FRICTION_RESOLUTION omega_f at 512 steps per cycle, times sqrt(512 / steps_per_cycle): the cut's
    error stays below the method's own at every step. On the test's 21 designs the worst errors
    are unchanged by it (2.37e-5 at 128 steps per cycle, where the cut is twice as coarse, and
    7.18e-7 at 512); the median at 128 rises from 3.0e-7 to 4.3e-7.
    """
    return FRICTION_RESOLUTION * math.sqrt(512.0 / steps_per_cycle) * c[20]


@numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _friction_pieces(rate, acceleration, h, c, resolution):
    """Pieces (1, 2, 4 or 8) to cut a step of length h [s] into where the motor friction's tanh turns.

    tanh(omega_m / omega_f) turns within a few omega_f of rotor speed; at a
    reversal the rotor crosses that band in a millisecond or two, shorter than
    a step, and a step across it loses the method's order. Where the rotor
    speed, extrapolated from the tail's rate [rad/s] and acceleration [rad/s^2]
    at the step's start, comes within FRICTION_BAND omega_f of 0, the step is
    cut so that the rotor speed changes by at most ``resolution`` [rad/s] per
    piece (:func:`friction_resolution`; at most MAX_FRICTION_PIECES). A rotor that
    turns slowly through the band (a small amplitude, a low gear ratio) keeps its whole step.
    """
    if c[13] <= 0.0 or c[19] <= 0.0:
        return 1
    start = c[14] * rate
    change = c[14] * acceleration * h
    end = start + change
    pieces = 1
    if (start >= 0.0) != (end >= 0.0) or min(abs(start), abs(end)) < FRICTION_BAND * c[20]:
        while pieces < MAX_FRICTION_PIECES and abs(change) > resolution * pieces:
            pieces *= 2
    return pieces


@numba.njit(cache=True, nogil=True, error_model="numpy")
def integrate_physical_one(
    c,
    duration,
    window_start,
    start,
    steps_per_cycle,
    speed_limit,
    sample_times,
    samples,
    cycle_x,
    window_state,
    end_state,
    extras,
    cache,
):
    """Integrate one physical-model episode; returns a status code, outputs in place.

    c: (N_PHYSICAL_COEFFICIENTS,); start: the state at t = 0 (:func:`launch_states`; the tail's
    phase is 0 there, so a start at any whole cycle is one at t = 0); sample_times (m,) sorted, samples (m, PHYSICAL_STATE_SIZE);
    cycle_x (K,) receives x1 at whole cycles; window_state / end_state the state at
    window_start and at duration; extras (N_EXTRAS,) peak |i| and event counts; cache
    (CACHE_ROWS + 1, 3 + N_PACK) the step matrices (:func:`new_caches`), NaN rows free: a
    caller that integrates the same design again (the periodic solve) hands the same one back.
    """
    n_state = window_state.shape[0]  # the physical model's state, or the planar model's
    frequency = c[1] / (2.0 * math.pi)
    dt = 1.0 / (frequency * steps_per_cycle)
    n_steps = int(math.ceil(duration / dt * (1.0 - 1e-14)))
    last_whole = abs(duration - n_steps * dt) <= 1e-12 * duration
    work = np.zeros((N_STATE_ROWS, n_state))
    switch_work = np.zeros((N_SWITCH_ROWS, N_SWITCHES))
    s0, k1, s1, k_end, s_event, k_left = work[S0], work[K1], work[S1], work[K_END], work[S_EVENT], work[K_LEFT]
    modes, switches, switches_start, switches_end = switch_work[MODES], switch_work[SWITCHES], switch_work[SWITCHES_START], switch_work[SWITCHES_END]
    stage, fractions = work[STAGE], switch_work[FRACTIONS]
    for q in range(n_state):
        s0[q] = start[q]
    phase = (0.0, 1.0)  # (sin, cos) of eq. 1's phase omega t
    command = _command(phase, c)
    regeneration_loss = 1.0 - c[28]
    resolution = friction_resolution(c, steps_per_cycle)
    if c[13] > 0.0:
        consistent_modes(s0[ep.P_THETA], s0[ep.P_DTHETA], command[0], command[1], c, modes)
        modes[ELECTRICAL] = 1.0
    else:
        for k in range(N_SWITCHES):
            modes[k] = 1.0
        _derivative_at_time(0.0, c, work, S0, K1, modes, switches)
        modes[JOINT] = 1.0 if switches[JOINT] >= 0.0 else -1.0
    tail = _tail_trig(s0[ep.P_THETA])
    current_start = _derivative(command[0], command[1], command[2], c, work, S0, K1, switch_work, SWITCHES_START, tail)[0]
    peak = abs(current_start)
    # The way swum at whole cycles: X, or a yawing body's surge distance (it need not keep to X).
    progress = SURGE_DISTANCE if _is_planar(c) and c[YAW_FREE] > 0.0 else ep.P_X
    cycle_x[0] = s0[progress]
    window_done = window_start <= 0.0
    if window_done:
        window_state[:] = s0
    next_sample = 0
    n_samples = sample_times.shape[0]
    while next_sample < n_samples and sample_times[next_sample] <= 0.0:
        samples[next_sample, :] = s0
        next_sample += 1
    changes = 0
    unlocated = 0
    step_in_cycle = 0  # counted: an integer division per step cost more than the step's bookkeeping
    for i in range(n_steps):
        step_in_cycle += 1
        cycle_end = step_in_cycle == steps_per_cycle
        if cycle_end:
            step_in_cycle = 0
        # A rotor reversal within the step: the friction's tanh turns within a few omega_f of rotor
        # speed, in a millisecond or two; the step is cut into pieces short against that turn. A last
        # step shortened to end with the episode stays whole; a whole one is cut like the others, so
        # that a period integrated alone (the periodic mode's map) is the period of a longer swim.
        pieces = _friction_pieces(s0[ep.P_DTHETA], k1[ep.P_DTHETA], dt, c, resolution) if i < n_steps - 1 or last_whole else 1
        t = i * dt
        for piece in range(pieces):
            last = i == n_steps - 1 and piece == pieces - 1
            # The last step ends at the episode's end: one past it that located a switch past the end
            # would end its last piece at the switch, and give the switch's state as the end state.
            t_end = duration if last else ((i + 1) * dt if piece == pieces - 1 else i * dt + (piece + 1) * (dt / pieces))
            events = 0
            while True:
                h = t_end - t
                stiffness, damping, row = _step_coefficients(c, modes, h, cache, events == 0)
                phase_end = _exponential_step(t, h, phase, c, stiffness, damping, cache, row, work, S1, switch_work, tail)
                if not _all_finite(s1):
                    return _NON_FINITE
                command_end = _command(phase_end, c)
                current_end, sin_end, cos_end = _derivative(command_end[0], command_end[1], command_end[2], c, work, S1, K_END, switch_work, SWITCHES_END, tail)
                if events < MAX_EVENTS_PER_STEP:
                    first, first_fraction = _first_switch(h, t, phase, c, work, switch_work)
                else:
                    first, first_fraction = -1, 2.0
                    unlocated += _unlocated_switches(switches_end, modes)
                if first < 0 or first_fraction >= 1.0:
                    break
                # Redo the step up to the switch, flip that mode, go on from there.
                t_event = t + first_fraction * h
                stiffness, damping, row = _step_coefficients(c, modes, t_event - t, cache, False)
                phase_event = _exponential_step(t, t_event - t, phase, c, stiffness, damping, cache, row, work, S_EVENT, switch_work, tail)
                command = _command(phase_event, c)
                # The modes flip first and the new modes' derivative starts the next piece. The current is
                # continuous across every located switch (the limits are kinks, the gearbox acts on the
                # torque), so it is also the piece's end current; the old modes' end derivative (the
                # piece's interpolant) is needed only where the power may dip or outputs fall in the piece.
                _flip(modes, fractions, first_fraction)
                current_event, sin_event, cos_event = _derivative(command[0], command[1], command[2], c, work, S_EVENT, K_END, switch_work, SWITCHES_START, tail)
                may_dip = _power_may_dip(s0, s_event, c, current_start, current_event)
                outputs_due = _outputs_fall_in(t_event, False, window_start, window_done, sample_times, next_sample)
                if may_dip or outputs_due:
                    _flip(modes, fractions, first_fraction)
                    _derivative(command[0], command[1], command[2], c, work, S_EVENT, K_LEFT, switch_work, SWITCHES, tail)
                    if may_dip:
                        s_event[ep.P_ELECTRICAL_COUNTED] -= regeneration_loss * _negative_electrical_energy(
                            t_event - t, t, phase, c, work, S_EVENT, K_LEFT, switch_work, current_start, current_event
                        )
                    if outputs_due:
                        next_sample, window_done = _emit(
                            t, t_event, s0, k1, s_event, k_left, False, window_start, duration,
                            sample_times, samples, next_sample, window_state, window_done, end_state, stage,
                        )
                    _flip(modes, fractions, first_fraction)
                for q in range(n_state):
                    s0[q] = s_event[q]
                    k1[q] = k_end[q]
                current_start = current_event
                tail = (sin_event, cos_event, s0[ep.P_THETA])
                peak = max(peak, abs(current_start))
                t = t_event
                phase = phase_event
                events += 1
                changes += 1
            if abs(s1[ep.P_VX]) > speed_limit or abs(s1[ep.P_VY]) > speed_limit:
                return _DIVERGED
            peak = max(peak, abs(current_end))
            if _power_may_dip(s0, s1, c, current_start, current_end):
                s1[ep.P_ELECTRICAL_COUNTED] -= regeneration_loss * _negative_electrical_energy(
                    t_end - t, t, phase, c, work, S1, K_END, switch_work, current_start, current_end
                )
            if _outputs_fall_in(t_end, last, window_start, window_done, sample_times, next_sample):
                next_sample, window_done = _emit(
                    t, t_end, s0, k1, s1, k_end, last, window_start, duration,
                    sample_times, samples, next_sample, window_state, window_done, end_state, stage,
                )
            if piece == pieces - 1 and cycle_end and not (last and (i + 1) * dt > duration * (1.0 + 1e-12)):
                cycle = (i + 1) // steps_per_cycle
                if cycle < cycle_x.shape[0]:
                    cycle_x[cycle] = s1[progress]
            # Modes that flipped exactly at the step's end (or unlocated ones) take effect now.
            if _unlocated_switches(switches_end, modes):
                if c[13] > 0.0:
                    consistent_modes(s1[ep.P_THETA], s1[ep.P_DTHETA], command_end[0], command_end[1], c, modes)
                    modes[ELECTRICAL] = 1.0
                else:
                    modes[JOINT] = 1.0 if switches_end[JOINT] >= 0.0 else -1.0
                current_end, sin_end, cos_end = _derivative(command_end[0], command_end[1], command_end[2], c, work, S1, K_END, switch_work, SWITCHES_END, tail)
            current_start = current_end
            tail = (sin_end, cos_end, s1[ep.P_THETA])
            for k in range(N_SWITCHES):
                switches_start[k] = switches_end[k]
            for q in range(n_state):
                s0[q] = s1[q]
                k1[q] = k_end[q]
            phase = phase_end
            if piece == pieces - 1 and cycle_end:
                # The phase is carried by rotations (:func:`_advance`); libm resets their rounding once a cycle.
                phase = (math.sin(c[1] * t_end), math.cos(c[1] * t_end))
                tail = _tail_trig(s1[ep.P_THETA])
            command = _command(phase, c)
            t = t_end
    extras[0] = peak
    extras[1] = changes
    extras[2] = unlocated
    return _OK


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def integrate_physical_batch(
    coefficients, duration, window_start, starts, steps_per_cycle, speed_limit, cycle_x, window_state, end_state, extras, status, caches
):
    """Every row of ``coefficients`` in parallel; duration, window_start, starts, steps_per_cycle and caches are per row."""
    no_times = np.empty(0)
    no_samples = np.empty((0, window_state.shape[1]))
    for row in numba.prange(coefficients.shape[0]):
        status[row] = integrate_physical_one(
            coefficients[row],
            duration[row],
            window_start[row],
            starts[row],
            steps_per_cycle[row],
            speed_limit,
            no_times,
            no_samples,
            cycle_x[row],
            window_state[row],
            end_state[row],
            extras[row],
            caches[row],
        )


def new_caches(n: int) -> np.ndarray:
    """Empty step-matrix caches for n designs, shape (n, CACHE_ROWS + 1, 3 + N_PACK)."""
    return np.full((n, CACHE_ROWS + 1, 3 + N_PACK), np.nan)


def launch_states(coefficients, n_state: int, initial_speed_mps: float) -> np.ndarray:
    """The states at t = 0 of a launch, shape (n, n_state): at ``initial_speed_mps`` [m/s] along X, the
    integrals at zero, the tail at rest at its command (eq. 1 at t = 0; a planar tail's bias)."""
    coefficients = np.atleast_2d(coefficients)
    states = np.zeros((len(coefficients), n_state))
    states[:, ep.P_VX] = initial_speed_mps
    if coefficients.shape[1] > BIAS:
        states[:, ep.P_THETA] = np.where(coefficients[:, 13] > 0.0, coefficients[:, BIAS], 0.0)
    return states


def physical_steps_per_cycle(coefficients, motor, steps_per_cycle: int) -> np.ndarray:
    """Steps per tail cycle of each row: ``steps_per_cycle``, more for a slow motor-driven tail.

    The exponential step integrates the servo's ringing exactly, so the step no
    longer follows the servo's natural frequency (5 to 9 times the tail's);
    the switches (the voltage and current limits the servo crosses in clusters
    at every stroke) are located, and the friction's turn at every reversal is
    cut finer (:func:`_friction_pieces`). The motor-driven tail then takes the
    paper model's steps per cycle, and at least MIN_STEPS_PER_SECOND per
    simulated second for a slow tail (scaled by ``steps_per_cycle`` / 128):
    measured against the DOP853 reference on 12 designs, 2.1e-5 worst relative
    error in mean speed and electrical power at 128, 4.6e-7 at 512. ``motor``
    stays in the signature: the policy does not depend on the servo's bandwidth.
    """
    coefficients = np.atleast_2d(coefficients)
    frequency = coefficients[:, 1] / (2.0 * np.pi)
    steps = np.full(len(coefficients), int(steps_per_cycle), dtype=np.int64)
    motor_rows = coefficients[:, 13] > 0
    per_second = np.ceil(MIN_STEPS_PER_SECOND * steps_per_cycle / 128.0 / frequency).astype(np.int64)
    needed = np.maximum(int(steps_per_cycle), per_second)
    steps[motor_rows] = needed[motor_rows]
    return steps


def evaluate_physical_batch(designs, settings, constants, steps_per_cycle, speed_limit_mps, options, motor, steady_means=False):
    """:func:`ucika_sim.physics.batch.evaluate_batch` for a model with options: the same contract."""
    from .design import as_design_array, validate_design_array
    from .metrics import compute_physical_metrics, cycle_x_length, whole_cycle_window_start
    from .model import physical_coefficients

    designs = as_design_array(designs)
    errors = validate_design_array(designs)
    rows = np.array([index for index, error in enumerate(errors) if error is None], dtype=int)
    n = len(designs)
    window_start = whole_cycle_window_start(designs[:, 1], settings) if n else np.empty(0)
    window_state = np.full((n, ep.PHYSICAL_STATE_SIZE), np.nan)
    end_state = np.full((n, ep.PHYSICAL_STATE_SIZE), np.nan)
    extras = np.full((n, N_EXTRAS), np.nan)
    cycle_x = np.full((n, cycle_x_length(designs[rows, 1], settings.duration_s)), np.nan)
    status = np.full(n, int(EpisodeStatus.INVALID_DESIGN), dtype=np.int64)
    if len(rows):
        coefficients = np.ascontiguousarray(physical_coefficients(designs[rows], options, motor, constants))
        sub_window = np.ascontiguousarray(window_start[rows])
        sub_state = np.full((len(rows), ep.PHYSICAL_STATE_SIZE), np.nan)
        sub_end = np.full((len(rows), ep.PHYSICAL_STATE_SIZE), np.nan)
        sub_extras = np.full((len(rows), N_EXTRAS), np.nan)
        sub_cycles = np.full((len(rows), cycle_x.shape[1]), np.nan)
        sub_status = np.empty(len(rows), dtype=np.int64)
        integrate_physical_batch(
            coefficients,
            np.full(len(rows), settings.duration_s),
            sub_window,
            launch_states(coefficients, ep.PHYSICAL_STATE_SIZE, settings.initial_speed_mps),
            physical_steps_per_cycle(coefficients, motor, steps_per_cycle),
            float(speed_limit_mps),
            sub_cycles,
            sub_state,
            sub_end,
            sub_extras,
            sub_status,
            new_caches(len(rows)),
        )
        window_state[rows], end_state[rows], extras[rows], status[rows] = sub_state, sub_end, sub_extras, sub_status
        cycle_x[rows] = sub_cycles
    messages = [str(error) if error is not None else "" for error in errors]
    return compute_physical_metrics(
        designs, settings, window_start, window_state, end_state, cycle_x, status, extras, options, motor, messages, constants,
        steady_means=steady_means,
    )
