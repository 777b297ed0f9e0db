"""The multi-objective swarm (ucika_optimiser.strategies.mopso): archive, Deb's rules, directions,
determinism and replay, and its hypervolume against pymoo's NSGA-II."""

import statistics

import numpy as np
import pytest

from swarm_helpers import NUMPY_AND_STANDARD_LIBRARY, drive, imported_libraries
from ucika_optimiser.strategies import mopso, test_problems
from ucika_optimiser.strategies.front import crowding_distance, non_dominated
from ucika_optimiser.strategies.mopso import MOPSOSettings, MultiObjectiveSwarm
from ucika_optimiser.strategies.test_problems import get_problem

ZDT1 = get_problem('zdt1', n_variables=10)


def small(**changes):
    base = MOPSOSettings(n_particles=20, n_iterations=30, archive_size=15, seed=3)
    return base.replace(**changes)


def is_mutually_non_dominated(f):
    le = np.all(f[:, None, :] <= f[None, :, :], axis=2)
    lt = np.any(f[:, None, :] < f[None, :, :], axis=2)
    return not np.any(le & lt)


# ------------------------------------------------------------------ settings

@pytest.mark.parametrize('field, bad', [
    ('n_particles', 0), ('n_iterations', 1.5), ('archive_size', 0), ('seed', -1),
    ('directions', ('minimise',)), ('directions', ('minimise', 'minimize')),
    ('inertia', (0.5, 0.1)), ('cognitive', (1.0,)), ('social', (-1.0, 1.0)),
    ('velocity_clamp', 0.0), ('mutation', 'gaussian'), ('mutation_probability', 1.5),
    ('epsilon', -0.1), ('epsilon', (0.1, 0.1, 0.1)), ('constriction', 1),
    ('polynomial_period', 0), ('turbulence_at_leader', 'yes'), ('anchor_share', -0.1), ('anchor_share', 1.5), ('init_attempts', -1), ('backtracking', -1), ('backtracking', 1.5),
    ('anchor_refinement', -1), ('anchor_refinement', 2.5), ('refinement_step', 0.0), ('refinement_step', float('inf')), ('refinement_probability', 0.0), ('refinement_probability', 1.5),
])
def test_invalid_settings_name_the_field(field, bad):
    with pytest.raises(ValueError, match=f'MOPSOSettings.{field}'):
        MOPSOSettings(**{field: bad})


def test_module_imports_only_numpy_and_the_standard_library():
    assert imported_libraries(mopso) <= NUMPY_AND_STANDARD_LIBRARY


# ------------------------------------------------------------------ helpers

def test_non_dominated_keeps_the_first_of_duplicates_and_drops_non_finite_rows():
    f = np.array([[1.0, 2.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0], [0.5, np.nan], [3.0, 0.5]])
    assert non_dominated(f).tolist() == [True, True, False, False, False, True]


def test_crowding_distance_matches_a_hand_computation():
    f = np.array([[0.0, 1.0], [0.25, 0.5], [0.5, 0.4], [1.0, 0.0]])
    # interior: (0.5 - 0) / 1 + (1.0 - 0.4) / 1 and (1 - 0.25) / 1 + (0.5 - 0) / 1
    assert crowding_distance(f).tolist() == [np.inf, 0.5 + 0.6, 0.75 + 0.5, np.inf]
    assert np.all(crowding_distance(f[:2]) == np.inf)


# ------------------------------------------------------------------ ask/tell

def test_ask_tell_shapes_and_errors():
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small())
    x = swarm.ask()
    assert x.shape == (20, 10) and np.array_equal(x, swarm.ask())
    with pytest.raises(RuntimeError, match='tell'):
        swarm.snapshot()
    for bad in (np.zeros((20, 3)), np.zeros(20), np.zeros((19, 2))):
        with pytest.raises(ValueError, match=r'shape \(20, 2\)'):
            swarm.tell(bad)
    drive(swarm, ZDT1)
    assert swarm.done and swarm.n_evaluations == 600
    with pytest.raises(RuntimeError, match='done'):
        swarm.ask()
    snap = swarm.snapshot()
    assert snap['next_positions'] is None and snap['leaders'] is None
    assert np.array_equal(snap['archive_objectives'], ZDT1(snap['archive_positions']))


