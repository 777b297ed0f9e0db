"""The foxglove_bridge node, seen by a Foxglove WebSocket client, and the Foxglove layout file.

A simulator and the bridge run as separate processes (as ``ros2 run`` starts
them); a plain WebSocket client speaks the Foxglove WebSocket protocol to the
bridge: it reads ``serverInfo`` and the ``advertise``d channels, subscribes,
and decodes the binary message-data frames (opcode 1, subscription id,
timestamp, payload) with rclpy's own deserializer.
"""

import json
import math
import re
import socket
import struct
import threading
import time
from pathlib import Path

import pytest

from ros_helpers import process_log, spin_until, wait_for_node, wait_until

pytestmark = pytest.mark.timeout(240)
#: How long the simulator may take to come up: its kernels load from numba's cache, slowly on a busy machine.
SIMULATOR_START_S = 150

#: The subprotocols the Foxglove app offers; the server picks the one it speaks.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
#: Opcode of a server's binary message-data frame.
MESSAGE_DATA = 1
#: The simulator and the bridge run in a namespace of their own, which the bridge's relative topic names follow.
NAMESPACE = "/fish"
LATCHED_PROBE = f"{NAMESPACE}/latched_probe"


def start_bridge(ros_processes, probe_node, *args, namespace="/"):
    """Start foxglove_bridge on a free port; return (process, port) once it is listening."""
    proc = ros_processes.run("ucika_sim", "foxglove_bridge", "--ros-args", "-r", f"__ns:={namespace}",
                             "-p", "port:=0", *args)
    wait_for_node(probe_node, "foxglove_bridge", namespace=namespace, timeout=30, proc=proc)
    found = {}

    def listening():
        match = re.search(r"listening on ws://[^:]+:(\d+)", process_log(proc))
        if match:
            found["port"] = int(match.group(1))
        return bool(found)

    assert wait_until(listening, 15), f"no 'listening on' line:\n{process_log(proc)}"
    return proc, found["port"]


