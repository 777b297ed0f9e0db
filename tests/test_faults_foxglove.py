"""Bad start-up arguments, hostile WebSocket clients and unusable topics given to foxglove_bridge.

A case passes when the bridge says what was wrong in one line (a FATAL line
and exit code 2 at start-up, one warning for a topic it cannot forward) and
keeps serving everything else. The module ends with one summary line.
"""

import json
import signal
import socket
import subprocess
import time

import pytest

from fault_helpers import count_case, new_tally, summary_fixture
from ros_helpers import process_log, spin_until
from test_foxglove_bridge import FoxgloveClient, in_process, start_bridge  # noqa: F401 (a fixture)

pytestmark = pytest.mark.timeout(120)

_tally = new_tally(silently_wrong=True)

fault_summary = summary_fixture("foxglove bridge", _tally)


def judge(clear: bool, crashed: bool = False, hung: bool = False, wrong: bool = False, lost: bool = False):
    """``wrong``: the bridge went on as if the input were fine; ``lost``: it stopped serving the other clients."""
    count_case(_tally, clear, crashed, hung, wrong, lost)


def fatal_line_verdict(proc, code, *fragments):
    """Judge a start-up that must be one FATAL line naming ``fragments`` and exit code 2."""
    log = process_log(proc)
    fatal = [line for line in log.splitlines() if "FATAL" in line]
    clear = code == 2 and len(fatal) == 1 and all(fragment in fatal[0] for fragment in fragments)
    judge(clear, crashed="Traceback" in log, hung=code is None, wrong=code == 0)


def exit_of(proc, timeout=60):
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        judge(False, hung=True)
        raise AssertionError(f"the bridge did not exit on a bad start-up; log:\n{process_log(proc)}")


def assert_one_fatal_line(proc, *fragments):
    log = process_log(proc)
    assert "Traceback" not in log, log
    fatal = [line for line in log.splitlines() if "FATAL" in line]
    assert len(fatal) == 1, log
    for fragment in fragments:
        assert fragment in fatal[0], fatal[0]


def test_a_port_in_use_is_one_fatal_line(ros_processes):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = ros_processes.run("ucika_sim", "foxglove_bridge", "--ros-args", "-p", f"port:={port}")
        code = exit_of(proc)
    fatal_line_verdict(proc, code, f"127.0.0.1:{port}", "in use")
    assert code == 2
    assert_one_fatal_line(proc, f"127.0.0.1:{port}", "in use")


@pytest.mark.parametrize("argument, fragment", [
    ("port:=70000", "port = 70000 is invalid: out of range [0, 65535]"),
    ("topics:=['pose', 'bad name!']", "'bad name!' is not a topic name"),
    ("graph_poll_period_s:=0.0", "graph_poll_period_s = 0.0 is invalid"),
    ("port:=eight", "port = 'eight' has the wrong type"),
])
def test_a_bad_parameter_is_one_fatal_line(ros_processes, argument, fragment):
    proc = ros_processes.run("ucika_sim", "foxglove_bridge", "--ros-args", "-p", argument)
    code = exit_of(proc)
    fatal_line_verdict(proc, code, fragment)
    assert code == 2
    assert_one_fatal_line(proc, fragment)


