"""Translation between ucika_msgs / builtin messages and the plain core types.

Part of the ROS shell: imports generated message classes, never rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from ucika_msgs.msg import Design as DesignMsg
from ucika_msgs.msg import EpisodeOutcome, EpisodeTrajectory
from ucika_msgs.msg import ModelOptions as ModelOptionsMsg
from ucika_msgs.msg import MotorParameters as MotorParametersMsg

from ucika_sim.physics.batch import Trajectory
from ucika_sim.physics.design import DESIGN_FIELDS, Design, as_full_designs
from ucika_sim.physics.metrics import OBJECTIVES, BatchMetrics
from ucika_sim.physics.model_options import ModelOptions, MotorParameters

#: EpisodeOutcome field for each core metric name.
OUTCOME_FIELDS = {
    "mean_speed": "mean_speed_mps",
    "mean_thrust": "mean_thrust_n",
    "eta_paper": "eta_paper",
    "eta_froude": "eta_froude",
    "eta_froude_no_regen": "eta_froude_no_regen",
    "mean_motor_power": "mean_motor_power_w",
    "strouhal": "strouhal",
    "speed_body_lengths": "speed_body_lengths_per_s",
    "time_to_steady": "time_to_steady_s",
    "y_offset": "y_offset_m",
    "y_fluctuation": "y_fluctuation_m",
    "mean_electrical_power": "mean_electrical_power_w",
    "eta_electrical": "eta_electrical",
    "cost_of_transport": "cost_of_transport",
    "cost_of_transport_j_per_kg_m": "cost_of_transport_j_per_kg_m",
    "energy_per_metre": "energy_per_metre_j_per_m",
    "tail_amplitude": "tail_amplitude_rad",
    "tracking_error_rms": "tracking_error_rms_rad",
    "tracking_error_ratio": "tracking_error_ratio",
    "voltage_saturation_fraction": "voltage_saturation_fraction",
    "current_saturation_fraction": "current_saturation_fraction",
    "peak_current": "peak_current_a",
    "rms_current": "rms_current_a",
    "rms_current_ratio": "rms_current_ratio",
    "strouhal_trailing_edge": "strouhal_trailing_edge",
    "power_balance_error": "power_balance_error",
    "yaw_amplitude": "yaw_amplitude_rad",
    "mean_heading": "mean_heading_rad",
    "turn_rate": "turn_rate_rad_s",
    "path_speed": "path_speed_mps",
    "turning_radius": "turning_radius_m",
    "head_excursion": "head_excursion_m",
    "tail_tip_excursion": "tail_tip_excursion_m",
    "tail_tip_excursion_body_lengths": "tail_tip_excursion_body_lengths",
}


def model_options_msg(options: ModelOptions) -> ModelOptionsMsg:
    return ModelOptionsMsg(**options.to_dict())


def model_options_from_msg(msg: ModelOptionsMsg) -> ModelOptions:
    """The request's model; ValueError names a bad field. A message of an older definition (a bag's)
    lacks the newer fields: they take their defaults, which are what that definition meant."""
    defaults = ModelOptions()
    return ModelOptions(**{field: getattr(msg, field, getattr(defaults, field)) for field in ModelOptions.__dataclass_fields__})


def motor_msg(motor: MotorParameters) -> MotorParametersMsg:
    return MotorParametersMsg(**motor.to_dict())


def motor_from_msg(msg: MotorParametersMsg) -> MotorParameters:
    """The request's motor; ValueError names a bad field."""
    return MotorParameters(**{field: getattr(msg, field) for field in MotorParameters.__dataclass_fields__})


def design_to_msg(design) -> DesignMsg:
    """A Design, or a row in DESIGN_FIELDS order (7 values: the default gear ratio), as a ucika_msgs/Design."""
    row = design.as_array() if isinstance(design, Design) else as_full_designs(np.asarray(design, dtype=float))
    return DesignMsg(**{name: float(value) for name, value in zip(DESIGN_FIELDS, row)})