class FoxgloveClient:
    """A minimal client of the Foxglove WebSocket protocol (the app's side of it)."""

    def __init__(self, port):
        from websockets.sync.client import connect

        self._connection = connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, open_timeout=10)
        self.ws = self._connection.__enter__()
        self.server_info = None
        self.channels = {}  # topic -> advertised channel
        self.frames = []  # (subscription id, timestamp ns, payload)
        self._next_subscription = 0

    def pump(self, timeout):
        """Read whatever arrives for up to timeout seconds."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if isinstance(frame, bytes):
                assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
                subscription, stamp_ns = struct.unpack_from("<IQ", frame, 1)
                self.frames.append((subscription, stamp_ns, frame[13:]))
                continue
            message = json.loads(frame)
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                self.channels.update({channel["topic"]: channel for channel in message["channels"]})

    def pump_until(self, predicate, timeout, what, log_of=None):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}; channels "
                                     f"{sorted(self.channels)}\n{process_log(log_of) if log_of else ''}")
            self.pump(0.1)

    def subscribe(self, topic):
        self._next_subscription += 1
        self.ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": self._next_subscription, "channelId": self.channels[topic]["id"]}],
        }))
        return self._next_subscription

    def payloads(self, subscription):
        return [payload for sid, _, payload in self.frames if sid == subscription]

    def close(self):
        self._connection.__exit__(None, None, None)


@pytest.fixture
def spinning(ros_executor, ros_node):
    """ros_node spun by ros_executor in a background thread while the test talks WebSocket."""
    ros_executor.add_node(ros_node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ros_executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield ros_node
    stop.set()
    thread.join(timeout=5)


def test_a_client_sees_the_simulator_topics_and_decodes_them(ros_processes, spinning):
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    node = spinning
    # The ROS side of the comparison: the exact bytes the simulator publishes on pose.
    published_pose = []
    node.create_subscription(PoseStamped, f"{NAMESPACE}/pose", published_pose.append,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    topics = "[pose, twist, odom, joint_states, fin_wrench, /tf, latched_probe]"
    # The bridge first: every topic it forwards appears after it started, found by polling the graph.
    bridge, port = start_bridge(ros_processes, node, "-p", f"topics:={topics}", "-p", "graph_poll_period_s:=0.2",
                                namespace=NAMESPACE)
    simulator = ros_processes.run("ucika_sim", "simulator", "--ros-args", "-r", f"__ns:={NAMESPACE}")
    state = {f"{NAMESPACE}/{name}" for name in ("pose", "twist", "odom", "joint_states", "fin_wrench")}

    client = FoxgloveClient(port)
    try:
        assert client.ws.subprotocol == "foxglove.sdk.v1"  # the protocol's current name, as the app offers it
        client.pump_until(lambda: state <= set(client.channels),
                          SIMULATOR_START_S, "the simulator's state topics to be advertised", simulator)
        assert client.server_info is not None and client.server_info["op"] == "serverInfo"
        pose_channel = client.channels[f"{NAMESPACE}/pose"]
        assert pose_channel["encoding"] == "cdr"
        assert pose_channel["schemaEncoding"] == "ros2msg"
        assert pose_channel["schemaName"] == "geometry_msgs/msg/PoseStamped"
        # The full definition, with the nested types after rosbag2's delimiter, for the app's decoder.
        assert pose_channel["schema"].startswith("# A Pose with reference coordinate frame and timestamp")
        assert "MSG: geometry_msgs/Pose\n" in pose_channel["schema"]
        assert client.channels[f"{NAMESPACE}/joint_states"]["schemaName"] == "sensor_msgs/msg/JointState"
        # Only the chosen topics: the simulator's /diagnostics is not forwarded.
        assert set(client.channels) <= state | {LATCHED_PROBE, "/tf"}, sorted(client.channels)

        # A latched topic that appears after the bridge started, with two publishers: found by polling,
        # and each publisher's message sent again to each client that subscribes.
        latched_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
        descriptions = {"<robot name='probe'/>", "<robot name='second'/>"}
        for text in sorted(descriptions):
            node.create_publisher(String, LATCHED_PROBE, latched_qos).publish(String(data=text))
        client.pump_until(lambda: LATCHED_PROBE in client.channels, 20, f"{LATCHED_PROBE} to be advertised", bridge)

        pose_sub = client.subscribe(f"{NAMESPACE}/pose")
        twist_sub = client.subscribe(f"{NAMESPACE}/twist")
        client.pump_until(lambda: len(client.payloads(pose_sub)) >= 20 and client.payloads(twist_sub), 30,
                          "20 pose messages", bridge)
        poses = [deserialize_message(payload, PoseStamped) for payload in client.payloads(pose_sub)]
        for pose in poses:
            assert pose.header.frame_id == "odom"
            assert all(math.isfinite(v) for v in (pose.pose.position.x, pose.pose.position.y, pose.pose.orientation.w))
        stamps = [p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in poses]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), "pose stamps must increase"
        assert 0.015 < (stamps[-1] - stamps[0]) / (len(stamps) - 1) < 0.025, "pose at the simulator's 50 Hz"
        assert poses[-1].pose.position.x > poses[0].pose.position.x, "the fish swims forward (+x)"
        twist = deserialize_message(client.payloads(twist_sub)[-1], TwistStamped)
        assert twist.header.frame_id == "base_link" and math.isfinite(twist.twist.linear.x)
        # Forwarded unchanged: every payload is, byte for byte, a message the simulator published. Only
        # from the first message our own reader got: it may match the simulator later than the bridge did.
        def stamp_of(payload):
            stamp = deserialize_message(payload, PoseStamped).header.stamp
            return (stamp.sec, stamp.nanosec)

        def unmatched():
            ours = set(published_pose)
            first = min((stamp_of(p) for p in ours), default=None)
            both = [p for p in client.payloads(pose_sub) if first is not None and stamp_of(p) >= first]
            return both, [p for p in both if p not in ours]

        client.pump_until(lambda: len(unmatched()[0]) >= 10, 20, "10 pose messages our reader got too", bridge)
        assert wait_until(lambda: not unmatched()[1], 5), (
            f"{len(unmatched()[1])} of {len(unmatched()[0])} forwarded pose messages (of "
            f"{len(client.payloads(pose_sub))}) are not among the {len(published_pose)} the simulator published")
        frame_stamps = [stamp for sid, stamp, _ in client.frames if sid == pose_sub]
        assert abs(frame_stamps[-1] * 1e-9 - time.time()) < 5, "frames carry the bridge's receive time"

        def latched_texts(of, subscription):
            return {deserialize_message(payload, String).data for payload in of.payloads(subscription)}

        probe_sub = client.subscribe(LATCHED_PROBE)
        client.pump_until(lambda: latched_texts(client, probe_sub) == descriptions, 20, "both latched messages")
        second = FoxgloveClient(port)
        try:
            second.pump_until(lambda: LATCHED_PROBE in second.channels, 10, "the advertisement")
            late_sub = second.subscribe(LATCHED_PROBE)
            second.pump_until(lambda: latched_texts(second, late_sub) == descriptions, 20,
                              "both latched messages, for a later client", bridge)
        finally:
            second.close()
    finally:
        client.close()

    log = process_log(bridge)
    assert f"forwarding {NAMESPACE}/pose (geometry_msgs/msg/PoseStamped, reliable)" in log
    assert f"forwarding {LATCHED_PROBE} (std_msgs/msg/String, latched, reliable)" in log
    ros_processes.assert_clean_stop(bridge)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


def test_parameters_are_described_and_read_only(ros_processes, spinning):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    node = spinning
    bridge, port = start_bridge(ros_processes, node)
    describe = node.create_client(DescribeParameters, "/foxglove_bridge/describe_parameters")
    assert describe.wait_for_service(timeout_sec=10)
    result = describe.call(DescribeParameters.Request(names=["address", "port", "topics", "graph_poll_period_s"]))
    by_name = {d.name: d for d in result.descriptors}
    assert by_name["port"].integer_range[0].from_value == 0 and by_name["port"].integer_range[0].to_value == 65535
    assert by_name["graph_poll_period_s"].floating_point_range[0].from_value > 0
    assert all(d.read_only and d.description for d in by_name.values())
    setter = node.create_client(SetParameters, "/foxglove_bridge/set_parameters")
    assert setter.wait_for_service(timeout_sec=10)
    reply = setter.call(SetParameters.Request(parameters=[Parameter(
        name="port", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=9000))]))
    assert not reply.results[0].successful
    ros_processes.assert_clean_stop(bridge)


@pytest.fixture
def in_process(ros_context):
    """make(topics) -> (bridge node, talker node, executor), all in ros_context; the bridge on a free port."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from ucika_sim.ros.foxglove_bridge_node import FoxgloveBridgeNode

    executor = SingleThreadedExecutor(context=ros_context)
    nodes = []

    def make(topics):
        bridge = FoxgloveBridgeNode(context=ros_context, parameter_overrides=[
            Parameter("port", value=0), Parameter("topics", value=topics),
            Parameter("graph_poll_period_s", value=0.05)])
        talker = Node("talker", context=ros_context)
        nodes.extend([bridge, talker])
        executor.add_node(bridge)
        executor.add_node(talker)
        return bridge, talker, executor

    yield make
    executor.shutdown(timeout_sec=1.0)
    for node in nodes:
        node.destroy_node()


