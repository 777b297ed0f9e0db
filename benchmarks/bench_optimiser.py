"""Optimiser benchmark: the paper's budget end to end through ROS, ROS against
in-process throughput, and the speed-up with 1, 2 and 4 simulator workers.

Run: ``python benchmarks/bench_optimiser.py`` (after ``source scripts/env.sh``).
Starts installed executables as ``ros2 run`` would, on a private ROS domain:

1. wall time of the paper-budget run (5 particles x 40 iterations), from
   starting a simulator worker to the optimiser's exit with its run folder,
   bag, plots and best trajectory written;
2. episodes per second of RunEpisodeBatch calls (64 designs a call) to one
   worker against ``evaluate_batch`` of the same designs in this process;
3. the optimisation loop's episodes per second (from the run summary) with
   1, 2 and 4 workers for 64 particles x 10 iterations.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from ucika_optimiser import processes


def start_workers(count):
    return [processes.start("ucika_sim", "simulator", "--ros-args", "-r", f"__ns:=/bench{index}") for index in range(count)]


def stop(started):
    for process in started:
        processes.stop(process)


def run_optimiser(folder, workers, *parameters):
    names = ", ".join(f"'/bench{index}'" for index in range(workers))
    argv = [
        str(processes.executable_path("ucika_optimiser", "optimiser")), "--ros-args",
        "-p", f"run_folder:={folder}", "-p", "progress_bar:=false", "-p", f"workers:=[{names}]", "-p", "worker_wait_s:=60.0",
        *parameters,
    ]
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return json.loads((Path(folder) / "summary.json").read_text())


def wait_for_workers(count, timeout=60.0):
    import rclpy
    from rclpy.node import Node

    node = Node("bench_wait")
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            services = {name for name, _ in node.get_service_names_and_types()}
            if all(f"/bench{index}/run_episode_batch" in services for index in range(count)):
                return
            rclpy.spin_once(node, timeout_sec=0.1)
        raise RuntimeError(f"{count} workers did not come up in {timeout} s")
    finally:
        node.destroy_node()


def paper_budget_end_to_end(scratch):
    started = time.monotonic()
    workers = start_workers(1)
    try:
        summary = run_optimiser(scratch / "paper", 1)
    finally:
        stop(workers)
    return time.monotonic() - started, summary


def batch_throughput(calls, batch):
    import rclpy
    from rclpy.node import Node
    from ucika_msgs.srv import RunEpisodeBatch
    from ucika_sim.physics.batch import evaluate_batch
    from ucika_sim.physics.design import random_designs
    from ucika_sim.ros.conversions import design_to_msg

    designs = random_designs(batch, np.random.default_rng(3))
    workers = start_workers(1)
    node = Node("bench_batch")
    try:
        wait_for_workers(1)
        client = node.create_client(RunEpisodeBatch, "/bench0/run_episode_batch")
        assert client.wait_for_service(timeout_sec=30)
        request = RunEpisodeBatch.Request(designs=[design_to_msg(row) for row in designs])
        for timed in (False, True):  # a warm-up call, then the timed ones
            started = time.perf_counter()
            for _ in range(calls if timed else 1):
                future = client.call_async(request)
                rclpy.spin_until_future_complete(node, future, timeout_sec=60)
                assert len(future.result().outcomes) == len(designs)
            ros_time = time.perf_counter() - started
        evaluate_batch(designs)
        started = time.perf_counter()
        for _ in range(calls):
            evaluate_batch(designs)
        local_time = time.perf_counter() - started
    finally:
        node.destroy_node()
        stop(workers)
    episodes = calls * len(designs)
    return episodes / ros_time, episodes / local_time


def worker_scaling(scratch, counts, particles, iterations):
    rates = {}
    for count in counts:
        workers = start_workers(count)
        try:
            wait_for_workers(count)
            summary = run_optimiser(
                scratch / f"scale{count}", count, "-p", f"n_particles:={particles}", "-p", f"n_iterations:={iterations}",
                "-p", "record_best_trajectory:=false",
            )
        finally:
            stop(workers)
        rates[count] = summary["episodes_evaluated"] / summary["wall_time_s"]
    return rates


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=20, help="timed RunEpisodeBatch calls")
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", "43")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy

    rclpy.init()
    try:
        with tempfile.TemporaryDirectory() as scratch:
            scratch = Path(scratch)
            wall, summary = paper_budget_end_to_end(scratch)
            print(
                f"paper budget (5 x 40 = 200 episodes) end to end through ROS: {wall:.1f} s "
                f"(optimisation loop {summary['wall_time_s']:.2f} s; best {summary['objective']} {summary['best_value']:.4f}, "
                f"Table 1 {summary['table1_value']:.4f}) (target < 30 s)"
            )
            ros_rate, local_rate = batch_throughput(args.calls, 64)
            print(
                f"RunEpisodeBatch, 64 designs a call: {ros_rate:.0f} episodes/s through ROS, {local_rate:.0f} in-process: "
                f"{ros_rate / local_rate * 100:.0f}% (target >= 50%)"
            )
            rates = worker_scaling(scratch, (1, 2, 4), particles=64, iterations=10)
            print(
                "optimisation loop, 64 particles x 10 iterations: "
                + ", ".join(f"{count} worker{'s' if count > 1 else ''} {rate:.0f} episodes/s ({rate / rates[1]:.2f}x)" for count, rate in rates.items())
                + f" on {os.cpu_count()} cores"
            )
    finally:
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
