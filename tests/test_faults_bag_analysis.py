"""Bad input to ``ucika-bag analyse|export``: one clear line, exit 1, nothing written outside the chosen folder.

Each case is judged (:func:`judge`) and counted: handled (a clear one-line
error with exit 1, or the right result with whatever warning was due), a crash
(a traceback, exit 70 for a bug, killed, or more than one line), a hang (no
answer within TIMEOUT_S), unclear (a one-line refusal that does not name the
cause), silently wrong (exit 0 where a refusal, a warning or
another value was due) or data lost (a file outside the output changed). Cases
that could exhaust memory run the CLI in a subprocess under MEMORY_LIMIT_BYTES,
so a grid of 24 GB is a crash of that process, not of the test run. The module
ends with the summary line.
"""

import json
import math
import resource
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from ucika_sim.cli import bag as bag_cli
from ucika_sim.bag import BagWriter
from ucika_sim.bag import writer as bag_writer
from ucika_sim.bag.cdr import serialize_cdr
from ucika_sim.bag.definitions import message_definition

from fault_helpers import new_tally, summary_fixture

TIMEOUT_S = 120
#: Address space of a subprocess case: ample for the CLI (about 1 GB), far below a runaway grid.
MEMORY_LIMIT_BYTES = 4 << 30

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture('bag analysis', _tally)


def cli(argv, capsys):
    code = bag_cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))