def design_row(msg: DesignMsg) -> np.ndarray:
    """A ucika_msgs/Design as a row of shape (8,), unvalidated (the evaluator validates)."""
    return np.array([getattr(msg, name) for name in DESIGN_FIELDS], dtype=float)


def seconds_to_time(seconds: float) -> Time:
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def nanoseconds_to_time(nanoseconds: int) -> Time:
    """An integer time [ns] as builtin_interfaces/Time, exactly (a float would lose the nanoseconds of a wall-clock time)."""
    nanoseconds = int(nanoseconds)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def time_to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def outcome_msg(batch: BatchMetrics, index: int, objective: str, settings) -> EpisodeOutcome:
    """Row ``index`` of a batch result as an EpisodeOutcome (failed episodes: NaN metrics, a status and a message);
    ``settings`` the batch's EpisodeSettings."""
    outcome = EpisodeOutcome(
        design=design_to_msg(batch.designs[index]),
        duration_s=float(settings.duration_s),
        steady_start_s=float(settings.steady_start_s),
        episode_mode=settings.episode_mode,
        status=int(batch.status[index]),
        message=batch.messages[index],
    )
    if batch.periodic is not None:
        outcome.periodic_periods = int(batch.periodic.periods[index])
        outcome.periodic_fallback = bool(batch.periodic.fallback[index])
        outcome.periodic_converged = bool(batch.periodic.converged[index])
    for name, field in OUTCOME_FIELDS.items():
        setattr(outcome, field, float(batch[name][index]))
    outcome.objective_value = float(batch.objective(objective)[index])
    return outcome


def invalid_request_outcome(
    reason: str, design_msg: DesignMsg, duration_s: float, steady_start_s: float, status: int = EpisodeOutcome.STATUS_INVALID_REQUEST
) -> EpisodeOutcome:
    """An outcome for a request that could not be run at all (or, with STATUS_WORKER_FAILED, failed in the node)."""
    outcome = EpisodeOutcome(
        design=design_msg,
        duration_s=float(duration_s) if math.isfinite(duration_s) else 0.0,
        steady_start_s=float(steady_start_s) if math.isfinite(steady_start_s) else 0.0,
        status=status,
        message=reason,
    )
    for field in list(OUTCOME_FIELDS.values()) + ["objective_value"]:
        setattr(outcome, field, math.nan)
    return outcome


def check_objective(objective: str) -> None:
    if objective not in OBJECTIVES:
        raise ValueError(f"objective = {objective!r} is invalid: choose one of {', '.join(OBJECTIVES)}")


def trajectory_msg(trajectory: Trajectory, sample_period_s: float) -> EpisodeTrajectory:
    forces = trajectory.forces
    heading = trajectory.heading_rad
    cos_psi, sin_psi = np.cos(heading), np.sin(heading)

    def world(x, y):  # the planar model's body-frame vectors in the world frame (a held heading: unchanged)
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        return (cos_psi * x - sin_psi * y).tolist(), (sin_psi * x + cos_psi * y).tolist()

    vx, vy = world(trajectory.vx_mps, trajectory.vy_mps)
    force_x, force_y = world(forces.fin_force_x_n, forces.fin_force_y_n)
    return EpisodeTrajectory(
        sample_period_s=float(sample_period_s),
        time_s=trajectory.time_s.tolist(),
        x_m=trajectory.x_m.tolist(),
        y_m=trajectory.y_m.tolist(),
        vx_mps=vx,
        vy_mps=vy,
        heading_rad=heading.tolist(),
        tail_angle_rad=np.asarray(trajectory.tail[0], dtype=float).tolist(),
        tail_velocity_rad_s=np.asarray(trajectory.tail[1], dtype=float).tolist(),
        fin_force_x_n=force_x,
        fin_force_y_n=force_y,
        joint_torque_nm=np.asarray(forces.joint_torque_nm, dtype=float).tolist(),
    )
