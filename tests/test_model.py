"""The canonical equations of MODEL.md, checked against independent derivations."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ucika_sim.physics import episode as ep
from ucika_sim.physics.batch import integrate_coefficients
from ucika_sim.physics.design import TABLE1
from ucika_sim.physics.model import (
    body_dynamics,
    fin_velocity,
    harmonic_tail,
    instant_forces,
    model_coefficients,
)

COEF = model_coefficients(TABLE1.as_array())
RHO = 998.0


def test_coefficients_match_table1():
    amplitude, omega, l2, lift_gain, added_mass, total_mass, kx, ky, inertia = COEF
    assert amplitude == pytest.approx(np.pi / 60)
    assert omega == pytest.approx(2 * np.pi * 1.502)
    assert added_mass == pytest.approx(np.pi * RHO * 0.26 * 0.07**2)  # 3.99 kg, as MODEL.md says
    assert added_mass == pytest.approx(3.99, abs=0.01)
    assert total_mass == pytest.approx(3.555)
    assert kx == pytest.approx(0.5 * RHO * np.pi * 0.084 * 0.05 / 2)
    assert ky == pytest.approx(0.5 * RHO * np.pi * 0.084 * 0.13 / 2)
    assert inertia == pytest.approx(0.479 * 0.14**2 / 3)


def test_harmonic_tail_derivatives():
    t = np.linspace(0.0, 2.0, 2001)
    theta, dtheta, ddtheta = harmonic_tail(t, 0.3, 5.0)
    assert np.allclose(theta, -0.3 * np.sin(5.0 * t))
    assert np.allclose(np.gradient(theta, t)[1:-1], dtheta[1:-1], atol=1e-4)
    assert np.allclose(np.gradient(dtheta, t)[1:-1], ddtheta[1:-1], atol=1e-3)


def random_instants(n=200, seed=3):
    rng = np.random.default_rng(seed)
    return (
        rng.normal(0.1, 0.1, n),
        rng.normal(0.0, 0.05, n),
        rng.uniform(-0.5, 0.5, n),
        rng.normal(0.0, 3.0, n),
        rng.normal(0.0, 30.0, n),
    )


def test_closed_form_solves_the_implicit_newton_equations():
    vx, vy, theta, dtheta, ddtheta = random_instants()
    _, _, l2, lift_gain, m_a, mass, kx, ky, _ = COEF
    ax, ay, lift, inertial, drag_x, drag_y = body_dynamics(vx, vy, theta, dtheta, ddtheta, l2, lift_gain, m_a, mass, kx, ky)
    # Independent solve: (M I + m_a n n^T) a = -G n - F_D with np.linalg.solve.
    v_t, v_n = fin_velocity(vx, vy, theta, dtheta, l2)
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    known = lift_gain * v_n * v_t - m_a * (l2 * ddtheta + dtheta * v_t)
    matrix = mass * np.eye(2) + m_a * normal[:, :, None] * normal[:, None, :]
    rhs = -known[:, None] * normal - np.stack([kx * vx * np.abs(vx), ky * vy * np.abs(vy)], axis=-1)
    expected = np.linalg.solve(matrix, rhs[..., None])[..., 0]
    assert np.allclose(ax, expected[:, 0], rtol=1e-12, atol=1e-12)
    assert np.allclose(ay, expected[:, 1], rtol=1e-12, atol=1e-12)
    # Eqs. 12-13 hold with eqs. 10-11 evaluated at that acceleration.
    assert np.allclose(mass * ax, (lift + inertial) * np.sin(theta) - drag_x, atol=1e-12)
    assert np.allclose(mass * ay, -(lift + inertial) * np.cos(theta) - drag_y, atol=1e-12)


def test_fin_force_is_normal_and_lift_matches_eq8():
    vx, vy, theta, dtheta, ddtheta = random_instants()
    forces = instant_forces(0.0, vx, vy, COEF, tail=(theta, dtheta, ddtheta))
    chordwise = forces.fin_force_x_n * np.cos(theta) + forces.fin_force_y_n * np.sin(theta)
    assert np.allclose(chordwise, 0.0, atol=1e-12)
    u, alpha = forces.fin_speed_mps, forces.angle_of_attack_rad
    expected_lift = 2 * np.pi * RHO * 0.26 * 0.07 * u**2 * np.sin(alpha) * np.cos(alpha)
    assert np.allclose(forces.lift_n, expected_lift, rtol=1e-10, atol=1e-14)


def test_drag_opposes_motion():
    vx, vy, theta, dtheta, ddtheta = random_instants()
    forces = instant_forces(0.0, vx, vy, COEF, tail=(theta, dtheta, ddtheta))
    assert np.all(forces.drag_x_n * vx >= 0)  # F_D enters eqs. 12-13 with a minus sign
    assert np.all(forces.drag_y_n * vy >= 0)


def reference_trajectory(coefficients, duration, times, initial_speed=0.05):
    def derivative(t, state):
        out = np.empty(ep.STATE_SIZE)
        ep.episode_derivative(t, state, coefficients, out)
        return out

    state0 = np.zeros(ep.STATE_SIZE)
    state0[ep.VX] = initial_speed
    return solve_ivp(derivative, (0, duration), state0, method="DOP853", rtol=1e-11, atol=1e-13, t_eval=times)


def test_inertial_force_is_added_mass_times_normal_acceleration():
    """FI = m_a d(v_n)/dt (eq. 9), checked by differentiating v_n along a trajectory."""
    times = np.linspace(0.0, 3.0, 30001)
    solution = reference_trajectory(COEF, 3.0, times)
    vx, vy = solution.y[ep.VX], solution.y[ep.VY]
    theta, dtheta, ddtheta = harmonic_tail(times, COEF[0], COEF[1])
    _, v_n = fin_velocity(vx, vy, theta, dtheta, COEF[2])
    forces = instant_forces(times, vx, vy, COEF)
    dvn_dt = np.gradient(v_n, times)
    assert np.allclose(forces.inertial_n[5:-5], COEF[4] * dvn_dt[5:-5], rtol=1e-4, atol=1e-5)


def test_still_tail_decays_monotonically_as_quadratic_drag_predicts():
    coefficients = COEF.copy()
    coefficients[0] = 0.0  # A = 0
    times = np.linspace(0.0, 30.0, 301)
    solution = reference_trajectory(coefficients, 30.0, times)
    vx = solution.y[ep.VX]
    assert np.all(np.diff(vx) < 0)
    assert np.all(vx > 0)
    assert np.allclose(solution.y[ep.Y], 0.0, atol=1e-15)
    mass, kx = COEF[5], COEF[6]
    exact = 0.05 / (1 + kx * 0.05 * times / mass)  # solution of M dv/dt = -kx v^2
    assert np.allclose(vx, exact, rtol=1e-9)


def test_mirrored_gait_gives_mirrored_y():
    mirrored = COEF.copy()
    mirrored[0] = -COEF[0]  # theta2 -> -theta2
    times = np.linspace(0.0, 20.0, 401)
    forward = reference_trajectory(COEF, 20.0, times)
    backward = reference_trajectory(mirrored, 20.0, times)
    assert np.max(np.abs(forward.y[ep.Y])) > 0.01
    assert np.allclose(backward.y[ep.Y], -forward.y[ep.Y], atol=1e-9)
    assert np.allclose(backward.y[ep.X], forward.y[ep.X], atol=1e-9)


def test_batch_kernel_handles_a_still_tail_exactly():
    coefficients = COEF.copy()
    coefficients[0] = 0.0
    settings = ep.EpisodeSettings()
    _, end, _, status = integrate_coefficients(coefficients[None, :], settings)
    mass, kx = COEF[5], COEF[6]
    assert status[0] == 0
    assert end[0, ep.VX] == pytest.approx(0.05 / (1 + kx * 0.05 * 30.0 / mass), rel=1e-9)
    assert end[0, ep.X] == pytest.approx(mass / kx * np.log(1 + kx * 0.05 * 30.0 / mass), rel=1e-9)


def test_instant_forces_vectorises_like_scalar_calls():
    times = np.array([0.1, 0.7, 1.3])
    vx = np.array([0.05, 0.1, 0.12])
    vy = np.array([0.0, 0.01, -0.02])
    batch = instant_forces(times, vx, vy, COEF)
    for k in range(3):
        single = instant_forces(times[k], vx[k], vy[k], COEF)
        for name in batch._fields:
            assert getattr(batch, name)[k] == pytest.approx(float(getattr(single, name)), rel=1e-14, abs=1e-300)
