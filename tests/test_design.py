"""The design type: Table 1, derived masses and validation that names what is wrong."""

import math

import numpy as np
import pytest

from ucika_sim.physics.design import (
    CONSTANT_BOUNDS,
    DESIGN_BOUNDS,
    DESIGN_FIELDS,
    TABLE1,
    Design,
    DesignError,
    FixedConstants,
    bounds_arrays,
    random_designs,
    validate_design_array,
)
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.fields import FieldError
from ucika_sim.physics.model_options import MODEL_OPTION_BOUNDS, MOTOR_BOUNDS, ModelOptions, MotorParameters


def test_table1_masses_are_the_papers():
    assert TABLE1.body_mass_kg() == pytest.approx(3.076, rel=1e-12)
    assert TABLE1.tail_mass_kg() == pytest.approx(0.479, rel=1e-12)


def test_masses_follow_geometry():
    wider = TABLE1.replace(body_horizontal_semi_axis_m=0.1, peduncle_length_m=0.07)
    assert wider.body_mass_kg() == pytest.approx(2 * 3.076)
    assert wider.tail_mass_kg() == pytest.approx(0.479)  # x2 from b, x1/2 from l2


def test_table1_is_inside_the_bounds():
    low, high = bounds_arrays()
    row = TABLE1.as_array()
    assert np.all(low < row) and np.all(row < high)


@pytest.mark.parametrize("field", DESIGN_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 0.0, -0.01])
def test_non_finite_and_non_positive_values_name_the_field(field, bad):
    with pytest.raises(DesignError) as caught:
        TABLE1.replace(**{field: bad})
    assert caught.value.field == field
    assert field in str(caught.value)
    assert repr(bad) in str(caught.value) or str(bad) in str(caught.value)


@pytest.mark.parametrize("field", DESIGN_FIELDS)
def test_values_outside_the_bounds_name_the_limit(field):
    low, high = DESIGN_BOUNDS[field]
    for value, word in ((low * 0.99, "lower"), (high * 1.01, "upper")):
        try:
            TABLE1.replace(**{field: value})
        except DesignError as error:
            # A span change can trip the span > chord rule first; either way the field is named.
            assert error.field in (field, "fin_span_m")
            if error.field == field:
                assert word in error.limit
                assert f"{(low if word == 'lower' else high):.6g}" in error.limit
        else:
            pytest.fail(f"{field} = {value} was accepted")


def test_span_must_exceed_chord():
    with pytest.raises(DesignError) as caught:
        TABLE1.replace(fin_span_m=0.14)  # exactly 2 * CC
    assert caught.value.field == "fin_span_m"
    assert "chord" in str(caught.value)
    TABLE1.replace(fin_span_m=0.1401)  # just above: valid


def test_non_numbers_are_rejected():
    with pytest.raises(DesignError, match="frequency_hz"):
        TABLE1.replace(frequency_hz="1.5")
    with pytest.raises(DesignError, match="amplitude_rad"):
        TABLE1.replace(amplitude_rad=True)


def test_symbols_and_arrays_round_trip():
    design = Design.from_symbols(A=0.1, f=2.0, a=0.05, b=0.04, l2=0.1, L=0.2, CC=0.05)
    assert Design.from_array(design.as_array()) == design
    assert design.as_dict()["fin_half_chord_m"] == 0.05
    with pytest.raises(ValueError, match="8 values"):
        Design.from_array([1.0, 2.0])


def test_validate_design_array_reports_each_row():
    rows = np.array([TABLE1.as_array()] * 3)
    rows[1, 1] = np.nan
    rows[2, 5] = 0.1  # span < chord 0.14
    errors = validate_design_array(rows)
    assert errors[0] is None
    assert errors[1].field == "frequency_hz"
    assert errors[2].field == "fin_span_m"
    with pytest.raises(ValueError, match="shape"):
        validate_design_array(np.zeros((2, 6)))


def test_fixed_constants_are_validated():
    with pytest.raises(DesignError, match="water_density_kg_m3"):
        FixedConstants(water_density_kg_m3=-1.0)


BOUNDED_FIELDS = (
    [(FixedConstants, name, limits) for name, limits in CONSTANT_BOUNDS.items()]
    + [(ModelOptions, name, limits) for name, limits in MODEL_OPTION_BOUNDS.items()]
    + [(MotorParameters, name, limits) for name, limits in MOTOR_BOUNDS.items()]
)


@pytest.mark.parametrize("kind, name, limits", BOUNDED_FIELDS, ids=[f"{kind.__name__}.{name}" for kind, name, _ in BOUNDED_FIELDS])
def test_every_bounded_field_refuses_the_same_bad_values_in_one_line_naming_it(kind, name, limits):
    low, high = limits[:2]
    for bad in (math.nan, -math.inf, True, "1", None, low - 1.0 - abs(low), high + 1.0 + abs(high)):
        with pytest.raises(FieldError) as error:
            kind(**{name: bad})
        assert str(error.value).startswith(f"{name} = {bad!r} is invalid: must be "), str(error.value)
        assert "\n" not in str(error.value) and error.value.field == name
    if kind is not MotorParameters:  # the motor has rules across fields on top
        extra = {"body_yaw": True} if name == "tail_bias_rad" else {}  # a bias needs the yawing body
        assert getattr(kind(**{name: np.int64(round(low)) if low == round(low) else low}, **extra), name) == low
        assert type(getattr(kind(**{name: high}, **extra), name)) is float


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": math.nan}, "duration_s"),
        ({"duration_s": 1e6}, "duration_s"),
        ({"steady_start_s": 30.0}, "steady_start_s"),
        ({"steady_start_s": -1.0}, "steady_start_s"),
        ({"initial_speed_mps": math.inf}, "initial_speed_mps"),
    ],
)
def test_episode_settings_are_validated(kwargs, name):
    with pytest.raises(ValueError, match=name):
        EpisodeSettings(**kwargs)


def test_random_designs_are_valid_seeded_and_spread():
    first = random_designs(200, np.random.default_rng(1))
    assert first.shape == (200, 8)
    assert all(error is None for error in validate_design_array(first))
    assert np.array_equal(first, random_designs(200, np.random.default_rng(1)))
    low, high = bounds_arrays()
    spread = (first.max(axis=0) - first.min(axis=0)) / (high - low)
    assert np.all(spread > 0.8)