@pytest.mark.parametrize('mutation', mopso.MUTATIONS)
def test_positions_stay_in_the_box(mutation):
    s = small(mutation=mutation, constriction=mutation == 'polynomial',
              inertia=(0.9, 1.2), n_iterations=20)
    swarm = MultiObjectiveSwarm(-np.ones(4), np.ones(4), s)
    for x in drive(swarm, lambda p: np.column_stack([p.sum(1), -p.sum(1) + p[:, 0] ** 2])):
        assert np.all(x >= -1) and np.all(x <= 1)


def test_initial_positions_start_the_first_particles():
    given = np.full((2, 10), 0.5)
    seeded = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(), initial_positions=given)
    plain = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small())
    assert np.array_equal(seeded.ask()[:2], given)
    assert np.array_equal(seeded.ask()[2:], plain.ask()[2:])
    with pytest.raises(ValueError, match='k <= 20'):
        MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(), initial_positions=np.zeros((21, 10)))


def test_init_attempts_redraw_infeasible_initial_positions_but_keep_given_ones():
    def violation(x):  # feasible only where x0 < 0.1: nine in ten random positions break it
        return np.maximum(0.0, x[:, 0] - 0.1)

    given = np.full((1, 10), 0.9)
    plain = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(), constraint=violation,
                                initial_positions=given)
    redrawn = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(init_attempts=100),
                                  constraint=violation, initial_positions=given)
    x0, x1 = plain.ask(), redrawn.ask()
    assert np.count_nonzero(violation(x0) > 0) > 10  # OMOPSO's uniform start
    assert np.array_equal(x1[0], given[0]) and np.all(violation(x1[1:]) == 0)
    feasible = violation(x0) == 0
    assert np.array_equal(x1[feasible], x0[feasible])  # feasible draws are kept
    again = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(init_attempts=100),
                                constraint=violation, initial_positions=given)
    assert np.array_equal(again.ask(), x1)


# ------------------------------------------------------------------ archive

@pytest.mark.parametrize('epsilon', [None, 0.05])
def test_the_archive_is_bounded_non_dominated_and_keeps_its_extremes(epsilon):
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(archive_size=12, epsilon=epsilon))
    sizes = []
    for _ in drive(swarm, ZDT1):
        f = swarm.archive_objectives
        sizes.append(len(f))
        assert len(f) <= 12
        assert is_mutually_non_dominated(f)
        assert np.array_equal(f, ZDT1(swarm.archive_positions))
        assert np.sum(np.isinf(swarm.archive_crowding)) >= 2  # both ends of the front
    assert max(sizes) == 12  # the bound was reached, not just never approached
    if epsilon is not None:  # no member lies within epsilon of another in every objective
        f = swarm.archive_objectives
        close = np.all(np.abs(f[:, None, :] - f[None, :, :]) <= epsilon, axis=2)
        assert np.count_nonzero(close) == len(f)


@pytest.mark.parametrize('truncation', mopso.TRUNCATIONS)
def test_truncation_removes_one_of_the_closest_pair(truncation):
    """Three archive slots and four non-dominated points told at once: one of the
    two middle points goes (both rules see them as the most crowded)."""
    s = MOPSOSettings(n_particles=4, n_iterations=2, archive_size=3,
                      archive_truncation=truncation)
    swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s)
    swarm.tell([[0.0, 1.0], [0.45, 0.55], [0.5, 0.5], [1.0, 0.0]])
    kept = {tuple(f) for f in swarm.archive_objectives}
    assert kept in ({(0.0, 1.0), (0.5, 0.5), (1.0, 0.0)}, {(0.0, 1.0), (0.45, 0.55), (1.0, 0.0)})
    assert len(swarm.archive_objectives) == 3


