"""The canonical model against what the paper reports (section 5, Figures 7-9, conclusion)."""

import numpy as np
import pytest

from ucika_sim.physics.batch import evaluate_batch, simulate_trajectory
from ucika_sim.physics.design import DESIGN_FIELDS, TABLE1
from ucika_sim.physics.metrics import EpisodeStatus


@pytest.fixture(scope="module")
def table1():
    return evaluate_batch([TABLE1]).episode(0)


def test_table1_cruises_steadily_by_15_s(table1):
    assert table1.ok
    assert table1.time_to_steady <= 15.0
    assert 0.05 < table1.mean_speed < 0.2


def test_table1_y_has_bounded_offset_and_small_fluctuation(table1):
    trajectory = simulate_trajectory(TABLE1, sample_period_s=0.05)
    y = trajectory.y_m
    assert table1.y_offset > 0.0  # the fin pushes the body to one side first (Figure 7)
    assert np.max(np.abs(y)) < 0.1  # bounded, no drift
    late, later = y[(trajectory.time_s > 15) & (trajectory.time_s < 22.5)], y[trajectory.time_s >= 22.5]
    assert late.mean() == pytest.approx(later.mean(), rel=0.02)  # the offset no longer grows
    assert table1.y_fluctuation < 0.2 * table1.y_offset


def test_table1_efficiencies(table1):
    assert 0.0 < table1.eta_froude < 1.0
    assert table1.eta_froude_no_regen <= table1.eta_froude
    assert table1.eta_paper > 0.0
    assert 0.1 < table1.strouhal < 0.5


INCREASING = ("amplitude_rad", "frequency_hz", "peduncle_length_m", "fin_span_m", "fin_half_chord_m")
DECREASING = ("body_vertical_semi_axis_m", "body_horizontal_semi_axis_m")


@pytest.mark.parametrize("field", INCREASING + DECREASING)
def test_speed_trends_of_the_conclusion(field):
    """Each parameter varied alone by -20%, 0, +20% around Table 1 (Figures 8, 9, section 6)."""
    column = DESIGN_FIELDS.index(field)
    rows = np.array([TABLE1.as_array()] * 3)
    rows[:, column] *= [0.8, 1.0, 1.2]
    result = evaluate_batch(rows)
    assert np.all(result.status == EpisodeStatus.OK)
    speeds = result["mean_speed"]
    if field in INCREASING:
        assert speeds[0] < speeds[1] < speeds[2]
    else:
        assert speeds[0] > speeds[1] > speeds[2]