def test_a_topic_with_only_subscribers_waits_for_its_publisher(in_process):
    """A subscription made before the publisher existed would miss a latched publisher's history."""
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    bridge, talker, executor = in_process(["late"])
    talker.create_subscription(String, "/late", lambda msg: None, 10)
    spin_until(executor, lambda: False, 0.5)  # ten graph polls
    assert "/late" not in bridge.forwarded
    talker.create_publisher(String, "/late", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert spin_until(executor, lambda: "/late" in bridge.forwarded, 20), "never forwarded once published"
    assert bridge.forwarded["/late"].latched


def test_the_bridge_subscribes_with_the_recorders_qos_rule(in_process):
    """The bridge takes the recorder's QoS (ucika_sim.ros.recording.subscription_qos) with its own queue depth."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    from ucika_sim.ros import foxglove_bridge_node as bridge_module
    from ucika_sim.ros.recording import subscription_qos

    assert bridge_module.subscription_qos is subscription_qos

    def offer(reliability, durability):
        return QoSProfile(depth=1, reliability=reliability, durability=durability)

    reliable_latched = offer(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    reliable_volatile = offer(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    best_effort = offer(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)

    qos = subscription_qos([reliable_latched], bridge_module.QUEUE_DEPTH)
    assert (qos.reliability, qos.durability, qos.depth) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, bridge_module.QUEUE_DEPTH)
    qos = subscription_qos([reliable_latched, reliable_volatile], bridge_module.QUEUE_DEPTH)
    assert qos.durability == DurabilityPolicy.VOLATILE  # a latched subscription would miss the volatile publisher
    qos = subscription_qos([reliable_volatile, best_effort], bridge_module.QUEUE_DEPTH)
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT  # a reliable one would miss the best-effort publisher

    bridge, talker, executor = in_process(["mixed"])
    talker.create_publisher(String, "/mixed", best_effort)  # first: a poll between the two sees best effort too
    talker.create_publisher(String, "/mixed", reliable_volatile)
    assert spin_until(executor, lambda: "/mixed" in bridge.forwarded, 20), "never forwarded"
    forwarded = bridge.forwarded["/mixed"].qos
    assert (forwarded.reliability, forwarded.durability, forwarded.depth) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, bridge_module.QUEUE_DEPTH)


# ------------------------------------------------------------------ the layout


def installed_layout():
    from ament_index_python.packages import get_package_share_directory

    return json.loads((Path(get_package_share_directory("ucika_sim")) / "foxglove" / "ucika_layout.json").read_text())


def mosaic_leaves(node):
    """Panel ids of a react-mosaic layout tree: a leaf is an id, a split has direction, first and second."""
    if isinstance(node, str):
        return [node]
    assert set(node) <= {"direction", "first", "second", "splitPercentage"}, f"not a mosaic node: {node}"
    assert node["direction"] in ("row", "column")
    assert 0 < node.get("splitPercentage", 50) < 100
    return mosaic_leaves(node["first"]) + mosaic_leaves(node["second"])


def test_layout_has_the_app_layout_structure():
    layout = installed_layout()
    # The app's LayoutData: configById, layout (a mosaic tree of panel ids), globalVariables, userNodes.
    assert set(layout) <= {"configById", "layout", "globalVariables", "userNodes", "playbackConfig",
                           "linkedGlobalVariables", "version"}
    assert isinstance(layout["globalVariables"], dict) and isinstance(layout["userNodes"], dict)
    leaves = mosaic_leaves(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"]), "the tree and configById must name the same panels"
    assert len(set(leaves)) == len(leaves)
    for panel_id in leaves:
        assert re.fullmatch(r"[A-Za-z0-9]+![A-Za-z0-9]+", panel_id), f"panel id {panel_id!r} is not Type!id"
    kinds = sorted(panel_id.split("!")[0] for panel_id in leaves)
    assert kinds == ["3D", "Plot", "Plot", "Plot"]


def test_layout_panels_are_what_the_sdk_layout_model_builds():
    """Each panel config rebuilds through foxglove.layouts (generated from the app's panel schemas) unchanged."""
    import foxglove.layouts as fl

    def snake(key):
        return re.sub(r"(?<!^)(?=[A-Z])", "_", key).lower()

    def build(cls, config, nested=None):
        nested = nested or {}
        kwargs = {}
        for key, value in config.items():
            if key in nested:
                value = nested[key](value)
            kwargs[snake(key)] = value
        return cls(**kwargs)  # TypeError on a key the panel does not have

    def to_plain(panel):
        return json.loads(fl.Layout(content=panel).to_json())["content"]["config"]

    layout = installed_layout()
    for panel_id, config in layout["configById"].items():
        config = dict(config)
        assert config.pop("foxglovePanelTitle")  # the app keeps a panel's title in its config
        if panel_id.startswith("3D!"):
            topic_settings = {"/robot_description": fl.BaseRendererUrdfTopicSettings,
                              "/markers": fl.BaseRendererRosMarkerTopicSettings}
            model = build(fl.ThreeDeeConfig, config, {
                "cameraState": lambda c: build(fl.ThreeDeeCameraState, c),
                "scene": lambda c: build(fl.BaseRendererSceneSettings, c, {
                    "transforms": lambda t: build(fl.BaseRendererTransforms, t)}),
                "layers": lambda layers: {k: build(fl.BaseRendererGridLayerSettings, v) for k, v in layers.items()},
                "topics": lambda topics: {k: build(topic_settings[k], v) for k, v in topics.items()},
            })
            assert config["fixedFrame"] == "odom"
            panel = fl.ThreeDeePanel(config=model)
        else:
            model = build(fl.PlotConfig, config, {
                "paths": lambda paths: [build(fl.PlotSeries, p) for p in paths]})
            panel = fl.PlotPanel(config=model)
        assert to_plain(panel) == config, f"{panel_id} does not round-trip through the SDK's layout model"


def test_layout_plots_name_forwarded_topics_and_real_fields():
    import importlib

    from ucika_sim.ros.foxglove_bridge_node import DEFAULT_TOPICS

    types = {"/twist": "geometry_msgs/msg/TwistStamped", "/joint_states": "sensor_msgs/msg/JointState",
             "/fin_wrench": "geometry_msgs/msg/WrenchStamped", "/odom": "nav_msgs/msg/Odometry"}

    def field_type(type_name, path):
        package, iface, name = type_name.split("/")
        fields = getattr(importlib.import_module(f"{package}.{iface}"), name).get_fields_and_field_types()
        head, _, rest = path.partition(".")
        field, index = re.fullmatch(r"(\w+)(\[\d+\])?", head).groups()
        kind = fields[field]
        if index:
            assert kind.startswith("sequence<"), f"{field} of {type_name} is not a sequence"
            kind = kind[len("sequence<"):-1]
        if not rest:
            return kind
        package, name = kind.split("/")
        return field_type(f"{package}/msg/{name}", rest)

    layout = installed_layout()
    forwarded = {"/" + t.lstrip("/") for t in DEFAULT_TOPICS}
    plotted = []
    for panel_id, config in layout["configById"].items():
        if panel_id.startswith("Plot!"):
            for series in config["paths"]:
                topic, _, path = series["value"].partition(".")
                assert topic in forwarded, f"{topic} is plotted but not forwarded by default"
                assert field_type(types[topic], path) == "double", series["value"]
                plotted.append(series["value"])
        else:
            assert set(config["topics"]) <= forwarded
    assert "/joint_states.position[0]" in plotted


def test_the_run_and_replay_layouts_show_their_bags_topics():
    # Before: one layout, of the live topics; a run bag (/best/*) or a replay bag (/replay/*) showed nothing.
    from ament_index_python.packages import get_package_share_directory
    from ucika_optimiser.ros import records as rr
    from ucika_optimiser.ros import replay

    share = Path(get_package_share_directory("ucika_sim")) / "foxglove"
    live = installed_layout()
    bag_topics = {
        "ucika_run_layout.json": ("/best", {rr.BEST_DESCRIPTION_TOPIC, rr.BEST_MARKERS_TOPIC, rr.BEST_TWIST_TOPIC, rr.BEST_JOINT_TOPIC, rr.BEST_WRENCH_TOPIC}),
        "ucika_replay_layout.json": ("/replay", {f"/replay/{name}" for name in replay.TOPICS}),
    }
    for name, (prefix, recorded) in bag_topics.items():
        layout = json.loads((share / name).read_text())
        assert mosaic_leaves(layout["layout"]) == mosaic_leaves(live["layout"]), name
        shown = set()
        for panel_id, config in layout["configById"].items():
            twin = live["configById"][panel_id]
            if panel_id.startswith("Plot!"):
                for series, live_series in zip(config["paths"], twin["paths"], strict=True):
                    assert series["value"] == prefix + live_series["value"], name
                    shown.add(series["value"].partition(".")[0])
            else:
                assert set(config["topics"]) == {prefix + topic for topic in twin["topics"]}, name
                assert config["fixedFrame"] == twin["fixedFrame"] and config["followTf"] == twin["followTf"]
                shown |= set(config["topics"])
        assert shown <= recorded, (name, shown - recorded)
