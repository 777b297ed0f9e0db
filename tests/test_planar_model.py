"""The planar model (MODEL.md, "The planar model"): its equations against Lagrange's method, and the checks
MODEL.md asks for: (a) the yaw held reproduces the 2-DOF physical model; (b) with no fluid, momentum is
conserved under any joint torque; (c) the energy balance closes; (d) Lamb's coefficients; (e) a symmetric
gait swims straight on average and a bias turns it."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ucika_sim.physics import episode as ep
from ucika_sim.physics import planar as pl
from ucika_sim.physics.design import TABLE1, Design
from ucika_sim.physics.model import N_SWITCHES, consistent_modes, harmonic_tail, physical_coefficients
from ucika_sim.physics.model_options import PHYSICAL, PLANAR_MODEL, STAND_IN_MOTOR
from ucika_sim.physics.metrics import METRIC_NAMES, PLANAR_METRIC_NAMES
from ucika_sim.physics.reference import evaluate_physical_reference, evaluate_planar_reference

KINEMATIC = PHYSICAL.replace(tail_model="kinematic")
#: The planar model reduced as MODEL.md's check (a) says: yaw held, no body added mass, the rod lumped.
AS_TWO_DOF = pl.PlanarOptions(body_added_mass=False, rigid_tail_rod=False, yaw_free=False)
#: Every fluid coefficient of a planar coefficient row but the body's added mass (inertial, in T).
DRAG_AND_FIN_COLUMNS = (4, 5, 7, 8, 10, 11, 12, pl.STRIP)
SHORT = ep.EpisodeSettings(duration_s=8.0, steady_start_s=4.0)


def _random_designs(count, seed):
    from ucika_sim.physics.design import DESIGN_BOUNDS, DESIGN_FIELDS

    rng = np.random.default_rng(seed)
    designs = []
    while len(designs) < count:
        row = [rng.uniform(*DESIGN_BOUNDS[name]) for name in DESIGN_FIELDS]
        if row[5] > 2 * row[6]:
            designs.append(Design(*row))
    return designs


def _derivative(t, state, c, modes=None):
    out = np.empty(pl.PLANAR_STATE_SIZE)
    modes = np.ones(N_SWITCHES) if modes is None else modes
    pl.compiled_planar_derivative(t, state, c, modes, out, np.empty(N_SWITCHES))
    return out


# -- the equations against sympy.physics.mechanics ---------------------------------------------

@pytest.fixture(scope="module")
def lagrange_equations():
    """Mass matrix and forcing of the planar model's inertia (rigid body, Kirchhoff added mass, rigid rod,
    rotor) by Lagrange's method in q = (X, Y, psi, theta), lambdified."""
    sp = pytest.importorskip("sympy")
    me = pytest.importorskip("sympy.physics.mechanics")
    X, Y, psi, theta = me.dynamicsymbols("X Y psi theta")
    m1, I1, m2, l2, b1, mx, my, Jz, Jr = sp.symbols("m1 I1 m2 l2 b1 mx my Jz Jr", positive=True)
    t = me.dynamicsymbols._t
    dX, dY, dpsi, dtheta = (q.diff(t) for q in (X, Y, psi, theta))
    u = dX * sp.cos(psi) + dY * sp.sin(psi)
    v = -dX * sp.sin(psi) + dY * sp.cos(psi)
    half = l2 / 2
    rod_x = X + sp.cos(psi) * (-b1 - half * sp.cos(theta)) - sp.sin(psi) * (-half * sp.sin(theta))
    rod_y = Y + sp.sin(psi) * (-b1 - half * sp.cos(theta)) + sp.cos(psi) * (-half * sp.sin(theta))
    kinetic = (
        m1 * (dX**2 + dY**2) / 2 + I1 * dpsi**2 / 2 + (mx * u**2 + my * v**2 + Jz * dpsi**2) / 2
        + m2 * (rod_x.diff(t) ** 2 + rod_y.diff(t) ** 2) / 2 + m2 * l2**2 / 12 * (dpsi + dtheta) ** 2 / 2
        + Jr * dtheta**2 / 2
    )
    method = me.LagrangesMethod(kinetic, [X, Y, psi, theta])
    method.form_lagranges_equations()
    state = [X, Y, psi, theta, dX, dY, dpsi, dtheta]
    parameters = [m1, I1, m2, l2, b1, mx, my, Jz, Jr]
    return (sp.lambdify(state + parameters, method.mass_matrix, "numpy"),
            sp.lambdify(state + parameters, method.forcing, "numpy"))