def test_hostile_clients_leave_the_others_served(ros_processes, ros_executor, ros_node):
    from std_msgs.msg import String

    ros_executor.add_node(ros_node)
    bridge, port = start_bridge(ros_processes, ros_node, "-p", "topics:=[chatter]", "-p", "graph_poll_period_s:=0.1")
    publisher = ros_node.create_publisher(String, "/chatter", 10)

    # Not the Foxglove protocol at all: a plain HTTP request, then bytes that are no handshake.
    with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
        raw.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        raw.recv(1024)
    with socket.create_connection(("127.0.0.1", port), timeout=5) as raw:
        raw.sendall(b"\x00\xff" * 4096)
    # An app that offers only the protocol's old name (older Foxglove Studio and Lichtblick releases) is
    # refused at the handshake, as docs/ros_interfaces.md says: the SDK's server speaks foxglove.sdk.v1 only.
    from websockets.exceptions import InvalidHandshake
    from websockets.sync.client import connect

    try:
        connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"], open_timeout=10).close()
        refused = False
    except InvalidHandshake:
        refused = True
    judge(refused, wrong=not refused)
    assert refused, "a client offering only foxglove.websocket.v1 was accepted: the docs say it is refused"
    # The protocol, misused: text that is no JSON, unknown operations, a subscription to no channel,
    # a binary frame a server never expects.
    rude = FoxgloveClient(port)
    for frame in ("{not json", json.dumps({"op": "conquer"}), json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": 999999}]}), json.dumps({"op": "subscribe", "subscriptions": "all"})):
        try:
            rude.ws.send(frame)
        except Exception:
            break  # the server may close a misbehaving client; that is fine too
    try:
        rude.ws.send(b"\x02" + b"\x00" * 64)
    except Exception:
        pass
    rude.close()

    client = FoxgloveClient(port)
    try:
        deadline = time.monotonic() + 30
        while "/chatter" not in client.channels:
            assert time.monotonic() < deadline, f"/chatter never advertised; log:\n{process_log(bridge)}"
            publisher.publish(String(data="wait"))
            ros_executor.spin_once(timeout_sec=0.05)
            client.pump(0.1)
        subscription = client.subscribe("/chatter")
        deadline = time.monotonic() + 15
        while not client.payloads(subscription):
            assert time.monotonic() < deadline, "no message forwarded after the hostile clients"
            publisher.publish(String(data="still here"))
            client.pump(0.1)
    finally:
        client.close()
    judge(bridge.poll() is None, crashed="Traceback" in process_log(bridge), lost=bridge.poll() is not None)
    assert bridge.poll() is None, process_log(bridge)
    ros_processes.assert_clean_stop(bridge)


def test_ctrl_c_with_a_client_subscribed_is_a_clean_stop(ros_processes, ros_executor, ros_node):
    from std_msgs.msg import String

    ros_executor.add_node(ros_node)
    bridge, port = start_bridge(ros_processes, ros_node, "-p", "topics:=[chatter]", "-p", "graph_poll_period_s:=0.1")
    publisher = ros_node.create_publisher(String, "/chatter", 10)
    client = FoxgloveClient(port)
    try:
        client.pump_until(lambda: "/chatter" in client.channels, 30, "/chatter to be advertised")
        client.subscribe("/chatter")
        publisher.publish(String(data="x"))
        client.pump(0.5)
        started = time.monotonic()
        try:
            ros_processes.assert_clean_stop(bridge, signal.SIGINT, timeout=15)
        except AssertionError:
            judge(False, crashed=bridge.poll() is not None, hung=bridge.poll() is None)
            raise
        judge(time.monotonic() - started < 10, hung=time.monotonic() - started >= 10)
        assert time.monotonic() - started < 10
    finally:
        client.close()


def test_a_topic_of_an_uninstalled_type_is_skipped_with_one_warning(in_process, monkeypatch):
    """In-process: the type's package is made unimportable; the topic is skipped once, the others forwarded."""
    from std_msgs.msg import Int32, String
    from ucika_sim.ros import foxglove_bridge_node as bridge_module

    real_message_class = bridge_module.message_class

    def without_string(type_name):
        if type_name == "std_msgs/msg/String":
            raise ImportError("No module named 'std_msgs_missing'")
        return real_message_class(type_name)

    monkeypatch.setattr(bridge_module, "message_class", without_string)
    bridge, talker, executor = in_process(["ghost", "counter"])
    warnings = []
    real_skip = bridge._skip
    monkeypatch.setattr(bridge, "_skip", lambda *args: (warnings.append(args), real_skip(*args)))
    talker.create_publisher(String, "/ghost", 10)
    talker.create_publisher(Int32, "/counter", 10)
    assert spin_until(executor, lambda: "/counter" in bridge.forwarded and warnings, 20), "found neither topic"
    spin_until(executor, lambda: False, 0.5)  # ten more graph polls
    assert "/ghost" not in bridge.forwarded
    judge(len(warnings) == 1 and "not installed" in warnings[0][2] and "/counter" in bridge.forwarded)
    assert len(warnings) == 1 and warnings[0][0] == "/ghost" and "not installed" in warnings[0][2]
