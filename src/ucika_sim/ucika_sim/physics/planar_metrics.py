"""The planar model's own metrics (MODEL.md, "The planar model": outputs), vectorised over a batch.

They come from the running integrals of :data:`ucika_sim.physics.planar.PLANAR_STATE_NAMES`
over the averaging window, which holds whole tail cycles, so the heading's
change over it is the mean turn, free of the stroke's own yaw.
"""

from __future__ import annotations

import numpy as np

from . import episode as ep
from . import planar as pl
from .metrics import PLANAR_METRIC_NAMES


#: A heading change over the window beyond this [rad] makes a swim a turn: the lateral
#: excursions (world Y) are NaN for it.
TURNING_HEADING_CHANGE_RAD = 0.05


def _amplitude(integral, squared, duration):
    mean = integral / duration
    return mean, np.sqrt(np.maximum(squared / duration - mean * mean, 0.0))


def planar_metrics(window_state, end_state, window_start_s, duration_s, body_length_m, frequency_hz) -> np.ndarray:
    """The planar metrics of n episodes, shape (n, len(PLANAR_METRIC_NAMES)), in that order.

    window_state, end_state : ndarray, shape (n, PLANAR_STATE_SIZE), the states at the window's
        start and at the episode's end; window_start_s : shape (n,) [s]; duration_s [s];
        frequency_hz : shape (n,), the tail's.
    """
    start = np.asarray(window_state, dtype=float)
    end = np.asarray(end_state, dtype=float)
    length = duration_s - np.asarray(window_start_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        difference = end - start
        mean_heading, _ = _amplitude(difference[:, pl.PSI_INTEGRAL], difference[:, pl.PSI_SQUARED], length)
        # The stroke's yaw from the yaw rate's RMS about its mean: a steady turn (a constant rate)
        # leaves it alone, where it would be most of the heading's RMS; for a harmonic yaw the two agree.
        _, rate_rms = _amplitude(difference[:, pl.PSI], difference[:, pl.YAW_RATE_SQUARED], length)
        yaw_amplitude = np.sqrt(2.0) * rate_rms / (2.0 * np.pi * np.asarray(frequency_hz, dtype=float))
        _, head_rms = _amplitude(difference[:, pl.HEAD_Y_INTEGRAL], difference[:, pl.HEAD_Y_SQUARED], length)
        _, tip_rms = _amplitude(difference[:, pl.TIP_Y_INTEGRAL], difference[:, pl.TIP_Y_SQUARED], length)
        turn_rate = difference[:, pl.PSI] / length
        path_speed = difference[:, pl.PATH_LENGTH] / length
        radius = np.where(turn_rate != 0.0, path_speed / np.abs(turn_rate), np.inf)
        tip = 2.0 * np.sqrt(2.0) * tip_rms
        # Y is the world's: in a turn the head and the tip follow the arc, which no excursion measures.
        turning = np.abs(difference[:, pl.PSI]) > TURNING_HEADING_CHANGE_RAD
        head_rms = np.where(turning, np.nan, head_rms)
        tip = np.where(turning, np.nan, tip)
        values = np.stack(
            [
                yaw_amplitude,
                mean_heading,
                turn_rate,
                path_speed,
                radius,
                2.0 * np.sqrt(2.0) * head_rms,
                tip,
                tip / body_length_m,
            ],
            axis=1,
        )
    assert values.shape[1] == len(PLANAR_METRIC_NAMES)
    return values


def planar_power_balance(window_state, end_state) -> np.ndarray:
    """The planar model's power balance error over the window, shape (n,): the kinetic energy's change
    as a share of the power the fluid dissipates, (W_joint + W_fluid) / -W_fluid over the window.

    The 2-DOF models compare thrust and drag power along X; a body that turns has no fixed
    thrust axis, but its energy balance (MODEL.md's check (c)) holds on any path: steady,
    the joint's power and the fluid's (its added mass aside) cancel.
    """
    start = np.asarray(window_state, dtype=float)
    end = np.asarray(end_state, dtype=float)
    joint = end[:, ep.P_JOINT_WORK] - start[:, ep.P_JOINT_WORK]
    fluid = end[:, pl.FLUID_WORK] - start[:, pl.FLUID_WORK]
    with np.errstate(divide="ignore", invalid="ignore"):
        return (joint + fluid) / -fluid


def physical_view(states, yaw_free: bool) -> np.ndarray:
    """Planar states (n, PLANAR_STATE_SIZE) as the physical metrics read them, shape (n, PHYSICAL_STATE_SIZE).

    A yawing body need not swim along X (a biased tail turns it), so its speed is its mean surge
    speed u (the column of X becomes the surge distance) and the power its swim is worth the
    surge drag's D(u) u (the column of thrust work becomes the drag work): the recoil's sway and
    yaw losses stay losses. Within 1% of X's rate and of the thrust's power along X for a straight
    swim; with the heading held (``yaw_free`` False) the columns are the 2-DOF models' own.
    """
    view = np.array(states, dtype=float)[:, : ep.PHYSICAL_STATE_SIZE]
    if yaw_free:
        view[:, ep.P_X] = np.asarray(states, dtype=float)[:, pl.SURGE_DISTANCE]
        view[:, ep.P_THRUST_WORK] = view[:, ep.P_DRAG_WORK]
    return view