def test_the_mass_matrix_and_velocity_terms_are_lagranges(lagrange_equations):
    mass_matrix, forcing = lagrange_equations
    rng = np.random.default_rng(3)
    for design in [TABLE1, *_random_designs(5, 11)]:
        c = pl.planar_coefficients(design.as_array(), PHYSICAL, STAND_IN_MOTOR)
        c[list(DRAG_AND_FIN_COLUMNS)] = 0.0
        parameters = [c[pl.M1], c[pl.I1], c[pl.M2], c[2], c[pl.B1], c[pl.MX], c[pl.MY], c[pl.JZ], c[21] - c[9]]
        for _ in range(4):
            psi, theta = rng.uniform(-1.0, 1.0, 2)
            u, v, r, omega = rng.normal(0.0, 1.0, 4)
            rotation = np.array([[math.cos(psi), -math.sin(psi), 0, 0], [math.sin(psi), math.cos(psi), 0, 0],
                                 [0, 0, 1, 0], [0, 0, 0, 1]])
            rates = rotation @ [u, v, r, omega]
            arguments = [0.0, 0.0, psi, theta, *rates, *parameters]
            m_q = np.array(mass_matrix(*arguments), dtype=float)
            f_q = np.array(forcing(*arguments), dtype=float).ravel()
            # dq/dt = S w, so d2q/dt2 = S dw/dt + dS/dt w: Kane's form is S^T M S dw/dt = S^T (f - M dS/dt w).
            rotation_rate = r * np.array([[-math.sin(psi), -math.cos(psi), 0, 0], [math.cos(psi), -math.sin(psi), 0, 0],
                                          [0, 0, 0, 0], [0, 0, 0, 0]])
            expected_matrix = rotation.T @ m_q @ rotation
            expected_rhs = rotation.T @ (f_q - m_q @ rotation_rate @ [u, v, r, omega])
            system = np.empty(pl.SYSTEM_SIZE)
            pl.planar_system(u, v, r, omega, math.cos(theta), math.sin(theta), 0.0, c, system)
            matrix, rhs = system[:16].reshape(4, 4), system[16:]
            np.testing.assert_allclose(matrix, expected_matrix, rtol=1e-12, atol=1e-12 * np.abs(expected_matrix).max())
            np.testing.assert_allclose(rhs, expected_rhs, rtol=1e-10, atol=1e-12 * np.abs(expected_rhs).max())


# -- (a) the yaw held: the 2-DOF physical model ---------------------------------------------------

