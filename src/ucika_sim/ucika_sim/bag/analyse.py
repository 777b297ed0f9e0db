"""``ucika-bag analyse``: the swim in a bag, as the project's metrics, a table and plots.

This module turns decoded bag messages into the arrays :mod:`ucika_sim.physics.analysis`
estimates from, finds the design a bag was recorded with, runs the evaluator
on it for ``--compare-with-model``, and draws the plots. It never opens a bag
itself: the caller hands it messages (so the bag code can live anywhere).
The plots are drawn by :mod:`ucika_sim.bag.plots`.

Topics: the pose (``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``,
``TransformStamped`` or ``nav_msgs/Odometry``, e.g. from motion capture), the
tail joint (``sensor_msgs/JointState``, the joint picked by name), and where
recorded the fin force (``geometry_msgs/WrenchStamped``) and the motor driver's
state (``ucika_msgs/MotorState``). Times are the messages' header stamps
(``--time log`` takes the bag's log times instead; so does a topic whose
stamps are all zero). Before anything is estimated the stamps are checked
(:mod:`ucika_sim.bag.stamps`): a stamp far from the rest of its stream, or pose
and tail streams of disjoint times, is refused naming topic, message and
stamp; out-of-order stamps are analysed in stamp order with a warning.
"""

from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass

from ucika_sim.bag import stamps
from ucika_sim.physics import analysis
from ucika_sim.physics.design import DESIGN_FIELDS, Design, FixedConstants
from ucika_sim.physics.episode import EPISODE_MODES

POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TransformStamped",
)
JOINT_TYPE = "sensor_msgs/msg/JointState"
WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
MOTOR_TYPE = "ucika_msgs/msg/MotorState"
DEFAULT_JOINT_NAME = "tail_joint"


class AnalysisError(ValueError):
    """The bag does not hold what an analysis needs (worded for the user)."""


@dataclass
class TopicChoice:
    """Which topic of a bag plays which part (None: not recorded)."""

    pose: str
    joint: str
    fin: str | None = None
    motor: str | None = None


def _pick(topics: dict, types, suffix: str, what: str, flag: str, required: bool):
    candidates = sorted(name for name, kind in topics.items() if kind in types)
    preferred = [name for name in candidates if name.endswith(suffix)]
    if len(preferred) == 1:
        return preferred[0]
    if len(candidates) == 1:
        return candidates[0]
    if not required:
        return None
    if not candidates:
        have = ", ".join(f"{n} [{k}]" for n, k in sorted(topics.items())) or "none"
        raise AnalysisError(f"no {what} topic in this bag (its topics: {have}); name one with {flag}")
    raise AnalysisError(f"several {what} topics ({', '.join(candidates)}); choose one with {flag}")


def choose_topics(topics: dict, pose=None, joint=None, fin=None, motor=None) -> TopicChoice:
    """The topics to analyse among ``{name: type}``: the ones given, else the only one of each type.

    Where several topics have the type, the one named like the simulator's
    (``.../pose``, ``.../joint_states``, ``.../fin_wrench``, ``.../motor_state``) is taken.
    """
    for name, flag, types in (
        (pose, "--pose-topic", POSE_TYPES),
        (joint, "--joint-topic", (JOINT_TYPE,)),
        (fin, "--fin-topic", (WRENCH_TYPE,)),
        (motor, "--motor-topic", (MOTOR_TYPE,)),
    ):
        if name is None:
            continue
        if name not in topics:
            raise AnalysisError(f"{flag} {name}: no such topic in this bag (its topics: {', '.join(sorted(topics)) or 'none'})")
        if topics[name] not in types:
            raise AnalysisError(f"{flag} {name}: its type is {topics[name] or 'unknown'}, not {' or '.join(types)}")
    return TopicChoice(
        pose=pose or _pick(topics, POSE_TYPES, "/pose", "pose", "--pose-topic", True),
        joint=joint or _pick(topics, (JOINT_TYPE,), "/joint_states", "JointState", "--joint-topic", True),
        fin=fin or _pick(topics, (WRENCH_TYPE,), "/fin_wrench", "fin force", "--fin-topic", False),
        motor=motor or _pick(topics, (MOTOR_TYPE,), "/motor_state", "motor state", "--motor-topic", False),
    )


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _position(type_name: str, message):
    if type_name.endswith("/Odometry") or type_name.endswith("/PoseWithCovarianceStamped"):
        return message.pose.pose.position
    if type_name.endswith("/TransformStamped"):
        return message.transform.translation
    return message.pose.position


