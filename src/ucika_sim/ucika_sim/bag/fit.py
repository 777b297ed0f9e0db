"""``ucika-bag fit``: the physical model's fluid coefficients from recorded swims, with a report.

Each bag gives a :class:`ucika_sim.physics.identification.Swim` (its pose and
tail-joint streams, read and checked as ``ucika-bag analyse`` reads them);
the fit (:func:`ucika_sim.physics.identification.fit`) runs on the segments
kept for it and is scored on the ones held out. The outputs are a JSON and a
Markdown report, a plot of recorded against fitted speed and tail angle, and
a ROS parameters file (``fitted_parameters.yaml``) that the simulator takes
with ``--ros-args --params-file`` and ``ucika-main`` with ``--params-file``.
"""

from __future__ import annotations

import json
import math
import pathlib
import time

import numpy as np
import yaml

from ucika_sim import bag
from ucika_sim.physics import identification as idf

from . import analyse

#: Every how many segments one is held out for scoring when no bag is held out as a whole.
HOLD_OUT_EVERY = 4


def read_swim(path, pose_topic=None, joint_topic=None, joint_name=analyse.DEFAULT_JOINT_NAME) -> idf.Swim:
    """The pose and tail streams of one bag (stamps checked as ``analyse`` checks them), in time order."""
    topics = {t["name"]: t["type"] for t in bag.bag_info(path)["topics"]}
    choice = analyse.choose_topics(topics, pose_topic, joint_topic)
    record = analyse.collect_swim(bag.read_bag(path, topics=[choice.pose, choice.joint]), choice, joint_name)
    analyse.check_stamps(record, choice)
    if len(record.joint_time_s) < 20:
        seen = ", ".join(sorted(record.joint_names_seen)) or "none"
        raise analyse.AnalysisError(f"{choice.joint}: {len(record.joint_time_s)} samples of joint {joint_name!r} (joints seen: {seen}), need 20")
    pose_t, x, y = (np.asarray(a, dtype=float) for a in (record.pose_time_s, record.x_m, record.y_m))
    joint_t, theta = (np.asarray(a, dtype=float) for a in (record.joint_time_s, record.tail_angle_rad))
    # a motion-capture dropout (NaN or inf) is no position: left out, as analyse leaves it out
    finite_pose = np.isfinite(pose_t) & np.isfinite(x) & np.isfinite(y)
    finite_joint = np.isfinite(joint_t) & np.isfinite(theta)
    pose_t, x, y, joint_t, theta = pose_t[finite_pose], x[finite_pose], y[finite_pose], joint_t[finite_joint], theta[finite_joint]
    pose = np.argsort(pose_t, kind="stable")
    joint = np.argsort(joint_t, kind="stable")
    pose_t, x, y, joint_t, theta = pose_t[pose], x[pose], y[pose], joint_t[joint], theta[joint]
    # repeated stamps (a driver publishing twice per tick) carry no new information: keep the first
    keep_pose = np.concatenate([[True], np.diff(pose_t) > 0])
    keep_joint = np.concatenate([[True], np.diff(joint_t) > 0])
    try:
        swim = idf.Swim(str(path), pose_t[keep_pose], x[keep_pose], y[keep_pose], joint_t[keep_joint], theta[keep_joint])
    except idf.FitError as error:
        raise analyse.AnalysisError(str(error)) from None
    swim.dropped = int((~finite_pose).sum() + (~finite_joint).sum())
    return swim


def read_motor(path, motor_topic, pose_topic=None, joint_topic=None):
    """(stamps [s], voltage [V], current [A], joint torque [N m]) of a bag's MotorState topic, in time
    order, the samples of a saturated driver left out, or None without 20 others; a message with a
    non-finite value is an AnalysisError naming it."""
    topics = {t["name"]: t["type"] for t in bag.bag_info(path)["topics"]}
    choice = analyse.choose_topics(topics, pose_topic, joint_topic, motor=motor_topic)
    if choice.motor is None:
        return None
    rows = []
    for index, message in enumerate(bag.read_bag(path, topics=[choice.motor])):
        m = message.message
        try:
            row = (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 or message.time_ns * 1e-9,
                   float(m.voltage_v), float(m.current_a), float(m.joint_torque_nm))
            saturated = bool(m.voltage_saturated) or bool(m.current_saturated)
        except (AttributeError, TypeError, ValueError) as error:
            raise analyse.AnalysisError(f"{choice.motor}: message {index} does not hold what a MotorState holds ({error})") from None
        if not all(math.isfinite(v) for v in row):
            raise analyse.AnalysisError(f"{choice.motor}: message {index} holds a non-finite value {row[1:]}")
        if not saturated:  # a saturated driver sets neither V = R i + k_e omega nor its own current
            rows.append(row)
    if len(rows) < 20:
        return None
    rows.sort()
    return tuple(np.array(column) for column in zip(*rows))