@pytest.mark.parametrize("options", [KINEMATIC, PHYSICAL], ids=["kinematic", "motor"])
def test_yaw_held_derivative_is_the_two_dof_physical_models(options):
    rng = np.random.default_rng(5)
    for design in [TABLE1, *_random_designs(6, 2)]:
        row = design.as_array()
        physical = physical_coefficients(row, options, STAND_IN_MOTOR)
        c = pl.planar_coefficients(row, options, STAND_IN_MOTOR, AS_TWO_DOF)
        for _ in range(5):
            t = rng.uniform(0.0, 10.0)
            state = np.zeros(pl.PLANAR_STATE_SIZE)
            state[[ep.P_Y, ep.P_VX, ep.P_VY, ep.P_THETA, ep.P_DTHETA]] = rng.normal(0.0, [0.01, 0.3, 0.05, 0.2, 2.0])
            command, rate, _ = harmonic_tail(t, c[0], c[1])
            modes = np.ones(N_SWITCHES)
            if options.motor:
                consistent_modes(state[ep.P_THETA], state[ep.P_DTHETA], command, rate, c, modes)
            expected = np.empty(ep.PHYSICAL_STATE_SIZE)
            ep.physical_derivative(t, state[: ep.PHYSICAL_STATE_SIZE], physical, modes, expected, np.empty(N_SWITCHES))
            got = _derivative(t, state, c, modes)[: ep.PHYSICAL_STATE_SIZE]
            np.testing.assert_allclose(got, expected, rtol=1e-11, atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("options", [KINEMATIC, PHYSICAL], ids=["kinematic", "motor"])
def test_yaw_held_episode_reproduces_the_two_dof_physical_model(options):
    # Tighter than the references' default: the planar state's extra integrals steer DOP853's steps
    # otherwise (the y1 offset then differs by 1.1e-9 m).
    tight = dict(rtol=1e-13, atol=1e-15)
    two_dof = evaluate_physical_reference(TABLE1, SHORT, options=options, **tight)
    planar, _ = evaluate_planar_reference(TABLE1, SHORT, options=options, planar=AS_TWO_DOF, **tight)
    assert planar.ok and two_dof.ok
    # y1 is the integral of a small drift: its tolerance is absolute (1e-9 m against offsets of 0.08 m).
    assert planar.y_offset == pytest.approx(two_dof.y_offset, abs=1e-9)
    for name in ("mean_speed", "mean_thrust", "eta_froude", "mean_motor_power", "tail_amplitude",
                 "mean_electrical_power", "eta_electrical"):
        expected = getattr(two_dof, name)
        if math.isnan(expected):
            assert math.isnan(getattr(planar, name)), name
        else:
            assert getattr(planar, name) == pytest.approx(expected, rel=1e-9, abs=1e-15), name
    assert planar.yaw_amplitude == 0.0 and planar.turn_rate == 0.0


# -- (b) no fluid: momentum conserved ---------------------------------------------------------------

def _momenta(state, t, c):
    """World linear momentum (2,) and angular momentum about the system's centre of mass of body and rod."""
    theta = state[ep.P_THETA] if c[13] > 0 else harmonic_tail(t, c[0], c[1])[0] + c[pl.BIAS]
    omega = state[ep.P_DTHETA] if c[13] > 0 else harmonic_tail(t, c[0], c[1])[1]
    psi, r = state[pl.PSI], state[pl.YAW_RATE]
    rotation = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])
    u, v = state[ep.P_VX], state[ep.P_VY]
    half, b1 = c[2] / 2, c[pl.B1]
    body_position = state[[ep.P_X, ep.P_Y]]
    rod_position = body_position + rotation @ [-b1 - half * math.cos(theta), -half * math.sin(theta)]
    body_velocity = rotation @ [u, v]
    rod_velocity = rotation @ [u + half * math.sin(theta) * (r + omega), v - r * b1 - half * math.cos(theta) * (r + omega)]
    m1, m2 = c[pl.M1], c[pl.M2]
    centre = (m1 * body_position + m2 * rod_position) / (m1 + m2)

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    momentum = m1 * body_velocity + m2 * rod_velocity
    angular = (m1 * cross(body_position - centre, body_velocity) + m2 * cross(rod_position - centre, rod_velocity)
               + c[pl.I1] * r + m2 * c[2] ** 2 / 12 * (r + omega))
    return momentum, angular


@pytest.mark.parametrize("options, bias", [(KINEMATIC, 0.0), (KINEMATIC, 0.3), (PHYSICAL, 0.2)],
                         ids=["kinematic", "kinematic-biased", "motor"])
def test_with_no_fluid_momentum_and_angular_momentum_are_conserved(options, bias):
    design = Design.from_symbols(math.radians(25), 2.0, 0.05, 0.04, 0.12, 0.2, 0.04, 30.0)
    c = pl.planar_coefficients(design.as_array(), options, STAND_IN_MOTOR, pl.PlanarOptions(tail_bias_rad=bias))
    c[list(DRAG_AND_FIN_COLUMNS) + [pl.MX, pl.MY, pl.JZ]] = 0.0
    state = np.zeros(pl.PLANAR_STATE_SIZE)
    state[[ep.P_VX, ep.P_VY, pl.YAW_RATE, ep.P_THETA]] = (0.2, -0.05, 0.3, bias)
    modes = np.ones(N_SWITCHES)
    if options.motor:
        consistent_modes(state[ep.P_THETA], 0.0, bias, harmonic_tail(0.0, c[0], c[1])[1], c, modes)
    solution = solve_ivp(lambda t, y: _derivative(t, y, c, modes), (0.0, 2.0), state, method="DOP853",
                         rtol=1e-12, atol=1e-14, dense_output=True)
    assert solution.success
    start_momentum, start_angular = _momenta(state, 0.0, c)
    swing = 0.0
    for t in np.linspace(0.1, 2.0, 20):
        momentum, angular = _momenta(solution.sol(t), t, c)
        np.testing.assert_allclose(momentum, start_momentum, rtol=0, atol=1e-9)
        assert angular == pytest.approx(start_angular, abs=1e-10)
        swing = max(swing, abs(solution.sol(t)[pl.PSI]))
    assert swing > 0.01  # the body did recoil: the conservation is not a body at rest


# -- (c) the energy balance -----------------------------------------------------------------------

