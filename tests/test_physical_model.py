"""The physical model: losses, the motor-driven tail, its metrics and its integrators."""

import math

import numba
import numpy as np
import pytest
from design_helpers import EASY_TAIL, UNDRIVABLE_TAIL
from ucika_sim.physics import episode as ep
from ucika_sim.physics import physical_batch as pb
from ucika_sim.physics.batch import evaluate_batch
from ucika_sim.physics.hermite import _hermite
from ucika_sim.physics.design import TABLE1, Design, random_designs
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.metrics import EpisodeStatus, whole_cycle_window_start
from ucika_sim.physics.model import friction_tanh, lift_slope_per_rad, physical_coefficients
from ucika_sim.physics.model_options import (
    IDEAL_MOTOR,
    PAPER,
    PHYSICAL,
    STAND_IN_MOTOR,
    ModelOptions,
    MotorParameters,
    catalogue_gearbox_efficiency,
    nearest_gear_ratio,
)
from ucika_sim.physics.reference import evaluate_physical_reference


def whole_cycle_settings(design: Design, duration_s: float = 30.0) -> EpisodeSettings:
    """A steady window of whole tail cycles ending at the episode's end, as the paper model sees it."""
    cycles = math.floor(0.5 * duration_s * design.frequency_hz)
    return EpisodeSettings(duration_s=duration_s, steady_start_s=duration_s - cycles / design.frequency_hz)


SAMPLE_DESIGNS = [TABLE1] + [Design.from_array(row) for row in random_designs(4, np.random.default_rng(5))]


def test_the_paper_model_is_unchanged():
    # Values of the paper model for Table 1 before the physical model existed.
    paper = evaluate_batch([TABLE1]).episode(0)
    assert paper.mean_speed == 0.09785243431130297
    assert paper.eta_froude == 0.3457898972159257
    assert paper.eta_paper == 0.010055963187015396
    assert paper.eta_froude_no_regen == 0.15909903278151394
    explicit = evaluate_batch([TABLE1], options=PAPER, motor=STAND_IN_MOTOR.replace(resistance_ohm=5.0))
    assert np.array_equal(explicit.values, evaluate_batch([TABLE1]).values, equal_nan=True)
    assert math.isnan(paper.mean_electrical_power) and math.isnan(paper.cost_of_transport)


def test_with_every_option_off_the_general_equations_are_the_papers():
    # A body drag factor a hair above 1 sends the episode through the physical
    # model's code with the paper's physics: the two implementations agree.
    for design in SAMPLE_DESIGNS:
        settings = whole_cycle_settings(design)
        paper = evaluate_batch([design], settings).episode(0)
        general = evaluate_batch([design], settings, options=ModelOptions(body_drag_factor=1.0 + 1e-9)).episode(0)
        assert general.mean_speed == pytest.approx(paper.mean_speed, rel=1e-7)
        assert general.eta_froude == pytest.approx(paper.eta_froude, rel=1e-6)


def test_an_ideal_motor_reproduces_the_kinematic_tail():
    options = ModelOptions(tail_model="motor")
    for design in SAMPLE_DESIGNS:
        settings = whole_cycle_settings(design)
        kinematic = evaluate_batch([design], settings).episode(0)
        driven = evaluate_batch([design], settings, options=options, motor=IDEAL_MOTOR).episode(0)
        assert driven.status == "OK"
        assert driven.mean_speed == pytest.approx(kinematic.mean_speed, rel=1e-3)
        assert driven.tracking_error_ratio < 1e-3
        assert driven.tail_amplitude == pytest.approx(design.amplitude_rad, rel=1e-3)


