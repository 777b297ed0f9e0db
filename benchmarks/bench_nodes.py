"""Live simulator benchmark: publish rate and jitter, real-time factor, RunEpisode overhead.

Run: ``python benchmarks/bench_nodes.py`` (after ``source scripts/env.sh``).
Starts the installed executables as ``ros2 run`` would, on a private ROS
domain, and prints:

1. achieved publish rate of /pose and inter-message jitter (p50, p99 of
   |interval - period|) over 10 s at 50 Hz and at 200 Hz, from the message
   stamps (when the simulator's timer fired) and from arrival times here;
2. the real-time factor on simulated time as fast as possible, lock-stepped
   with the tail driver;
3. the wall time of a RunEpisode call for a 30 s episode against evaluating
   the same design in-process, and the overhead;
4. the /pose rate at 50 Hz while 4 clients call run_episode_batch (64
   designs of 30 s each) back to back, and its longest gap;
5. with ``--only-visuals``: the lock-stepped real-time factor at 200 Hz with
   the fish drawn (TF every state, markers) and without, side by side.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
from ucika_optimiser import processes


def stop(*started):
    for process in started:
        processes.stop(process)


def percentiles(values):
    return np.percentile(np.asarray(values) * 1000.0, [50, 99])


def sleep_floor(period_s, seconds):
    """Lateness of a plain time.sleep(period) loop: how punctual this machine is at all."""
    lateness = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        started = time.perf_counter()
        time.sleep(period_s)
        lateness.append(time.perf_counter() - started - period_s)
    return percentiles(lateness)


def measure_rate(node, rate_hz, seconds):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    stamps, arrivals = [], []

    def on_pose(msg):
        arrivals.append(time.monotonic())
        stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    simulator = processes.start("ucika_sim", "simulator", "--ros-args", "-p", f"publish_rate_hz:={rate_hz}")
    driver = processes.start("ucika_sim", "tail_driver")
    subscription = node.create_subscription(PoseStamped, "/pose", on_pose, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    try:
        deadline = time.monotonic() + 60
        while len(stamps) < 2 * rate_hz and time.monotonic() < deadline:  # started and settled
            rclpy.spin_once(node, timeout_sec=0.01)
        stamps.clear()
        arrivals.clear()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_subscription(subscription)
        stop(simulator, driver)
    period = 1.0 / rate_hz
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    stamp_jitter = percentiles(np.abs(np.diff(stamps) - period))
    arrival_jitter = percentiles(np.abs(np.diff(arrivals) - period))
    return rate, stamp_jitter, arrival_jitter


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, all its threads [s] (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_real_time_factor(node, simulated_s, *simulator_args, driver_rate_hz=100.0):
    """(real-time factor, simulator CPU seconds per simulated second) of a lock-stepped swim."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    latest = [0.0]

    def on_pose(msg):
        latest[0] = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    simulator = processes.start(
        "ucika_sim", "simulator", "--ros-args", "-p", "clock_mode:=simulated", "-p", "real_time_factor:=0.0", "-p", "lockstep:=true", *simulator_args
    )
    subscription = node.create_subscription(PoseStamped, "/pose", on_pose, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    time.sleep(3.0)  # let the simulator load its kernels before the clock starts
    driver = processes.start("ucika_sim", "tail_driver", "--ros-args", "-p", "use_sim_time:=true", "-p", f"publish_rate_hz:={driver_rate_hz!r}")
    try:
        while latest[0] < 1.0:
            rclpy.spin_once(node, timeout_sec=0.01)
        wall0, sim0, cpu0 = time.monotonic(), latest[0], cpu_seconds(simulator.pid)
        while latest[0] < sim0 + simulated_s:
            rclpy.spin_once(node, timeout_sec=0.01)
        simulated = latest[0] - sim0
        return simulated / (time.monotonic() - wall0), (cpu_seconds(simulator.pid) - cpu0) / simulated
    finally:
        node.destroy_subscription(subscription)
        stop(simulator, driver)


def measure_episode_overhead(node, repeats):
    import rclpy
    from std_srvs.srv import Trigger
    from ucika_msgs.srv import RunEpisode
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import TABLE1
    from ucika_sim.ros.conversions import design_to_msg

    simulator = processes.start("ucika_sim", "simulator")
    client = node.create_client(RunEpisode, "/run_episode")
    try:
        assert client.wait_for_service(timeout_sec=60)
        request = RunEpisode.Request(design=design_to_msg(TABLE1))
        calls = []
        for _ in range(repeats + 3):
            started = time.perf_counter()
            future = client.call_async(request)
            while not future.done():
                rclpy.spin_once(node, timeout_sec=0.0005)
            calls.append(time.perf_counter() - started)
        evaluate_batch([TABLE1])
        local = []
        for _ in range(repeats):
            started = time.perf_counter()
            evaluate_batch([TABLE1])
            local.append(time.perf_counter() - started)
        trigger = node.create_client(Trigger, "/reset")
        assert trigger.wait_for_service(timeout_sec=10)
        empty = []
        for _ in range(repeats):
            started = time.perf_counter()
            future = trigger.call_async(Trigger.Request())
            while not future.done():
                rclpy.spin_once(node, timeout_sec=0.0005)
            empty.append(time.perf_counter() - started)
        node.destroy_client(trigger)
        return statistics.median(calls[3:]), statistics.median(local), statistics.median(empty)
    finally:
        node.destroy_client(client)
        stop(simulator)


def measure_rate_under_load(node, clients, designs, seconds, rate_hz=50.0):
    """/pose rate and longest arrival gap while ``clients`` keep run_episode_batch busy."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ucika_msgs.srv import RunEpisodeBatch
    from ucika_sim.ros import conversions as conv
    from ucika_sim.physics.design import TABLE1

    stamps, arrivals = [], []

    def on_pose(msg):
        arrivals.append(time.monotonic())
        stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    simulator = processes.start("ucika_sim", "simulator", "--ros-args", "-p", f"publish_rate_hz:={rate_hz}")
    subscription = node.create_subscription(PoseStamped, "/pose", on_pose, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    # One client each, as four optimisers sharing the node would be.
    batch_clients = [node.create_client(RunEpisodeBatch, "/run_episode_batch") for _ in range(clients)]
    try:
        for client in batch_clients:
            assert client.wait_for_service(timeout_sec=60)
        deadline = time.monotonic() + 60
        while len(stamps) < 2 * rate_hz and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.01)
        request = RunEpisodeBatch.Request(designs=[conv.design_to_msg(TABLE1)] * designs)
        futures = [client.call_async(request) for client in batch_clients]
        stamps.clear()
        arrivals.clear()
        started = time.monotonic()
        replies = 0
        end = started + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.005)
            for index, future in enumerate(futures):
                if future.done():
                    assert len(future.result().outcomes) == designs
                    replies += 1
                    futures[index] = batch_clients[index].call_async(request)
        elapsed = time.monotonic() - started
        while not all(future.done() for future in futures):
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        for client in batch_clients:
            node.destroy_client(client)
        node.destroy_subscription(subscription)
        stop(simulator)
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    arrived = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    return rate, arrived, float(np.diff(arrivals).max()), replies / elapsed


def report_rate_under_load(node, seconds):
    rate, arrived, gap, batches = measure_rate_under_load(node, clients=4, designs=64, seconds=seconds)
    print(
        f"/pose at 50 Hz under 4 clients calling run_episode_batch (64 designs x 30 s): achieved {rate:.3f} Hz "
        f"({(rate / 50.0 - 1) * 100:+.3f}%) from stamps, {arrived:.3f} Hz arrived, longest gap {gap * 1000:.0f} ms; "
        f"{batches:.1f} batches/s served"
    )


def report_visuals_cost(node, simulated_s, rounds=3):
    """Lock-stepped real-time factor at the replay's rates (simulator 200 Hz, tail driver 400 Hz) with the fish drawn (/tf every state, markers at 10 Hz) and
    without (publish_tf:=false, marker_rate_hz:=0), runs alternated so that both see the same machine."""
    rate = ("-p", "publish_rate_hz:=200.0")
    runs = {"drawn": [], "not drawn": []}
    for _ in range(rounds):
        runs["drawn"].append(measure_real_time_factor(node, simulated_s, *rate, driver_rate_hz=400.0))
        runs["not drawn"].append(
            measure_real_time_factor(node, simulated_s, *rate, "-p", "publish_tf:=false", "-p", "marker_rate_hz:=0.0", driver_rate_hz=400.0)
        )
    # The simulator's CPU time per simulated second is what drawing costs; the wall-clock factor also
    # carries whatever else the machine runs.
    for name, values in runs.items():
        factors, cpus = zip(*values)
        print(
            f"lock-stepped at 200 Hz, fish {name}: simulator CPU median {statistics.median(cpus) * 1000:.0f} ms per simulated s "
            f"(runs: {', '.join(f'{c * 1000:.0f}' for c in cpus)}); real-time factor median {statistics.median(factors):.2f} "
            f"(runs: {', '.join(f'{f:.2f}' for f in factors)})"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window per rate")
    parser.add_argument("--only-load", action="store_true", help="measure only the live rate under episode load (4.)")
    parser.add_argument("--only-visuals", action="store_true", help="measure only the cost of drawing the fish (TF, markers) in a lock-stepped swim")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from rclpy.node import Node

    rclpy.init()
    node = Node("bench_nodes")
    try:
        if args.only_load:
            report_rate_under_load(node, args.seconds)
            return 0
        if args.only_visuals:
            report_visuals_cost(node, simulated_s=20.0)
            return 0
        floor = sleep_floor(0.02, args.seconds)
        print(f"machine floor: a time.sleep(20 ms) loop wakes late by p50/p99 {floor[0]:.3f}/{floor[1]:.3f} ms")
        for rate_hz in (50.0, 200.0):
            rate, stamp_jitter, arrival_jitter = measure_rate(node, rate_hz, args.seconds)
            print(
                f"/pose at {rate_hz:.0f} Hz: achieved {rate:.3f} Hz ({(rate / rate_hz - 1) * 100:+.3f}%); jitter p50/p99 "
                f"{stamp_jitter[0]:.3f}/{stamp_jitter[1]:.3f} ms (stamps), {arrival_jitter[0]:.3f}/{arrival_jitter[1]:.3f} ms (arrival)"
            )
        factor, _ = measure_real_time_factor(node, simulated_s=30.0)
        print(f"as fast as possible, lock-stepped with the tail driver (50 Hz steps): real-time factor {factor:.1f}")
        call, local, empty = measure_episode_overhead(node, repeats=50)
        print(
            f"RunEpisode, 30 s Table 1 episode (median of 50): {call * 1000:.2f} ms through ROS, {local * 1000:.2f} ms in-process, "
            f"overhead {(call / local - 1) * 100:.0f}% ({(call - local) * 1000:.2f} ms); "
            f"an empty std_srvs/Trigger call to the same node takes {empty * 1000:.2f} ms"
        )
        report_rate_under_load(node, args.seconds)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