def cli_subprocess(argv):
    """(exit code, stdout, stderr) of the CLI in its own process under MEMORY_LIMIT_BYTES; None on a hang."""
    try:
        done = subprocess.run([sys.executable, '-m', 'ucika_sim.cli.bag', *argv], capture_output=True, text=True,
                              timeout=TIMEOUT_S, check=False, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return None
    return done.returncode, done.stdout, done.stderr


def write_swim(folder, n=400, joint=True, bad_every=0, unstamped_joint=False, start_ns=1_000_000_000, stray_stamp=None,
               stray_pose=None, joint_shift_s=0.0, swap_poses=None, pose_bytes_of_joint_states=False):
    """A swimming body at 0.1 m/s with a 1.5 Hz tail, sampled at 100 Hz; every ``bad_every``-th pose is NaN or inf;
    ``stray_stamp``: the 10th joint state is stamped with this (sec, nanosec); ``stray_pose``: (index, (sec, nanosec)),
    that pose stamped so; ``joint_shift_s``: every joint stamp that much later; ``swap_poses``: poses k and k + 1 logged
    in each other's place (arrived out of order, stamps true); ``pose_bytes_of_joint_states``: /pose declared a
    PoseStamped but each message a JointState's bytes."""
    with BagWriter(folder) as bag:
        bag.add_topic("/pose", PoseStamped)
        if joint:
            bag.add_topic("/joint_states", JointState)
        for k in range(n):
            ns = int(round(0.01 * k * 1e9)) + start_ns
            sample = {swap_poses: swap_poses + 1, (swap_poses or 0) + 1: swap_poses}.get(k, k) if swap_poses else k
            t = 0.01 * sample
            pose = PoseStamped()
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(int(round(t * 1e9)) + start_ns, 1_000_000_000)
            pose.pose.position.x = 0.1 * t
            if bad_every and k % bad_every == 0:
                pose.pose.position.x = [math.nan, math.inf][k // bad_every % 2]
            if stray_pose and k == stray_pose[0]:
                pose.header.stamp.sec, pose.header.stamp.nanosec = stray_pose[1]
            state = JointState(name=["tail_joint"], position=[0.3 * math.sin(2 * math.pi * 1.5 * 0.01 * k)])
            bag.write("/pose", serialize_cdr(state) if pose_bytes_of_joint_states else pose, ns)
            if joint:
                if not unstamped_joint:
                    state.header.stamp.sec, state.header.stamp.nanosec = divmod(ns + int(round(joint_shift_s * 1e9)), 1_000_000_000)
                if stray_stamp and k == 10:
                    state.header.stamp.sec, state.header.stamp.nanosec = stray_stamp
                bag.write("/joint_states", state, ns)


def one_line(err):
    return err.startswith("ucika-bag: ") and err.count("\n") == 1


def judge(result, *, refused_with=(), mean_speed=None, warned_with=()):
    """Count one case in the tally and return its outcome: 'handled', 'crash', 'hang', 'unclear' (one line
    without the words) or 'silently wrong'.

    ``result`` is (code, out, err) or None (a hang). A case wants a refusal (exit 1, one line holding
    each of ``refused_with``) or, with ``mean_speed``, a result: exit 0, that speed (from --json
    output) and a warning holding each of ``warned_with``.
    """
    _tally['tried'] += 1
    if result is None:
        _tally['hangs'] += 1
        return 'hang'
    code, out, err = result
    if code not in (0, 1) or 'Traceback' in err:
        outcome = 'crash'
    elif mean_speed is None:
        outcome = 'silently wrong' if code == 0 else 'crash' if not one_line(err) else 'handled' if all(
            w in err for w in refused_with) else 'unclear'
    elif code != 0:
        outcome = 'crash'
    else:
        speed = json.loads(out)["bag"]["mean_speed_mps"]
        right = speed == pytest.approx(mean_speed, rel=1e-6) and all(w in err for w in warned_with)
        outcome = 'handled' if right else 'silently wrong'
    _tally['crashes' if outcome == 'crash' else outcome] += 1
    return outcome


def analyse(folder, capsys, *flags):
    return cli(["analyse", str(folder), "--plots", "", *flags], capsys)


def test_a_bag_without_a_joint_state_is_named_with_its_topics(tmp_path, capsys):
    write_swim(tmp_path / "b", joint=False)
    outcome = judge(analyse(tmp_path / "b", capsys), refused_with=("no JointState topic", "/pose [geometry_msgs/msg/PoseStamped]"))
    assert outcome == 'handled'


def test_non_finite_poses_are_dropped_not_trusted(tmp_path, capsys):
    write_swim(tmp_path / "b", bad_every=7)
    result = analyse(tmp_path / "b", capsys, "--json")
    assert judge(result, mean_speed=0.1) == 'handled', result[2]
    assert json.loads(result[1])["bag"]["tail_frequency_hz"] == pytest.approx(1.5, rel=1e-6)


def test_unset_joint_stamps_fall_back_to_the_log_time(tmp_path, capsys):
    write_swim(tmp_path / "b", unstamped_joint=True)
    result = analyse(tmp_path / "b", capsys, "--json")
    assert judge(result, mean_speed=0.1) == 'handled', result[2]
    assert json.loads(result[1])["bag"]["tail_amplitude_rad"] == pytest.approx(0.3, rel=1e-6)


def test_a_swim_stamped_from_zero_keeps_its_first_sample(tmp_path, capsys):
    # simulated time starts at 0: a zero stamp there is a time, not an unset stamp
    write_swim(tmp_path / "b", start_ns=0)
    result = analyse(tmp_path / "b", capsys, "--json")
    assert judge(result, mean_speed=0.1) == 'handled', result[2]
    estimate = json.loads(result[1])["bag"]
    assert estimate["record_s"] == pytest.approx(3.99) and estimate["tail_frequency_hz"] == pytest.approx(1.5, rel=1e-6)


def test_a_stray_stamp_is_one_line_not_a_huge_allocation(tmp_path, capsys):
    write_swim(tmp_path / "b", stray_stamp=(1_700_000_000, 0))
    result = analyse(tmp_path / "b", capsys)
    assert judge(result, refused_with=("/joint_states: message 10 is stamped 1.7e+09 s, far outside",)) == 'handled', result[2]


# -- stamps: far off, out of order, disjoint streams; and arrays no larger than the input justifies -----------

#: An ordinary 20 s swim at 100 Hz.
N_20_S = 2000


@pytest.mark.parametrize("stray_pose, flags, words", [
    # one pose stamped in 2033: the cycle grid over the span alone was 24 GB
    ((1000, (2_000_000_000, 0)), (), "/pose: message 1000 is stamped 2e+09 s, far outside the rest of its stream (1 to 20.99 s"),
    # one pose stamped 1 ns after the epoch in a bag stamped from 2023: the same grid, backwards
    ((1000, (0, 1)), (), "/pose: message 1000 is stamped 1e-09 s, far outside"),
    # a time origin 30 years before a clean swim: the cycles before the first pose were a grid too
    (None, ("--time-origin=-1e9",), "before the first pose"),
    # ... unless the steady start puts the window on the poses: then the cycles before are counted, not a grid
    (None, ("--time-origin=-1e9", "--steady-start=1000000010", "--json"), None),
])
def test_a_far_stamp_or_origin_is_one_line_not_a_huge_allocation(tmp_path, stray_pose, flags, words):
    start_ns = 1_700_000_000_000_000_000 if stray_pose and stray_pose[1] == (0, 1) else 1_000_000_000
    write_swim(tmp_path / "b", n=N_20_S, stray_pose=stray_pose, start_ns=start_ns)
    result = cli_subprocess(["analyse", str(tmp_path / "b"), "--plots", "", *flags])
    if words is None:
        assert judge(result, mean_speed=0.1) == 'handled', result
        assert json.loads(result[1])["bag"]["record_s"] == pytest.approx(1e9 + 20.99, rel=1e-12)
    else:
        assert judge(result, refused_with=(words,)) == 'handled', result


def test_a_pose_stamped_far_ahead_is_refused_not_a_wrong_speed(tmp_path, capsys):
    # was: mean speed -1e-6 m/s, exit 0 (true 0.1 m/s)
    write_swim(tmp_path / "b", n=N_20_S, stray_pose=(1000, (1_000_000, 0)))
    result = analyse(tmp_path / "b", capsys, "--json")
    assert judge(result, refused_with=("/pose: message 1000 is stamped 1000000 s, far outside", "--time log")) == 'handled', result


def test_out_of_order_stamps_are_named_and_analysed_in_stamp_order(tmp_path, capsys):
    write_swim(tmp_path / "b", n=N_20_S, swap_poses=500)
    result = analyse(tmp_path / "b", capsys, "--json")
    warning = "/pose: 1 stamp(s) out of order, the first message 501 stamped 6 s after one stamped 6.01 s; analysed in stamp order"
    assert judge(result, mean_speed=0.1, warned_with=(f"ucika-bag: warning: {warning}\n",)) == 'handled', result[2]
    assert json.loads(result[1])["warnings"] == [warning]


def test_pose_and_tail_streams_of_disjoint_times_are_refused_naming_both(tmp_path, capsys):
    write_swim(tmp_path / "b", n=N_20_S, joint_shift_s=100.0)
    result = analyse(tmp_path / "b", capsys)
    words = ("/pose (1 to 20.99 s) and /joint_states (101 to 120.99 s) do not overlap",)
    assert judge(result, refused_with=words) == 'handled', result


# -- topics of the wrong type, schemas that lie ----------------------------------------------------------------

@pytest.mark.parametrize("flag, topic, words", [
    ("--pose-topic", "/joint_states", "--pose-topic /joint_states: its type is sensor_msgs/msg/JointState, not geometry_msgs"),
    ("--fin-topic", "/pose", "--fin-topic /pose: its type is geometry_msgs/msg/PoseStamped, not geometry_msgs/msg/WrenchStamped"),
    ("--motor-topic", "/pose", "--motor-topic /pose: its type is geometry_msgs/msg/PoseStamped, not ucika_msgs/msg/MotorState"),
    ("--joint-topic", "/pose", "--joint-topic /pose: its type is geometry_msgs/msg/PoseStamped, not sensor_msgs/msg/JointState"),
])
def test_a_topic_of_the_wrong_type_is_one_line(tmp_path, capsys, flag, topic, words):
    write_swim(tmp_path / "b")
    assert judge(analyse(tmp_path / "b", capsys, flag, topic), refused_with=(words,)) == 'handled'


def test_a_schema_named_for_one_type_holding_another_is_one_line(tmp_path, capsys, monkeypatch):
    # the channel's schema is named PoseStamped, its text (which the reader decodes with) is JointState's
    joint_state_text = message_definition("sensor_msgs/msg/JointState")
    monkeypatch.setattr(bag_writer, "message_definition",
                        lambda name: joint_state_text if name == "geometry_msgs/msg/PoseStamped" else message_definition(name))
    write_swim(tmp_path / "b", pose_bytes_of_joint_states=True)
    words = ("/pose: message 0 does not hold what a geometry_msgs/msg/PoseStamped holds",)
    assert judge(analyse(tmp_path / "b", capsys), refused_with=words) == 'handled'


def test_data_that_does_not_decode_as_its_schema_is_one_line(tmp_path, capsys):
    write_swim(tmp_path / "b", pose_bytes_of_joint_states=True)
    words = ("/pose", "does not decode as geometry_msgs/msg/PoseStamped")
    assert judge(analyse(tmp_path / "b", capsys), refused_with=words) == 'handled'


# -- design files --------------------------------------------------------------------------------------------

DESIGN = {"amplitude_rad": 0.3, "frequency_hz": 1.5, "body_vertical_semi_axis_m": 0.05, "body_horizontal_semi_axis_m": 0.05,
          "peduncle_length_m": 0.14, "fin_span_m": 0.26, "fin_half_chord_m": 0.07}
#: An integer JSON allows and no float holds (float() of it is an OverflowError).
HUGE = "1" + "0" * 400


def _run(settings):
    """A run's summary.json of DESIGN and these settings (the text "HUGE" stands for the number)."""
    return json.dumps({"best_design": DESIGN, "settings": settings}).replace('"HUGE"', HUGE)


@pytest.mark.parametrize("content, words", [
    ("{not json", "not a readable JSON design"),
    ("[1, 2]", "not a JSON object"),
    ('"x"', "not a JSON object"),
    ("{}", "the design lacks amplitude_rad"),
    ('{"amplitude_rad": 0.05}', "the design lacks frequency_hz"),
    ('{"amplitude": 0.3, "frequency": 1.5}', "the design lacks amplitude_rad"),
    (json.dumps({"best_design": None}), "the run found no design"),
    (json.dumps({**DESIGN, "amplitude_rad": 5.0}), "amplitude_rad"),
    ('{"amplitude_rad": 1e400, "frequency_hz": 1.5}', "the design lacks body_vertical_semi_axis_m"),
    (json.dumps(DESIGN).replace("0.3", "1e400"), "amplitude_rad = inf is invalid"),
    (json.dumps(DESIGN).replace("0.3", "NaN"), "amplitude_rad = nan is invalid"),
    (json.dumps(DESIGN).replace("0.3", HUGE), "amplitude_rad is an integer of 401 digits, too large"),
    (json.dumps({**DESIGN, "amplitude_rad": "0.3"}), 'amplitude_rad is "0.3", not a number'),
    (json.dumps({**DESIGN, "amplitude_rad": True}), "amplitude_rad is true, not a number"),
    (json.dumps({**DESIGN, "fin_span_m": [0.26]}), "fin_span_m is [0.26], not a number"),
    (json.dumps({**DESIGN, "gear_ratio": None}), "gear_ratio is null, not a number"),
    (_run(3), "settings is 3, not a JSON object"),
    (_run({"model": {}}), None),  # a run's settings without an episode: the bag's own timing (was a KeyError)
    (_run({"episode": 5}), "settings.episode is 5, not a JSON object"),
    (_run({"episode": {"steady_start_s": "x"}}), 'settings.episode.steady_start_s is "x", not a number'),
    (_run({"episode": {"steady_start_s": 1e400}}), "steady start inf s is outside"),
    (_run({"episode": {"steady_start_s": "HUGE"}}), "settings.episode.steady_start_s is an integer of 401 digits"),
    (_run({"motor": 5}), "settings.motor is 5, not a JSON object"),
    (_run({"motor": {"torque_constant_nm_per_a": "HUGE"}}), "settings.motor.torque_constant_nm_per_a is an integer of 401 digits"),
])
def test_a_bad_design_file_is_one_line(tmp_path, capsys, content, words):
    write_swim(tmp_path / "b")
    design = tmp_path / "design.json"
    design.write_text(content)
    result = analyse(tmp_path / "b", capsys, "--design", str(design), "--json", "--compare-with-model")
    if words is None:
        assert judge(result, mean_speed=0.1) == 'handled', result[2]
    else:
        assert judge(result, refused_with=(words,)) == 'handled', result


@pytest.mark.parametrize("flag, value, words", [
    ("--steady-start", "nan", "steady start nan s is outside"),
    ("--steady-start", "99", "steady start 99 s is outside"),
    ("--time-origin", "inf", "time origin inf s"),
])
def test_bad_timing_flags_are_one_line(tmp_path, capsys, flag, value, words):
    write_swim(tmp_path / "b")
    assert judge(analyse(tmp_path / "b", capsys, flag, value), refused_with=(words,)) == 'handled'


def count_export(result, lost: bool, refused_with=None) -> str:
    """Count an export case: data lost if a file outside the output folder changed, else as :func:`judge`."""
    if lost:
        _tally['tried'] += 1
        _tally['data lost'] += 1
        return 'data lost'
    if refused_with is None:
        _tally['tried'] += 1
        ok = result[0] == 0
        _tally['handled' if ok else 'crashes'] += 1
        return 'handled' if ok else 'crash'
    return judge(result, refused_with=refused_with)


def test_export_into_a_file_or_an_unknown_topic_is_one_line(tmp_path, capsys):
    write_swim(tmp_path / "b", n=20)
    target = tmp_path / "taken"
    target.write_text("keep me")
    result = cli(["export", str(tmp_path / "b"), str(target)], capsys)
    assert count_export(result, target.read_text() != "keep me", refused_with=(str(target),)) == 'handled'
    result = cli(["export", str(tmp_path / "b"), str(tmp_path / "out"), "-t", "/nope"], capsys)
    assert count_export(result, (tmp_path / "out").exists(), refused_with=("no topic /nope",)) == 'handled'


def test_export_of_hostile_topic_names_stays_in_the_folder(tmp_path, capsys):
    with BagWriter(tmp_path / "b") as bag:
        for topic in ("/../escape", "/..", "/a/b"):
            bag.add_topic(topic, JointState)
            bag.write(topic, JointState(name=["j"], position=[1.0]), 1)
    out_dir = tmp_path / "deep" / "out"
    result = cli(["export", str(tmp_path / "b"), str(out_dir)], capsys)
    outside = sorted(p.name for p in (tmp_path / "deep").iterdir()) != ["out"] or not np.array_equal(
        sorted(p.name for p in tmp_path.iterdir()), ["b", "deep"])
    assert count_export(result, outside) == 'handled', result[2]
    assert sorted(p.name for p in out_dir.iterdir()) == sorted(["escape.csv", "_.csv", "a.b.csv"])


# -- ucika-bag fit ----------------------------------------------------------------------------------------------

def _design_file(tmp_path):
    from ucika_sim.physics.design import TABLE1

    path = tmp_path / "design.json"
    path.write_text(json.dumps({n: getattr(TABLE1, n) for n in TABLE1.__dataclass_fields__}))
    return str(path)


def fit(tmp_path, capsys, *args):
    return cli(["fit", *args, "--design", _design_file(tmp_path), "-o", str(tmp_path / "fit"), "--json"], capsys)


@pytest.mark.parametrize("swim, words", [
    ({"stray_pose": (1000, (1_000_000, 0))}, "far outside"),
    ({"joint_shift_s": 100.0}, "do not overlap"),
    ({"joint": False}, "no JointState topic"),
], ids=["far_stamp", "disjoint_streams", "no_joint"])
def test_fit_refuses_what_analyse_refuses(tmp_path, capsys, swim, words):
    write_swim(tmp_path / "b", n=N_20_S, **swim)
    assert judge(fit(tmp_path, capsys, str(tmp_path / "b")), refused_with=(words,)) == 'handled'


def test_fit_of_a_tail_that_does_not_move_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(math, "sin", lambda x: 0.0)  # write_swim's stroke, flat
    write_swim(tmp_path / "b", n=N_20_S)
    monkeypatch.undo()
    assert judge(fit(tmp_path, capsys, str(tmp_path / "b")), refused_with=("the tail hardly moves",)) == 'handled'


def test_fit_beyond_its_segment_limit_is_one_line(tmp_path, capsys, monkeypatch):
    from ucika_sim.physics import identification

    monkeypatch.setattr(identification, "MAX_SEGMENTS", 2)
    write_swim(tmp_path / "b", n=N_20_S)
    result = fit(tmp_path, capsys, str(tmp_path / "b"), "--segment", "2")
    assert judge(result, refused_with=("more than the fit's limit of 2",)) == 'handled', result


def test_fit_with_a_missing_held_out_bag_or_an_output_that_is_a_file_is_one_line(tmp_path, capsys):
    write_swim(tmp_path / "b", n=N_20_S)
    assert judge(fit(tmp_path, capsys, str(tmp_path / "b"), "--hold-out", str(tmp_path / "nowhere")),
                 refused_with=("nowhere",)) == 'handled'
    (tmp_path / "fit").write_text("a file")
    assert judge(fit(tmp_path, capsys, str(tmp_path / "b")), refused_with=("fit",)) == 'handled'
    assert (tmp_path / "fit").read_text() == "a file"


def test_fit_leaves_out_motion_capture_dropouts_and_says_how_many(tmp_path, capsys):
    write_swim(tmp_path / "b", n=N_20_S, bad_every=100)
    code, out, err = fit(tmp_path, capsys, str(tmp_path / "b"), "--bootstrap", "0")
    right = code == 0 and json.loads(out)["dropped_samples"] == {str(tmp_path / "b"): 20}
    _tally['tried'] += 1
    _tally['handled' if right else ('crashes' if code not in (0, 1) else 'silently wrong')] += 1
    assert right, (code, err[-2000:])
