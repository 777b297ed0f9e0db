"""ucika-record and the recorder node: any swim into a bag, raw, with the offered QoS; kill -9 is recoverable."""

import signal
import subprocess
import time

import pytest

from ros_helpers import installed_executable, process_log, wait_for_node, wait_until

from test_simulator_node import Probe


@pytest.fixture
def probe(ros_node, ros_executor):
    return Probe(ros_node, ros_executor)


def stamps_s(bag_folder, topic):
    from ucika_sim.bag import read_bag

    return [m.message.header.stamp.sec + m.message.header.stamp.nanosec * 1e-9 for m in read_bag(bag_folder, topics=[topic])]


def assert_no_gap(stamps, rate_hz):
    """The simulator publishes every point of its stamp grid: a recorded run of it has no hole."""
    assert len(stamps) > 10
    assert len(stamps) == round((stamps[-1] - stamps[0]) * rate_hz) + 1, (len(stamps), stamps[0], stamps[-1])


@pytest.mark.timeout(180)
def test_records_every_topic_including_ones_that_appear_later_with_their_offered_qos(probe, ros_processes, tmp_path):
    from ucika_sim.bag import bag_info, read_bag

    bag = tmp_path / "swim"
    recorder = ros_processes.run("ucika_sim", "ucika-record", "-o", str(bag), "--flush-period", "0.2")
    wait_for_node(probe.node, "recorder", timeout=30, proc=recorder)
    # The simulator starts after the recorder: its topics are picked up from the graph.
    simulator = ros_processes.run("ucika_sim", "simulator", "--ros-args", "-r", "__ns:=/later", "-p", "publish_rate_hz:=50.0")
    # (its publishers come up once its numerical kernels are ready)
    assert wait_until(lambda: "subscribed to /later/pose" in process_log(recorder), 90), process_log(simulator)
    probe.spin_for(3.0)
    ros_processes.assert_clean_stop(recorder)
    assert "recorded " in process_log(recorder)
    info = bag_info(bag)
    topics = {t["name"]: t for t in info["topics"]}
    for name in ("/later/pose", "/later/twist", "/later/odom", "/later/joint_states", "/later/fin_wrench", "/diagnostics"):
        assert topics[name]["message_count"] > 0, name
    assert not any(name.startswith("/_") for name in topics)
    # The QoS recorded is the publisher's offer as discovered (DDS discovery carries no history or
    # depth, so those read unknown / 0, as in a bag of `ros2 bag record`), not the recorder's request.
    (offered,) = topics["/later/pose"]["offered_qos_profiles"]
    assert (offered["reliability"], offered["durability"]) == ("reliable", "volatile")
    assert (offered["history"], offered["depth"]) == ("unknown", 0)
    assert topics["/rosout"]["offered_qos_profiles"][0]["durability"] == "transient_local"  # rclpy's /rosout is latched
    assert topics["/later/pose"]["type"] == "geometry_msgs/msg/PoseStamped"
    assert_no_gap(stamps_s(bag, "/later/pose"), 50.0)
    # Raw bytes as published: mcap_ros2 decodes every one of them.
    assert sum(1 for _ in read_bag(bag)) == info["message_count"]


@pytest.mark.timeout(120)
def test_a_second_ctrl_c_while_the_bag_closes_still_leaves_a_whole_bag(probe, ros_processes, tmp_path):
    # Before: `timeout -s INT 10 ucika-record ...` (which signals the recorder and its process group,
    # so twice) interrupted the bag's close with a KeyboardInterrupt and left it without its footer.
    from ucika_sim.bag import bag_info

    bag = tmp_path / "swim"
    recorder = ros_processes.run("ucika_sim", "ucika-record", "-o", str(bag), "/rosout")
    wait_for_node(probe.node, "recorder", timeout=30, proc=recorder)
    assert wait_until(lambda: "subscribed to /rosout" in process_log(recorder), 30), process_log(recorder)
    for _ in range(3):
        recorder.send_signal(signal.SIGINT)
        time.sleep(0.002)
    assert recorder.wait(30) == 0, process_log(recorder)
    assert "Traceback" not in process_log(recorder)
    assert bag_info(bag)["message_count"] >= 0 and (bag / "metadata.yaml").is_file()