def hypervolume_2d(f, reference):
    """Area dominated by mutually non-dominated points f (k, 2), minimised, up to reference."""
    f = f[np.argsort(f[:, 0])]
    right = np.append(f[1:, 0], reference[0])
    return float(np.sum((right - f[:, 0]) * (reference[1] - f[:, 1])))


def test_hypervolume_truncation_removes_the_least_contribution_one_at_a_time():
    """Forty jittered points of a convex front thinned to eight: each removal is the inner point
    whose loss costs the least hypervolume (brute force over the candidates), the ends stay,
    and the kept set dominates more than either spreading rule keeps."""
    rng = np.random.default_rng(5)
    f1 = np.sort(np.clip(np.linspace(0.0, 1.0, 40) + rng.uniform(-0.01, 0.01, 40), 0.0, 1.0))
    points = np.column_stack([f1, 1.0 - np.sqrt(f1)])
    reference = np.array([2.0, 2.0])
    alive = list(range(40))
    while len(alive) > 8:  # brute-force greedy: the removal that keeps the most area
        inner = alive[1:-1]
        best = max(inner, key=lambda i: hypervolume_2d(points[[j for j in alive if j != i]],
                                                       reference))
        alive.remove(best)
    kept = {}
    for truncation in mopso.TRUNCATIONS:
        s = MOPSOSettings(n_particles=40, n_iterations=2, archive_size=8,
                          archive_truncation=truncation)
        swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s)
        swarm.tell(points[rng.permutation(40)])  # the order told does not matter
        kept[truncation] = swarm.archive_objectives
    assert {tuple(p) for p in kept['hypervolume']} == {tuple(p) for p in points[alive]}
    area = {name: hypervolume_2d(f, reference) for name, f in kept.items()}
    assert area['hypervolume'] > max(area['nearest'], area['crowding'])
    one = MultiObjectiveSwarm(np.zeros(2), np.ones(2), MOPSOSettings(
        n_particles=40, n_iterations=2, archive_size=1))
    one.tell(points)
    assert len(one.archive_objectives) == 1


def test_nearest_neighbour_truncation_spreads_three_objectives_more_evenly():
    """Thin 400 random points of the unit-sphere octant to 20: the closest pair left
    by nearest-neighbour truncation is further apart than with crowding distance."""
    rng = np.random.default_rng(1)
    w = np.abs(rng.normal(size=(400, 3)))
    points = w / np.linalg.norm(w, axis=1, keepdims=True)
    closest = {}
    for truncation in mopso.TRUNCATIONS:
        s = MOPSOSettings(n_particles=400, n_iterations=2, archive_size=20,
                          directions=('minimise',) * 3, archive_truncation=truncation)
        swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s)
        swarm.tell(points)
        f = swarm.archive_objectives
        assert len(f) == 20
        assert all(np.isin(np.argmin(points, axis=0), [np.flatnonzero(
            np.all(points == row, axis=1))[0] for row in f]))  # the extremes stay
        gaps = np.linalg.norm(f[:, None] - f[None, :], axis=2) + np.eye(20) * 9
        closest[truncation] = gaps.min()
    assert closest['nearest'] > 1.5 * closest['crowding']


@pytest.mark.parametrize('factor', [0.0, -1.0])
def test_walls_stop_or_reverse_the_velocity(factor):
    s = small(mutation='none', wall_velocity_factor=factor, inertia=(1.0, 1.0))
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    hits = 0
    while not swarm.done:
        swarm.tell(ZDT1(swarm.ask()))
        if swarm.done:
            break
        x, v = swarm.ask(), swarm.velocities
        low, high = x == 0.0, x == 1.0
        hits += np.count_nonzero(low | high)
        if factor == 0.0:
            assert np.all(v[low | high] == 0.0)
        else:  # the velocity that carried it out now points back inside
            assert np.all(v[low] >= 0.0) and np.all(v[high] <= 0.0)
    assert hits > 0