@pytest.mark.parametrize("design", SAMPLE_DESIGNS[:3], ids=["table1", "random1", "random2"])
def test_the_electrical_energy_balance_closes(design):
    """Electrical energy in = copper + friction + gearbox losses + the tail's work on water and body + its kinetic energy."""
    coefficients = physical_coefficients(design.as_array(), PHYSICAL, STAND_IN_MOTOR)
    end = np.full(ep.PHYSICAL_STATE_SIZE, np.nan)
    status = pb.integrate_physical_one(
        coefficients, 10.0, 5.0, pb.launch_states(coefficients, ep.PHYSICAL_STATE_SIZE, 0.05)[0], 512, 100.0, np.empty(0), np.empty((0, ep.PHYSICAL_STATE_SIZE)),
        np.full(64, np.nan), np.empty(ep.PHYSICAL_STATE_SIZE), end, np.empty(pb.N_EXTRAS), pb.new_caches(1)[0],
    )
    assert status == 0
    kinetic = 0.5 * coefficients[21] * end[ep.P_DTHETA] ** 2  # the tail starts at rest
    losses = end[ep.P_COPPER] + end[ep.P_FRICTION] + end[ep.P_GEARBOX]
    assert end[ep.P_COPPER] > 0 and end[ep.P_FRICTION] > 0 and end[ep.P_GEARBOX] > 0
    balance = losses + end[ep.P_TAIL_WORK_OUT] + kinetic
    assert end[ep.P_ELECTRICAL] == pytest.approx(balance, rel=1e-6)
    # The joint's work is what the gearbox passes on.
    assert end[ep.P_JOINT_WORK] == pytest.approx(end[ep.P_TAIL_WORK_OUT] + kinetic, rel=1e-5)


def _batch_end_state(design, settings):
    """(status, end state, extras) of one design through the physical batch kernel at 128 steps per cycle."""
    c = physical_coefficients(design.as_array()[None, :], PHYSICAL, STAND_IN_MOTOR)
    window_start = whole_cycle_window_start(np.array([design.frequency_hz]), settings)
    end_state = np.full((1, ep.PHYSICAL_STATE_SIZE), np.nan)
    extras = np.full((1, pb.N_EXTRAS), np.nan)
    status = np.zeros(1, dtype=np.int64)
    n_cycles = int(settings.duration_s * design.frequency_hz) + 2
    pb.integrate_physical_batch(
        c, np.full(1, settings.duration_s), window_start, pb.launch_states(c, ep.PHYSICAL_STATE_SIZE, settings.initial_speed_mps),
        pb.physical_steps_per_cycle(c, STAND_IN_MOTOR, 128),
        100.0, np.full((1, n_cycles), np.nan), np.full((1, ep.PHYSICAL_STATE_SIZE), np.nan), end_state, extras, status, pb.new_caches(1),
    )
    return status[0], end_state[0], extras[0]


def test_a_physical_trajectory_is_sampled_across_the_located_switches():
    """Samples every 1 ms of a tail the motor cannot drive (the limits and the gearbox switch at
    every stroke) agree with those of an integration at four times the steps, and the last one is
    the batch's end state. A sample in a piece that ends at a switch is interpolated with the
    derivative on the piece's own side of it: with the other side's the rate is off by 3e-3 of
    its peak and the body's speed by 7e-5 of its, against 5e-6 here."""
    from ucika_sim.physics.batch import simulate_trajectory

    design = UNDRIVABLE_TAIL
    settings = EpisodeSettings(duration_s=6.0, steady_start_s=2.0)
    sampled = simulate_trajectory(design, settings, sample_period_s=0.001, options=PHYSICAL)
    finer = simulate_trajectory(design, settings, sample_period_s=0.001, options=PHYSICAL, steps_per_cycle=512)
    assert sampled.status == finer.status == EpisodeStatus.OK
    for column in (ep.P_THETA, ep.P_DTHETA, ep.P_VX, ep.P_ELECTRICAL):
        peak = np.max(np.abs(finer.states[:, column]))
        assert np.max(np.abs(sampled.states[:, column] - finer.states[:, column])) < 2e-5 * peak, ep.PHYSICAL_STATE_NAMES[column]

    status, end_state, extras = _batch_end_state(design, settings)
    assert status == 0 and extras[1] > 100  # mode changes located
    assert sampled.states[-1] == pytest.approx(end_state, rel=1e-12, abs=1e-15)


