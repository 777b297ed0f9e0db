"""The PSO core (ucika_optimiser.strategies.pso): settings, ask/tell, equations, walls, determinism."""

import dataclasses
import math

import numpy as np
import pytest

from swarm_helpers import NUMPY_AND_STANDARD_LIBRARY, drive, imported_libraries
from ucika_optimiser.strategies import pso, test_problems
from ucika_optimiser.strategies.pso import (
    BOUNDARY_MODES,
    INITIAL_VELOCITY_FRACTION,
    TOPOLOGIES,
    PSOSettings,
    ParticleSwarm,
    minimize,
    optimize,
)

LOWER = np.array([0.0, -1.0, 10.0, -5.0])
UPPER = np.array([1.0, 1.0, 20.0, 5.0])
RANGE = UPPER - LOWER


def push_out(x):
    """Maximised, drives every particle to the upper corner (and past it)."""
    return x.sum(axis=1) / RANGE.sum()


# ------------------------------------------------------------------ settings

def test_defaults_are_the_papers():
    s = PSOSettings()
    assert (s.n_particles, s.n_iterations) == (5, 40)
    assert (s.cognitive, s.social) == (1.49, 1.49)
    assert (s.inertia_start, s.inertia_end) == (0.9, 0.4)
    assert s.topology == 'gbest' and s.ring_radius == 1
    assert s.velocity_clamp == 0.2 and s.boundary == 'clip'
    assert s.seed == 0 and s.maximize is True


@pytest.mark.parametrize('field, bad', [
    ('n_particles', 0), ('n_particles', 2.5), ('n_particles', True), ('n_particles', '5'),
    ('n_iterations', 0), ('n_iterations', -3),
    ('ring_radius', 0),
    ('topology', 'star'), ('topology', None),
    ('inertia_start', -0.1), ('inertia_start', math.nan), ('inertia_end', math.inf),
    ('cognitive', -1.0), ('social', math.nan), ('social', '1.49'),
    ('velocity_clamp', 0.0), ('velocity_clamp', -0.2), ('velocity_clamp', math.inf),
    ('boundary', 'wrap'),
    ('seed', -1), ('seed', 1.0),
    ('maximize', 1), ('maximize', 'yes'),
    ('init_attempts', -1),
])
def test_invalid_settings_name_the_field_and_value(field, bad):
    with pytest.raises(ValueError) as info:
        PSOSettings(**{field: bad})
    assert f'PSOSettings.{field}' in str(info.value)
    assert repr(bad) in str(info.value)


def test_no_attraction_at_all_is_rejected():
    with pytest.raises(ValueError, match='cognitive'):
        PSOSettings(cognitive=0.0, social=0.0)


def test_settings_are_frozen_and_replace_revalidates():
    s = PSOSettings()
    with pytest.raises(AttributeError):
        s.seed = 3
    assert s.replace(seed=3).seed == 3 and s.seed == 0
    with pytest.raises(ValueError, match='n_particles'):
        s.replace(n_particles=0)


@pytest.mark.parametrize('lower, upper, message', [
    ([0.0, 0.0], [1.0], 'differ in shape'),
    ([[0.0, 0.0]], [[1.0, 1.0]], 'shape'),
    ([], [], 'shape'),
    ([0.0, 1.0], [1.0, 1.0], 'dimension 1'),
    ([0.0, 2.0], [1.0, 1.0], 'dimension 1'),
    ([0.0, -math.inf], [1.0, 1.0], 'dimension 1'),
    ([0.0, math.nan], [1.0, 1.0], 'dimension 1'),
    (['a', 0.0], [1.0, 1.0], 'numeric'),
])
def test_invalid_bounds_are_rejected(lower, upper, message):
    with pytest.raises(ValueError, match=message):
        ParticleSwarm(lower, upper, PSOSettings())


def test_settings_and_constraint_types_are_checked():
    with pytest.raises(TypeError, match='PSOSettings'):
        ParticleSwarm(LOWER, UPPER, {'n_particles': 5})
    with pytest.raises(TypeError, match='callable'):
        ParticleSwarm(LOWER, UPPER, PSOSettings(), constraint=3.0)


# ------------------------------------------------------------------ ask/tell

def test_ask_shape_copy_and_idempotence():
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings(n_particles=7))
    first = swarm.ask()
    assert first.shape == (7, 4) and first.dtype == float
    first[:] = 123.0  # the caller may scribble on its copy
    second, third = swarm.ask(), swarm.ask()
    assert np.array_equal(second, third)
    assert not np.any(second == 123.0)
    assert swarm.iteration == 0 and swarm.n_evaluations == 0


@pytest.mark.parametrize('bad, message', [
    (np.zeros(4), r'shape \(5,\)'),
    (np.zeros((5, 1)), r'got shape \(5, 1\)'),
    (np.zeros((1, 5)), r'got shape \(1, 5\)'),
    (3.0, r'got shape \(\)'),
    (['a', 'b', 'c', 'd', 'e'], 'numbers'),
])
def test_tell_rejects_wrong_input(bad, message):
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings())
    with pytest.raises(ValueError, match=message):
        swarm.tell(bad)
    assert swarm.iteration == 0  # nothing was consumed


def test_tell_after_done_and_ask_after_done_raise():
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings(n_iterations=3))
    drive(swarm, push_out)
    assert swarm.done and swarm.iteration == 3 and swarm.n_evaluations == 15
    with pytest.raises(RuntimeError, match='tell'):
        swarm.tell(np.zeros(5))
    with pytest.raises(RuntimeError, match='done'):
        swarm.ask()
    assert swarm.iteration == 3