@pytest.mark.parametrize("options", [KINEMATIC, PHYSICAL], ids=["kinematic", "motor"])
def test_energy_balance_closes(options):
    settings = ep.EpisodeSettings(duration_s=4.0, steady_start_s=2.0)
    for design in [TABLE1, *_random_designs(2, 7)]:
        metrics, states = evaluate_planar_reference(design, settings, options=options)
        assert metrics.ok
        c = pl.planar_coefficients(design.as_array(), options, STAND_IN_MOTOR)
        start = pl.planar_initial_state(settings, c)
        end = states["end"]
        gained = pl.kinetic_energy(end, settings.duration_s, c) - pl.kinetic_energy(start, 0.0, c)
        supplied = end[ep.P_JOINT_WORK] + end[pl.FLUID_WORK]
        scale = abs(end[ep.P_JOINT_WORK]) + abs(end[pl.FLUID_WORK])
        assert abs(gained - supplied) <= 1e-6 * scale, (design, gained, supplied)


# -- (d) Lamb's coefficients --------------------------------------------------------------------

def test_a_sphere_adds_half_its_displaced_mass():
    for radius in (0.01, 0.3):
        surge, sway, yaw = pl.body_added_mass(radius, radius, radius, 1000.0)
        displaced = 1000.0 * 4 / 3 * math.pi * radius**3
        assert surge == pytest.approx(displaced / 2, rel=1e-13)
        assert sway == pytest.approx(displaced / 2, rel=1e-13)
        assert yaw == 0.0


@pytest.mark.parametrize("aspect", [1.5, 2.0, 5.0, 10.0])
def test_prolate_spheroid_coefficients_are_lambs(aspect):
    e = math.sqrt(1 - 1 / aspect**2)
    log = math.log((1 + e) / (1 - e))
    alpha = 2 * (1 - e**2) / e**3 * (log / 2 - e)
    beta = 1 / e**2 - (1 - e**2) / (2 * e**3) * log
    k1, k2 = alpha / (2 - alpha), beta / (2 - beta)
    k_rot = e**4 * (beta - alpha) / ((2 - e**2) * (2 * e**2 - (2 - e**2) * (beta - alpha)))
    long, short = 0.1 * aspect, 0.1
    displaced = 1000.0 * 4 / 3 * math.pi * long * short * short
    surge, sway, yaw = pl.body_added_mass(long, short, short, 1000.0)
    assert surge == pytest.approx(k1 * displaced, rel=1e-10)
    assert sway == pytest.approx(k2 * displaced, rel=1e-10)
    assert yaw == pytest.approx(k_rot * displaced * (long**2 + short**2) / 5, rel=1e-10)


def test_prolate_spheroid_of_aspect_two_matches_the_tabulated_values():
    # Lamb, "Hydrodynamics", sec. 373: a/b = 2 gives k1 = 0.210, k2 = 0.704, k' = 0.240.
    surge, sway, yaw = pl.body_added_mass(0.2, 0.1, 0.1, 1000.0)
    displaced = 1000.0 * 4 / 3 * math.pi * 0.2 * 0.1 * 0.1
    assert surge / displaced == pytest.approx(0.210, abs=1e-3)
    assert sway / displaced == pytest.approx(0.704, abs=1e-3)
    assert yaw / (displaced * (0.2**2 + 0.1**2) / 5) == pytest.approx(0.240, abs=1e-3)


def test_crossflow_strips_integrate_exactly():
    c = pl.planar_coefficients(TABLE1.as_array(), PHYSICAL, STAND_IN_MOTOR)
    b1 = c[pl.B1]
    xi, weights = np.polynomial.legendre.leggauss(4000)
    for v, r in ((0.1, 0.0), (-0.2, 0.0), (0.05, 2.0), (-0.03, 1.0), (0.01, -3.0), (0.0, 1.0), (0.3, 0.5)):
        lateral = v + r * b1 * xi
        per_length = -c[pl.STRIP] * np.sqrt(1 - xi**2) * np.abs(lateral) * lateral
        force, moment = pl.crossflow_strips(v, r, c)
        assert force == pytest.approx(np.sum(weights * per_length), rel=1e-5, abs=1e-12)
        assert moment == pytest.approx(b1 * np.sum(weights * xi * per_length), rel=1e-5, abs=1e-12)
    # At r = 0 the strips are the 2-DOF model's sway drag, CDy rho Aby / 2 |v| v.
    assert pl.crossflow_strips(0.1, 0.0, c)[0] == pytest.approx(-c[8] * 0.01, rel=1e-14)


