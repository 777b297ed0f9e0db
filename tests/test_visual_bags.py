"""Every bag the project writes draws the fish: /tf, /tf_static, the URDF and markers, read back by an
independent reader (mcap + mcap_ros2, which decodes from the schemas in the bag; rosbags reads them too) and checked against the
pose and joint topics of the same bag."""

import json
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ucika_sim.physics.design import TABLE1

#: tf2_msgs/msg/TFMessage's type hash in ROS 2 Jazzy.
OFFICIAL_TF_MESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


def stamp_s(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def read_bag_independently(folder):
    """({topic: [decoded message, ...]}, {topic: channel}) of every .mcap file of a bag folder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    messages, channels = {}, {}
    files = sorted(folder.glob("*.mcap"))
    assert files, f"no .mcap file in {folder}"
    for path in files:
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=True):
                messages.setdefault(channel.topic, []).append(decoded)
                channels[channel.topic] = channel
    return messages, channels


def read_bag_with_rosbags(folder):
    """{topic: [decoded message, ...]} of a bag folder through rosbags, a second independent reader
    (it reads metadata.yaml and decodes with the definitions stored in the bag)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    messages = {}
    with AnyReader([folder], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return messages


def check_rosbags_agrees(folder, messages, topics):
    """rosbags reads the same messages of ``topics`` as mcap_ros2, its transforms included."""
    other = read_bag_with_rosbags(folder)
    assert {topic: len(items) for topic, items in other.items()} == {topic: len(items) for topic, items in messages.items()}
    for topic in topics:
        assert other[topic], f"rosbags finds no {topic}"
    for ours, theirs in zip(messages["/tf"], other["/tf"]):
        for a, b in zip(ours.transforms, theirs.transforms):
            assert (a.child_frame_id, a.transform.translation.x, a.transform.rotation.z) == (
                b.child_frame_id, b.transform.translation.x, b.transform.rotation.z)


def yaw(rotation):
    return 2.0 * np.arctan2(rotation.z, rotation.w)


def check_transforms_follow_the_state(messages, pose_topic, joint_topic, minimum):
    """Every odom -> base_link equals the pose of its stamp, every base_link -> tail_link turns by the joint's angle."""
    body, tail = {}, {}
    for message in messages["/tf"]:
        for transform in message.transforms:
            (body if transform.child_frame_id == "base_link" else tail)[stamp_s(transform.header)] = transform
    poses = {stamp_s(pose.header): pose.pose.position for pose in messages[pose_topic]}
    angles = {stamp_s(joint.header): joint.position[0] for joint in messages[joint_topic]}
    common = sorted(set(body) & set(tail) & set(poses) & set(angles))
    assert len(common) >= minimum, (len(common), minimum)
    for stamp in common:
        assert body[stamp].header.frame_id == "odom" and tail[stamp].header.frame_id == "base_link"
        assert (body[stamp].transform.translation.x, body[stamp].transform.translation.y) == (poses[stamp].x, poses[stamp].y)
        assert tail[stamp].child_frame_id == "tail_link" and tail[stamp].transform.translation.x == pytest.approx(-0.13)
        assert yaw(tail[stamp].transform.rotation) == pytest.approx(angles[stamp], abs=1e-12)
    angles = np.array([angles[stamp] for stamp in common])
    xs = np.array([poses[stamp].x for stamp in common])
    assert np.ptp(angles) > 0.05 and np.ptp(xs) > 0.05  # the fish swam and beat its tail: real motion compared
    return common


def check_description_and_markers(messages, channels, description_topic, markers_topic, design=TABLE1):
    [static] = messages["/tf_static"]
    [fin] = static.transforms
    assert (fin.header.frame_id, fin.child_frame_id) == ("tail_link", "fin_link")
    assert fin.transform.translation.x == pytest.approx(-design.peduncle_length_m)
    description = messages[description_topic][-1].data
    robot = ET.fromstring(description)
    box = robot.find("link[@name='fin_link']/visual/geometry/box").get("size").split()
    assert [float(box[0]), float(box[2])] == pytest.approx([2 * design.fin_half_chord_m, design.fin_span_m])
    body = messages[markers_topic][-1].markers[0]
    assert body.header.frame_id == "base_link" and body.type == 2  # visualization_msgs/Marker SPHERE
    assert (body.scale.x, body.scale.y, body.scale.z) == pytest.approx(
        (0.26, 2 * design.body_horizontal_semi_axis_m, 2 * design.body_vertical_semi_axis_m)
    )
    assert channels["/tf"].metadata["topic_type_hash"] == OFFICIAL_TF_MESSAGE_HASH
    for latched in ("/tf_static", description_topic):  # ros2 bag play offers them latched again
        assert "durability: transient_local" in channels[latched].metadata["offered_qos_profiles"], latched


@pytest.mark.timeout(240)
def test_a_replay_bag_of_a_live_swim_draws_the_fish(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    duration = 3.0
    summary = {
        "best_design": TABLE1.as_dict(),
        "best_metrics": {"mean_speed": 0.0979},
        "settings": {"episode": {"duration_s": duration, "steady_start_s": 1.0}},
    }
    (run / "summary.json").write_text(json.dumps(summary))
    result = subprocess.run(["ucika-replay", str(run), "--namespace", "/swim"], capture_output=True, text=True, timeout=220)
    assert result.returncode == 0, result.stdout + result.stderr
    messages, channels = read_bag_independently(run / "replay")
    for topic in ("/tf", "/tf_static", "/swim/robot_description", "/swim/markers", "/swim/pose", "/swim/joint_states"):
        assert messages.get(topic), f"no {topic} in the replay bag; it has {sorted(messages)}"
    # 200 Hz of simulated time, lock-stepped: each state is in the bag with its TF beside it (the first
    # few tenths of a second may pass before the recorder's subscriptions are matched).
    common = check_transforms_follow_the_state(messages, "/swim/pose", "/swim/joint_states", minimum=int(0.8 * 200 * duration))
    assert common[-1] >= duration - 0.01
    check_description_and_markers(messages, channels, "/swim/robot_description", "/swim/markers")
    check_rosbags_agrees(run / "replay", messages, ("/tf", "/tf_static", "/swim/robot_description", "/swim/markers"))
    marker_stamps = np.array([stamp_s(array.markers[0].header) for array in messages["/swim/markers"]])
    # 10 Hz of simulated time, on its grid (the first one at the first state published).
    assert np.diff(marker_stamps[1:]) == pytest.approx(0.1, abs=1e-6) and len(marker_stamps) >= 0.8 * 10 * duration


def test_a_run_bag_draws_the_best_trajectory(tmp_path):
    from ucika_optimiser.ros import records as rr
    from ucika_sim.bag import BagWriter
    from ucika_sim.physics.batch import simulate_trajectory
    from ucika_sim.physics.episode import EpisodeSettings
    from ucika_sim.ros.conversions import trajectory_msg
    from ucika_optimiser.ros.optimiser_node import declare_visual_topics

    period = 0.02
    trajectory = trajectory_msg(simulate_trajectory(TABLE1, EpisodeSettings(duration_s=30.0, steady_start_s=15.0), period), period)
    with BagWriter(tmp_path / "bag") as bag:
        declare_visual_topics(bag)
        for t, items in rr.trajectory_messages(trajectory, design=TABLE1.as_array()):
            for topic, message in items:
                bag.write(topic, message, int(round(t * 1e9)))
    messages, channels = read_bag_independently(tmp_path / "bag")
    samples = len(trajectory.time_s)
    assert len(messages["/tf"]) == len(messages["/best/pose"]) == samples == 1501
    check_transforms_follow_the_state(messages, "/best/pose", "/best/joint_states", minimum=samples)
    check_description_and_markers(messages, channels, "/best/robot_description", "/best/markers")
    check_rosbags_agrees(tmp_path / "bag", messages, ("/tf", "/tf_static", "/best/robot_description", "/best/markers"))
    assert len(messages["/best/markers"]) == 61  # every 0.5 s of the 30 s
    trail = messages["/best/markers"][-1].markers[-1]
    assert trail.header.frame_id == "odom" and 40 <= len(trail.points) <= 60  # 2 s of the fin tip, at 25 Hz
    size = sum(path.stat().st_size for path in (tmp_path / "bag").glob("*.mcap"))
    assert size < 2_000_000, size  # small beside the run's episodes