#: The arrays a SwimRecord keeps of each stream it reads: the stream's times [s], then its values (SI units).
STREAM_ARRAYS = {
    "pose": ("pose_time_s", "x_m", "y_m"),
    "joint": ("joint_time_s", "tail_angle_rad", "tail_velocity_rad_s", "tail_effort_nm"),
    "fin": ("fin_time_s", "fin_force_x_n", "fin_force_y_n"),
    "motor": ("motor_time_s", "electrical_power_w"),
}


class SwimRecord:
    """The arrays of one recorded swim, as lists named in :data:`STREAM_ARRAYS` (empty where not
    recorded); ``message_index``, for each stream the index of each sample's message on its topic;
    ``joint_names_seen``, the joints the JointState topic named; ``warnings``, what the stamp
    checks found and let pass (see :func:`check_stamps`)."""

    def __init__(self):
        for names in STREAM_ARRAYS.values():
            for name in names:
                setattr(self, name, [])
        self.message_index = {stream: [] for stream in STREAM_ARRAYS}
        self.joint_names_seen = set()
        self.warnings = []

    def add(self, stream: str, index: int, time_s: float, *values) -> None:
        """One sample of a stream: its message's index on the topic, its time and its values in the
        order of STREAM_ARRAYS (as floats: a field that is not a number is a TypeError or ValueError)."""
        numbers = [float(value) for value in (time_s, *values)]
        for name, value in zip(STREAM_ARRAYS[stream], numbers, strict=True):
            getattr(self, name).append(value)
        self.message_index[stream].append(index)


def _joint_sample(message, joint_name: str, record: SwimRecord):
    """(index of the tail joint in a JointState, or None to skip the message)."""
    names = list(message.name)
    record.joint_names_seen.update(str(name) for name in names)
    if joint_name in names:
        index = names.index(joint_name)
    elif len(message.position) == 1 and len(names) <= 1:
        index = 0
    else:
        return None
    return index if index < len(message.position) else None


def collect_swim(messages, choice: TopicChoice, joint_name: str = DEFAULT_JOINT_NAME, time_source: str = "stamp") -> SwimRecord:
    """Arrays of the chosen topics from ``(topic, type_name, time_ns, message)`` tuples.

    A JointState without the named joint is skipped, except that a message
    with a single joint stands for the tail whatever its name. Rate and
    effort count only where every message of the joint carried them. A
    message without the fields its type names (a schema that lies about the
    type) is an :class:`AnalysisError` naming the topic and the message.
    """
    record = SwimRecord()
    logged = {stream: [] for stream in STREAM_ARRAYS}
    counts = {}
    rate_complete = effort_complete = True
    for topic, type_name, time_ns, message in messages:
        index = counts[topic] = counts.get(topic, -1) + 1

        def add(stream, *values):
            use_stamp = time_source == "stamp" and hasattr(message, "header")
            stamp = _seconds(message.header.stamp) if use_stamp else time_ns * 1e-9
            record.add(stream, index, stamp, *values)
            logged[stream].append(time_ns * 1e-9)

        try:
            if topic == choice.pose:
                position = _position(type_name, message)
                add("pose", position.x, position.y)
            elif topic == choice.joint:
                k = _joint_sample(message, joint_name, record)
                if k is None:
                    continue
                rate_complete &= k < len(message.velocity)
                effort_complete &= k < len(message.effort)
                add(
                    "joint",
                    message.position[k],
                    message.velocity[k] if k < len(message.velocity) else math.nan,
                    message.effort[k] if k < len(message.effort) else math.nan,
                )
            elif topic == choice.fin:
                add("fin", message.wrench.force.x, message.wrench.force.y)
            elif topic == choice.motor:
                add("motor", message.electrical_power_w)
        except (AttributeError, TypeError, ValueError) as error:
            # the schema's name promised these fields; the schema's text (which decoded it) did not hold them
            raise AnalysisError(f"{topic}: message {index} does not hold what a {type_name} holds ({error})") from None
    for stream, log_times in logged.items():
        # a driver that never sets the stamp (all zero): when each message was logged
        time_name = STREAM_ARRAYS[stream][0]
        if not any(getattr(record, time_name)):
            setattr(record, time_name, log_times)
    if not (rate_complete and effort_complete):
        record.tail_velocity_rad_s, record.tail_effort_nm = [], []
    return record