def test_particles_restarted_at_their_leader_always_mutate_a_variable():
    s = small(mutation_probability=0.0, n_iterations=5)  # no variable drawn for mutation
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    for _ in range(3):
        swarm.tell(ZDT1(swarm.ask()))
        archive, x = swarm.archive_positions, swarm.ask()
        restarted = x[np.arange(len(x)) % 3 == 1]
        changed = np.count_nonzero(restarted[:, None, :] != archive[None, :, :], axis=2)
        assert np.all(changed.min(axis=1) == 1)  # a leader with exactly one variable moved
        others = x[np.arange(len(x)) % 3 != 1]
        assert np.all(np.count_nonzero(others[:, None, :] != archive[None, :, :],
                                       axis=2).min(axis=1) > 1)  # flown, not restarted


def test_anchors_follow_and_remember_the_best_in_their_objective():
    """The last 2 x 3 particles anchor f1, f2, f1, f2, f1, f2: their leader is the archive's
    best member in that objective, their personal best the best position they met in it
    (a position as good replaces it, as in OMOPSO)."""
    s = small(anchor_share=0.3)
    assert s.anchors == 3
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    objective = np.array([-1] * 14 + [0, 1] * 3)
    met = {}  # particle -> every (f, x) it evaluated
    for _ in range(10):
        x = swarm.ask()
        f = ZDT1(x)
        for i in range(20):
            met.setdefault(i, []).append((f[i], x[i]))
        swarm.tell(f)
        leaders, archive = swarm.snapshot()['leaders'], swarm.archive_objectives
        for i in range(14, 20):
            j = objective[i]
            assert leaders[i] == np.argmin(archive[:, j])
            # ties replace, as in OMOPSO: the last of the best
            best_f, best_x = min(reversed(met[i]), key=lambda pair: pair[0][j])
            assert np.array_equal(swarm.personal_best_positions[i], best_x)
    # the others keep OMOPSO's rules: some personal best is not the best of its first objective
    assert any(swarm.personal_best_objectives[i][0] > min(f[0] for f, _ in met[i]) for i in range(14))


def test_anchors_fly_without_turbulence():
    """Each anchor is told the best value of its objective, so it is its own leader and personal
    best: it moves by its inertia alone (0.9 of its random initial velocity, ucika_optimiser.strategies.pso's
    first weight), while every particle in a turbulence group moves too."""
    s = MOPSOSettings(n_particles=8, n_iterations=3, archive_size=10, anchor_share=0.25,
                      mutation_probability=1.0)
    swarm = MultiObjectiveSwarm(np.zeros(3), np.ones(3), s)
    x0, v0 = swarm.ask(), swarm.velocities
    f = np.array([[1.0, 5.0]] * 6 + [[0.0, 9.0], [9.0, 0.0]])  # particle 6 best in f1, 7 in f2
    swarm.tell(f)
    x1 = swarm.ask()
    leaders = swarm.snapshot()['leaders'][6:]
    assert np.array_equal(swarm.archive_positions[leaders], x0[6:])
    assert np.array_equal(x1[6:], np.clip(x0[6:] + 0.9 * v0[6:], 0.0, 1.0))
    assert np.all(np.any(x1[:6] != x0[:6], axis=1)[np.arange(6) % 3 != 2])


def test_anchors_start_with_random_velocities_the_others_at_rest():
    s = small(anchor_share=0.3)
    v0 = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s).velocities
    vmax = mopso.ANCHOR_VELOCITY_CLAMP * (ZDT1.upper - ZDT1.lower)
    assert np.all(v0[:14] == 0.0)
    assert np.all(np.abs(v0[14:]) <= vmax) and np.all(v0[14:] != 0.0)
    assert np.any(v0[14:] > 0.5 * vmax) and np.any(v0[14:] < -0.5 * vmax)
    # without anchors OMOPSO's swarm at rest, and its first draws unchanged
    plain = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small())
    assert np.all(plain.velocities == 0.0)


