"""foxglove_bridge benchmark: what a Foxglove client gets of the simulator's state topics, beside a ROS subscriber.

Run: ``python benchmarks/bench_foxglove.py [--rate 200] [--seconds 10]`` (after
``source scripts/env.sh``). Starts the simulator (physical model, state topics at ``--rate``)
and the bridge as ``ros2 run`` would, on a private ROS domain; a WebSocket
client subscribes to the six state topics through the bridge while a plain
ROS subscriber in this process takes the same topics directly. Over one
window it prints, side by side:

1. messages per topic: through the bridge, directly, and their ratio (target 1.0);
2. the delay from a pose's stamp to its arrival here, p50/p99, both ways;
3. the bridge's CPU use (user + system time over the window, % of one core).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import threading
import time
from pathlib import Path

import numpy as np
from ucika_optimiser import processes

TOPICS = ("pose", "twist", "odom", "joint_states", "fin_wrench", "motor_state")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def header_stamp_s(payload: bytes) -> float:
    """header.stamp of a little-endian CDR message whose first field is a std_msgs/Header (all six are)."""
    sec, nanosec = struct.unpack_from("<iI", payload, 4)  # after the 4-byte encapsulation header
    return sec + nanosec * 1e-9


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=200.0, help="the simulator's publish_rate_hz")
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window")
    parser.add_argument("--bridge-log", help="write the bridge's output to this file")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "43")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ucika_sim.bag import message_class
    from websockets.sync.client import connect

    port = free_port()
    simulator = processes.start("ucika_sim", "simulator", "--ros-args", "-p", f"publish_rate_hz:={args.rate}",
                                "-p", "model:=physical")  # the motor-driven tail: motor_state too
    bridge = processes.start("ucika_sim", "foxglove_bridge", "--ros-args", "-p", f"port:={port}",
                             "-p", f"topics:=[{', '.join(TOPICS)}]", "-p", "graph_poll_period_s:=0.2",
                             log_path=args.bridge_log)
    rclpy.init()
    node = Node("bench_foxglove")
    direct = {f"/{topic}": [] for topic in TOPICS}  # (arrival, stamp) in s of each ROS message
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    types = {"pose": "geometry_msgs/msg/PoseStamped", "twist": "geometry_msgs/msg/TwistStamped",
             "odom": "nav_msgs/msg/Odometry", "joint_states": "sensor_msgs/msg/JointState",
             "fin_wrench": "geometry_msgs/msg/WrenchStamped", "motor_state": "ucika_msgs/msg/MotorState"}
    for topic in TOPICS:
        box = direct[f"/{topic}"]

        def on_message(payload, box=box):
            box.append((time.time(), header_stamp_s(payload)))

        node.create_subscription(message_class(types[topic]), f"/{topic}", on_message, qos, raw=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        with ws:
            channels = {}
            deadline = time.monotonic() + 300  # the simulator's kernels load slowly on a busy machine
            while len(channels) < len(TOPICS):
                if time.monotonic() > deadline:
                    raise SystemExit(f"only {sorted(channels)} advertised")
                message = ws.recv(timeout=300)
                if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                    channels.update({c["topic"]: c["id"] for c in json.loads(message)["channels"]})
            # foxglove-sdk 0.30.3 can refuse a subscription sent within microseconds of the advertisement.
            time.sleep(0.5)
            topic_of = {sid: topic for sid, topic in enumerate(sorted(channels), start=1)}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sid, "channelId": channels[topic]} for sid, topic in topic_of.items()]}))
            bridged = {topic: [] for topic in channels}  # (arrival, stamp) in s
            warm_up_end = time.time() + 2.0
            window = (warm_up_end, warm_up_end + args.seconds)  # of stamps, on the simulator's real-time grid
            cpu_start = None
            while time.time() < window[1] + 1.0:  # the window's last messages still arrive
                if cpu_start is None and time.time() >= window[0]:
                    cpu_start = cpu_seconds(bridge.pid)
                try:
                    frame = ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                now = time.time()
                if isinstance(frame, bytes) and frame[0] == 1:
                    bridged[topic_of[struct.unpack_from("<I", frame, 1)[0]]].append((now, header_stamp_s(frame[13:])))
            cpu_used = cpu_seconds(bridge.pid) - cpu_start
    finally:
        stop.set()
        spinner.join(timeout=5)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
        processes.stop(bridge)
        processes.stop(simulator)

    def in_window(samples):
        return [(arrived, stamp) for arrived, stamp in samples if window[0] <= stamp < window[1]]

    print(f"simulator at {args.rate:.0f} Hz, {args.seconds:.0f} s window; messages through the bridge / directly:")
    total_bridged = total_direct = 0
    for topic in sorted(direct):
        through, straight = len(in_window(bridged.get(topic, []))), len(in_window(direct[topic]))
        total_bridged, total_direct = total_bridged + through, total_direct + straight
        print(f"  {topic:14s} {through:6d} / {straight:6d} = {through / max(straight, 1):.4f}")
    print(f"  {'all':14s} {total_bridged:6d} / {total_direct:6d} = {total_bridged / max(total_direct, 1):.4f} "
          f"({total_bridged / args.seconds:.0f} messages/s forwarded)")
    for name, samples in (("through the bridge", bridged.get("/pose", [])), ("directly", direct["/pose"])):
        delays = [(arrived - stamp) * 1000 for arrived, stamp in in_window(samples)]
        p50, p99 = np.percentile(delays, [50, 99])
        print(f"pose stamp-to-arrival delay {name}: p50 {p50:.2f} ms, p99 {p99:.2f} ms")
    print(f"bridge CPU: {cpu_used:.2f} s in {args.seconds:.0f} s = {100 * cpu_used / args.seconds:.1f}% of one core")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
