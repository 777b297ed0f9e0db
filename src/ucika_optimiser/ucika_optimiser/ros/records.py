"""Translation between the optimiser's core records and ROS messages (the shell side).

Imports generated message classes, never rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from ucika_msgs.msg import EpisodeOutcome, OptimiserProgress, ParetoFront, SwarmState
from ucika_sim.ros import conversions as conv
from ucika_sim.physics.design import Design, FixedConstants
from ucika_sim.visual.fish_geometry import FishGeometry, fin_trailing_edge_xy
from ucika_sim.physics.metrics import METRIC_NAMES
from ucika_sim.physics.model_options import ModelOptions
from ucika_sim.visual.markers import MovingTransforms, fish_markers, static_transforms
from ucika_sim.visual.urdf import LinkNames, robot_urdf

from ucika_optimiser.dispatch import WorkerEvent
from ucika_optimiser.run import EpisodeRecord, IterationReport, RunSettings

#: Topics of a run bag.
EPISODES_TOPIC = "/optimiser/episodes"
SWARM_TOPIC = "/optimiser/swarm"
PROGRESS_TOPIC = "/optimiser/progress"
EVENTS_TOPIC = "/optimiser/events"
SETTINGS_TOPIC = "/optimiser/settings"
BEST_POSE_TOPIC = "/best/pose"
BEST_TWIST_TOPIC = "/best/twist"
BEST_JOINT_TOPIC = "/best/joint_states"
BEST_WRENCH_TOPIC = "/best/fin_wrench"
#: The best design drawn: its TF tree on the standard topics (the bag holds one fish), its URDF and markers.
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
BEST_DESCRIPTION_TOPIC = "/best/robot_description"
BEST_MARKERS_TOPIC = "/best/markers"
#: The best swim's simulated time in the run bag, as ``ros2 bag play --clock`` would publish it.
CLOCK_TOPIC = "/clock"
#: Markers of the best trajectory every this many seconds (body, tail and fin follow the TF between
#: them), with a trail this long sampled at most at this rate: with the TF, about 0.55 MB for 30 s.
BEST_MARKER_PERIOD_S = 0.5
BEST_TRAIL_S = 2.0
BEST_TRAIL_SAMPLE_PERIOD_S = 0.04


#: Metrics that bags written before them lack, each derived from the metrics they have.
DERIVED_FOR_OLD_BAGS = {
    "energy_per_metre": lambda metrics: metrics["mean_electrical_power"] / metrics["mean_speed"] if metrics["mean_speed"] else math.nan,
}


def record_from_outcome(outcome: EpisodeOutcome, worker: str = "") -> EpisodeRecord:
    """The record of an outcome, live or read from a bag (a bag older than a metric gets it derived)."""
    metrics = {name: float(getattr(outcome, conv.OUTCOME_FIELDS[name], math.nan)) for name in METRIC_NAMES}
    for name, derive in DERIVED_FOR_OLD_BAGS.items():
        if not hasattr(outcome, conv.OUTCOME_FIELDS[name]):
            metrics[name] = derive(metrics)
    periodic = getattr(outcome, "episode_mode", "window") == "periodic"
    return EpisodeRecord(
        design=conv.design_row(outcome.design), metrics=metrics, status=int(outcome.status), message=outcome.message, worker=worker,
        periodic_converged=bool(outcome.periodic_converged) if periodic else True,
        periodic_fallback=bool(outcome.periodic_fallback) if periodic else False,
    )


def outcome_from_record(record: EpisodeRecord, settings: RunSettings, objective_value: float) -> EpisodeOutcome:
    outcome = EpisodeOutcome(
        design=conv.design_to_msg(record.design),
        duration_s=settings.episode.duration_s,
        steady_start_s=settings.episode.steady_start_s,
        episode_mode=settings.episode.episode_mode,
        periodic_converged=record.periodic_converged,
        periodic_fallback=record.periodic_fallback,
        status=int(record.status),
        message=record.message,
        objective_value=float(objective_value),
    )
    for name, field in conv.OUTCOME_FIELDS.items():
        setattr(outcome, field, float(record.metrics[name]))
    return outcome


def _finite_or_nan(value) -> float:
    return float(value) if value is not None and np.isfinite(value) else float("nan")


def swarm_msg(report: IterationReport, stamp) -> SwarmState:
    snapshot = report.snapshot
    best = snapshot["global_best_position"]
    return SwarmState(
        header=_header(stamp),
        iteration=report.iteration,
        positions=[conv.design_to_msg(row) for row in snapshot["positions"]],
        objective_values=[float(value) for value in report.values],
        personal_best=[conv.design_to_msg(row) for row in snapshot["personal_best_positions"]],
        personal_best_values=[float(value) for value in snapshot["personal_best_values"]],
        global_best=conv.design_to_msg(best) if best is not None else conv.design_to_msg(np.full(len(conv.DESIGN_FIELDS), np.nan)),
        global_best_value=_finite_or_nan(snapshot["global_best_value"]),
    )


def progress_msg(report: IterationReport, settings: RunSettings, stamp) -> OptimiserProgress:
    best = report.best_design
    return OptimiserProgress(
        header=_header(stamp),
        iteration=report.iteration,
        iterations_total=settings.iterations_total,
        episodes_done=report.episodes_done,
        episodes_total=settings.episodes_total,
        objective=settings.objective,
        best_objective=_finite_or_nan(report.best_value),
        best_design=conv.design_to_msg(best) if best is not None else conv.design_to_msg(np.full(len(conv.DESIGN_FIELDS), np.nan)),
    )


def event_msg(event: WorkerEvent) -> DiagnosticStatus:
    return DiagnosticStatus(
        level=DiagnosticStatus.WARN if event.kind != "no_workers" else DiagnosticStatus.ERROR,
        name=f"optimiser: worker {event.worker or '(none)'}",
        message=event.message,
        hardware_id=event.worker,
        values=[KeyValue(key="kind", value=event.kind), KeyValue(key="designs", value=str(event.designs))],
    )


def _header(stamp):
    return Header(stamp=stamp)


def trajectory_messages(trajectory, base_frame="base_link", odom_frame="odom", joint_name="tail_joint", design=None, options=None, start_ns=0):
    """Per sample of an EpisodeTrajectory: (time_s, [(topic, message), ...]) for the run bag.

    Every header is stamped ``start_ns`` + the sample's time, and each sample
    starts with a ``/clock`` of that time: the run bag logs the swim at those
    times too, so one time base serves its log times, its stamps and a
    simulated-time playback (tf drops transforms stamped far from /clock).
    With ``design`` (a Design or a row of it), the fish drawn too: ``/tf`` each
    sample, ``/tf_static`` and ``/best/robot_description`` first, and
    ``/best/markers`` every BEST_MARKER_PERIOD_S (:func:`trajectory_visuals`).
    """
    visuals = {}
    if design is not None:
        names = LinkNames(odom=odom_frame, base=base_frame, tail_joint=joint_name)
        visuals = dict(trajectory_visuals(trajectory, design, options or ModelOptions(), names, start_ns))
    heading = trajectory_heading(trajectory)
    velocity = body_frame(heading, trajectory.vx_mps, trajectory.vy_mps)
    fin_force = body_frame(heading, trajectory.fin_force_x_n, trajectory.fin_force_y_n)
    for k, t in enumerate(trajectory.time_s):
        stamp = sample_stamp(start_ns, t)
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, odom_frame
        pose.pose.position.x, pose.pose.position.y = trajectory.x_m[k], trajectory.y_m[k]
        pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.5 * heading[k]), math.cos(0.5 * heading[k])
        twist = TwistStamped()
        twist.header.stamp, twist.header.frame_id = stamp, base_frame
        twist.twist.linear.x, twist.twist.linear.y = velocity[k]
        joint = JointState(name=[joint_name], position=[trajectory.tail_angle_rad[k]], velocity=[trajectory.tail_velocity_rad_s[k]])
        joint.effort = [trajectory.joint_torque_nm[k]]
        joint.header.stamp = stamp
        wrench = WrenchStamped()
        wrench.header.stamp, wrench.header.frame_id = stamp, base_frame
        wrench.wrench.force.x, wrench.wrench.force.y = fin_force[k]
        yield t, [(CLOCK_TOPIC, Clock(clock=stamp)), (BEST_POSE_TOPIC, pose), (BEST_TWIST_TOPIC, twist), (BEST_JOINT_TOPIC, joint), (BEST_WRENCH_TOPIC, wrench)] + visuals.get(k, [])


def sample_stamp(start_ns: int, time_s: float):
    """The stamp of a sample ``time_s`` [s] into a swim that starts at ``start_ns`` [ns]."""
    return conv.nanoseconds_to_time(int(start_ns) + int(round(float(time_s) * 1e9)))


def trajectory_heading(trajectory) -> np.ndarray:
    """The heading [rad] of an EpisodeTrajectory, shape (m,): zeros for one of a model that holds it, or
    of a bag recorded before the field existed."""
    heading = np.asarray(getattr(trajectory, "heading_rad", []), dtype=float)
    return heading if len(heading) == len(trajectory.time_s) else np.zeros(len(trajectory.time_s))


def body_frame(heading, x, y) -> np.ndarray:
    """World-frame vectors (x, y), each (m,), in the body frame of the heading (m,) [rad]: shape (m, 2)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    cos_psi, sin_psi = np.cos(heading), np.sin(heading)
    return np.stack([cos_psi * x + sin_psi * y, -sin_psi * x + cos_psi * y], axis=-1)


