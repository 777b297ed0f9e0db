"""The paper model's batch kernel: one episode, or one per row in parallel, by classical RK4.

:mod:`ucika_sim.physics.batch` (the window mode) and
:mod:`ucika_sim.physics.periodic_batch` (the periodic mode's period map) both
run it; see the former for the method and its accuracy.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import episode as ep
from .hermite import _hermite
from .metrics import EpisodeStatus

_OK = int(EpisodeStatus.OK)
_DIVERGED = int(EpisodeStatus.DIVERGED)
_NON_FINITE = int(EpisodeStatus.NON_FINITE)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _integrate_one(
    c,
    duration,
    steady_start,
    start,
    steps_per_cycle,
    speed_limit,
    sample_times,
    samples,
    cycle_x,
    state_at_steady_start,
    state_at_end,
):
    """Integrate one episode; returns a status code. Outputs are written in place.

    c: coefficients (9,); start (STATE_SIZE,) the state at t = 0 (the tail's phase is 0 there,
    so a start at any whole cycle is one at t = 0); sample_times (m,) sorted, samples (m, STATE_SIZE);
    cycle_x (K,) receives x1 at whole cycles (entries past the end untouched).
    """
    n_state = ep.STATE_SIZE
    frequency = c[1] / (2.0 * math.pi)
    dt = 1.0 / (frequency * steps_per_cycle)
    n_steps = int(math.ceil(duration / dt * (1.0 - 1e-14)))
    s0 = start.copy()
    s1 = np.empty(n_state)
    stage = np.empty(n_state)
    k1 = np.empty(n_state)
    k2 = np.empty(n_state)
    k3 = np.empty(n_state)
    k4 = np.empty(n_state)
    ep.episode_derivative(0.0, s0, c, k1)
    cycle_x[0] = s0[ep.X]
    if steady_start == 0.0:
        state_at_steady_start[:] = s0
    next_sample = 0
    n_samples = sample_times.shape[0]
    while next_sample < n_samples and sample_times[next_sample] <= 0.0:
        samples[next_sample, :] = s0
        next_sample += 1
    steady_done = steady_start == 0.0
    for i in range(n_steps):
        t0 = i * dt
        t1 = (i + 1) * dt
        half = 0.5 * dt
        for q in range(n_state):
            stage[q] = s0[q] + half * k1[q]
        ep.episode_derivative(t0 + half, stage, c, k2)
        for q in range(n_state):
            stage[q] = s0[q] + half * k2[q]
        ep.episode_derivative(t0 + half, stage, c, k3)
        for q in range(n_state):
            stage[q] = s0[q] + dt * k3[q]
        ep.episode_derivative(t1, stage, c, k4)
        for q in range(n_state):
            s1[q] = s0[q] + dt / 6.0 * (k1[q] + 2.0 * (k2[q] + k3[q]) + k4[q])
        for q in range(n_state):
            if not math.isfinite(s1[q]):
                return _NON_FINITE
        if abs(s1[ep.VX]) > speed_limit or abs(s1[ep.VY]) > speed_limit:
            return _DIVERGED
        # k4 becomes the next step's first stage: the derivative at t1.
        ep.episode_derivative(t1, s1, c, k4)
        last = i == n_steps - 1
        if not steady_done and (t1 >= steady_start or last):
            _hermite(min((steady_start - t0) / dt, 1.0), dt, s0, k1, s1, k4, state_at_steady_start)
            steady_done = True
        if last:
            _hermite(min((duration - t0) / dt, 1.0), dt, s0, k1, s1, k4, state_at_end)
        while next_sample < n_samples and (sample_times[next_sample] <= t1 or last):
            theta = min(max((sample_times[next_sample] - t0) / dt, 0.0), 1.0)
            _hermite(theta, dt, s0, k1, s1, k4, stage)
            samples[next_sample, :] = stage
            next_sample += 1
        if (i + 1) % steps_per_cycle == 0 and not (last and t1 > duration * (1.0 + 1e-12)):
            cycle = (i + 1) // steps_per_cycle
            if cycle < cycle_x.shape[0]:
                cycle_x[cycle] = s1[ep.X]
        for q in range(n_state):
            s0[q] = s1[q]
            k1[q] = k4[q]
    return _OK


@numba.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def _integrate_batch(
    coefficients,
    duration,
    steady_start,
    starts,
    steps_per_cycle,
    speed_limit,
    cycle_x,
    state_at_steady_start,
    state_at_end,
    status,
):
    """Every row in parallel; duration, steady_start (n,) and starts (n, STATE_SIZE) are per row."""
    no_times = np.empty(0)
    no_samples = np.empty((0, ep.STATE_SIZE))
    for row in numba.prange(coefficients.shape[0]):
        status[row] = _integrate_one(
            coefficients[row],
            duration[row],
            steady_start[row],
            starts[row],
            steps_per_cycle,
            speed_limit,
            no_times,
            no_samples,
            cycle_x[row],
            state_at_steady_start[row],
            state_at_end[row],
        )
