"""The reference integrator: scipy's DOP853 (the 7/8-order Runge-Kutta closest
to the paper's Maple method) at tight tolerances, one design at a time.

Slow and simple on purpose: it calls the model's plain Python functions, and
the batch integrator is validated against it.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.integrate import solve_ivp

from . import episode as ep
from .episode import DEFAULT_SPEED_LIMIT_MPS
from .design import Design, FixedConstants
from .metrics import EpisodeMetrics, EpisodeStatus, compute_metrics, cycle_x_length
from .model import N_SWITCHES, harmonic_tail, model_coefficients, motor_drive
from .planar import compiled_planar_derivative


def evaluate_reference(
    design: Design,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    constants: FixedConstants = FixedConstants(),
    rtol: float = 1e-11,
    atol: float = 1e-13,
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS,
) -> EpisodeMetrics:
    """One episode of one design with ``solve_ivp(method="DOP853")``.

    The integration is split at the steady-window start so that both window
    ends are integration end points; x1 at whole tail cycles comes from the
    dense output.
    """
    design_row = design.as_array()
    coefficients = model_coefficients(design_row, constants)

    def derivative(t, state):
        out = np.empty(ep.STATE_SIZE)
        ep.episode_derivative(t, state, coefficients, out)
        return out

    def too_fast(t, state):
        return speed_limit_mps - max(abs(state[ep.VX]), abs(state[ep.VY]))

    too_fast.terminal = True

    frequency = design.frequency_hz
    cycle_x = np.full(cycle_x_length(frequency, settings.duration_s), np.nan)
    cycle_times = np.arange(len(cycle_x)) / frequency
    status = EpisodeStatus.OK
    states = {}
    segment_start = ep.initial_state(settings)
    for t_begin, t_end, key in (
        (0.0, settings.steady_start_s, "steady_start"),
        (settings.steady_start_s, settings.duration_s, "end"),
    ):
        if t_end == t_begin:
            states[key] = segment_start.copy()
            continue
        solution = solve_ivp(
            derivative,
            (t_begin, t_end),
            segment_start,
            method="DOP853",
            rtol=rtol,
            atol=atol,
            dense_output=True,
            events=too_fast,
        )
        if not np.all(np.isfinite(solution.y)):
            status = EpisodeStatus.NON_FINITE
            break
        if solution.status == 1:
            status = EpisodeStatus.DIVERGED
            break
        if solution.status != 0:
            status = EpisodeStatus.NON_FINITE
            break
        inside = (cycle_times >= t_begin) & (cycle_times <= t_end)
        if inside.any():
            cycle_x[inside] = solution.sol(cycle_times[inside])[ep.X]
        segment_start = solution.y[:, -1]
        states[key] = segment_start.copy()
    nan_state = np.full(ep.STATE_SIZE, np.nan)
    batch = compute_metrics(
        design_row[None, :],
        settings,
        states.get("steady_start", nan_state)[None, :],
        states.get("end", nan_state)[None, :],
        cycle_x[None, :],
        [int(status)],
        constants=constants,
    )
    return batch.episode(0)


def evaluate_physical_reference(
    design: Design,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    constants: FixedConstants = FixedConstants(),
    options=None,
    motor=None,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS,
) -> EpisodeMetrics:
    """One physical-model episode with DOP853, every mode change an integration end point.

    The motor's switching functions (:data:`ucika_sim.physics.model.SWITCH_NAMES`) that
    change the dynamics are terminal events: at each, the solver stops, the
    mode flips and a new solve starts from there, so DOP853 never steps across
    a discontinuity. The electrical power's positive part changes no dynamics
    and its sign can flip and flip back within one solver step, which events
    (checked at step ends) miss: it is integrated from the dense output on a
    20 us grid instead, as is the peak current.
    """
    from .metrics import compute_physical_metrics
    from .model import physical_coefficients
    from .model_options import PHYSICAL, STAND_IN_MOTOR

    options = PHYSICAL if options is None else options
    motor = STAND_IN_MOTOR if motor is None else motor
    design_row = design.as_array()
    c = physical_coefficients(design_row, options, motor, constants)
    status, states, cycle_x, peak, window_start = integrate_switched_episode(
        ep.physical_derivative, ep.physical_initial_state(settings), c, design.frequency_hz, settings,
        motor.regeneration_efficiency, rtol, atol, speed_limit_mps,
    )
    nan_state = np.full(ep.PHYSICAL_STATE_SIZE, np.nan)
    batch = compute_physical_metrics(
        design_row[None, :],
        settings,
        np.array([window_start]),
        states.get("window", nan_state)[None, :],
        states.get("end", nan_state)[None, :],
        cycle_x[None, :],
        [int(status)],
        np.array([[peak, np.nan, np.nan]]),
        options,
        motor,
        constants=constants,
    )
    return batch.episode(0)


def _command(t, c, tail_bias_rad):
    """The tail command (angle [rad], rate, acceleration) at t: eq. 1 plus the bias."""
    command, command_rate, command_acceleration = harmonic_tail(t, c[0], c[1])
    return command + tail_bias_rad, command_rate, command_acceleration


def integrate_switched_episode(
    derivative_function, initial_state, c, frequency, settings, regeneration_efficiency,
    rtol, atol, speed_limit_mps, tail_bias_rad=0.0, electrical_grid_s=2e-5, progress_index=ep.P_X,
):
    """Integrate one episode of a model with the motor's switches (physical or planar) by DOP853.

    ``derivative_function(t, y, c, modes, out, switches)`` returns the current [A]
    and follows :func:`ucika_sim.physics.episode.physical_derivative` (the first
    columns of its state are the physical state's). Returns (status, states
    {"window", "end"}, cycle_x, peak current [A], window start [s]).
    """
    from .metrics import whole_cycle_window_start
    from .model import consistent_modes

    size = initial_state.shape[0]
    motor_driven = c[13] > 0
    modes = np.ones(N_SWITCHES)
    state = initial_state.copy()
    if motor_driven:
        command, command_rate, _ = _command(0.0, c, tail_bias_rad)
        consistent_modes(state[ep.P_THETA], state[ep.P_DTHETA], command, command_rate, c, modes)
    else:
        switches = np.empty(N_SWITCHES)
        derivative_function(0.0, state, c, modes, np.empty(size), switches)
        modes[6] = 1.0 if switches[6] >= 0 else -1.0
    electrical_switch = 5
    watched = tuple(k for k in range(N_SWITCHES) if k != electrical_switch) if motor_driven else (6,)
    # The integrand of the counted energy is recomputed below; the state's own column is not used.
    modes[electrical_switch] = 1.0
    pieces = []
    cache = {}

    def evaluate(t, y):
        key = (t, y.tobytes(), modes.tobytes())
        if key not in cache:
            cache.clear()
            out = np.empty(size)
            switches = np.empty(N_SWITCHES)
            current = derivative_function(t, y, c, modes, out, switches)
            cache[key] = (out, switches, current)
        return cache[key]

    def derivative(t, y):
        return evaluate(t, y)[0].copy()

    def make_event(k):
        def event(t, y):
            return evaluate(t, y)[1][k]

        event.terminal = True
        return event

    def too_fast(t, y):
        return speed_limit_mps - max(abs(y[ep.P_VX]), abs(y[ep.P_VY]))

    too_fast.terminal = True
    events = [make_event(k) for k in watched]

    cycle_x = np.full(cycle_x_length(frequency, settings.duration_s), np.nan)
    cycle_times = np.arange(len(cycle_x)) / frequency
    window_start = float(whole_cycle_window_start(np.array([frequency]), settings)[0])
    status = EpisodeStatus.OK
    states = {}
    peak = abs(evaluate(0.0, state)[2])
    t = 0.0
    if window_start == 0.0:
        states["window"] = state.copy()
    for t_stop, key in ((window_start, "window"), (settings.duration_s, "end")):
        while t < t_stop and status == EpisodeStatus.OK:
            for event, k in zip(events, watched):
                # Only a crossing out of the current mode ends the piece.
                event.direction = -1.0 if modes[k] > 0 else 1.0
            solution = solve_ivp(
                derivative, (t, t_stop), state, method="DOP853", rtol=rtol, atol=atol,
                dense_output=True, events=events + [too_fast],
            )
            if not np.all(np.isfinite(solution.y)):
                status = EpisodeStatus.NON_FINITE
                break
            if solution.status == -1:
                status = EpisodeStatus.NON_FINITE
                break
            t_end = float(solution.t[-1])
            if motor_driven and t_end > window_start:
                pieces.append((max(t, window_start), t_end, solution.sol, modes.copy()))
            inside = (cycle_times >= t) & (cycle_times <= t_end)
            if inside.any():
                cycle_x[inside] = solution.sol(cycle_times[inside])[progress_index]
            for t_step, y in zip(solution.t, solution.y.T):
                peak = max(peak, abs(evaluate(t_step, y)[2]))
            state = solution.y[:, -1].copy()
            if solution.status == 1:
                if len(solution.t_events[-1]):
                    status = EpisodeStatus.DIVERGED
                    break
                t_end = min(float(times[0]) for times in solution.t_events[:-1] if len(times))
                state = solution.sol(t_end) if t_end != float(solution.t[-1]) else state
                # The modes after the switch: the signs just past it (several may switch at once).
                probe_step = 1e-9 / frequency
                probe = state + probe_step * evaluate(t_end, state)[0]
                cache.clear()
                if motor_driven:
                    command, command_rate, _ = _command(t_end + probe_step, c, tail_bias_rad)
                    consistent_modes(probe[ep.P_THETA], probe[ep.P_DTHETA], command, command_rate, c, modes)
                    modes[electrical_switch] = 1.0
                else:
                    modes[6] = 1.0 if evaluate(t_end + probe_step, probe)[1][6] >= 0 else -1.0
                cache.clear()
            t = t_end
        if status != EpisodeStatus.OK:
            break
        states[key] = state.copy()
    if motor_driven and "end" in states:
        # counted = int P_el - (1 - eta_regen) int min(P_el, 0): the exact signed integral of
        # the state, less the small negative part from the grid.
        negative = 0.0
        for piece_start, piece_end, sol, piece_modes in pieces:
            n_points = max(3, int(np.ceil((piece_end - piece_start) / electrical_grid_s)) + 1)
            times = np.linspace(piece_start, piece_end, n_points)
            samples = sol(times)
            power, current = _electrical_samples(times, samples[ep.P_THETA], samples[ep.P_DTHETA], c, piece_modes, tail_bias_rad)
            negative += np.trapezoid(np.minimum(power, 0.0), times)
            peak = max(peak, float(np.max(np.abs(current))))
        signed = states["end"][ep.P_ELECTRICAL] - states["window"][ep.P_ELECTRICAL]
        states["window"][ep.P_ELECTRICAL_COUNTED] = 0.0
        states["end"][ep.P_ELECTRICAL_COUNTED] = signed - (1.0 - regeneration_efficiency) * negative
    return status, states, cycle_x, peak, window_start


@numba.njit(cache=True)
def _electrical_samples(times, theta, dtheta, c, modes, tail_bias_rad):
    """Electrical power [W] and current [A] at given tail states, with the voltage and current modes given."""
    power = np.empty(times.shape[0])
    current = np.empty(times.shape[0])
    switches = np.empty(N_SWITCHES)
    for j in range(times.shape[0]):
        command, command_rate, _ = harmonic_tail(times[j], c[0], c[1])
        command += tail_bias_rad
        _, current[j], _, power[j], _, _ = motor_drive(theta[j], dtheta[j], command, command_rate, c, modes, switches)
    return power, current


def evaluate_planar_reference(
    design: Design,
    settings: ep.EpisodeSettings = ep.EpisodeSettings(),
    constants: FixedConstants = FixedConstants(),
    options=None,
    motor=None,
    planar=None,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    speed_limit_mps: float = DEFAULT_SPEED_LIMIT_MPS,
):
    """One planar-model episode with DOP853 (as :func:`evaluate_physical_reference`).

    Returns (metrics, the planar columns filled; the states {"window", "end"}). With the yaw free the
    speed is the mean surge speed and the swim's power the surge drag's
    (:func:`ucika_sim.physics.planar_metrics.physical_view`).
    """
    from .metrics import METRIC_NAMES, PLANAR_METRIC_NAMES, compute_physical_metrics
    from .model_options import PLANAR_MODEL, STAND_IN_MOTOR
    from .planar import PLANAR, PLANAR_STATE_SIZE, SURGE_DISTANCE, BIAS, planar_coefficients, planar_initial_state
    from .planar_metrics import physical_view, planar_metrics, planar_power_balance

    options = PLANAR_MODEL if options is None else options
    motor = STAND_IN_MOTOR if motor is None else motor
    planar = (options.planar or PLANAR) if planar is None else planar
    design_row = design.as_array()
    c = planar_coefficients(design_row, options, motor, planar, constants)
    status, states, cycle_x, peak, window_start = integrate_switched_episode(
        compiled_planar_derivative, planar_initial_state(settings, c), c, design.frequency_hz, settings,
        motor.regeneration_efficiency, rtol, atol, speed_limit_mps, tail_bias_rad=float(c[BIAS]),
        progress_index=SURGE_DISTANCE if planar.yaw_free else ep.P_X,
        # The negative electrical power's grid: at the physical reference's 20 us its trapezoids were
        # 2e-6 of the power on a 4.3 Hz design at 114:1 (the batch, converged, agrees to 2e-9 at 2.5 us).
        electrical_grid_s=2.5e-6,
    )
    nan_state = np.full(PLANAR_STATE_SIZE, np.nan)
    window, end = states.get("window", nan_state), states.get("end", nan_state)
    batch = compute_physical_metrics(
        design_row[None, :], settings, np.array([window_start]),
        physical_view(window[None, :], planar.yaw_free), physical_view(end[None, :], planar.yaw_free), cycle_x[None, :],
        [int(status)], np.array([[peak, np.nan, np.nan]]), options, motor, constants=constants,
    )
    columns = slice(len(METRIC_NAMES) - len(PLANAR_METRIC_NAMES), None)
    batch.values[0, columns] = planar_metrics(window[None, :], end[None, :], np.array([window_start]), settings.duration_s,
                                              constants.body_length_m, np.array([design.frequency_hz]))[0]
    batch.values[0, METRIC_NAMES.index("power_balance_error")] = planar_power_balance(window[None, :], end[None, :])[0]
    if batch.status[0] != EpisodeStatus.OK:
        batch.values[0] = np.nan
    return batch.episode(0), {"window": window, "end": end}