def run_fit(bags, design_file=None, names=idf.DEFAULT_FIT, hold_out_bags=(), segment_s=idf.DEFAULT_SEGMENT_S,
            position_noise_m=0.001, angle_noise_rad=0.002, skip_s=0.5, pose_topic=None, joint_topic=None,
            joint_name=analyse.DEFAULT_JOINT_NAME, max_evaluations=400, input_replicates=8, motor=True, motor_topic=None) -> dict:
    """Fit, score and describe; returns the report as a dict (JSON numbers only)."""
    started = time.monotonic()
    context = analyse.load_context(bags[0], design_file)
    if context.design is None:
        raise analyse.AnalysisError("no design for the swim: give --design (a run's summary.json or a JSON object of design fields)")
    problem = idf.FitProblem(context.design, tuple(names), position_noise_m=position_noise_m)
    swims, held_swims, tails, motor_rows = [], [], {}, []
    for path in [*bags, *hold_out_bags]:
        swim = read_swim(path, pose_topic, joint_topic, joint_name)
        (held_swims if path in hold_out_bags else swims).append(swim)
        if np.ptp(swim.tail_angle_rad) < 10.0 * angle_noise_rad:
            raise analyse.AnalysisError(f"{path}: the tail hardly moves (its angle spans {np.ptp(swim.tail_angle_rad):.3g} rad, "
                                        f"less than 10 times the stated noise {angle_noise_rad:g} rad): a swim without a stroke fits nothing")
        tail, tails[str(path)] = idf.tail_model(swim, angle_noise_rad)
        record = read_motor(path, motor_topic, pose_topic, joint_topic) if motor and path not in hold_out_bags else None
        if record is not None:
            inside = (record[0] >= swim.joint_time_s[0] + skip_s) & (record[0] <= swim.joint_time_s[-1])
            motor_rows.append((record[1][inside], record[2][inside], record[3][inside], tail.derivative(1)(record[0][inside])))

    def segments_of(some):
        try:
            return [segment for swim in some for segment in idf.make_segments(swim, segment_s, skip_s=skip_s, angle_noise_rad=angle_noise_rad)]
        except idf.FitError as error:
            raise analyse.AnalysisError(str(error)) from None

    def split(segments):
        """(fitted, held out): without held-out bags, every HOLD_OUT_EVERY-th segment is held out."""
        if hold_out_bags or len(segments) < HOLD_OUT_EVERY:
            return segments, []
        return ([s for k, s in enumerate(segments) if k % HOLD_OUT_EVERY != HOLD_OUT_EVERY - 1],
                segments[HOLD_OUT_EVERY - 1::HOLD_OUT_EVERY])

    fitted, held = split(segments_of(swims))
    held = held + segments_of(held_swims)
    if len(fitted) + len(held) > idf.MAX_SEGMENTS:
        raise analyse.AnalysisError(f"{len(fitted) + len(held)} segments is more than the fit's limit of {idf.MAX_SEGMENTS} "
                                    "(the Jacobian's size): give longer --segment, or fewer or shorter bags")
    result = idf.fit(problem, fitted, max_evaluations)
    spread = idf.input_uncertainty(problem, swims, lambda redrawn: split(segments_of(redrawn))[0], result, angle_noise_rad,
                                   replicates=input_replicates)
    result = idf.with_input_uncertainty(result, spread)
    result.validation["input_spread"] = spread
    validation = idf.score(problem, result.values, held) if held else {}
    motor_fit = None
    if motor_rows:
        columns = [np.concatenate(parts) for parts in zip(*motor_rows)]
        try:
            motor_fit = idf.fit_motor(*columns, problem.design.gear_ratio, problem.motor.friction_speed_rad_s)
        except idf.FitError as error:
            raise analyse.AnalysisError(f"motor: {error}") from None
    elapsed = time.monotonic() - started
    report = report_dict(result, problem, bags, hold_out_bags, fitted, held, validation, tails, elapsed, angle_noise_rad)
    report["_problem"], report["_swims"] = problem, swims
    report["dropped_samples"] = {swim.name: swim.dropped for swim in [*swims, *held_swims] if getattr(swim, "dropped", 0)}
    report["motor"] = motor_dict(motor_fit)
    return report


