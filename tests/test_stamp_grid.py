"""The fixed-rate stamp grid: late ticks catch up, long stalls restart it."""

import pytest

from ucika_sim.ros.stamp_grid import StampGrid


def test_on_time_ticks_get_one_stamp_each():
    grid = StampGrid(max_lag_s=1.0)
    grid.restart(10.0)
    assert grid.due(10.0, 0.02) == [10.0]
    assert grid.due(10.0199, 0.02) == pytest.approx([10.02])  # within 1% of a period: on time
    assert grid.due(10.03, 0.02) == []


def test_a_late_tick_gets_the_stamps_it_missed():
    grid = StampGrid(max_lag_s=1.0)
    grid.restart(0.0)
    assert grid.due(0.0, 0.01) == [0.0]
    assert grid.due(0.035, 0.01) == pytest.approx([0.01, 0.02, 0.03])


def test_a_long_stall_restarts_at_now():
    grid = StampGrid(max_lag_s=0.1)
    assert grid.due(5.0, 0.01) == [5.0]  # the first call starts the grid
    assert grid.due(7.0, 0.01) == [7.0]
