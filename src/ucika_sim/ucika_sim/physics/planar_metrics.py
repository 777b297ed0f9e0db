"""The planar model's own metrics (MODEL.md, "The planar model": outputs), vectorised over a batch.

They come from the running integrals of :data:`ucika_sim.physics.planar.PLANAR_STATE_NAMES`
over the averaging window, which holds whole tail cycles, so the heading's
change over it is the mean turn, free of the stroke's own yaw.
"""

from __future__ import annotations

import numpy as np

from . import planar as pl

#: Planar metrics, in the column order of :func:`planar_metrics`.
PLANAR_METRIC_NAMES = (
    "yaw_amplitude_rad",  # sqrt(2) RMS of the heading about its mean over the window
    "mean_heading_rad",  # mean heading over the window
    "turn_rate_rad_s",  # change of heading over the window / its length; > 0 counter-clockwise
    "path_speed_mps",  # mean of sqrt(u^2 + v^2): the speed along the path, turning or not
    "turning_radius_m",  # path_speed / |turn_rate| (inf for no turn)
    "head_excursion_m",  # 2 sqrt(2) RMS of the head's Y about its mean: peak to peak for a harmonic
    "tail_tip_excursion_m",  # the same for the fin's trailing edge, recoil included
    "tail_tip_excursion_body_lengths",  # tail_tip_excursion over the body length (fish: about 0.2)
)


def _amplitude(integral, squared, duration):
    mean = integral / duration
    return mean, np.sqrt(np.maximum(squared / duration - mean * mean, 0.0))


def planar_metrics(window_state, end_state, window_start_s, duration_s, body_length_m) -> np.ndarray:
    """The planar metrics of n episodes, shape (n, len(PLANAR_METRIC_NAMES)).

    window_state, end_state : ndarray, shape (n, PLANAR_STATE_SIZE), the states at the window's
        start and at the episode's end; window_start_s : shape (n,) [s]; duration_s [s].
    """
    start = np.asarray(window_state, dtype=float)
    end = np.asarray(end_state, dtype=float)
    length = duration_s - np.asarray(window_start_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        difference = end - start
        mean_heading, heading_rms = _amplitude(difference[:, pl.PSI_INTEGRAL], difference[:, pl.PSI_SQUARED], length)
        _, head_rms = _amplitude(difference[:, pl.HEAD_Y_INTEGRAL], difference[:, pl.HEAD_Y_SQUARED], length)
        _, tip_rms = _amplitude(difference[:, pl.TIP_Y_INTEGRAL], difference[:, pl.TIP_Y_SQUARED], length)
        turn_rate = difference[:, pl.PSI] / length
        path_speed = difference[:, pl.PATH_LENGTH] / length
        radius = np.where(turn_rate != 0.0, path_speed / np.abs(turn_rate), np.inf)
        tip = 2.0 * np.sqrt(2.0) * tip_rms
        return np.stack(
            [
                np.sqrt(2.0) * heading_rms,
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