def check_stamps(record: SwimRecord, choice: TopicChoice) -> list:
    """Check the record's stamps (:mod:`ucika_sim.bag.stamps`): an outlying stamp or disjoint pose
    and tail streams are an :class:`AnalysisError`; out-of-order stamps are kept (the estimators
    sort by time) and their warnings returned, and kept in ``record.warnings``."""
    streams = {
        stream: stamps.Stream.of(getattr(choice, stream), getattr(record, names[0]), record.message_index[stream])
        for stream, names in STREAM_ARRAYS.items()
        if getattr(record, names[0])
    }
    try:
        record.warnings = stamps.check_streams(streams)
    except stamps.StampError as error:
        raise AnalysisError(str(error)) from None
    return record.warnings


@dataclass
class SwimContext:
    """What a bag was recorded with, where known: the design, the model and the episode timing."""

    design: Design | None = None
    settings: dict | None = None  # a run's settings (RunSettings.to_dict()), None when unknown
    source: str = ""

    @property
    def steady_start_s(self):
        return (self.settings or {}).get("episode", {}).get("steady_start_s")


#: How a run's settings write a non-finite number (JSON has none): the only text taken for one.
NON_FINITE_TEXT = ("inf", "-inf", "nan")


def _shown(value) -> str:
    """A JSON value as it was written, cut short."""
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _json_number(value, what: str, non_finite_text: bool = False) -> float:
    """A JSON number as a float; a string, a boolean, a list or an integer too large for a float
    is refused (``"0.3"`` or ``true`` is a design file gone wrong, not a value), except
    :data:`NON_FINITE_TEXT` where ``non_finite_text``."""
    if non_finite_text and value in NON_FINITE_TEXT:
        return float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AnalysisError(f"{what} is {_shown(value)}, not a number")
    try:
        return float(value)
    except OverflowError:
        raise AnalysisError(f"{what} is an integer of {len(str(value))} digits, too large for a number") from None


def _design(fields: dict) -> Design:
    missing = [name for name in DESIGN_FIELDS[:7] if name not in fields]
    if missing:
        raise AnalysisError(f"the design lacks {missing[0]}")
    values = [_json_number(fields[name], name) for name in DESIGN_FIELDS[:7]]
    if "gear_ratio" in fields:
        values.append(_json_number(fields["gear_ratio"], "gear_ratio"))
    try:
        return Design(*values)
    except (TypeError, ValueError) as error:
        raise AnalysisError(str(error)) from None


#: The parts of a run's settings analyse reads, and which of them hold only numbers.
SETTINGS_PARTS = {"episode": True, "motor": True, "model": False}
#: The words among those numbers, and the values each may take.
SETTINGS_WORDS = {("episode", "episode_mode"): EPISODE_MODES}


def _settings(settings) -> dict | None:
    """A run's settings, each part analyse reads checked to be an object (of numbers where it must be)."""
    if settings is None:
        return None
    if not isinstance(settings, dict):
        raise AnalysisError(f"settings is {_shown(settings)}, not a JSON object")
    for part, numbers_only in SETTINGS_PARTS.items():
        value = settings.get(part, {})
        if not isinstance(value, dict):
            raise AnalysisError(f"settings.{part} is {_shown(value)}, not a JSON object")
        if numbers_only:
            for key, item in value.items():
                words = SETTINGS_WORDS.get((part, key))
                if words is None:
                    _json_number(item, f"settings.{part}.{key}", non_finite_text=True)
                elif item not in words:
                    raise AnalysisError(f"settings.{part}.{key} is {_shown(item)}, not one of {', '.join(words)}")
    return settings or None