def test_snapshot_describes_the_last_tell_with_copies():
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings())
    with pytest.raises(RuntimeError, match='tell'):
        swarm.snapshot()
    x = swarm.ask()
    values = push_out(x)
    swarm.tell(values)
    snap = swarm.snapshot()
    assert snap['iteration'] == 1 and snap['n_evaluations'] == 5
    assert np.array_equal(snap['positions'], x)
    assert np.array_equal(snap['values'], values)
    assert np.array_equal(snap['violations'], np.zeros(5))
    assert np.array_equal(snap['personal_best_positions'], x)  # first tell
    best = int(np.argmax(values))
    assert np.array_equal(snap['global_best_position'], x[best])
    assert snap['global_best_value'] == values[best]
    assert np.array_equal(snap['neighbourhood_best'], np.full(5, best))
    assert np.array_equal(snap['next_positions'], swarm.ask())
    assert snap['inertia'] == pytest.approx(0.9)
    assert isinstance(snap['global_best_value'], float)
    snap['positions'][:] = -1.0
    snap['global_best_position'][:] = -1.0
    again = swarm.snapshot()
    assert np.array_equal(again['positions'], x)
    assert np.array_equal(again['global_best_position'], x[best])


def test_the_function_is_called_once_per_iteration_with_the_whole_swarm():
    shapes = []

    def f(x):
        shapes.append(x.shape)
        return -np.sum(x ** 2, axis=1)

    result = optimize(f, LOWER, UPPER, PSOSettings(n_particles=6, n_iterations=9))
    assert shapes == [(6, 4)] * 9
    assert result.nfev == 54 and result.nit == 9 and len(result.history) == 9


def test_module_imports_only_numpy_and_the_standard_library():
    assert imported_libraries(pso) <= NUMPY_AND_STANDARD_LIBRARY


# ------------------------------------------------------------ the equations

def test_one_update_follows_the_equations_and_the_documented_draw_order():
    """Re-derive the first two moves with an independent generator (module docstring eqs.)."""
    s = PSOSettings(n_particles=6, n_iterations=5, seed=11, cognitive=1.3, social=1.7,
                    inertia_start=0.8, inertia_end=0.5, velocity_clamp=0.05)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    rng = np.random.Generator(np.random.PCG64(11))
    x = LOWER + rng.random((6, 4)) * RANGE
    vmax = 0.05 * RANGE
    v = (2.0 * rng.random((6, 4)) - 1.0) * vmax
    assert np.array_equal(swarm.ask(), x)
    assert np.array_equal(swarm.velocities, v)

    def target(p):  # maximised
        return -np.sum(((p - LOWER) / RANGE - 0.5) ** 2, axis=1)

    pbest, pbest_f = x.copy(), target(x)
    for w in s.inertia_weights()[:2]:
        swarm.tell(target(x))
        f = target(x)
        improved = f > pbest_f
        pbest[improved], pbest_f[improved] = x[improved], f[improved]
        g = pbest[np.argmax(pbest_f)]
        r1, r2 = rng.random((6, 4)), rng.random((6, 4))
        v = np.clip(w * v + 1.3 * r1 * (pbest - x) + 1.7 * r2 * (g - x), -vmax, vmax)
        x = x + v
        wall = (x < LOWER) | (x > UPPER)
        x, v = np.clip(x, LOWER, UPPER), np.where(wall, 0.0, v)
        np.testing.assert_allclose(swarm.ask(), x, rtol=0, atol=1e-15)
        np.testing.assert_allclose(swarm.velocities, v, rtol=0, atol=1e-15)


def lone_particle(boundary, clamp, inertia, seed=3):
    """One particle in [0, 1]: its personal and global best are itself, so v <- w v exactly."""
    s = PSOSettings(n_particles=1, n_iterations=10, boundary=boundary, velocity_clamp=clamp,
                    inertia_start=inertia, inertia_end=inertia, seed=seed)
    return ParticleSwarm([0.0], [1.0], s)


@pytest.mark.parametrize('seed', range(6))
def test_clip_puts_the_particle_on_the_wall_and_stops_that_component(seed):
    swarm = lone_particle('clip', None, 1000.0, seed)
    x0, v0 = swarm.ask()[0, 0], swarm.velocities[0, 0]
    swarm.tell([0.0])
    expected = min(max(x0 + 1000.0 * v0, 0.0), 1.0)
    assert swarm.ask()[0, 0] == expected and expected in (0.0, 1.0)
    assert swarm.velocities[0, 0] == 0.0


@pytest.mark.parametrize('seed', range(6))
def test_reflect_folds_back_inside_and_reverses_velocity_after_odd_reflections(seed):
    swarm = lone_particle('reflect', None, 1000.0, seed)
    x0, v0 = swarm.ask()[0, 0], swarm.velocities[0, 0]
    swarm.tell([0.0])
    free = x0 + 1000.0 * v0  # far outside [0, 1]: several reflections
    k = math.floor(free)
    expected = free - k if k % 2 == 0 else 1.0 - (free - k)
    assert swarm.ask()[0, 0] == pytest.approx(expected, abs=1e-12)
    assert swarm.velocities[0, 0] == pytest.approx((-1) ** (k % 2) * 1000.0 * v0)


def test_random_boundary_resamples_the_coordinate_and_stops_it():
    swarm = lone_particle('random', None, 1000.0)
    x0, v0 = swarm.ask()[0, 0], swarm.velocities[0, 0]
    swarm.tell([0.0])
    assert not 0.0 <= x0 + 1000.0 * v0 <= 1.0
    assert 0.0 <= swarm.ask()[0, 0] <= 1.0 and swarm.velocities[0, 0] == 0.0


def test_velocity_clamp_limits_the_lone_particle_step():
    swarm = lone_particle('clip', 0.01, 40.0)
    x0 = swarm.ask()[0, 0]
    swarm.tell([0.0])
    assert abs(swarm.ask()[0, 0] - x0) == pytest.approx(0.01, rel=1e-12)
    assert abs(swarm.velocities[0, 0]) == pytest.approx(0.01, rel=1e-12)


