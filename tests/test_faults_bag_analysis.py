"""Bad input to ``ucika-bag analyse|export``: one clear line, exit 1, nothing written outside the chosen folder."""

import json
import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from ucika_sim.cli import bag as bag_cli
from ucika_sim.bag import BagWriter


def cli(argv, capsys):
    code = bag_cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def write_swim(folder, n=400, joint=True, bad_every=0, unstamped_joint=False, start_ns=1_000_000_000, stray_stamp=None):
    """A swimming body at 0.1 m/s with a 1.5 Hz tail; every ``bad_every``-th pose is NaN or inf;
    ``stray_stamp``: the 10th joint state is stamped with this (sec, nanosec)."""
    with BagWriter(folder) as bag:
        bag.add_topic("/pose", PoseStamped)
        if joint:
            bag.add_topic("/joint_states", JointState)
        for k in range(n):
            t = 0.01 * k
            ns = int(round(t * 1e9)) + start_ns
            pose = PoseStamped()
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            pose.pose.position.x = 0.1 * t
            if bad_every and k % bad_every == 0:
                pose.pose.position.x = [math.nan, math.inf][k // bad_every % 2]
            bag.write("/pose", pose, ns)
            if joint:
                state = JointState(name=["tail_joint"], position=[0.3 * math.sin(2 * math.pi * 1.5 * t)])
                if not unstamped_joint:
                    state.header.stamp = pose.header.stamp
                if stray_stamp and k == 10:
                    state.header.stamp.sec, state.header.stamp.nanosec = stray_stamp
                bag.write("/joint_states", state, ns)


def one_line(err):
    return err.startswith("ucika-bag: ") and err.count("\n") == 1


def test_a_bag_without_a_joint_state_is_named_with_its_topics(tmp_path, capsys):
    write_swim(tmp_path / "b", joint=False)
    code, _, err = cli(["analyse", str(tmp_path / "b"), "--plots", ""], capsys)
    assert code == 1 and one_line(err) and "no JointState topic" in err and "/pose [geometry_msgs/msg/PoseStamped]" in err


def test_non_finite_poses_are_dropped_not_trusted(tmp_path, capsys):
    write_swim(tmp_path / "b", bad_every=7)
    code, out, err = cli(["analyse", str(tmp_path / "b"), "--json", "--plots", ""], capsys)
    assert code == 0, err
    estimate = json.loads(out)["bag"]
    assert estimate["mean_speed_mps"] == pytest.approx(0.1, rel=1e-9)
    assert estimate["tail_frequency_hz"] == pytest.approx(1.5, rel=1e-6)


def test_unset_joint_stamps_fall_back_to_the_log_time(tmp_path, capsys):
    write_swim(tmp_path / "b", unstamped_joint=True)
    code, out, err = cli(["analyse", str(tmp_path / "b"), "--json", "--plots", ""], capsys)
    assert code == 0, err
    assert json.loads(out)["bag"]["tail_amplitude_rad"] == pytest.approx(0.3, rel=1e-6)


def test_a_swim_stamped_from_zero_keeps_its_first_sample(tmp_path, capsys):
    # simulated time starts at 0: a zero stamp there is a time, not an unset stamp
    write_swim(tmp_path / "b", start_ns=0)
    code, out, err = cli(["analyse", str(tmp_path / "b"), "--json", "--plots", ""], capsys)
    assert code == 0, err
    estimate = json.loads(out)["bag"]
    assert estimate["record_s"] == pytest.approx(3.99) and estimate["tail_frequency_hz"] == pytest.approx(1.5, rel=1e-6)


def test_a_stray_stamp_is_one_line_not_a_huge_allocation(tmp_path, capsys):
    write_swim(tmp_path / "b", stray_stamp=(1_700_000_000, 0))
    code, _, err = cli(["analyse", str(tmp_path / "b"), "--plots", ""], capsys)
    assert code == 1 and one_line(err) and "tail angle: samples too unevenly spaced" in err, err


@pytest.mark.parametrize("content, words", [
    ("{not json", "not a readable JSON design"),
    ("[1, 2]", "not a JSON object"),
    ('{"amplitude_rad": 0.05}', "the design lacks frequency_hz"),
    (json.dumps({"best_design": None}), "the run found no design"),
    (json.dumps({"amplitude_rad": 5.0, "frequency_hz": 1.5, "body_vertical_semi_axis_m": 0.05,
                 "body_horizontal_semi_axis_m": 0.05, "peduncle_length_m": 0.14, "fin_span_m": 0.26,
                 "fin_half_chord_m": 0.07}), "amplitude_rad"),
])
def test_a_bad_design_file_is_one_line(tmp_path, capsys, content, words):
    write_swim(tmp_path / "b")
    design = tmp_path / "design.json"
    design.write_text(content)
    code, _, err = cli(["analyse", str(tmp_path / "b"), "--design", str(design), "--plots", ""], capsys)
    assert code == 1 and one_line(err) and words in err, err


@pytest.mark.parametrize("flag, value, words", [
    ("--steady-start", "nan", "steady start nan s is outside"),
    ("--steady-start", "99", "steady start 99 s is outside"),
    ("--time-origin", "inf", "time origin inf s"),
])
def test_bad_timing_flags_are_one_line(tmp_path, capsys, flag, value, words):
    write_swim(tmp_path / "b")
    code, _, err = cli(["analyse", str(tmp_path / "b"), flag, value, "--plots", ""], capsys)
    assert code == 1 and one_line(err) and words in err, err


def test_export_into_a_file_or_an_unknown_topic_is_one_line(tmp_path, capsys):
    write_swim(tmp_path / "b", n=20)
    target = tmp_path / "taken"
    target.write_text("keep me")
    code, _, err = cli(["export", str(tmp_path / "b"), str(target)], capsys)
    assert code == 1 and one_line(err) and str(target) in err
    assert target.read_text() == "keep me"
    code, _, err = cli(["export", str(tmp_path / "b"), str(tmp_path / "out"), "-t", "/nope"], capsys)
    assert code == 1 and one_line(err) and "no topic /nope" in err and not (tmp_path / "out").exists()


def test_export_of_hostile_topic_names_stays_in_the_folder(tmp_path, capsys):
    with BagWriter(tmp_path / "b") as bag:
        for topic in ("/../escape", "/..", "/a/b"):
            bag.add_topic(topic, JointState)
            bag.write(topic, JointState(name=["j"], position=[1.0]), 1)
    out_dir = tmp_path / "deep" / "out"
    code, _, err = cli(["export", str(tmp_path / "b"), str(out_dir)], capsys)
    assert code == 0, err
    written = sorted(p.name for p in out_dir.iterdir())
    assert written == sorted(["escape.csv", "_.csv", "a.b.csv"])
    assert sorted(p.name for p in (tmp_path / "deep").iterdir()) == ["out"]
    assert np.array_equal(sorted(p.name for p in tmp_path.iterdir()), ["b", "deep"])
