"""Swim metrics from bags: the estimators (ucika_sim.physics.analysis) on arrays, and
``ucika-bag analyse|export|info`` on bags of simulated, replayed and
motion-capture-like swims."""

import json
import math
import os
import subprocess

import numpy as np
import pandas as pd
import pytest
from ucika_sim.physics import analysis
from ucika_sim.physics.batch import evaluate_batch, simulate_trajectory
from ucika_sim.physics.design import TABLE1, FixedConstants
from ucika_sim.physics.episode import EpisodeSettings
from ucika_sim.physics.model_options import PHYSICAL

from ucika_sim.cli import bag as bag_cli

from ucika_sim.bag import tables as bag_tables
from ucika_sim.bag import BagWriter, read_bag

# ------------------------------------------------------------------ the estimators


def test_sine_fit_finds_frequency_and_amplitude_between_spectral_bins():
    rng = np.random.default_rng(3)
    # unevenly sampled, noisy, offset: what a motor encoder over a busy bus gives
    t = np.sort(rng.uniform(0.0, 20.0, 3000))
    angle = 0.02 + 0.31 * np.sin(2 * np.pi * 1.2345 * t + 0.7) + rng.normal(0, 0.02, t.size)
    spectrum = analysis.amplitude_spectrum(t, angle)
    bin_hz = spectrum.frequency_hz[1]
    peak = analysis.spectral_peak_hz(spectrum)
    assert abs(peak - 1.2345) < bin_hz
    fit = analysis.tail_harmonic(t, angle)
    assert fit.frequency_hz == pytest.approx(1.2345, rel=2e-4)
    assert fit.amplitude == pytest.approx(0.31, rel=5e-3)
    assert fit.offset == pytest.approx(0.02, abs=2e-3)
    assert fit.phase_rad == pytest.approx(0.7, abs=0.01)
    shifted = analysis.fit_sine(t + 100.0, angle, fit.frequency_hz)  # the same signal 100 s later
    assert math.remainder(shifted.phase_rad - (0.7 - 2 * np.pi * fit.frequency_hz * 100.0), 2 * np.pi) == pytest.approx(0, abs=0.01)
    assert fit.rms_residual == pytest.approx(0.02, rel=0.1)


def test_clean_series_drops_repeated_stamps_and_non_finite_samples():
    t = [0.0, 0.1, 0.1, np.nan, 0.3, 0.2, 0.4, 0.5, 0.6, 0.7, 0.8]
    v = [0.0, 1.0, 9.0, 5.0, 3.0, 2.0, 4.0, np.nan, 6.0, 7.0, 8.0]
    time_s, values = analysis.clean_series(t, v)
    np.testing.assert_array_equal(time_s, [0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 0.7, 0.8])
    np.testing.assert_array_equal(values, [0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 7.0, 8.0])
    with pytest.raises(analysis.SignalError, match="usable samples"):
        analysis.clean_series(t[:5], v[:5], name="pose")
    with pytest.raises(analysis.SignalError, match="3 values for 2 times"):
        analysis.clean_series([0, 1], [0, 1, 2])


def swim(options=None, settings=EpisodeSettings(), period=0.005):
    kwargs = {} if options is None else {"options": options}
    trajectory = simulate_trajectory(TABLE1, settings, sample_period_s=period, **kwargs)
    metrics = evaluate_batch([TABLE1], settings, **kwargs).episode(0)
    return trajectory, metrics