def trajectory_visuals(trajectory, design, options: ModelOptions = ModelOptions(), names: LinkNames = LinkNames(), start_ns: int = 0):
    """(sample index, [(topic, message), ...]) of the fish's TF and markers along an EpisodeTrajectory, stamped from ``start_ns``."""
    design = design if isinstance(design, Design) else Design.from_array(design)
    geometry = FishGeometry.from_design(design, FixedConstants(), options.peduncle_height_m)
    time_s = np.asarray(trajectory.time_s, dtype=float)
    x, y = np.asarray(trajectory.x_m, dtype=float), np.asarray(trajectory.y_m, dtype=float)
    theta = np.asarray(trajectory.tail_angle_rad, dtype=float)
    heading = trajectory_heading(trajectory)
    force = body_frame(heading, trajectory.fin_force_x_n, trajectory.fin_force_y_n)  # the arrow is drawn in base_link
    tips = fin_trailing_edge_xy(geometry, x, y, theta, heading)
    period = time_s[1] - time_s[0] if len(time_s) > 1 else BEST_TRAIL_SAMPLE_PERIOD_S
    trail_stride = max(1, int(round(BEST_TRAIL_SAMPLE_PERIOD_S / period)))
    next_marker_s = -np.inf
    for k, t in enumerate(time_s):
        stamp = sample_stamp(start_ns, t)
        messages = []
        if k == 0:
            messages += [(TF_STATIC_TOPIC, static_transforms(geometry, names, stamp)), (BEST_DESCRIPTION_TOPIC, String(data=robot_urdf(geometry, names)))]
        messages.append((TF_TOPIC, MovingTransforms(geometry, names).update(stamp, x[k], y[k], theta[k], heading[k])))
        if t >= next_marker_s - 1e-9:
            next_marker_s = t + BEST_MARKER_PERIOD_S
            recent = np.flatnonzero((time_s >= t - BEST_TRAIL_S) & (time_s <= t))[::-1][::trail_stride][::-1]
            trail = tips[recent] if len(recent) >= 2 else None
            markers = fish_markers(geometry, names, stamp, theta[k], force[k], trail, options.fin_force_at_mid_chord)
            messages.append((BEST_MARKERS_TOPIC, markers))
        yield k, messages