def test_the_end_state_is_the_episodes_end_when_a_switch_follows_it_within_the_last_step():
    """A design (the 56th of the benchmark's 64) whose motor switches after the episode's end but
    within what was its last step: that step located the switch and ended its last piece there,
    so the end state was the switch's, 4.4e-4 m further (9.8e-5 relative in mean speed against
    the DOP853 reference). The last step now ends with the episode."""
    from ucika_sim.physics.batch import simulate_trajectory

    design = Design(
        amplitude_rad=0.49910265865612613, frequency_hz=3.1177338978967355,
        body_vertical_semi_axis_m=0.056929864311685424, body_horizontal_semi_axis_m=0.07641649639279874,
        peduncle_length_m=0.0350389762179255, fin_span_m=0.3034442066886536,
        fin_half_chord_m=0.10714895066723469, gear_ratio=66.77610155424443,
    )
    status, end_state, _ = _batch_end_state(design, EpisodeSettings())
    # the state sampled at 30 s in an episode that goes on past it
    longer = simulate_trajectory(design, EpisodeSettings(duration_s=30.5), sample_period_s=0.5, options=PHYSICAL)
    assert status == 0 and longer.status == EpisodeStatus.OK and longer.time_s[60] == 30.0
    assert end_state[ep.P_X] == pytest.approx(longer.states[60, ep.P_X], abs=1e-9)
    assert end_state[ep.P_VX] == pytest.approx(longer.states[60, ep.P_VX], rel=1e-7)


def test_a_tail_the_motor_cannot_drive_saturates_and_falls_behind():
    result = evaluate_batch([UNDRIVABLE_TAIL], options=PHYSICAL).episode(0)
    assert result.status == "OK"
    assert result.voltage_saturation_fraction > 0.3 or result.current_saturation_fraction > 0.3
    assert result.tracking_error_ratio > 0.2
    assert result.tail_amplitude < 0.8 * UNDRIVABLE_TAIL.amplitude_rad
    assert result.rms_current_ratio > 1.0  # beyond the continuous rating
    easy = evaluate_batch([EASY_TAIL], options=PHYSICAL).episode(0)
    assert easy.voltage_saturation_fraction == 0 and easy.current_saturation_fraction == 0
    assert easy.tracking_error_ratio < 0.1


@pytest.mark.parametrize(
    "loss",
    [
        {"fin_profile_drag_coefficient": 0.03},
        {"fin_crossflow_drag_coefficient": 1.2},
        {"peduncle_drag_coefficient": 1.2},
        {"body_drag_factor": 1.5},
    ],
    ids=["fin_profile", "fin_crossflow", "peduncle", "body_drag"],
)
@pytest.mark.parametrize("tail_model", ["kinematic", "motor"])
def test_each_loss_alone_lowers_table1s_efficiency(loss, tail_model):
    base = ModelOptions(tail_model=tail_model, body_drag_factor=1.0 + 1e-9)
    without = evaluate_batch([TABLE1], options=base).episode(0)
    with_loss = evaluate_batch([TABLE1], options=base.replace(**loss)).episode(0)
    assert with_loss.eta_froude_no_regen < without.eta_froude_no_regen
    if tail_model == "motor":
        assert with_loss.eta_electrical < without.eta_electrical


def test_no_efficiency_exceeds_one_whatever_the_window():
    rng = np.random.default_rng(11)
    designs = random_designs(24, rng)
    for steady_start in (3.3, 7.77, 15.0, 21.123):
        settings = EpisodeSettings(duration_s=25.0 + rng.random(), steady_start_s=steady_start)
        for options in (PHYSICAL, PHYSICAL.replace(tail_model="kinematic")):
            result = evaluate_batch(designs, settings, options=options)
            ok = result.status == EpisodeStatus.OK
            assert ok.sum() >= 20
            assert np.all(result["eta_froude_no_regen"][ok] <= 1.0)
            if options.motor:
                assert np.all(result["eta_electrical"][ok] <= 1.0)
                assert np.all(result["eta_electrical"][ok] > 0.0)