@pytest.mark.parametrize("model", ["paper", "physical"])
def test_estimates_from_a_simulated_swim_equal_the_evaluators_metrics(model):
    trajectory, metrics = swim(PHYSICAL if model == "physical" else None)
    t = trajectory.time_s
    torque = np.broadcast_to(trajectory.forces.joint_torque_nm, t.shape)
    estimate = analysis.estimate_swim(
        t, trajectory.x_m, trajectory.y_m, t, trajectory.tail[0],
        steady_start_s=15.0, time_origin_s=0.0,
        peduncle_length_m=TABLE1.peduncle_length_m, fin_half_chord_m=TABLE1.fin_half_chord_m, body_length_m=FixedConstants().body_length_m,
        tail_velocity_rad_s=trajectory.tail[1], tail_effort_nm=torque,
        fin_force=(t, trajectory.forces.fin_force_x_n, trajectory.forces.fin_force_y_n),
    )
    # the physical model averages over whole cycles, as the estimator does; the
    # paper's window is [15, 30] s, which differs by a part cycle
    tight = 1e-6 if model == "physical" else 2e-3
    assert estimate.tail_frequency_hz == pytest.approx(TABLE1.frequency_hz, rel=1e-5)
    assert estimate.tail_amplitude_rad == pytest.approx(metrics.tail_amplitude, rel=1e-3)
    assert estimate.mean_speed_mps == pytest.approx(metrics.mean_speed, rel=tight)
    assert estimate.speed_body_lengths == pytest.approx(metrics.speed_body_lengths, rel=tight)
    assert estimate.time_to_steady_s == pytest.approx(metrics.time_to_steady, abs=1e-3)
    assert estimate.y_offset_m == pytest.approx(metrics.y_offset, rel=max(tight, 1e-5) * 10)
    assert estimate.y_fluctuation_m == pytest.approx(metrics.y_fluctuation, rel=max(tight, 1e-5) * 10)
    assert estimate.strouhal == pytest.approx(metrics.strouhal, rel=2e-3)
    assert estimate.strouhal_trailing_edge == pytest.approx(metrics.strouhal_trailing_edge, rel=2e-3)
    assert estimate.mean_tail_power_w == pytest.approx(metrics.mean_motor_power, rel=5e-3)
    assert estimate.mean_fin_force_x_n > 0 and estimate.rms_fin_force_y_n > estimate.mean_fin_force_x_n
    assert math.isnan(estimate.mean_electrical_power_w)
    assert estimate.window_end_s == pytest.approx(30.0)
    cycles = (estimate.window_end_s - estimate.window_start_s) * estimate.tail_frequency_hz
    assert cycles == pytest.approx(round(cycles), abs=1e-9) and estimate.window_start_s >= 15.0


def test_time_to_steady_counts_from_the_origin_when_recording_started_later():
    trajectory, metrics = swim(PHYSICAL)
    t = trajectory.time_s
    late = t >= 2.0  # the pose recorder came up 2 s into the swim; the joint was there all along
    estimate = analysis.estimate_swim(t[late], trajectory.x_m[late], trajectory.y_m[late], t, trajectory.tail[0],
                                      steady_start_s=15.0, time_origin_s=0.0)
    assert estimate.time_to_steady_s == pytest.approx(metrics.time_to_steady, abs=1e-3)
    assert estimate.mean_speed_mps == pytest.approx(metrics.mean_speed, rel=1e-6)


def test_estimator_refuses_what_it_cannot_analyse():
    t = np.linspace(0, 10, 200)
    with pytest.raises(analysis.SignalError, match="steady start 12"):
        analysis.estimate_swim(t, t, 0 * t, t, np.sin(t), steady_start_s=12.0)
    with pytest.raises(analysis.SignalError, match="tail angle: 3 usable samples"):
        analysis.estimate_swim(t, t, 0 * t, t[:3], np.sin(t[:3]))
    with pytest.raises(analysis.SignalError, match="does not oscillate"):
        analysis.estimate_swim(t, t, 0 * t, t, 0.5 + 1e-3 * t)
    with pytest.raises(analysis.SignalError, match="time origin"):
        analysis.estimate_swim(t, t, 0 * t, t, np.sin(t), time_origin_s=math.nan)


# ------------------------------------------------------------------ bags