def test_anchors_refine_around_the_best_in_their_objective_at_the_end():
    """In the last ``anchor_refinement`` iterations an anchor does not fly: it is the archive's
    best in its objective with normal steps of ``refinement_step`` of the range on some variables
    (about ``refinement_probability`` of them, at least one), at rest; before, it flies."""
    s = small(anchor_share=0.3, n_iterations=12, anchor_refinement=4, refinement_step=0.02,
              refinement_probability=0.3)
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    objective = np.array([-1] * 14 + [0, 1] * 3)
    steps = []
    while not swarm.done:
        swarm.tell(ZDT1(swarm.ask()))
        if swarm.done:
            break
        x, state = swarm.ask(), swarm.snapshot()
        anchors = x[14:]
        best = swarm.archive_positions[np.argmin(swarm.archive_objectives, axis=0)[objective[14:]]]
        if swarm.iteration >= 12 - 4:  # positions for the last four evaluations
            changed = anchors != best
            assert np.all(changed.any(axis=1))
            steps.append((anchors - best)[changed])
            assert np.all(swarm.velocities[14:] == 0.0)
        else:
            assert np.any(swarm.velocities[14:] != 0.0)  # flying
    steps = np.concatenate(steps)
    assert len(steps) >= 4 * 6  # every anchor moved at least one variable each time
    assert 0.01 < np.std(steps) < 0.03  # the 0.02 of ZDT1's unit range, about
    assert len(steps) < 4 * 6 * 10 * 0.6  # about 0.3 of the ten variables, not all
    # without mutation there is no draw to pick variables: every one takes a step
    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s.replace(mutation='none'))
    for _ in range(12 - 4):
        swarm.tell(ZDT1(swarm.ask()))
    best = swarm.archive_positions[np.argmin(swarm.archive_objectives, axis=0)[objective[14:]]]
    assert np.all(swarm.ask()[14:] != best)


@pytest.mark.parametrize('changes', [{}, {'anchor_share': 0.5}])
def test_backtracking_halves_steps_that_break_a_known_constraint(changes):
    """A step from a feasible position (the particle's last, or the leader it restarts from)
    onto an infeasible one is halved until feasible, at most ``backtracking`` times: far fewer
    asked positions that follow a feasible one break the constraint (ZDT1's front has x2 = 0,
    where the constraint binds; a particle still on an infeasible random start has no feasible
    start to halve towards, so those are not counted)."""
    def violation(x):
        return np.maximum(0.0, 0.05 - x[:, 1])

    def broken(settings):
        swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, settings, constraint=violation)
        asked = drive(swarm, ZDT1)
        return sum(int(np.sum((violation(x) > 0) & (violation(previous) == 0)))
                   for previous, x in zip(asked, asked[1:])), asked

    plain, _ = broken(small(**changes))
    halved, asked = broken(small(backtracking=6, **changes))
    assert plain > 30 and halved < plain / 3
    # without halvings left the rule does nothing: backtracking=0 is the plain run
    assert broken(small(backtracking=0, **changes))[0] == plain
    assert all(np.all((x >= ZDT1.lower) & (x <= ZDT1.upper)) for x in asked)


def test_the_published_omopso_configuration():
    s = MOPSOSettings.omopso(seed=4)
    assert (s.n_particles, s.n_iterations, s.archive_size) == (100, 250, 100)
    assert s.archive_truncation == 'crowding' and s.wall_velocity_factor == -1.0
    assert s.turbulence_at_leader is False and s.mutation == 'omopso' and s.seed == 4
    assert (s.inertia, s.cognitive, s.social) == ((0.1, 0.5), (1.5, 2.0), (1.5, 2.0))
    default = MOPSOSettings()
    assert default.n_particles * default.n_iterations == 25000