# ------------------------------------------------------------------ bounds

@pytest.mark.parametrize('boundary', BOUNDARY_MODES)
@pytest.mark.parametrize('topology', TOPOLOGIES)
@pytest.mark.parametrize('clamp', [0.2, 3.0, None])
@pytest.mark.parametrize('direction', [1.0, -1.0])
def test_positions_stay_inside_the_bounds_after_every_step(boundary, topology, clamp, direction):
    s = PSOSettings(n_particles=8, n_iterations=60, boundary=boundary, topology=topology,
                    velocity_clamp=clamp, cognitive=2.0, social=2.0, inertia_start=1.2,
                    inertia_end=1.0, seed=5)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    hits = 0
    for x in drive(swarm, lambda p: direction * push_out(p)):
        assert x.shape == (8, 4)
        assert np.all(x >= LOWER) and np.all(x <= UPPER)
        hits += np.count_nonzero((x == LOWER) | (x == UPPER))
    if boundary == 'clip':
        assert hits > 0  # the walls were really reached


@pytest.mark.parametrize('boundary', ['clip', 'reflect'])
@pytest.mark.parametrize('clamp', [0.05, 0.2])
def test_velocity_clamp_is_respected(boundary, clamp):
    s = PSOSettings(n_particles=10, n_iterations=50, boundary=boundary, velocity_clamp=clamp,
                    cognitive=2.0, social=2.0, seed=2)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    vmax = clamp * RANGE
    assert np.array_equal(swarm.max_velocity, vmax)
    assert np.all(np.abs(swarm.velocities) <= vmax)
    previous = swarm.ask()
    reached = 0.0
    while not swarm.done:
        x = swarm.ask()
        swarm.tell(push_out(x) + 0.1 * np.sin(7 * x[:, 0]))
        if swarm.done:
            break
        x = swarm.ask()
        assert np.all(np.abs(swarm.velocities) <= vmax * (1 + 1e-12))
        step = np.abs(x - previous)
        assert np.all(step <= vmax * (1 + 1e-12))
        reached = max(reached, float(np.max(step / vmax)))
        previous = x
    assert reached > 0.99  # the clamp was active, not just never approached


def test_initial_velocities_without_clamp_use_the_documented_fraction():
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings(n_particles=400, velocity_clamp=None))
    v = swarm.velocities
    assert swarm.max_velocity is None
    assert np.all(np.abs(v) <= INITIAL_VELOCITY_FRACTION * RANGE)
    assert np.all(np.abs(v).max(axis=0) > 0.95 * INITIAL_VELOCITY_FRACTION * RANGE)


def test_initial_positions_fill_the_box():
    x = ParticleSwarm(LOWER, UPPER, PSOSettings(n_particles=2000)).ask()
    u = (x - LOWER) / RANGE
    assert np.all((u >= 0) & (u < 1))
    np.testing.assert_allclose(u.mean(axis=0), 0.5, atol=0.03)


# ------------------------------------------------------------- determinism

@pytest.mark.parametrize('boundary', BOUNDARY_MODES)
@pytest.mark.parametrize('topology', TOPOLOGIES)
def test_same_seed_gives_bit_identical_runs(boundary, topology):
    def f(x):
        return np.sin(3 * x).sum(axis=1)

    s = PSOSettings(n_particles=6, n_iterations=25, boundary=boundary, topology=topology,
                    seed=42)
    a, b = ParticleSwarm(LOWER, UPPER, s), ParticleSwarm(LOWER, UPPER, s)
    xa, xb = drive(a, f), drive(b, f)
    assert all(np.array_equal(p, q) for p, q in zip(xa, xb))
    assert a.history == b.history
    assert np.array_equal(a.best_position, b.best_position)

    c = ParticleSwarm(LOWER, UPPER, s.replace(seed=43))
    xc = drive(c, f)
    assert not np.array_equal(xa[0], xc[0])
    assert not np.array_equal(xa[-1], xc[-1])


def test_replay_reproduces_a_killed_run_and_continues_identically():
    rng = np.random.default_rng(7)
    noise = rng.normal(size=(30, 5))  # values need not be a function of x

    def values(x, k):
        return -np.sum(x ** 2, axis=1) + 0.1 * noise[k]

    s = PSOSettings(n_iterations=30, seed=9, topology='lbest', boundary='random')
    original = ParticleSwarm(LOWER, UPPER, s)
    asked, told = [], []
    for k in range(12):
        asked.append(original.ask())
        told.append(values(asked[-1], k))
        original.tell(told[-1])

    resumed = ParticleSwarm.replay(LOWER, UPPER, s, told, positions_sequence=asked)
    assert resumed.iteration == 12 and resumed.history == original.history
    for k in range(12, 30):
        x = original.ask()
        assert np.array_equal(resumed.ask(), x)
        original.tell(values(x, k))
        resumed.tell(values(x, k))
    assert original.history == resumed.history
    assert np.array_equal(original.best_position, resumed.best_position)


def test_replay_detects_a_changed_configuration():
    s = PSOSettings(seed=1)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    asked, told = [], []
    for _ in range(3):
        asked.append(swarm.ask())
        told.append(push_out(asked[-1]))
        swarm.tell(told[-1])
    with pytest.raises(ValueError, match='iteration 0'):
        ParticleSwarm.replay(LOWER, UPPER, s.replace(seed=2), told, positions_sequence=asked)
    with pytest.raises(ValueError, match='no recorded positions for iteration 2'):
        ParticleSwarm.replay(LOWER, UPPER, s, told, positions_sequence=asked[:2])


# ---------------------------------------------------------------- topology