def spread_of(result, name):
    return result.validation.get("input_spread", {}).get(name, 0.0)


def report_dict(result, problem, bags, hold_out_bags, fitted, held, validation, tails, elapsed, angle_noise_rad) -> dict:
    coefficients = {}
    for name in result.names:
        low, high = result.interval_95(name)
        symbol, lower, upper = idf.FIT_PARAMETERS[name]
        coefficients[name] = {
            "symbol": symbol, "value": result.values[name], "standard_error": result.standard_errors[name],
            "interval_95": [low, high], "bounds": [lower, upper], "on_bound": name in result.on_bounds,
            "start": float(getattr(problem.options, name)), "input_spread": spread_of(result, name),
        }
    verdict = []
    if result.model_mismatch:
        verdict.append(f"the model does not explain these swims: the residuals are {math.sqrt(result.reduced_chi2):.1f} times the "
                       f"stated position noise ({problem.position_noise_m * 1000:g} mm); the coefficients are the best of a wrong model")
    for name in result.on_bounds:
        verdict.append(f"{name} sits on its bound: the swim asks for a value outside {idf.FIT_PARAMETERS[name][1:]} "
                       "(or the model lacks a loss it needs)")
    for a, b, r in result.not_told_apart:
        verdict.append(f"{a} and {b} cannot be told apart from these swims (correlation {r:+.3f}): their sum effect is "
                       "known, the split is not; swims at other gaits separate them")
    return {
        "bags": [str(b) for b in bags], "held_out_bags": [str(b) for b in hold_out_bags],
        "design": {name: float(getattr(problem.design, name)) for name in problem.design.__dataclass_fields__},
        "model": "physical, the tail following the recorded angle, the heading held",
        "coefficients": coefficients,
        "correlation": {"names": list(result.names), "matrix": np.nan_to_num(result.correlation).tolist()},
        "not_told_apart": [{"a": a, "b": b, "correlation": r} for a, b, r in result.not_told_apart],
        "residuals": {"position_rms_m": result.residual_rms_m, "reduced_chi2": result.reduced_chi2,
                      "position_noise_m": problem.position_noise_m, "angle_noise_rad": angle_noise_rad,
                      "model_mismatch": result.model_mismatch},
        "tail_input": tails,
        "segments": {"fitted": len(fitted), "held_out": len(held)},
        "dropped_samples": {},
        "validation": validation,
        "verdict": verdict,
        "evaluations": result.evaluations, "solver": result.message, "elapsed_s": elapsed,
        "_segments": (fitted, held, result),
    }


def motor_dict(motor_fit) -> dict:
    """The motor fit's part of the report ({} without a motor record)."""
    if motor_fit is None:
        return {}
    entries = {}
    for name, value in motor_fit.values.items():
        symbol, lower, upper = idf.MOTOR_FIT_PARAMETERS[name]
        low, high = motor_fit.interval_95(name)
        entries[name] = {"symbol": symbol, "value": value, "standard_error": motor_fit.standard_errors[name],
                         "interval_95": [low, high], "bounds": [lower, upper]}
    return {"coefficients": entries, "residual_rms": motor_fit.residual_rms, "samples": motor_fit.samples,
            "not_identified": motor_fit.not_identified}


def parameters_yaml(report: dict) -> str:
    """The fitted coefficients as a ROS parameters file for every node (``/**``); k_e is k_t (one constant)."""
    values = {name: round(entry["value"], 6) for name, entry in report["coefficients"].items()}
    for name, entry in report.get("motor", {}).get("coefficients", {}).items():
        values[name] = round(entry["value"], 6)
        if name == "torque_constant_nm_per_a":
            values["back_emf_constant_v_s_per_rad"] = values[name]
    return "# ucika-bag fit: " + ", ".join(report["bags"]) + "\n" + yaml.safe_dump({"/**": {"ros__parameters": values}}, sort_keys=False)