def write_mocap_bag(folder, trajectory, stamp0_s=1.7e9, joint_names=("motor_1",), decimate=4):
    """A bag as the real robot's: PoseStamped from motion capture (100 Hz), the motor's
    JointState (200 Hz, several joints possible), stamps on the wall clock, nothing else."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    def stamp(msg, t):
        ns = int(round((stamp0_s + t) * 1e9))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        return ns

    with BagWriter(folder) as bag:
        bag.add_topic("/mocap/ucika/pose", PoseStamped)
        bag.add_topic("/motor/joint_states", JointState)
        for k, t in enumerate(trajectory.time_s):
            joint = JointState(name=list(joint_names))
            # the tail is the last joint; any others stand still
            joint.position = [0.5] * (len(joint_names) - 1) + [float(trajectory.tail[0][k])]
            ns = stamp(joint, t)
            bag.write("/motor/joint_states", joint, ns + 300_000)
            if k % decimate == 0:
                pose = PoseStamped()
                pose.header.frame_id = "world"
                stamp(pose, t)
                pose.pose.position.x, pose.pose.position.y = float(trajectory.x_m[k]), float(trajectory.y_m[k])
                pose.pose.orientation.w = 1.0
                bag.write("/mocap/ucika/pose", pose, ns + 1_000_000)


def cli(argv, capsys):
    code = bag_cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def physical_swim():
    return swim(PHYSICAL, EpisodeSettings(duration_s=12.0, steady_start_s=6.0))


def test_analyse_a_bag_of_pose_and_joint_state_only(tmp_path, capsys, physical_swim):
    trajectory, metrics = physical_swim
    bag_path = tmp_path / "robot_swim"
    write_mocap_bag(bag_path, trajectory, joint_names=("pan", "motor_1"))
    plots = tmp_path / "plots"
    code, out, err = cli(["analyse", str(bag_path), "--joint-name", "motor_1", "--steady-start", "6",
                          "--json", "--plots", str(plots)], capsys)
    assert code == 0, err
    result = json.loads(out)
    assert result["topics"] == {"pose": "/mocap/ucika/pose", "joint": "/motor/joint_states", "fin": None, "motor": None}
    bag = result["bag"]
    assert bag["mean_speed_mps"] == pytest.approx(metrics.mean_speed, rel=1e-3)
    assert bag["tail_frequency_hz"] == pytest.approx(TABLE1.frequency_hz, rel=1e-4)
    assert bag["tail_amplitude_rad"] == pytest.approx(metrics.tail_amplitude, rel=2e-3)
    assert bag["time_to_steady_s"] == pytest.approx(metrics.time_to_steady, abs=0.02)
    # no design known, no force or power recorded: those are absent, not made up
    assert bag["strouhal"] is None and bag["mean_fin_force_x_n"] is None and bag["mean_tail_power_w"] is None
    for name in ("trajectory", "speed", "tail_angle", "spectra"):
        assert (plots / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the wrong joint name is named in the error, with the joints the bag has
    code, out, err = cli(["analyse", str(bag_path), "--joint-name", "tail_joint", "--plots", ""], capsys)
    assert code == 1 and "0 samples of the tail joint (joints seen: motor_1, pan)" in err and "--joint-name" in err
    code, out, err = cli(["analyse", str(bag_path), "--pose-topic", "/nope", "--plots", ""], capsys)
    assert code == 1 and err.count("\n") == 1 and "--pose-topic /nope: no such topic" in err


def test_analyse_compares_with_the_model_of_a_given_design(tmp_path, capsys, physical_swim):
    trajectory, metrics = physical_swim
    bag_path = tmp_path / "swim"
    write_mocap_bag(bag_path, trajectory, stamp0_s=0.0, joint_names=("tail_joint",))
    design_file = tmp_path / "design.json"
    design_file.write_text(json.dumps(TABLE1.as_dict()))
    code, out, err = cli(["analyse", str(bag_path), "--design", str(design_file), "--compare-with-model", "--model",
                          "physical", "--steady-start", "6", "--time-origin", "0", "--plots", ""], capsys)
    assert code == 0, err
    assert "model (physical)" in out and f"design from {design_file}" in out
    speed_row = next(line for line in out.splitlines() if line.startswith("mean steady speed"))
    bag_value, model_value, difference = speed_row.split()[-3:]
    assert float(bag_value) == pytest.approx(metrics.mean_speed, rel=1e-3)
    assert float(model_value) == pytest.approx(metrics.mean_speed, rel=1e-5)
    assert abs(float(difference.rstrip("%"))) < 0.1
    strouhal_row = next(line for line in out.splitlines() if line.startswith("Strouhal number (2"))
    assert float(strouhal_row.split()[-3]) == pytest.approx(metrics.strouhal, rel=3e-3)

    code, out, err = cli(["analyse", str(bag_path), "--compare-with-model", "--plots", ""], capsys)
    assert code == 1 and "needs the design" in err


def test_info_shows_each_topics_rate(tmp_path, capsys, physical_swim):
    trajectory, _ = physical_swim
    bag_path = tmp_path / "swim"
    write_mocap_bag(bag_path, trajectory)
    code, out, err = cli(["info", str(bag_path)], capsys)
    assert code == 0, err
    rates = out.split("Topic rates:")[1]
    assert "/motor/joint_states: 200 Hz" in rates and "/mocap/ucika/pose: 50 Hz" in rates
    code, out, err = cli(["info", str(bag_path), "--json"], capsys)
    by_topic = {t["name"]: t["rate_hz"] for t in json.loads(out)["topics"]}
    assert by_topic["/motor/joint_states"] == pytest.approx(200.0, rel=1e-9)


def test_info_gives_no_rate_for_a_burst(tmp_path, capsys):
    """Before: 8 messages logged within 0.16 ms showed as a 43,532 Hz topic."""
    from std_msgs.msg import String
    from ucika_sim import bag

    folder = tmp_path / "burst"
    with bag.BagWriter(folder) as writer:
        for k in range(8):
            writer.write("/burst", String(data=str(k)), 1_000_000_000 + 20_000 * k)
        for k in range(3):
            writer.write("/slow", String(data=str(k)), 1_000_000_000 + 5_000_000_000 * k)
    code, out, err = cli(["info", str(folder), "--json"], capsys)
    assert code == 0, err
    by_topic = {t["name"]: t["rate_hz"] for t in json.loads(out)["topics"]}
    assert by_topic["/burst"] is None
    assert by_topic["/slow"] == pytest.approx(0.2)  # few messages, but over 10 s: a rate
    code, out, err = cli(["info", str(folder)], capsys)
    assert "/burst: -" in out.split("Topic rates:")[1]


def export_fixture(folder):
    """Topics of every kind of field: nested, stamps, fixed arrays, variable and long sequences, strings."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    with BagWriter(folder) as bag:
        for k in range(5):
            odom = Odometry()
            odom.header.stamp.sec, odom.header.stamp.nanosec = 1_700_000_000 + k, 123_456_789
            odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
            odom.pose.pose.position.x = 0.1 * k + 1e-17
            odom.pose.covariance = [float(i) * (k + 1) / 7 for i in range(36)]
            bag.write("/odom", odom, 1_000_000_000 * k + 1)
            joint = JointState(name=["tail_joint", "spare"][: 1 + k % 2], position=[0.25 * k, -1.0][: 1 + k % 2])
            bag.write("/joint_states", joint, 1_000_000_000 * k + 2)
            array = Float64MultiArray(data=[math.pi * i for i in range(100 + k)])
            bag.write("/long", array, 1_000_000_000 * k + 3)
            status = DiagnosticStatus(name=f"part {k}", message="", values=[KeyValue(key="a,b", value='say "hi"')])
            bag.write("/diagnostics", DiagnosticArray(status=[status, DiagnosticStatus(name="other")]), 1_000_000_000 * k + 4)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_round_trips_every_value(tmp_path, capsys, fmt):
    bag_path = tmp_path / "mixed"
    export_fixture(bag_path)
    out_dir = tmp_path / "tables"
    code, out, err = cli(["export", str(bag_path), "--format", fmt, str(out_dir)], capsys)
    assert code == 0, err
    files = sorted(p.name for p in out_dir.iterdir())
    assert files == sorted(f"{name}.{fmt}" for name in ("odom", "joint_states", "long", "diagnostics"))
    read = pd.read_csv if fmt == "csv" else pd.read_parquet
    messages = {}
    for topic, _type, time_ns, msg in read_bag(bag_path):
        messages.setdefault(topic, []).append((time_ns, msg))
    for topic, rows in messages.items():
        table = read(out_dir / f"{topic.strip('/')}.{fmt}")
        assert len(table) == len(rows)
        for i, (time_ns, msg) in enumerate(rows):
            assert table["log_time_ns"][i] == time_ns
            assert table["log_time_s"][i] == time_ns * 1e-9
            expected = bag_tables.flatten_message(msg)
            got = {k: v for k, v in table.iloc[i].items() if not k.startswith("log_time")}
            present = {k: v for k, v in got.items() if not _missing(v)}
            assert set(present) <= set(expected)
            for key, value in expected.items():
                cell = got[key]
                if isinstance(value, list):
                    cell = json.loads(cell) if fmt == "csv" else list(cell)
                    assert cell == value, (topic, key)
                elif value == "" and fmt == "csv":
                    assert _missing(cell), (topic, key)  # pandas reads an empty CSV cell as NaN
                else:
                    assert cell == value, (topic, key, cell, value)
    # the flattening itself, against the messages' fields
    odom = pd.read_csv(out_dir / f"odom.{fmt}") if fmt == "csv" else pd.read_parquet(out_dir / "odom.parquet")
    assert odom["header.stamp"][2] == 1_700_000_002 + 0.123456789
    assert odom["pose.pose.position.x"][3] == 0.1 * 3 + 1e-17
    assert odom["pose.covariance.35"][4] == 35.0 * 5 / 7 and odom["child_frame_id"][0] == "base_link"
    joints = read(out_dir / f"joint_states.{fmt}")
    assert joints["name.1"][1] == "spare" and _missing(joints["name.1"][0]) and joints["position.0"][4] == 1.0
    diagnostics = read(out_dir / f"diagnostics.{fmt}")
    assert diagnostics["status.0.values.0.value"][0] == 'say "hi"' and diagnostics["status.1.name"][3] == "other"