def rastrigin(x):
    return np.sum(x ** 2 - 10 * np.cos(2 * np.pi * x) + 10, axis=1)


def test_lbest_ring_neighbourhoods():
    s = PSOSettings(n_particles=7, n_iterations=5, topology='lbest', ring_radius=1, seed=4,
                    maximize=False)
    swarm = ParticleSwarm(-5.12 * np.ones(3), 5.12 * np.ones(3), s)
    for _ in range(4):
        swarm.tell(rastrigin(swarm.ask()))
        snap = swarm.snapshot()
        pbest = snap['personal_best_values']
        for i, j in enumerate(snap['neighbourhood_best']):
            ring = [(i - 1) % 7, i, (i + 1) % 7]
            assert j in ring
            assert pbest[j] == min(pbest[ring])
    wide = ParticleSwarm(-np.ones(2), np.ones(2),
                         s.replace(ring_radius=10, n_particles=4))  # covers the whole ring
    wide.tell(rastrigin(wide.ask()))
    snap = wide.snapshot()
    assert len(set(snap['neighbourhood_best'])) == 1
    assert snap['personal_best_values'][snap['neighbourhood_best'][0]] == min(
        snap['personal_best_values'])


def test_gbest_and_lbest_behave_differently():
    """lbest is slower but keeps its diversity; gbest collapses onto one point."""
    lower, upper = -5.12 * np.ones(10), 5.12 * np.ones(10)
    early, spread = {}, {}
    for topology in TOPOLOGIES:
        early[topology], spread[topology] = [], []
        for seed in range(6):
            s = PSOSettings(n_particles=20, n_iterations=200, topology=topology, seed=seed,
                            maximize=False)
            result = minimize(rastrigin, lower, upper, s)
            x = result.swarm.snapshot()['positions']
            spread[topology].append(np.mean(np.linalg.norm(x - x.mean(axis=0), axis=1)))
            early[topology].append(result.history[30])
    assert min(spread['lbest']) > 5 * max(spread['gbest'])
    assert np.mean(early['gbest']) < np.mean(early['lbest'])


# ----------------------------------------------------------------- inertia

def test_inertia_decreases_linearly_or_stays_constant():
    w = PSOSettings(n_iterations=40).inertia_weights()
    assert w.shape == (39,) and w[0] == 0.9 and w[-1] == pytest.approx(0.4)
    assert np.allclose(np.diff(w), -0.5 / 38)
    flat = PSOSettings(inertia_start=0.7, inertia_end=0.7).inertia_weights()
    assert np.all(flat == 0.7)
    assert PSOSettings(n_iterations=1).inertia_weights().shape == (0,)
    assert np.array_equal(PSOSettings(n_iterations=2).inertia_weights(), [0.9])


def test_the_swarm_applies_the_inertia_schedule():
    """A lone particle that improves every time is its own attractor: v <- w_k v exactly."""
    s = PSOSettings(n_particles=1, n_iterations=8, velocity_clamp=1e-3, seed=8)
    swarm = ParticleSwarm([-1e6], [1e6], s)
    inertia = []
    while not swarm.done:
        v = swarm.velocities[0, 0]
        x = swarm.ask()[0, 0]
        swarm.tell([float(swarm.iteration)])  # each position better than the last
        if not swarm.done:
            assert swarm.velocities[0, 0] == pytest.approx(swarm.snapshot()['inertia'] * v)
            assert swarm.ask()[0, 0] - x == pytest.approx(swarm.velocities[0, 0])
            inertia.append(swarm.snapshot()['inertia'])
    assert inertia == pytest.approx(list(s.inertia_weights()))


def test_constant_and_decreasing_inertia_give_different_runs():
    base = PSOSettings(n_particles=10, n_iterations=30, seed=3)
    a = ParticleSwarm(LOWER, UPPER, base)
    b = ParticleSwarm(LOWER, UPPER, base.replace(inertia_end=0.9))
    xa, xb = drive(a, waves), drive(b, waves)
    assert np.array_equal(xa[1], xb[1])  # the first update uses inertia_start in both
    assert not np.array_equal(xa[2], xb[2])
    assert not np.array_equal(xa[-1], xb[-1])


# ------------------------------------------------------- failed evaluations

@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('maximize', [True, False])
def test_non_finite_values_never_become_the_best(bad, maximize):
    """Values are bad wherever x0 > 0.5: the objective pushes the swarm right into that region."""
    sign = 1.0 if maximize else -1.0

    def f(x):
        out = sign * x[:, 0]
        return np.where(x[:, 0] > 0.5, bad, out)

    s = PSOSettings(n_particles=8, n_iterations=40, maximize=maximize, seed=6)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    failed = 0
    for x in drive(swarm, f):
        failed += np.count_nonzero(x[:, 0] > 0.5)
        assert math.isfinite(swarm.best_value)
        assert swarm.best_position[0] <= 0.5
        snap = swarm.snapshot()
        assert not np.any(np.isinf(snap['personal_best_values']))
        assert np.all(snap['personal_best_positions'][:, 0] <= 0.5)
        assert snap['global_best_position'][0] <= 0.5
    assert failed > 0
    assert all(math.isfinite(h) for h in swarm.history)
    assert abs(swarm.best_value) == pytest.approx(0.5, abs=0.05)  # on the edge of the bad region


def test_all_failed_evaluations_leave_no_best():
    result = optimize(lambda x: np.full(x.shape[0], np.nan), LOWER, UPPER,
                      PSOSettings(n_iterations=5))
    assert result.x is None and result.success is False
    assert result.fun == -math.inf
    assert result.history.tolist() == [-math.inf] * 5
    assert np.all(np.isnan(result.swarm.personal_best_values))
    assert 'no feasible' in result.message
    low = minimize(lambda x: np.full(x.shape[0], np.inf), LOWER, UPPER,
                   PSOSettings(n_iterations=5))
    assert low.x is None and low.fun == math.inf