FRONT_TOPIC = "/optimiser/front"
#: What a resumed run records again in full: every iteration, the best trajectory.
REWRITTEN_ON_RESUME = (
    SWARM_TOPIC, PROGRESS_TOPIC, FRONT_TOPIC, BEST_POSE_TOPIC, BEST_TWIST_TOPIC, BEST_JOINT_TOPIC, BEST_WRENCH_TOPIC,
    TF_TOPIC, TF_STATIC_TOPIC, BEST_DESCRIPTION_TOPIC, BEST_MARKERS_TOPIC, CLOCK_TOPIC,
)


def front_msg(iteration: int, front_designs, front_values, objectives, directions, stamp) -> ParetoFront:
    """The current front as ucika_msgs/ParetoFront: designs and a flat row-major (rows x objectives) value array."""
    values = np.asarray(front_values, dtype=float).reshape(-1, len(objectives))
    return ParetoFront(
        header=_header(stamp),
        iteration=int(iteration),
        objective_names=list(objectives),
        directions=list(directions),
        designs=[conv.design_to_msg(row) for row in front_designs],
        rows=int(values.shape[0]),
        objective_values=[float(v) for v in values.ravel()],
    )


def front_from_msg(message):
    """(designs (a, 8), values (a, M)) of a ParetoFront message."""
    values = np.asarray(message.objective_values, dtype=float).reshape(message.rows, len(message.objective_names))
    designs = np.array([conv.design_row(design) for design in message.designs]).reshape(message.rows, -1)
    return designs, values