def load_context(bag_path, design_file=None) -> SwimContext:
    """The design and settings of a swim: from ``design_file`` (a run's summary.json or a
    ``{field: value}`` design), else from the summary.json of the run folder the bag is in
    (``runs/<run>/replay``), else unknown. Design fields and the settings' episode and motor
    values must be JSON numbers."""
    if design_file is not None:
        path = pathlib.Path(design_file)
    else:
        folder = pathlib.Path(bag_path)
        folder = folder.parent if folder.is_file() else folder
        path = folder.parent / "summary.json"
        if not path.is_file():
            return SwimContext()
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise AnalysisError(f"{path}: not a readable JSON design ({error})") from None
    if not isinstance(data, dict):
        raise AnalysisError(f"{path}: not a JSON object")
    fields = data.get("best_design", data) if "best_design" in data else data
    if not isinstance(fields, dict):
        raise AnalysisError(f"{path}: the run found no design (best_design is empty)")
    try:
        return SwimContext(design=_design(fields), settings=_settings(data.get("settings")), source=str(path))
    except AnalysisError as error:
        raise AnalysisError(f"{path}: {error}") from None


def estimate(record: SwimRecord, choice: TopicChoice, context: SwimContext, steady_start_s=None, time_origin_s=None):
    """The :class:`ucika_sim.physics.analysis.SwimEstimate` of a record."""
    if len(record.pose_time_s) < analysis.MIN_SAMPLES:
        raise AnalysisError(f"{choice.pose}: {len(record.pose_time_s)} poses, need at least {analysis.MIN_SAMPLES}")
    if len(record.joint_time_s) < analysis.MIN_SAMPLES:
        seen = ", ".join(sorted(record.joint_names_seen)) or "none"
        raise AnalysisError(
            f"{choice.joint}: {len(record.joint_time_s)} samples of the tail joint (joints seen: {seen}); name it with --joint-name"
        )
    design = context.design
    steady = steady_start_s if steady_start_s is not None else context.steady_start_s
    try:
        return analysis.estimate_swim(
            record.pose_time_s,
            record.x_m,
            record.y_m,
            record.joint_time_s,
            record.tail_angle_rad,
            steady_start_s=steady,
            time_origin_s=time_origin_s,
            peduncle_length_m=design.peduncle_length_m if design else None,
            fin_half_chord_m=design.fin_half_chord_m if design else None,
            body_length_m=FixedConstants().body_length_m,
            tail_velocity_rad_s=record.tail_velocity_rad_s or None,
            tail_effort_nm=record.tail_effort_nm or None,
            fin_force=(record.fin_time_s, record.fin_force_x_n, record.fin_force_y_n) if record.fin_time_s else None,
            electrical_power=(record.motor_time_s, record.electrical_power_w) if record.motor_time_s else None,
        )
    except analysis.SignalError as error:
        raise AnalysisError(str(error)) from None


#: Rows of the table: estimate field, label, unit, the evaluator's metric (``design:`` a design
#: field, ``model:`` a force from the model's trajectory).
ROWS = (
    ("tail_frequency_hz", "tail frequency", "Hz", "design:frequency_hz"),
    ("tail_amplitude_rad", "tail amplitude", "rad", "tail_amplitude"),
    ("mean_speed_mps", "mean steady speed", "m/s", "mean_speed"),
    ("speed_body_lengths", "speed", "body lengths/s", "speed_body_lengths"),
    ("time_to_steady_s", "time to steady", "s", "time_to_steady"),
    ("y_offset_m", "Y offset", "m", "y_offset"),
    ("y_fluctuation_m", "Y fluctuation (std)", "m", "y_fluctuation"),
    ("strouhal", "Strouhal number (2 f l2 sin A / U)", "", "strouhal"),
    ("strouhal_trailing_edge", "Strouhal number, trailing edge", "", "strouhal_trailing_edge"),
    ("mean_fin_force_x_n", "mean fin force X (steady window)", "N", "model:mean_fin_force_x_n"),
    ("rms_fin_force_y_n", "RMS fin force Y (steady window)", "N", "model:rms_fin_force_y_n"),
    ("mean_tail_power_w", "mean tail power (torque x rate)", "W", "mean_motor_power"),
    ("mean_electrical_power_w", "mean electrical power", "W", "mean_electrical_power"),
)


@dataclass
class ModelComparison:
    """The evaluator's view of the same design: metrics, and a sampled trajectory for the plots."""

    values: dict  # estimate field -> model value
    trajectory: object  # ucika_sim.physics.batch.Trajectory
    model_name: str