def test_later_dominating_points_replace_archive_members():
    s = MOPSOSettings(n_particles=2, n_iterations=3, archive_size=5)
    swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s)
    swarm.tell([[1.0, 2.0], [2.0, 1.0]])
    swarm.tell([[0.5, 1.5], [2.0, 1.0]])  # the first dominates (1, 2); the second is a duplicate
    assert sorted(map(tuple, swarm.archive_objectives)) == [(0.5, 1.5), (2.0, 1.0)]


# --------------------------------------------------------- Deb's rules

def test_only_feasible_finite_points_enter_the_archive():
    def violation(x):  # infeasible where x0 > 0.5
        return np.maximum(0.0, x[:, 0] - 0.5)

    def objectives(x):
        f = ZDT1(x)
        f[x[:, 1] > 0.8] = np.nan  # failed evaluations
        return f

    swarm = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, small(), constraint=violation)
    infeasible = failed = 0
    for x in drive(swarm, objectives):
        infeasible += np.count_nonzero(violation(x) > 0)
        failed += np.count_nonzero((x[:, 1] > 0.8) & (violation(x) == 0))
        a = swarm.archive_positions
        assert np.all(a[:, 0] <= 0.5) and np.all(a[:, 1] <= 0.8)
        assert np.all(np.isfinite(swarm.archive_objectives))
    assert infeasible > 0 and failed > 0  # both rules were exercised
    pbest = swarm.personal_best_positions
    assert np.all(swarm.personal_best_violations == violation(pbest))


def test_personal_bests_follow_debs_rules():
    violations = iter([np.array([0.5, 0.2, 0.0, 0.0]), np.array([0.3, 0.0, 0.4, 0.0]),
                       np.array([0.0, 0.0, 0.0, 0.0])])
    s = MOPSOSettings(n_particles=4, n_iterations=4, archive_size=5)
    swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s, constraint=lambda x: next(violations))
    swarm.tell([[9.0, 9.0], [np.nan, np.nan], [1.0, 1.0], [np.nan, 1.0]])
    x1 = swarm.ask()
    swarm.tell([[9.0, 9.0], [5.0, 5.0], [0.0, 0.0], [np.nan, np.nan]])
    x2 = swarm.ask()
    # 0: lower violation (0.3 < 0.5) replaces; 1: feasible beats infeasible;
    # 2: infeasible never replaces feasible; 3: a failed point has no experience, follows
    assert np.array_equal(swarm.personal_best_violations, [0.3, 0.0, 0.0, 0.0])
    pbest = swarm.personal_best_positions
    assert np.array_equal(pbest[[0, 1, 3]], x1[[0, 1, 3]])
    assert np.array_equal(swarm.personal_best_objectives[2], [1.0, 1.0])
    assert np.all(np.isnan(swarm.personal_best_objectives[3]))
    swarm.tell([[1.0, 1.0], [6.0, 4.0], [2.0, 2.0], [3.0, 3.0]])
    # 1: mutually non-dominated, the new one replaces (OMOPSO); 2: dominated, kept;
    # 3: any valid evaluation beats a failed one
    pbest = swarm.personal_best_positions
    assert np.array_equal(pbest[[1, 3]], x2[[1, 3]])
    assert np.array_equal(swarm.personal_best_objectives[[1, 2, 3]],
                          [[6.0, 4.0], [1.0, 1.0], [3.0, 3.0]])
    assert sorted(map(tuple, swarm.archive_objectives)) == [(1.0, 1.0)]


def test_infeasible_only_swarm_has_an_empty_archive_and_follows_the_least_violating():
    s = MOPSOSettings(n_particles=3, n_iterations=3, archive_size=5)
    swarm = MultiObjectiveSwarm(np.zeros(2), np.ones(2), s,
                                constraint=lambda x: np.array([0.5, 0.1, 0.9]))
    swarm.tell(np.zeros((3, 2)))
    assert swarm.archive_objectives.shape == (0, 2)
    assert np.array_equal(swarm.snapshot()['leaders'], [-1, -1, -1])


# -------------------------------------------------------------- directions