def test_the_window_holds_whole_cycles():
    settings = EpisodeSettings(duration_s=30.0, steady_start_s=15.0)
    start = whole_cycle_window_start(np.array([1.502, 0.2, 3.0]), settings)
    cycles = (30.0 - start) * np.array([1.502, 0.2, 3.0])
    assert np.allclose(cycles, np.round(cycles)) and np.all(start >= 15.0)
    assert start[2] == pytest.approx(15.0)


def test_batch_agrees_with_the_reference_on_table1_and_random_designs():
    designs = [TABLE1] + [Design.from_array(row) for row in random_designs(20, np.random.default_rng(3))]
    fine = evaluate_batch(designs, options=PHYSICAL, steps_per_cycle=512)
    default = evaluate_batch(designs, options=PHYSICAL)
    for index, design in enumerate(designs):
        reference = evaluate_physical_reference(design)
        assert reference.status == "OK"
        for name in ("mean_speed", "mean_electrical_power"):
            expected = getattr(reference, name)
            assert fine.episode(index).__getattribute__(name) == pytest.approx(expected, rel=1e-6), (index, name)
            assert default.episode(index).__getattribute__(name) == pytest.approx(expected, rel=5e-5), (index, name)


@pytest.mark.parametrize("stiffness, damping, h", [(4864.0, 165.0, 0.005), (3000.0, 480.0, 0.03), (0.0, 14.0, 0.05), (0.0, 0.0, 0.01)])
def test_the_exponential_steps_matrices_are_the_phi_functions(stiffness, damping, h):
    """Against scipy's expm of the augmented matrix [[hL, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0] (its top row: e^hL, phi1..3)."""
    from scipy.linalg import expm

    def phi(z):
        augmented = np.zeros((8, 8))
        augmented[:2, :2] = z
        for k in range(3):
            augmented[2 * k : 2 * k + 2, 2 * k + 2 : 2 * k + 4] = np.eye(2)
        top = expm(augmented)[:2]
        return [top[:, 2 * k : 2 * k + 2] for k in range(4)]

    linear = np.array([[0.0, 1.0], [-stiffness, -damping]])
    e, p1, p2, p3 = phi(h * linear)
    half_e, half_p1, half_p2, _ = phi(0.5 * h * linear)
    expected = [
        half_e, 0.5 * h * half_p1, h * half_p2, e, h * p1, 2 * h * p2,
        h * (p1 - 3 * p2 + 4 * p3), h * (2 * p2 - 4 * p3), h * (4 * p3 - p2),
    ]
    out = np.empty(pb.N_PACK)
    angular_frequency = 2.0 * np.pi * 2.5
    pb.exponential_coefficients(stiffness, damping, h, angular_frequency, out)
    for got, want in zip(out[:36].reshape(9, 2, 2), expected):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-14 * np.abs(want).max())
    # eq. 1's phase advance over h / 2 and h, as (cos, sin)
    for got, advance in ((out[36:38], 0.5 * angular_frequency * h), (out[38:40], angular_frequency * h)):
        assert got == pytest.approx([math.cos(advance), math.sin(advance)], rel=0.0, abs=2e-16)


