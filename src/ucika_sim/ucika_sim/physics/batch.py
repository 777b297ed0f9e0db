"""Fast batch evaluation: a whole swarm of designs per call.

Each design is integrated with the classical 4th-order Runge-Kutta method at
a fixed number of steps per tail cycle, compiled by numba and run in parallel
over the designs (each design's result is independent of the thread count, so
results are deterministic). The derivative at the end of a step is the first
stage of the next, so a cubic Hermite interpolant between steps is free: it
places the steady-window start, the episode end and trajectory samples at
their exact times. Whole tail cycles fall on step boundaries, which gives x1
at every cycle for the time-to-steady criterion.

With the default 128 steps per cycle the mean speed agrees with the DOP853
reference to better than 1e-7 relative over the design bounds (see the tests
and ``benchmarks/bench_batch.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import episode as ep
from .episode import DEFAULT_SPEED_LIMIT_MPS
from .design import Design, DesignError, FixedConstants, as_design_array, validate_design_array
from .metrics import BatchMetrics, EpisodeStatus, compute_metrics, cycle_x_length, whole_cycle_window_start
from .model import Forces, harmonic_tail, instant_forces, model_coefficients
from .model_options import PAPER, STAND_IN_MOTOR, ModelOptions, MotorParameters
from .paper_batch import _integrate_batch, _integrate_one

#: Default RK4 steps per tail cycle. 64 already gives ~1e-8 for Table 1, but
#: designs near the 30 deg amplitude bound need 128 to stay below 1e-7.
DEFAULT_STEPS_PER_CYCLE = 128
#: Most RK4 steps per tail cycle: 32 times the default, far past the point
#: where round-off stops the error falling; beyond, an episode's work (and a
#: hang, or an integer overflow in the kernel) is all it would buy.
MAX_STEPS_PER_CYCLE = 4096

def integrate_coefficients(
    coefficients,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    steps_per_cycle: int = DEFAULT_STEPS_PER_CYCLE,
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS,
    steady_start_s=None,
):
    """Integrate episodes given model coefficients, without any validation.

    The low-level entry point (tests use it for cases outside the design
    bounds, such as a still tail). Prefer :func:`evaluate_batch`.

    Parameters
    ----------
    coefficients : ndarray, shape (n, 9)
        Rows of :func:`ucika_sim.physics.model.model_coefficients`; frequency must be > 0.
    steady_start_s : ndarray, shape (n,), optional
        Each episode's window start [s] (default: ``settings.steady_start_s``).

    Returns
    -------
    state_at_steady_start, state_at_end : ndarray, shape (n, STATE_SIZE)
    cycle_x : ndarray, shape (n, K), x1 at whole tail cycles (NaN past the end)
    status : ndarray of int64, shape (n,)
    """
    coefficients = np.ascontiguousarray(np.atleast_2d(coefficients), dtype=float)
    if not 4 <= steps_per_cycle <= MAX_STEPS_PER_CYCLE:
        raise ValueError(f"steps_per_cycle = {steps_per_cycle} is invalid: must be in [4, {MAX_STEPS_PER_CYCLE}]")
    n = len(coefficients)
    frequency = coefficients[:, 1] / (2.0 * np.pi)
    if not np.all(frequency > 0):
        raise ValueError("every episode needs a tail frequency > 0")
    state_at_steady_start = np.full((n, ep.STATE_SIZE), np.nan)
    state_at_end = np.full((n, ep.STATE_SIZE), np.nan)
    cycle_x = np.full((n, cycle_x_length(frequency, settings.duration_s)), np.nan)
    status = np.empty(n, dtype=np.int64)
    if n:
        _integrate_batch(
            coefficients,
            np.full(n, settings.duration_s),
            np.full(n, settings.steady_start_s) if steady_start_s is None else np.ascontiguousarray(steady_start_s, dtype=float),
            np.tile(ep.initial_state(settings), (n, 1)),
            int(steps_per_cycle),
            float(speed_limit_mps),
            cycle_x,
            state_at_steady_start,
            state_at_end,
            status,
        )
    return state_at_steady_start, state_at_end, cycle_x, status


def evaluate_batch(
    designs,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    constants: FixedConstants = FixedConstants(),
    steps_per_cycle: int = DEFAULT_STEPS_PER_CYCLE,
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS,
    options: ModelOptions = PAPER,
    motor: MotorParameters = STAND_IN_MOTOR,
    steady_means: bool = False,
) -> BatchMetrics:
    """Run one episode per design and return their metrics.

    Parameters
    ----------
    designs : array_like, shape (n, 8), or sequence of Design
        Invalid rows are not integrated: they get status INVALID_DESIGN and
        the reason as message. No exception escapes for a bad design.
    settings : EpisodeSettings
    constants : FixedConstants
    steps_per_cycle : int
        RK4 steps per tail cycle (accuracy knob).
    speed_limit_mps : float
        Body speed beyond which an episode counts as diverged.
    options : ModelOptions
        The model: :data:`ucika_sim.physics.model_options.PAPER` (default) runs the
        paper's equations; anything else the physical model
        (:mod:`ucika_sim.physics.physical_batch`), averaged over whole tail cycles;
        with ``options.body_yaw`` the planar model (:mod:`ucika_sim.physics.planar_batch`).
    motor : MotorParameters
        The tail's motor (used when ``options.tail_model == "motor"``).
    steady_means : bool
        Take every mean over the window, mean_thrust and eta_paper's too (the whole episode's
        by default, the paper's definition), and with the paper's model a window of whole tail
        cycles ending at the episode's end, as the physical model's always is: the long-time
        reference's means (:func:`ucika_sim.physics.long_time.long_time_reference`).

    Returns
    -------
    BatchMetrics with n rows, in the order of ``designs``; with ``settings.episode_mode``
    "periodic" the steady swims' (:mod:`ucika_sim.physics.periodic_batch`).
    """
    if settings.episode_mode == "periodic":
        from .periodic_batch import evaluate_periodic_batch

        return evaluate_periodic_batch(designs, settings, constants, steps_per_cycle, speed_limit_mps, options, motor)
    if options.body_yaw:
        from .planar_batch import evaluate_planar_batch

        return evaluate_planar_batch(designs, settings, constants, steps_per_cycle, speed_limit_mps, options, motor,
                                     steady_means=steady_means)
    if not options.is_paper:
        from .physical_batch import evaluate_physical_batch

        return evaluate_physical_batch(designs, settings, constants, steps_per_cycle, speed_limit_mps, options, motor,
                                       steady_means)
    designs = as_design_array(designs)
    errors = validate_design_array(designs)
    rows = np.array([index for index, error in enumerate(errors) if error is None], dtype=int)
    n = len(designs)
    state_at_steady_start = np.full((n, ep.STATE_SIZE), np.nan)
    state_at_end = np.full((n, ep.STATE_SIZE), np.nan)
    cycle_x = np.full((n, cycle_x_length(designs[rows, 1], settings.duration_s)), np.nan)
    status = np.full(n, int(EpisodeStatus.INVALID_DESIGN), dtype=np.int64)
    window_start = whole_cycle_window_start(designs[:, 1], settings) if steady_means else np.full(n, settings.steady_start_s)
    if len(rows):
        start, end, cycles, valid_status = integrate_coefficients(
            model_coefficients(designs[rows], constants), settings, steps_per_cycle, speed_limit_mps, window_start[rows]
        )
        state_at_steady_start[rows], state_at_end[rows], status[rows] = start, end, valid_status
        cycle_x[rows, : cycles.shape[1]] = cycles
    messages = [str(error) if error is not None else "" for error in errors]
    return compute_metrics(designs, settings, state_at_steady_start, state_at_end, cycle_x, status, messages, constants,
                           window_start_s=window_start, steady_means=steady_means)


@dataclass
class Trajectory:
    """A sampled episode: times (m,) [s], states (m, STATE_SIZE), forces at the samples."""

    time_s: np.ndarray
    states: np.ndarray
    forces: Forces
    tail: tuple  # (theta2, dtheta2, ddtheta2), each (m,)
    status: EpisodeStatus

    x_m = property(lambda self: self.states[:, ep.X], doc="x1 [m], shape (m,)")
    y_m = property(lambda self: self.states[:, ep.Y], doc="y1 [m], shape (m,)")
    vx_mps = property(lambda self: self.states[:, ep.VX], doc="dx1 [m/s], shape (m,)")
    vy_mps = property(lambda self: self.states[:, ep.VY], doc="dy1 [m/s], shape (m,)")

    @property
    def heading_rad(self) -> np.ndarray:
        """psi [rad], shape (m,): the planar model's heading, zeros where the model holds it.

        In the planar model vx_mps and vy_mps are the body-frame velocities (u, v)."""
        from .planar import PLANAR_STATE_SIZE, PSI

        if self.states.shape[1] == PLANAR_STATE_SIZE:
            return self.states[:, PSI]
        return np.zeros(len(self.time_s))


def simulate_trajectory(
    design: Design,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    sample_period_s: float = 0.02,
    constants: FixedConstants = FixedConstants(),
    steps_per_cycle: int = DEFAULT_STEPS_PER_CYCLE,
    options: ModelOptions = PAPER,
    motor: MotorParameters = STAND_IN_MOTOR,
) -> Trajectory:
    """Sample one episode every ``sample_period_s`` from 0 to the duration, with telemetry.

    With the physical model the states have :data:`ucika_sim.physics.episode.PHYSICAL_STATE_NAMES`
    columns (the first four are the body's, as in the paper's; the planar model's
    :data:`ucika_sim.physics.planar.PLANAR_STATE_NAMES`, velocities in the body frame), ``tail`` is
    the achieved motion of a motor-driven tail and ``forces.fin_force_*`` the
    whole tail's force on the body.
    """
    if not isinstance(design, Design):
        raise DesignError("design", design, "must be a ucika_sim.physics.design.Design")
    if not (math.isfinite(sample_period_s) and sample_period_s > 0):
        raise ValueError(f"sample_period_s = {sample_period_s!r} is invalid: must be finite and > 0")
    n_samples = int(math.floor(settings.duration_s / sample_period_s * (1 + 1e-12))) + 1
    if n_samples > 2_000_000:
        raise ValueError(f"sample_period_s = {sample_period_s!r} is invalid: {n_samples} samples is too many")
    times = np.arange(n_samples) * sample_period_s
    if not options.is_paper:
        return _simulate_physical_trajectory(design, settings, times, constants, steps_per_cycle, options, motor)
    samples = np.full((n_samples, ep.STATE_SIZE), np.nan)
    coefficients = model_coefficients(design.as_array(), constants)
    status = _integrate_one(
        coefficients,
        settings.duration_s,
        settings.steady_start_s,
        ep.initial_state(settings),
        int(steps_per_cycle),
        DEFAULT_SPEED_LIMIT_MPS,
        times,
        samples,
        np.full(cycle_x_length(design.frequency_hz, settings.duration_s), np.nan),
        np.empty(ep.STATE_SIZE),
        np.empty(ep.STATE_SIZE),
    )
    tail = harmonic_tail(times, coefficients[0], coefficients[1])
    forces = instant_forces(times, samples[:, ep.VX], samples[:, ep.VY], coefficients, tail)
    return Trajectory(times, samples, forces, tail, EpisodeStatus(status))


def _simulate_physical_trajectory(design, settings, times, constants, steps_per_cycle, options, motor) -> Trajectory:
    from .metrics import whole_cycle_window_start
    from .model import physical_coefficients, physical_instant_forces
    from .physical_batch import N_EXTRAS, integrate_physical_one, launch_states, new_caches, physical_steps_per_cycle

    if options.body_yaw:
        from .planar import PLANAR_STATE_SIZE, planar_coefficients

        coefficients = planar_coefficients(design.as_array()[None, :], options, motor, options.planar, constants)[0]
        n_state = PLANAR_STATE_SIZE
    else:
        coefficients = physical_coefficients(design.as_array(), options, motor, constants)
        n_state = ep.PHYSICAL_STATE_SIZE
    samples = np.full((len(times), n_state), np.nan)
    status = integrate_physical_one(
        coefficients,
        settings.duration_s,
        float(whole_cycle_window_start(np.array([design.frequency_hz]), settings)[0]),
        launch_states(coefficients, n_state, settings.initial_speed_mps)[0],
        int(physical_steps_per_cycle(coefficients[None, :], motor, steps_per_cycle)[0]),
        DEFAULT_SPEED_LIMIT_MPS,
        times,
        samples,
        np.full(cycle_x_length(design.frequency_hz, settings.duration_s), np.nan),
        np.empty(n_state),
        np.empty(n_state),
        np.empty(N_EXTRAS),
        new_caches(1)[0],
    )
    if options.motor:
        theta, dtheta = samples[:, ep.P_THETA], samples[:, ep.P_DTHETA]
        ddtheta = np.gradient(dtheta, times) if len(times) > 1 else np.zeros_like(dtheta)
        tail = (theta, dtheta, ddtheta)
    else:
        tail = harmonic_tail(times, coefficients[0], coefficients[1])
    forces = physical_instant_forces(times, samples[:, ep.P_VX], samples[:, ep.P_VY], tail[0], tail[1], coefficients)
    return Trajectory(times, samples, forces, tail, EpisodeStatus(status))