def markdown(report: dict) -> str:
    lines = ["# Fit of the physical model to recorded swims", "", f"Bags: {', '.join(report['bags'])}"]
    if report["held_out_bags"]:
        lines.append(f"Held out for scoring: {', '.join(report['held_out_bags'])}")
    lines += ["", "| coefficient | value | standard error | 95% interval | bounds | start |", "| --- | --- | --- | --- | --- | --- |"]
    for name, c in report["coefficients"].items():
        flag = " (on a bound)" if c["on_bound"] else ""
        lines.append(f"| {c['symbol']} (`{name}`) | {c['value']:.4g}{flag} | {c['standard_error']:.2g} | "
                     f"{c['interval_95'][0]:.4g} to {c['interval_95'][1]:.4g} | {c['bounds'][0]:g} to {c['bounds'][1]:g} | {c['start']:g} |")
    r = report["residuals"]
    lines += ["", "Position residual RMS per bag [mm]: " + ", ".join(f"{k}: {v * 1000:.2f}" for k, v in r["position_rms_m"].items()),
              f"Reduced chi-square {r['reduced_chi2']:.2f} at the stated noise ({r['position_noise_m'] * 1000:g} mm, "
              f"{r['angle_noise_rad']:g} rad); tail input: " + ", ".join(f"{k}: {v}" for k, v in report["tail_input"].items())]
    v = report["validation"]
    if v:
        lines.append(f"Held-out segments ({v['segments']}): speed RMS error {v['speed_rms_error_mps'] * 1000:.2f} mm/s, worst "
                     f"mean-speed error {v['mean_speed_error_mps'] * 1000:.2f} mm/s, position RMS {v['position_rms_m'] * 1000:.2f} mm")
    motor = report.get("motor") or {}
    if motor:
        lines += ["", f"Motor, from {motor['samples']} driver samples:", "", "| coefficient | value | standard error | 95% interval |",
                  "| --- | --- | --- | --- |"]
        for name, c in motor["coefficients"].items():
            lines.append(f"| {c['symbol']} (`{name}`) | {c['value']:.4g} | {c['standard_error']:.2g} | "
                         f"{c['interval_95'][0]:.4g} to {c['interval_95'][1]:.4g} |")
        lines += ["", "Not identified: " + "; ".join(f"{k} ({v})" for k, v in motor["not_identified"].items())]
    if report["verdict"]:
        lines += ["", "What limits the answer:", *[f"- {line}" for line in report["verdict"]]]
    lines += ["", f"{report['evaluations']} evaluations in {report['elapsed_s']:.1f} s ({report['solver']})", ""]
    return "\n".join(lines)


def write_outputs(report: dict, folder) -> list:
    """fit.json, fit.md, fitted_parameters.yaml and fit.png in ``folder``; returns their paths."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in report.items() if not k.startswith("_")}
    paths = [folder / "fit.json", folder / "fit.md", folder / "fitted_parameters.yaml", folder / "fit.png"]
    paths[0].write_text(json.dumps(public, indent=2) + "\n")
    paths[1].write_text(markdown(report))
    paths[2].write_text(parameters_yaml(report))
    _plot(report, paths[3])
    return paths


def _plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fitted, held, result = report["_segments"]
    problem_values = [result.values[name] for name in result.names]
    fig, (speed_ax, tail_ax) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for k, segment in enumerate(fitted):
        c = report["_problem"].coefficients(problem_values)
        simulated = idf.simulate_segment(segment, c, result.segment_states[k])
        recorded, model = idf.speeds(segment, simulated, report['_problem'].position_noise_m)
        speed_ax.plot(segment.pose_time_s, recorded, color="C0", lw=1, label="recorded" if k == 0 else None)
        speed_ax.plot(segment.pose_time_s, model, color="C1", lw=1, ls="--", label="fitted model" if k == 0 else None)
        grid = segment.start_s + 0.5 * segment.step_s * np.arange(len(segment.tail))
        tail_ax.plot(grid, segment.tail[:, 0], color="C1", lw=1, ls="--", label="model input" if k == 0 else None)
    for k, swim in enumerate(report["_swims"]):
        tail_ax.plot(swim.joint_time_s, swim.tail_angle_rad, ".", color="C0", ms=1.5, label="recorded" if k == 0 else None)
    speed_ax.set(ylabel="forward speed [m/s]", title="recorded against fitted (fitted segments)")
    tail_ax.set(xlabel="time [s]", ylabel="tail angle [rad]")
    speed_ax.legend(loc="lower right")
    tail_ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