def _missing(value):
    return value is None or (isinstance(value, float) and math.isnan(value))


def test_export_file_names_stay_inside_the_folder():
    for topic in ("/..", "/../../etc/passwd", "/a/b", "/", "weird name!"):
        name = bag_tables.table_file_name(topic, "csv")
        assert os.sep not in name and name not in ("..csv", "...csv") and not name.startswith("..")
    assert bag_tables.table_file_name("/replay/pose", "parquet") == "replay.pose.parquet"


# ------------------------------------------------------------------ a replay's bag


@pytest.mark.timeout(400)
def test_analyse_of_a_replay_bag_matches_the_episodes_metrics(tmp_path):
    """A run folder's best design replayed live and recorded (as the main job does), then analysed."""
    from ros_helpers import installed_executable
    from ucika_optimiser.run import RunSettings

    settings = RunSettings(objective="speed", episode=EpisodeSettings(duration_s=8.0, steady_start_s=4.0), model=PHYSICAL)
    metrics = evaluate_batch([TABLE1], settings.episode, options=settings.model, motor=settings.motor).episode(0)
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    summary = {"best_design": TABLE1.as_dict(), "best_metrics": {"mean_speed": metrics.mean_speed}, "settings": settings.to_dict()}
    (run_folder / "summary.json").write_text(json.dumps(summary))
    replay = subprocess.run([str(installed_executable("ucika_optimiser", "ucika-replay")), str(run_folder)],
                            capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    analysed = subprocess.run([str(installed_executable("ucika_optimiser", "ucika-bag")), "analyse", str(run_folder / "replay"),
                               "--compare-with-model", "--json"], capture_output=True, text=True, timeout=120)
    assert analysed.returncode == 0, analysed.stderr
    result = json.loads(analysed.stdout)
    assert result["topics"]["pose"] == "/replay/pose" and result["topics"]["fin"] == "/replay/fin_wrench"
    bag, model = result["bag"], result["model"]
    assert result["model_name"] == "physical" and model["mean_speed_mps"] == pytest.approx(metrics.mean_speed, rel=1e-9)
    assert bag["mean_speed_mps"] == pytest.approx(metrics.mean_speed, rel=0.01)
    assert bag["tail_frequency_hz"] == pytest.approx(TABLE1.frequency_hz, rel=0.01)
    assert bag["tail_amplitude_rad"] == pytest.approx(metrics.tail_amplitude, rel=0.02)
    assert bag["strouhal"] == pytest.approx(metrics.strouhal, rel=0.02)
    # the live tail follows the driver's sampled command, the episode's the exact harmonic: their
    # powers differ by several per cent (7.6% measured; tests/test_live.py), the speeds by far less
    assert bag["mean_tail_power_w"] == pytest.approx(metrics.mean_motor_power, rel=0.15)
    assert bag["mean_fin_force_x_n"] == pytest.approx(model["mean_fin_force_x_n"], rel=0.15)
    for name in ("trajectory", "speed", "tail_angle", "spectra"):
        assert (run_folder / "replay_analysis" / f"{name}.png").is_file()
    print(json.dumps(result, indent=1))