def test_a_failed_evaluation_does_not_replace_a_personal_best():
    s = PSOSettings(n_particles=4, n_iterations=5, seed=1)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    x0 = swarm.ask()
    swarm.tell(np.arange(4.0))
    swarm.tell(np.full(4, np.nan))
    assert np.array_equal(swarm.personal_best_positions, x0)
    assert np.array_equal(swarm.personal_best_values, np.arange(4.0))
    assert swarm.best_value == 3.0 and np.array_equal(swarm.best_position, x0[3])


def test_a_particle_without_any_valid_evaluation_has_no_cognitive_pull():
    """Its personal best follows its current position until a valid value arrives."""
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings(n_particles=3, seed=2))
    x0 = swarm.ask()
    swarm.tell([np.nan, 1.0, np.nan])
    x1 = swarm.ask()
    swarm.tell([np.nan, 0.5, np.nan])
    pbest = swarm.personal_best_positions
    assert np.array_equal(pbest[[0, 2]], x1[[0, 2]])
    assert np.array_equal(pbest[1], x0[1])  # 0.5 < 1.0: the valid best is kept
    assert np.all(np.isnan(swarm.personal_best_values[[0, 2]]))
    x2 = swarm.ask()
    swarm.tell([-3.0, 0.0, np.nan])
    assert np.array_equal(swarm.personal_best_positions[0], x2[0])
    assert swarm.personal_best_values[0] == -3.0


# --------------------------------------------------------------- constraint

def span_over_chord(x):
    """Feasible when x0 > 2 x1 (like span > chord); violation = how far from it."""
    return np.maximum(0.0, 2.0 * x[:, 1] - x[:, 0])


def test_constraint_keeps_the_best_feasible():
    """Maximise x1 - x0 on [0, 1]^2 subject to x0 >= 2 x1: optimum (0, 0), value 0.

    The objective pulls the swarm into the infeasible corner (x0 = 0, x1 = 1).
    """
    lower, upper = np.zeros(2), np.ones(2)
    s = PSOSettings(n_particles=10, n_iterations=60, seed=12)
    swarm = ParticleSwarm(lower, upper, s, constraint=span_over_chord)
    assert np.all(span_over_chord(swarm.ask()) == 0)  # initial swarm re-sampled feasible
    infeasible_seen = 0
    for x in drive(swarm, lambda p: p[:, 1] - p[:, 0]):
        infeasible_seen += np.count_nonzero(span_over_chord(x) > 0)
        best = swarm.snapshot()['global_best_position']
        assert span_over_chord(best[None, :])[0] == 0
        assert swarm.best_value <= 0.0
    assert infeasible_seen > 0  # the constraint really was challenged
    assert span_over_chord(swarm.best_position[None, :])[0] == 0
    assert swarm.best_value > -0.05
    np.testing.assert_allclose(swarm.best_position, [0.0, 0.0], atol=0.05)
    snap = swarm.snapshot()
    assert np.array_equal(snap['violations'], span_over_chord(snap['positions']))


def test_infeasible_points_rank_by_violation_and_never_beat_feasible_ones():
    s = PSOSettings(n_particles=3, n_iterations=4, seed=0)
    swarm = ParticleSwarm(np.zeros(2), np.ones(2), s,
                          constraint=lambda x: np.array([0.5, 0.2, 0.0]))
    swarm.tell([100.0, np.nan, -100.0])  # huge value infeasible; NaN infeasible; feasible
    snap = swarm.snapshot()
    assert snap['global_best_value'] == -100.0  # the only feasible one
    assert np.array_equal(snap['neighbourhood_best'], [2, 2, 2])
    assert np.array_equal(snap['personal_best_violations'], [0.5, 0.2, 0.0])


def test_among_infeasible_points_the_least_violating_leads():
    swarm = ParticleSwarm(np.zeros(2), np.ones(2), PSOSettings(n_particles=3, seed=0),
                          constraint=lambda x: np.array([0.5, 0.2, 0.9]))
    swarm.tell([100.0, np.nan, 1.0])
    assert swarm.best_position is None and swarm.best_value == -math.inf
    assert np.array_equal(swarm.snapshot()['neighbourhood_best'], [1, 1, 1])


def test_nan_violation_is_infeasible_and_negative_violation_is_feasible():
    s = PSOSettings(n_particles=4, seed=0, init_attempts=0)
    swarm = ParticleSwarm(np.zeros(2), np.ones(2), s,
                          constraint=lambda x: np.array([np.nan, -1.0, 0.5, 0.0]))
    swarm.tell([100.0, 5.0, 9.0, 1.0])
    assert swarm.best_value == 5.0  # NaN violation: infeasible; -1: feasible (g(x) <= 0)
    assert np.array_equal(swarm.snapshot()['violations'], [np.inf, 0.0, 0.5, 0.0])


def test_unsatisfiable_constraint_keeps_the_least_violating_initial_samples():
    calls = []

    def impossible(x):
        calls.append(len(x))
        return 1.0 + np.abs(x[:, 0])

    s = PSOSettings(n_particles=4, n_iterations=3, init_attempts=7)
    swarm = ParticleSwarm(-np.ones(2), np.ones(2), s, constraint=impossible)
    assert len(calls) == 8  # the first draw and 7 re-sample attempts
    x = swarm.ask()
    assert np.all(np.abs(x[:, 0]) < 0.5)  # the least violating of 8 draws, for 4 particles
    result_swarm = ParticleSwarm(-np.ones(2), np.ones(2), s, constraint=impossible)
    drive(result_swarm, lambda p: p[:, 1])
    assert result_swarm.best_position is None