def test_maximising_the_negated_objectives_gives_the_same_run():
    s = small()
    low = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    high = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s.replace(directions=('maximise',) * 2))
    mixed = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper,
                                s.replace(directions=('minimise', 'maximise')))
    xl = drive(low, ZDT1)
    xh = drive(high, lambda x: -ZDT1(x))
    xm = drive(mixed, lambda x: ZDT1(x) * [1.0, -1.0])
    assert all(np.array_equal(a, b) and np.array_equal(a, c) for a, b, c in zip(xl, xh, xm))
    assert np.array_equal(high.archive_objectives, -low.archive_objectives)
    assert np.array_equal(mixed.archive_objectives, low.archive_objectives * [1.0, -1.0])
    assert np.array_equal(high.archive_positions, low.archive_positions)
    # and the direction matters: maximising ZDT1 itself gives another front
    wrong = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s.replace(directions=('maximise',) * 2))
    drive(wrong, ZDT1)
    assert wrong.archive_objectives[:, 1].max() > 3.0 > low.archive_objectives[:, 1].max()


# ------------------------------------------------------ determinism, replay

@pytest.mark.parametrize('mutation', mopso.MUTATIONS)
def test_same_seed_gives_bit_identical_runs(mutation):
    s = small(mutation=mutation, turbulence_at_leader=mutation == 'polynomial')
    a = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    b = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s)
    xa, xb = drive(a, ZDT1), drive(b, ZDT1)
    assert all(np.array_equal(p, q) for p, q in zip(xa, xb))
    assert np.array_equal(a.archive_positions, b.archive_positions)
    c = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s.replace(seed=4))
    xc = drive(c, ZDT1)
    assert not np.array_equal(xa[0], xc[0]) and not np.array_equal(xa[-1], xc[-1])


@pytest.mark.parametrize('changes', [{}, {'anchor_share': 0.5, 'init_attempts': 50},
                                     {'anchor_share': 0.5, 'init_attempts': 50, 'backtracking': 3},
                                     {'anchor_share': 0.5, 'init_attempts': 50, 'backtracking': 3,
                                      'anchor_refinement': 3}])
def test_replay_reproduces_the_archive_and_continues_identically(changes):
    rng = np.random.default_rng(5)
    noise = 0.01 * rng.normal(size=(30, 20, 2))  # objectives need not be a function of x

    def objectives(x, k):
        return ZDT1(x) + noise[k]

    def violation(x):
        return np.maximum(0.0, x[:, 0] + x[:, 1] - 1.2)

    s = small(**changes)
    original = MultiObjectiveSwarm(ZDT1.lower, ZDT1.upper, s, constraint=violation)
    asked, told = [], []
    for k in range(12):
        asked.append(original.ask())
        told.append(objectives(asked[-1], k))
        original.tell(told[-1])
    resumed = MultiObjectiveSwarm.replay(ZDT1.lower, ZDT1.upper, s, told, constraint=violation,
                                         positions_sequence=asked)
    assert np.array_equal(resumed.archive_positions, original.archive_positions)
    assert np.array_equal(resumed.archive_objectives, original.archive_objectives)
    assert np.array_equal(resumed.velocities, original.velocities)
    for k in range(12, 30):
        x = original.ask()
        assert np.array_equal(resumed.ask(), x)
        original.tell(objectives(x, k))
        resumed.tell(objectives(x, k))
    assert np.array_equal(resumed.archive_objectives, original.archive_objectives)
    with pytest.raises(ValueError, match='iteration 0'):
        MultiObjectiveSwarm.replay(ZDT1.lower, ZDT1.upper, s.replace(seed=9), told,
                                   constraint=violation, positions_sequence=asked)


# ------------------------------------------------- against NSGA-II (pymoo)