def simulate_model(context: SwimContext, estimate_: analysis.SwimEstimate, model: str | None = None) -> ModelComparison:
    """Run the project's evaluator on the bag's design, timed like the bag's swim."""
    from ucika_sim.physics.batch import evaluate_batch, simulate_trajectory
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.physics.model_options import PRESETS, STAND_IN_MOTOR, ModelOptions, MotorParameters

    if context.design is None:
        raise AnalysisError("--compare-with-model needs the design: give --design FILE (a run's summary.json or a JSON design)")
    settings = context.settings or {}
    try:
        if model is not None:
            options, motor = PRESETS[model], STAND_IN_MOTOR
        elif settings:
            options = ModelOptions(**settings.get("model", {}))
            motor = MotorParameters(**{key: float(value) for key, value in settings.get("motor", {}).items()})
        else:
            options, motor = PRESETS["paper"], STAND_IN_MOTOR
        episode = settings.get("episode", {})
        timing = EpisodeSettings(
            duration_s=episode.get("duration_s", estimate_.record_s),
            steady_start_s=episode.get("steady_start_s", estimate_.window_start_s),
            initial_speed_mps=episode.get("initial_speed_mps", EpisodeSettings().initial_speed_mps),
        )
    except (TypeError, ValueError, OverflowError) as error:
        raise AnalysisError(f"{context.source or 'the design'}: {error}") from None
    metrics = evaluate_batch([context.design], timing, options=options, motor=motor).episode(0)
    if not metrics.ok:
        raise AnalysisError(f"the model's episode of this design failed: {metrics.status} {metrics.message}")
    trajectory = simulate_trajectory(context.design, timing, sample_period_s=0.005, options=options, motor=motor)
    start, end = estimate_.window_start_s, min(estimate_.window_end_s, timing.duration_s)
    values = {}
    for name, _label, _unit, source in ROWS:
        if source.startswith("design:"):
            values[name] = float(getattr(context.design, source.split(":", 1)[1]))
        elif source == "model:mean_fin_force_x_n":
            values[name] = analysis.window_mean(trajectory.time_s, trajectory.forces.fin_force_x_n, start, end)
        elif source == "model:rms_fin_force_y_n":
            values[name] = math.sqrt(analysis.window_mean(trajectory.time_s, trajectory.forces.fin_force_y_n**2, start, end))
        else:
            values[name] = float(getattr(metrics, source))
    return ModelComparison(values, trajectory, options.family)


def _number(value: float) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.6g}"


def format_table(estimate_: analysis.SwimEstimate, comparison: ModelComparison | None = None) -> str:
    """The estimate as an aligned text table, with the model's values and the difference when given."""
    values = estimate_.to_dict()
    header = ["metric", "unit", "bag"] + ([f"model ({comparison.model_name})", "difference"] if comparison else [])
    rows = []
    for name, label, unit, _source in ROWS:
        row = [label, unit, _number(values[name])]
        if comparison:
            model = comparison.values.get(name, math.nan)
            bag_value = values[name]
            diff = (bag_value - model) / abs(model) * 100 if math.isfinite(model) and model != 0 and math.isfinite(bag_value) else math.nan
            row += [_number(model), "-" if not math.isfinite(diff) else f"{diff:+.2f}%"]
        rows.append(row)
    widths = [max(len(r[k]) for r in rows + [header]) for k in range(len(header))]
    lines = ["  ".join(cell.ljust(widths[k]) if k < 2 else cell.rjust(widths[k]) for k, cell in enumerate(r)) for r in [header] + rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(
        f"steady window {estimate_.window_start_s:.3f} to {estimate_.window_end_s:.3f} s of {estimate_.record_s:.3f} s recorded"
    )
    return "\n".join(lines)


def result_dict(estimate_: analysis.SwimEstimate, choice: TopicChoice, comparison: ModelComparison | None, warnings=()) -> dict:
    """The analysis as JSON-ready data (NaN as null), with the stamp checks' warnings."""

    def clean(value):
        return value if not isinstance(value, float) or math.isfinite(value) else None

    data = {"topics": vars(choice), "bag": {k: clean(v) for k, v in estimate_.to_dict().items()}, "warnings": list(warnings)}
    if comparison:
        data["model"] = {k: clean(v) for k, v in comparison.values.items()}
        data["model_name"] = comparison.model_name
    return data