def test_constraint_output_is_validated():
    with pytest.raises(ValueError, match=r'constraint must return shape \(5,\)'):
        ParticleSwarm(LOWER, UPPER, PSOSettings(),
                      constraint=lambda x: np.zeros(len(x) + 1))


# ------------------------------------------------------- maximise/minimise

def waves(x):
    """Sum of sin(2 pi u), u the scaled coordinates: maximum 4 at u = 1/4, minimum -4 at 3/4."""
    return np.sum(np.sin(2 * np.pi * (x - LOWER) / RANGE), axis=1)


def test_maximise_and_minimise_go_opposite_ways():
    s = PSOSettings(n_particles=10, n_iterations=60, seed=4)
    low = minimize(waves, LOWER, UPPER, s)  # overrides maximize=True
    high = optimize(waves, LOWER, UPPER, s)
    assert low.swarm.settings.maximize is False and high.swarm.settings.maximize is True
    assert low.fun < -3.99 and high.fun > 3.99
    np.testing.assert_allclose((low.x - LOWER) / RANGE, 0.75, atol=0.02)
    np.testing.assert_allclose((high.x - LOWER) / RANGE, 0.25, atol=0.02)
    assert np.all(np.diff(low.history) <= 0) and np.all(np.diff(high.history) >= 0)
    assert optimize(waves, LOWER, UPPER, s.replace(maximize=False)).fun == low.fun


def test_convergence_on_a_quadratic_with_the_papers_budget():
    """5 particles x 40 iterations, 7 dimensions, default settings (maximising).

    The median run lands within 5 % of each range of the optimum, and at least
    8 of 10 runs beat a random search given the same 200 evaluations. (Not all:
    five gbest particles occasionally converge prematurely, the weakness the
    paper mentions for gbest.)
    """
    lower = np.zeros(7)
    upper = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    optimum = lower + 0.3 * (upper - lower)

    def objective(x):
        return -np.sum(((x - optimum) / (upper - lower)) ** 2, axis=1)

    errors, wins = [], 0
    for seed in range(10):
        result = optimize(objective, lower, upper, PSOSettings(seed=seed))
        assert result.nfev == 200
        errors.append(np.max(np.abs(result.x - optimum) / (upper - lower)))
        rng = np.random.default_rng(seed)
        random_best = objective(lower + rng.random((200, 7)) * (upper - lower)).max()
        wins += result.fun > random_best
    assert wins >= 8
    assert np.median(errors) < 0.05


# ------------------------------------------------------- initial positions

def test_initial_positions_start_the_first_particles_and_leave_the_others_as_they_were():
    s = PSOSettings(n_particles=6, seed=21)
    given = np.array([[0.5, 0.0, 15.0, 0.0], [0.1, 0.9, 11.0, -4.0]])
    seeded = ParticleSwarm(LOWER, UPPER, s, initial_positions=given)
    plain = ParticleSwarm(LOWER, UPPER, s)
    assert np.array_equal(seeded.ask()[:2], given)
    assert np.array_equal(seeded.ask()[2:], plain.ask()[2:])  # same random draws
    assert np.array_equal(seeded.velocities, plain.velocities)
    assert not np.array_equal(seeded.ask()[:2], plain.ask()[:2])


def test_an_initial_position_at_the_optimum_is_the_best_after_the_first_tell():
    optimum = LOWER + 0.3 * RANGE

    def distance(x):
        return np.sum(((x - optimum) / RANGE) ** 2, axis=1)

    s = PSOSettings(n_particles=5, n_iterations=3, direction='minimise', seed=2)
    swarm = ParticleSwarm(LOWER, UPPER, s, initial_positions=optimum[None, :])
    swarm.tell(distance(swarm.ask()))
    assert swarm.best_value == 0.0 and np.array_equal(swarm.best_position, optimum)


def test_initial_positions_are_clipped_onto_the_bounds_and_validated():
    s = PSOSettings(n_particles=3)
    swarm = ParticleSwarm(LOWER, UPPER, s, initial_positions=[[-1.0, 5.0, 15.0, 0.0]])
    assert np.array_equal(swarm.ask()[0], [0.0, 1.0, 15.0, 0.0])
    for bad, message in [(np.zeros((4, 4)), r'k <= 3'), (np.zeros((2, 3)), r'\(k, 4\)'),
                         (np.zeros(4), r'\(k, 4\)'), ([[0.0, np.nan, 15.0, 0.0]], 'not finite'),
                         ([['a'] * 4], 'numeric')]:
        with pytest.raises(ValueError, match=message):
            ParticleSwarm(LOWER, UPPER, s, initial_positions=bad)


def test_given_infeasible_positions_are_kept_and_random_ones_resampled():
    lower, upper = np.zeros(2), np.ones(2)
    s = PSOSettings(n_particles=8, seed=3)
    infeasible = np.array([[0.1, 0.9]])  # x0 < 2 x1
    swarm = ParticleSwarm(lower, upper, s, constraint=span_over_chord,
                          initial_positions=infeasible)
    x = swarm.ask()
    assert np.array_equal(x[0], infeasible[0]) and span_over_chord(x[:1])[0] > 0
    assert np.all(span_over_chord(x[1:]) == 0)


# ---------------------------------------------------------------- direction

def test_direction_and_maximize_are_two_spellings_of_one_setting():
    assert PSOSettings().direction == 'maximise' and PSOSettings().maximize is True
    low = PSOSettings(direction='minimise')
    assert low.maximize is False
    assert PSOSettings(maximize=False).direction == 'minimise'
    assert PSOSettings(direction='maximise', maximize=True).maximize is True
    assert low.replace(maximize=True).direction == 'maximise'
    assert PSOSettings().replace(direction='minimise').maximize is False
    assert PSOSettings(**dataclasses.asdict(low)) == low  # stored settings load again
    with pytest.raises(ValueError, match='PSOSettings.direction'):
        PSOSettings(direction='minimise', maximize=True)
    with pytest.raises(ValueError, match='PSOSettings.direction'):
        PSOSettings(direction='minimize')  # the spelling is British, like the docs