# -- (e) straight on average, and a bias turns ------------------------------------------------------

def test_a_symmetric_gait_swims_straight_and_a_bias_turns_the_right_way():
    settings = ep.EpisodeSettings(duration_s=12.0, steady_start_s=6.0)
    straight = evaluate_planar_reference(TABLE1, settings)[0]
    assert straight.yaw_amplitude > 0.005  # the body does yaw, stroke by stroke
    turns = {}
    for bias in (0.15, -0.15):
        metrics, _ = evaluate_planar_reference(TABLE1, settings, options=PLANAR_MODEL.replace(tail_bias_rad=bias))
        assert metrics.ok
        turns[bias] = metrics.turn_rate
        assert math.isfinite(metrics.turning_radius) and metrics.turning_radius > 0
    # The tail held to starboard (theta0 > 0: the tip to -Y) turns the body clockwise, and the mirror.
    assert turns[0.15] < 0 < turns[-0.15]
    assert abs(straight.turn_rate) < 0.02 * min(abs(turns[0.15]), abs(turns[-0.15]))


def test_planar_metrics_are_named_and_finite_for_a_good_episode():
    metrics, _ = evaluate_planar_reference(TABLE1, SHORT)
    assert metrics.ok
    extra = {name: getattr(metrics, name) for name in PLANAR_METRIC_NAMES}
    assert METRIC_NAMES[-len(PLANAR_METRIC_NAMES):] == PLANAR_METRIC_NAMES
    assert all(math.isfinite(value) for name, value in extra.items() if name != "turning_radius")
    assert extra["tail_tip_excursion_body_lengths"] == pytest.approx(extra["tail_tip_excursion"] / 0.26)
    # The 2-DOF models hold the heading: their planar columns are NaN, not a straight swim's zeros.
    two_dof = evaluate_physical_reference(TABLE1, SHORT, options=PHYSICAL)
    assert two_dof.ok and all(math.isnan(getattr(two_dof, name)) for name in PLANAR_METRIC_NAMES)


def test_planar_options_refuse_nonsense():
    for bad in (dict(tail_bias_rad=math.nan), dict(tail_bias_rad=1.0), dict(yaw_free="yes")):
        with pytest.raises(ValueError, match=next(iter(bad))):
            pl.PlanarOptions(**bad)


# -- the batch integrator ----------------------------------------------------------------------------

@pytest.mark.parametrize("options", [KINEMATIC, PHYSICAL], ids=["kinematic", "motor"])
def test_batch_with_the_yaw_held_is_the_physical_batch(options):
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.planar_batch import evaluate_planar_batch

    designs = [TABLE1, *_random_designs(5, 4)]
    physical = evaluate_batch(designs, SHORT, options=options)
    planar = evaluate_planar_batch(designs, SHORT, options=options, planar=AS_TWO_DOF)
    assert np.all(planar.status == 0) and np.all(physical.status == 0)
    for name in ("mean_speed", "mean_thrust", "eta_froude", "mean_electrical_power", "eta_electrical", "tail_amplitude"):
        np.testing.assert_allclose(planar[name], physical[name], rtol=1e-9, err_msg=name)
    assert np.all(planar["yaw_amplitude"] == 0.0) and np.all(np.isnan(physical["yaw_amplitude"]))


@pytest.mark.parametrize("options", [KINEMATIC, PHYSICAL], ids=["kinematic", "motor"])
def test_batch_agrees_with_the_reference(options):
    from ucika_sim.physics.batch import evaluate_batch

    designs = [TABLE1, *_random_designs(3, 1)]
    options = options.replace(body_yaw=True, tail_bias_rad=0.05)
    batch = evaluate_batch(designs, SHORT, options=options, steps_per_cycle=1024)  # the planar batch, by the options
    for k, design in enumerate(designs):
        reference, _ = evaluate_planar_reference(design, SHORT, options=options)
        assert batch.status[k] == 0
        assert batch["mean_speed"][k] == pytest.approx(reference.mean_speed, rel=1e-6)
        if options.motor:
            assert batch["mean_electrical_power"][k] == pytest.approx(reference.mean_electrical_power, rel=1e-6)
        assert batch["yaw_amplitude"][k] == pytest.approx(reference.yaw_amplitude, rel=1e-5)
        # The turn is a small difference of headings (0.01 rad over the window against a 0.03 rad
        # stroke): 3e-5 of it is 3e-7 rad of heading.
        assert batch["turn_rate"][k] == pytest.approx(reference.turn_rate, rel=3e-5)