def test_the_friction_turn_is_cut_finer_only_where_the_rotor_reverses_fast():
    c = physical_coefficients(TABLE1.as_array(), PHYSICAL, STAND_IN_MOTOR)
    ratio, friction_speed, h = c[14], c[20], 0.005
    resolution = pb.FRICTION_RESOLUTION * friction_speed
    # the cut's resolution follows the step: FRICTION_RESOLUTION omega_f at 512 steps per cycle, twice that at 128
    assert pb.friction_resolution(c, 512) == pytest.approx(resolution, rel=1e-15)
    assert pb.friction_resolution(c, 128) == pytest.approx(2.0 * resolution, rel=1e-15)

    def pieces(rotor_speed, rotor_change, row=c):
        return pb._friction_pieces(rotor_speed / ratio, rotor_change / ratio / h, h, row, resolution)

    assert pieces(30.0, -150.0) == pb.MAX_FRICTION_PIECES  # a fast reversal within the step
    assert pieces(300.0, -15.0) == 1  # far from the friction's turn
    assert pieces(3.0, -0.2 * resolution) == 1  # through the turn, but slowly
    assert pieces(3.0, -1.5 * resolution) == 2
    assert pieces(3.0, -3.5 * resolution) == 4
    assert pieces(0.9 * pb.FRICTION_BAND * friction_speed, 40.0) == pb.MAX_FRICTION_PIECES  # leaving the band
    kinematic, frictionless = c.copy(), c.copy()
    kinematic[13] = 0.0
    frictionless[19] = 0.0
    assert pieces(30.0, -150.0, kinematic) == 1
    assert pieces(30.0, -150.0, frictionless) == 1


def test_the_friction_tanh_is_libms_within_two_ulps_of_one():
    tanh = numba.njit(lambda x: friction_tanh(x))
    x = np.concatenate([np.linspace(-40.0, 40.0, 20001), np.geomspace(1e-300, 40.0, 5001), [0.55, 19.1, np.nextafter(19.1, 0.0)]])
    x = np.concatenate([x, -x])
    got = np.array([tanh(value) for value in x])
    want = np.tanh(x)
    assert np.all(np.abs(got - want) <= 2.0 * np.spacing(1.0))
    # relative to tanh x where it is not small against an ulp of 1
    large = np.abs(want) >= 0.5
    assert np.all(np.abs(got - want)[large] <= 2.0 * np.spacing(np.abs(want[large])))
    assert np.all((np.sign(got) == np.sign(want)) | (got == 0.0))
    assert tanh(np.inf) == 1.0 and tanh(-np.inf) == -1.0 and math.isnan(tanh(np.nan))


def test_the_phase_carried_by_rotations_stays_on_libms():
    angle = 0.7  # small, so that angle + advance rounds within 1e-16
    phase = (math.sin(angle), math.cos(angle))
    for advance in (0.0, 1e-9, -0.03, 0.05, pb.SERIES_ANGLE, 0.3, -2.0):  # the last two past the series, from libm
        sine, cosine = pb._advance(phase, advance)
        assert abs(sine - math.sin(angle + advance)) <= 2e-15
        assert abs(cosine - math.cos(angle + advance)) <= 2e-15
    # A whole episode's steps at 128 per cycle without a reset: the rounding stays far below the method's error.
    step = 2.0 * np.pi / 128.0
    carried = phase
    for _ in range(128 * 100):
        carried = pb._advance(carried, step)
    assert abs(carried[0] - phase[0]) <= 1e-12 and abs(carried[1] - phase[1]) <= 1e-12


def test_a_crossing_bracket_already_within_the_tolerance_is_returned_as_it_is():
    # A switch's parabola may turn just after a step's start: the bracket up to its vertex is then
    # shorter than the tolerance, with no room for the search's margins inside it.
    c = physical_coefficients(TABLE1.as_array(), PHYSICAL, STAND_IN_MOTOR)
    work = np.zeros((pb.N_STATE_ROWS, ep.PHYSICAL_STATE_SIZE))
    switch_work = np.ones((pb.N_SWITCH_ROWS, pb.N_SWITCHES))
    for short in (1e-9, 0.5 * pb.CROSSING_TOLERANCE, pb.CROSSING_TOLERANCE):
        fraction = pb._crossing(1e-3, 0.0, (0.0, 1.0), c, work, pb.S1, pb.K_END, switch_work, 0, True, 1.0, -1.0, short)
        assert fraction == short