def test_minimise_reports_values_in_the_callers_sense():
    s = PSOSettings(n_particles=10, n_iterations=60, seed=4, direction='minimise')
    low = optimize(waves, LOWER, UPPER, s)
    assert low.fun < -3.99 and low.fun == min(low.history)
    assert np.all(np.diff(low.history) <= 0)
    assert low.fun == minimize(waves, LOWER, UPPER, s.replace(direction='maximise')).fun


# ----------------------------------------------------------------- budgets

def test_stagnation_stops_a_flat_run_after_the_given_number_of_tells():
    s = PSOSettings(n_particles=4, n_iterations=100, stagnation_iterations=5, seed=1)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    drive(swarm, lambda x: np.ones(len(x)))
    # the first tell is an improvement (from nothing); five flat ones follow
    assert swarm.iteration == 6 and swarm.done and swarm.stop_reason == 'stagnation'
    assert swarm.snapshot()['stop_reason'] == 'stagnation'
    assert swarm.snapshot()['next_positions'] is None
    with pytest.raises(RuntimeError, match='stagnation'):
        swarm.ask()


def test_stagnation_tolerance_decides_what_counts_as_progress():
    def creeping(step):
        counter = iter(range(10 ** 6))

        def f(x):
            return np.full(len(x), step * next(counter))  # best improves by step per tell
        return f

    s = PSOSettings(n_particles=3, n_iterations=50, stagnation_iterations=3,
                    stagnation_tolerance=1e-3)
    small = ParticleSwarm(LOWER, UPPER, s)
    drive(small, creeping(1e-4))
    assert small.stop_reason == 'stagnation' and small.iteration == 4
    large = ParticleSwarm(LOWER, UPPER, s)
    drive(large, creeping(1e-2))
    assert large.stop_reason == 'max_iterations' and large.iteration == 50


def test_stagnation_is_off_by_default_and_settings_are_validated():
    swarm = ParticleSwarm(LOWER, UPPER, PSOSettings(n_iterations=30))
    drive(swarm, lambda x: np.zeros(len(x)))
    assert swarm.iteration == 30 and swarm.stop_reason == 'max_iterations'
    for field, bad in [('stagnation_iterations', 0), ('stagnation_iterations', 2.0),
                       ('stagnation_tolerance', -1e-9), ('stagnation_tolerance', math.nan),
                       ('max_evaluations', 0), ('max_evaluations', 10.0)]:
        with pytest.raises(ValueError, match=f'PSOSettings.{field}'):
            PSOSettings(**{field: bad})


def test_max_evaluations_cuts_the_last_iteration_short():
    s = PSOSettings(n_particles=5, n_iterations=1000, max_evaluations=23, seed=5)
    assert s.planned_iterations == 5 and s.inertia_weights().shape == (4,)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    sizes = [len(x) for x in drive(swarm, push_out)]
    assert sizes == [5, 5, 5, 5, 3]
    assert swarm.n_evaluations == 23 and swarm.stop_reason == 'max_evaluations'
    snap = swarm.snapshot()
    assert snap['positions'].shape == (3, 4) and snap['values'].shape == (3,)
    with pytest.raises(ValueError, match=r'shape \(3,\)'):
        ParticleSwarm.replay(LOWER, UPPER, s, [push_out(x) for x in drive(
            ParticleSwarm(LOWER, UPPER, s), push_out, steps=4)] + [np.zeros(5)])


def test_particles_not_asked_keep_their_personal_best():
    s = PSOSettings(n_particles=5, n_iterations=10, max_evaluations=8, seed=6)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    swarm.tell(np.zeros(5))
    before = swarm.personal_best_positions
    x = swarm.ask()
    assert x.shape == (3, 4)
    swarm.tell(np.ones(3))  # better for the three asked
    after = swarm.personal_best_positions
    assert np.array_equal(after[:3], x) and np.array_equal(after[3:], before[3:])
    assert np.array_equal(swarm.personal_best_values, [1, 1, 1, 0, 0])


def test_extending_early_or_late_gives_the_same_run():
    s = PSOSettings(n_particles=6, n_iterations=10, seed=7, topology='lbest', boundary='reflect')
    plain = ParticleSwarm(LOWER, UPPER, s)
    short = drive(plain, waves)
    late = ParticleSwarm(LOWER, UPPER, s)
    first = drive(late, waves)
    assert late.done and late.stop_reason == 'max_iterations'
    late.extend(iterations=5)
    assert not late.done and late.max_iterations == 15
    second = drive(late, waves)
    early = ParticleSwarm(LOWER, UPPER, s)
    head = drive(early, waves, steps=3)
    early.extend(5)
    tail = drive(early, waves)
    assert len(first) == 10 and len(second) == 5 and len(head) + len(tail) == 15
    assert all(np.array_equal(a, b) for a, b in zip(short, first))
    assert all(np.array_equal(a, b) for a, b in zip(first + second, head + tail))
    assert late.history == early.history and early.stop_reason == 'max_iterations'


def test_updates_beyond_the_plan_use_the_final_inertia():
    s = PSOSettings(n_particles=1, n_iterations=4, velocity_clamp=1e-3, seed=8)
    swarm = ParticleSwarm([-1e6], [1e6], s)
    inertia = []
    while swarm.iteration < 8:
        v = swarm.velocities[0, 0]
        if swarm.done:
            swarm.extend(iterations=2)  # makes the move the finished swarm skipped
        else:
            swarm.tell([float(swarm.iteration)])  # always an improvement: v <- w v
        if not swarm.done:
            inertia.append(swarm.snapshot()['inertia'])
            assert swarm.velocities[0, 0] == pytest.approx(inertia[-1] * v)
    assert inertia[:3] == pytest.approx(list(s.inertia_weights()))
    assert inertia[3:] == [s.inertia_end] * 4  # including the moves made by extend()
    assert [e['iteration'] for e in swarm.extensions] == [4, 6]