@pytest.mark.timeout(180)
def test_kill_9_leaves_a_bag_that_recover_repairs_with_every_flushed_message(probe, ros_processes, tmp_path):
    from ucika_sim.bag import BagTruncatedError, read_bag

    simulator = ros_processes.run("ucika_sim", "simulator", "--ros-args", "-r", "__ns:=/k", "-p", "publish_rate_hz:=100.0")
    bag = tmp_path / "killed"
    flush_period_s = 0.2
    recorder = ros_processes.run("ucika_sim", "ucika-record", "/k/pose", "/k/joint_states", "-o", str(bag), "--flush-period", str(flush_period_s))
    assert wait_until(lambda: "subscribed to /k/joint_states" in process_log(recorder), 90), process_log(simulator)
    probe.spin_for(3.0)
    killed_at_s = time.time()
    recorder.send_signal(signal.SIGKILL)
    recorder.wait(10)
    with pytest.raises(BagTruncatedError):
        list(read_bag(bag))
    done = subprocess.run([installed_executable("ucika_optimiser", "ucika-bag"), "recover", str(bag)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    poses = stamps_s(bag, "/k/pose")
    assert_no_gap(poses, 100.0)
    assert_no_gap(stamps_s(bag, "/k/joint_states"), 100.0)
    # Everything up to the last flush is there (the simulator stamps with the wall clock).
    assert poses[-1] > killed_at_s - flush_period_s - 1.0, (poses[-1], killed_at_s)


@pytest.mark.timeout(240)
def test_commands_sent_ahead_swim_exactly_as_one_command_per_step(tmp_path):
    """The replay's tail driver sends each command LOOKAHEAD_S ahead and the simulator buffers them by stamp:
    the recorded swim (physical model, motor-driven tail) is the one of a command sent at each step, to 1e-12 m."""
    import dataclasses
    import json

    from ucika_optimiser.ros.replay import LOOKAHEAD_S, ReplayProcesses, replay
    from ucika_sim.bag import read_bag
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.physics.model_options import PHYSICAL, STAND_IN_MOTOR

    run = tmp_path / "run"
    run.mkdir()
    summary = {
        "best_design": {name: float(value) for name, value in dataclasses.asdict(TABLE1).items()},
        "best_metrics": {"mean_speed": 0.0},
        "settings": {
            "episode": {"duration_s": 2.0, "steady_start_s": 1.0},
            "model": dataclasses.asdict(PHYSICAL),
            "motor": dataclasses.asdict(STAND_IN_MOTOR),
        },
    }
    (run / "summary.json").write_text(json.dumps(summary))
    poses = {}
    for lookahead_s in (0.0, LOOKAHEAD_S):
        result = replay(run, timeout_s=120.0, started=ReplayProcesses(run, lookahead_s=lookahead_s, log_prefix=f"lookahead_{lookahead_s}_"))
        poses[lookahead_s] = {
            (m.message.header.stamp.sec, m.message.header.stamp.nanosec): (m.message.pose.position.x, m.message.pose.position.y)
            for m in read_bag(result["bag"], topics=["/replay/pose"])
        }
    assert len(poses[0.0]) == len(poses[LOOKAHEAD_S]) == 400 and poses[0.0].keys() == poses[LOOKAHEAD_S].keys()
    worst = max(max(abs(a - b) for a, b in zip(poses[0.0][stamp], poses[LOOKAHEAD_S][stamp])) for stamp in poses[0.0])
    logs = "\n".join(f"{path.name}:\n{path.read_text()}" for path in sorted(run.glob("*.log")))
    assert worst <= 1e-12, f"{worst}\n{logs}"
    assert poses[0.0][(2, 0)][0] > 0.1  # it swam (about 0.1 m/s from 0.05 m/s)


@pytest.mark.timeout(180)
def test_the_replay_bag_holds_every_step_and_clock_on_simulated_time(tmp_path):
    """The replay records through the recorder's machinery: every step of every topic, /clock, log time = sim time."""
    import dataclasses
    import json

    from ucika_optimiser.ros.replay import replay
    from ucika_sim.bag import bag_info, read_bag
    from ucika_sim.physics.design import TABLE1

    duration_s, steps = 4.0, 800  # 200 Hz
    run = tmp_path / "run"
    run.mkdir()
    design = {name: float(value) for name, value in dataclasses.asdict(TABLE1).items()}
    summary = {
        "best_design": design,
        "best_metrics": {"mean_speed": 0.0},
        "settings": {"episode": {"duration_s": duration_s, "steady_start_s": 2.0}},
    }
    (run / "summary.json").write_text(json.dumps(summary))
    result = replay(run, timeout_s=120.0)
    info = bag_info(result["bag"])
    counts = {t["name"]: t["message_count"] for t in info["topics"]}
    topics = ["/clock", "/replay/pose", "/replay/twist", "/replay/odom", "/replay/fin_wrench", "/replay/joint_states"]
    assert {name: counts.get(name) for name in topics} == {name: steps for name in topics}, counts
    # A command for every step (the driver may also have sent one for t = 0 before the first step).
    commands = {round(m.message.header.stamp.sec * 1e9 + m.message.header.stamp.nanosec) for m in read_bag(result["bag"], topics=["/replay/tail_command"])}
    assert counts["/replay/tail_command"] == len(commands) and commands - {0} == {5_000_000 * k for k in range(1, steps + 1)}
    for topic in info["topics"]:
        (offered,) = topic["offered_qos_profiles"]  # the publisher's offer, as discovered
        assert offered["reliability"] == "reliable" and offered["history"] == "unknown", topic
    # Log times are simulated time: ros2 bag play plays the swim at the speed it swam.
    assert abs(info["duration_ns"] * 1e-9 - duration_s) < 0.02
    for message in read_bag(result["bag"], topics=["/replay/pose", "/replay/tail_command", "/clock"]):
        stamp = message.message.header.stamp if message.topic != "/clock" else message.message.clock
        assert message.time_ns == stamp.sec * 1_000_000_000 + stamp.nanosec, message.topic  # logged at its own stamp


@pytest.mark.parametrize("frame_id", ["", "o", "odom", "odom_", "a_longer_frame_id"])
def test_the_replay_reads_a_poses_x_and_stamp_from_its_bytes_as_rclpy_decodes_them(frame_id):
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from ucika_optimiser.ros.replay import header_stamp_ns, pose_x

    pose = PoseStamped()
    pose.header.frame_id = frame_id
    pose.header.stamp.sec, pose.header.stamp.nanosec = 29, 995_000_000
    pose.pose.position.x, pose.pose.position.y = -1.2345678901234567, 7.0
    raw = serialize_message(pose)
    assert pose_x(raw) == pose.pose.position.x
    assert header_stamp_ns(raw) == 29_995_000_000


def test_a_request_to_a_replayed_node_is_sent_again_when_its_answer_is_lost(monkeypatch):
    """A ready server may answer before it has discovered our response reader: the answer is lost."""
    from types import SimpleNamespace

    from rclpy.task import Future
    from ucika_optimiser.ros import replay

    monkeypatch.setattr(replay, "ANSWER_RETRY_S", 0.05)
    sent = []

    def send():
        future = Future()
        sent.append(future)
        if len(sent) == 3:
            future.set_result("answer")  # the first two answers never arrive
        return future

    caller = SimpleNamespace(context=SimpleNamespace(ok=lambda: True))
    executor = SimpleNamespace(spin_once=lambda timeout_sec: time.sleep(timeout_sec))
    deadline = time.monotonic() + 10.0
    assert replay.ReplayRecorder._answer(caller, executor, send, deadline, [], "a test service") == "answer"
    assert len(sent) == 3
    with pytest.raises(RuntimeError, match="timed out waiting for an answer of a test service"):
        replay.ReplayRecorder._answer(caller, executor, Future, time.monotonic() + 0.2, [], "a test service")