def test_the_interpolant_gives_back_a_component_that_stays_constant_over_its_piece():
    # A window's saturated time is a difference of two interpolated integrals: once a launch transient
    # has left the limits, the integral stays put, and the difference must be exactly 0, not an ulp.
    rng = np.random.default_rng(3)
    start = rng.uniform(1e-4, 10.0, 64)
    rate = np.zeros(64)
    out = np.empty(64)
    for theta in np.linspace(0.0, 1.0, 101):
        pb._interpolate(theta, 0.002, start, rate, start, rate, out)
        assert np.array_equal(out, start)
    # And it is the cubic Hermite interpolant: the same as the paper batch's at a general piece.
    end, end_rate, start_rate = rng.normal(size=64), rng.normal(size=64), rng.normal(size=64)
    want = np.empty(64)
    for theta in (0.0, 0.3, 0.5, 0.9, 1.0):
        pb._interpolate(theta, 0.002, start, start_rate, end, end_rate, out)
        _hermite(theta, 0.002, start, start_rate, end, end_rate, want)
        np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-14)


def test_helmbold_lift_slope_and_the_gear_catalogue():
    assert lift_slope_per_rad(0.26 / 0.14, True) == pytest.approx(2.47, abs=0.01)  # MODEL.md: 2.47 /rad for Table 1
    assert lift_slope_per_rad(5.0, False) == pytest.approx(2 * math.pi)
    assert catalogue_gearbox_efficiency(6.25) == pytest.approx(0.80)
    assert catalogue_gearbox_efficiency(150.0) == pytest.approx(0.55)
    assert 0.55 < catalogue_gearbox_efficiency(30.0) < 0.80
    assert list(nearest_gear_ratio([7.0, 26.0, 120.0, 149.0])) == [6.25, 30.0, 100.0, 150.0]


@pytest.mark.parametrize(
    "changes, name",
    [
        ({"resistance_ohm": -1.0}, "resistance_ohm"),
        ({"supply_voltage_v": math.nan}, "supply_voltage_v"),
        ({"continuous_current_a": 5.0}, "continuous_current_a"),
        ({"resistance_ohm": 0.0}, "resistance_ohm"),
        ({"servo_damping_ratio": "fast"}, "servo_damping_ratio"),
    ],
)
def test_bad_motor_parameters_are_refused_by_name(changes, name):
    with pytest.raises(ValueError, match=name):
        MotorParameters(**changes)


def test_bad_model_options_are_refused_by_name():
    with pytest.raises(ValueError, match="tail_model"):
        ModelOptions(tail_model="hydraulic")
    with pytest.raises(ValueError, match="fin_profile_drag_coefficient"):
        ModelOptions(fin_profile_drag_coefficient=-0.1)


def test_energy_per_metre_is_the_batterys_energy_per_metre_swum_and_is_minimised():
    from ucika_sim.physics.metrics import OBJECTIVE_DIRECTIONS, OBJECTIVES

    designs = [TABLE1] + SAMPLE_DESIGNS[1:]
    metrics = evaluate_batch(designs, options=PHYSICAL)
    power, speed = metrics["mean_electrical_power"], metrics["mean_speed"]
    energy = metrics["energy_per_metre"]
    ok = np.isfinite(energy)
    assert ok.sum() >= 2
    assert np.allclose(energy[ok], power[ok] / speed[ok], rtol=1e-12)
    # Energy per metre is the cost of transport times the weight: the two rank designs of one mass alike only.
    cot = metrics["cost_of_transport"]
    weights = energy[ok] / cot[ok] / 9.80665
    masses = np.array([d.body_mass_kg() for d, k in zip(designs, ok) if k])
    assert np.all(weights > masses)  # the tail's mass counts too
    assert OBJECTIVES["energy_per_metre"] == "energy_per_metre" and OBJECTIVE_DIRECTIONS["energy_per_metre"] == "minimise"
    paper = evaluate_batch([TABLE1]).episode(0)
    assert math.isnan(paper.energy_per_metre)