def test_extend_clears_a_stagnation_stop_and_checks_its_arguments():
    s = PSOSettings(n_particles=3, n_iterations=50, stagnation_iterations=2)
    swarm = ParticleSwarm(LOWER, UPPER, s)
    drive(swarm, lambda x: np.zeros(len(x)))
    assert swarm.stop_reason == 'stagnation' and swarm.iteration == 3
    swarm.extend(iterations=1)
    assert not swarm.done and swarm.stagnant_iterations == 0
    drive(swarm, lambda x: np.zeros(len(x)))
    assert swarm.stop_reason == 'stagnation' and swarm.iteration == 5
    with pytest.raises(ValueError, match='no evaluation cap'):
        swarm.extend(evaluations=5)
    with pytest.raises(ValueError, match='iterations and/or evaluations'):
        swarm.extend()
    with pytest.raises(ValueError, match='>= 0'):
        swarm.extend(iterations=-1)
    capped = ParticleSwarm(LOWER, UPPER, PSOSettings(n_particles=5, max_evaluations=10))
    drive(capped, push_out)
    with pytest.raises(ValueError, match='leaves the swarm done'):
        capped.extend(iterations=3)  # the evaluation cap is the one reached
    capped.extend(evaluations=7)
    assert [len(x) for x in drive(capped, push_out)] == [5, 2]
    assert capped.n_evaluations == 17


def test_replay_re_applies_extensions_and_initial_positions():
    s = PSOSettings(n_particles=5, n_iterations=6, max_evaluations=32, seed=13,
                    stagnation_iterations=30, boundary='random')
    given = LOWER + 0.5 * RANGE
    swarm = ParticleSwarm(LOWER, UPPER, s, initial_positions=given[None, :])
    asked, told = [], []
    for extension in [None, {'iterations': 2}, {'evaluations': 9}]:
        if extension:
            swarm.extend(**extension)
        for x in drive(swarm, waves):
            asked.append(x)
            told.append(waves(x))
    # 6 iterations, then 2 more of which the first hits the cap, then 9 evaluations
    assert [len(x) for x in asked] == [5] * 6 + [2] + [5]
    replayed = ParticleSwarm.replay(LOWER, UPPER, s, told, positions_sequence=asked,
                                    initial_positions=given[None, :],
                                    extensions=swarm.extensions)
    assert replayed.history == swarm.history and replayed.extensions == swarm.extensions
    assert replayed.n_evaluations == swarm.n_evaluations == 37
    assert replayed.stop_reason == swarm.stop_reason == 'max_iterations'
    with pytest.raises(ValueError, match='iteration 0'):
        ParticleSwarm.replay(LOWER, UPPER, s, told, positions_sequence=asked,
                             extensions=swarm.extensions)  # initial positions missing
    with pytest.raises(RuntimeError, match='done'):
        ParticleSwarm.replay(LOWER, UPPER, s, told, initial_positions=given[None, :])


# ------------------------------------------------- the loop on any problem

@pytest.mark.parametrize('name, target', [('rastrigin', 1e-6), ('rosenbrock', 1e-4)])
def test_the_generic_loop_minimises_standard_problems(name, target):
    """2-D Rastrigin and Rosenbrock: most seeds reach the global minimum 0."""
    problem = test_problems.get_problem(name, n_variables=2)
    s = PSOSettings(n_particles=20, n_iterations=300, direction='minimise')
    results = [optimize(problem, problem.lower, problem.upper, s.replace(seed=seed))
               for seed in range(5)]
    assert all(r.nfev == 6000 and r.stop_reason == 'max_iterations' for r in results)
    assert sorted(r.fun for r in results)[2] < target  # the median run
    assert all(r.fun >= 0.0 for r in results)


def test_the_generic_loop_stops_on_stagnation_and_on_the_callback():
    problem = test_problems.get_problem('sphere', n_variables=3)
    # A constant inertia: a linear schedule over a huge budget would keep the
    # swarm exploring (w near 0.9) long after it could have converged.
    s = PSOSettings(n_particles=10, n_iterations=10000, direction='minimise',
                    inertia_start=0.7298, inertia_end=0.7298,
                    stagnation_iterations=30, stagnation_tolerance=1e-12, seed=3)
    result = optimize(problem, problem.lower, problem.upper, s)
    assert result.stop_reason == 'stagnation' and result.nit < 1000
    assert result.fun < 1e-10 and 'stagnation' in result.message
    assert result.history[-31] - result.fun <= 1e-12  # no progress over the last 30
    assert result.history[-32] > result.history[-31]  # the last counted improvement
    stopped = optimize(problem, problem.lower, problem.upper, s,
                       callback=lambda swarm: swarm.best_value < 1.0)
    assert stopped.stop_reason == 'callback' and stopped.fun < 1.0
    assert stopped.history[-2] >= 1.0  # it stopped at the first tell below 1


def test_max_evaluations_caps_the_generic_loop():
    problem = test_problems.get_problem('rastrigin', n_variables=4)
    s = PSOSettings(n_particles=7, n_iterations=10 ** 6, max_evaluations=500, seed=1)
    calls = []

    def counted(x):
        calls.append(len(x))
        return problem(x)

    result = minimize(counted, problem.lower, problem.upper, s)
    assert sum(calls) == result.nfev == 500 and calls[-1] == 500 % 7
    assert result.stop_reason == 'max_evaluations' and result.nit == 72