def test_test_problems_match_pymoo():
    problems = pytest.importorskip('pymoo.problems')
    rng = np.random.default_rng(0)
    for name in ('zdt1', 'zdt2', 'zdt3'):
        x = rng.random((40, 30))
        np.testing.assert_allclose(get_problem(name)(x), problems.get_problem(name).evaluate(x),
                                   rtol=1e-12, atol=1e-12)
        front = problems.get_problem(name).pareto_front()
        np.testing.assert_allclose(get_problem(name).ideal, front.min(axis=0), atol=1e-6)
        np.testing.assert_allclose(get_problem(name).nadir, front.max(axis=0), atol=1e-6)
    x = rng.random((40, 12))
    np.testing.assert_allclose(test_problems.dtlz2(x),
                               problems.get_problem('dtlz2', n_var=12, n_obj=3).evaluate(x),
                               rtol=1e-12, atol=1e-12)


def hypervolume(objectives, problem):
    from pymoo.indicators.hv import HV
    return float(HV(ref_point=np.full(problem.n_objectives, 1.1))(problem.normalise(objectives)))


def test_the_hypervolume_setup_gives_the_analytic_value():
    """ZDT1's front dominates 1.1^2 - (1 - 2/3) of the reference box."""
    pytest.importorskip('pymoo')
    zdt1 = get_problem('zdt1')
    assert hypervolume(test_problems.zdt1_front(5000), zdt1) == pytest.approx(1.21 - 1 / 3,
                                                                              abs=1e-3)
    octant = 1.1 ** 3 - np.pi / 6  # DTLZ2: the unit-sphere octant cut from the box
    assert hypervolume(test_problems.dtlz2_front(5000), get_problem('dtlz2')) == pytest.approx(
        octant, abs=0.02)


BUDGET, SEEDS = 5000, range(5)
#: Measured ours / NSGA-II ratios of median hypervolume at this budget and these
#: seeds (benchmarks/bench_mopso.py --budget 5000 --seeds 5): zdt1 1.251,
#: zdt2 2.799, zdt3 1.156, dtlz2 1.008. Both algorithms are deterministic given
#: the seed, so these are exact, not a sample of a flaky outcome; the margin
#: leaves room for small changes of the algorithm or of pymoo.
MARGIN = 0.98
_ratios = {}


def hypervolume_ratio(name):
    """Median hypervolume ours / NSGA-II (pymoo defaults) at BUDGET evaluations over SEEDS."""
    if name in _ratios:
        return _ratios[name]
    pytest.importorskip('pymoo')
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize
    from pymoo.problems import get_problem as pymoo_problem
    problem = get_problem(name)
    target = (pymoo_problem('dtlz2', n_var=12, n_obj=3) if name == 'dtlz2'
              else pymoo_problem(name, n_var=30))
    settings = MOPSOSettings(directions=('minimise',) * problem.n_objectives)
    settings = settings.replace(n_iterations=BUDGET // settings.n_particles)
    ours, theirs = [], []
    for seed in SEEDS:
        swarm = MultiObjectiveSwarm(problem.lower, problem.upper, settings.replace(seed=seed))
        drive(swarm, problem)
        assert swarm.n_evaluations == BUDGET
        assert len(swarm.archive_objectives) <= 100
        ours.append(hypervolume(swarm.archive_objectives, problem))
        result = minimize(target, NSGA2(), ('n_eval', BUDGET), seed=seed, verbose=False)
        theirs.append(hypervolume(result.F, problem))
    _ratios[name] = statistics.median(ours) / statistics.median(theirs)
    return _ratios[name]


@pytest.mark.timeout(300)
@pytest.mark.parametrize('name', ['zdt1', 'zdt2', 'zdt3', 'dtlz2'])
def test_median_hypervolume_is_within_the_margin_of_nsga2s(name):
    """Same budget (5 000 evaluations), five seeds, NSGA-II with pymoo's defaults."""
    assert hypervolume_ratio(name) >= MARGIN


@pytest.mark.timeout(300)
@pytest.mark.parametrize('name', ['zdt1', 'zdt2', 'zdt3', 'dtlz2'])
def test_median_hypervolume_is_at_least_nsga2s(name):
    """The acceptance criterion itself (ratio >= 1) at the reduced budget."""
    assert hypervolume_ratio(name) >= 1.0
