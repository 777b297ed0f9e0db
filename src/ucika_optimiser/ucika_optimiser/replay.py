"""``ucika-replay RUN_FOLDER``: swim a run's best design live and record it.

Starts a ``simulator`` and a ``tail_driver`` for the best design (from the
run's summary.json) in their own namespace, as ``ros2 run`` would, and records
their topics into ``RUN_FOLDER/replay`` (an MCAP bag; ``replay_2`` and so on for later replays) until the episode's
duration has passed on the simulator's clock. By default the pair runs on
simulated time, lock-stepped and as fast as possible; ``--real-time`` swims
in real time instead. The exact bytes of every message are recorded
(raw subscriptions, ucika_sim.recording), with each topic's offered QoS and
``/clock``; log times are simulated time, so ``ros2 bag play`` plays the bag
at the speed the fish swam.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from ucika_sim.bag import BagWriter
from ucika_sim.design import DESIGN_FIELDS
from ucika_sim.node_runner import events_executor
from ucika_sim.recording import TopicRecorder

from . import processes

#: The replayed nodes' topics in the bag (beside /clock).
TOPICS = ("pose", "twist", "odom", "joint_states", "fin_wrench", "tail_command", "motor_state")


class ReplayRecorder(Node):
    """Follows the replay on its poses and, given a bag, records its topics and /clock, byte for byte.

    On simulated time (``use_sim_time``), so the bag's log times are the
    swim's own and ``ros2 bag play`` plays it at the speed it swam."""

    def __init__(self, namespace: str, bag=None):
        super().__init__("replay_recorder", parameter_overrides=[Parameter("use_sim_time", value=True)])
        self.pose_topic = f"{namespace}/pose"
        self.last_stamp_s = 0.0
        self.samples = []  # (stamp_s, x) of the poses
        self.recorder = None
        if bag is not None:
            topics = [f"{namespace}/{name}" for name in TOPICS] + ["/clock"]
            self.recorder = TopicRecorder(self, bag, topics, on_message=self._on_message)
            self.create_timer(0.05, self.recorder.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        else:
            self.create_subscription(PoseStamped, self.pose_topic, self._on_pose, 1000, raw=True)

    def _on_message(self, topic: str, raw: bytes, _time_ns: int):
        if topic == self.pose_topic:
            self._on_pose(raw)

    def _on_pose(self, raw: bytes):
        pose = deserialize_message(raw, PoseStamped)
        stamp = pose.header.stamp.sec + pose.header.stamp.nanosec * 1e-9
        self.samples.append((stamp, pose.pose.position.x))
        self.last_stamp_s = max(self.last_stamp_s, stamp)

    def mean_speed(self, start_s: float, end_s: float) -> float:
        """Mean forward speed between the poses nearest to start_s and end_s [m/s]."""
        if len(self.samples) < 2:
            return math.nan
        first = min(self.samples, key=lambda sample: abs(sample[0] - start_s))
        last = min(self.samples, key=lambda sample: abs(sample[0] - end_s))
        return (last[1] - first[1]) / (last[0] - first[0]) if last[0] > first[0] else math.nan


def design_parameters(design: dict) -> list:
    return [f"{name}:={design[name]!r}" for name in DESIGN_FIELDS if name in design]


def model_parameters(settings: dict) -> list:
    """Simulator parameters of the run's model options and motor (none for a run of the paper's model)."""
    parameters = []
    for name, value in {**settings.get("model", {}), **settings.get("motor", {})}.items():
        if isinstance(value, bool):
            parameters.append(f"{name}:={'true' if value else 'false'}")
        elif isinstance(value, str) and name == "tail_model":
            parameters.append(f"{name}:={value}")
        else:
            parameters.append(f"{name}:={float(value)!r}")
    return parameters


def replay(run_folder, real_time: bool = False, namespace: str = "/replay", timeout_s: float = 600.0, record: bool = True) -> dict:
    """Replay the best design of a run (recorded into a bag unless ``record`` is false); returns what was measured.

    ``real_time_factor`` is simulated seconds per wall second from the first pose on."""
    run_folder = pathlib.Path(run_folder)
    summary = json.loads((run_folder / "summary.json").read_text())
    design = summary["best_design"]
    if design is None:
        raise ValueError(f"{run_folder}: the run found no valid design to replay")
    episode = summary["settings"]["episode"]
    duration, steady_start = episode["duration_s"], episode["steady_start_s"]
    # 200 Hz steps keep the extrapolation of each tail command within 5 ms
    # (a fast tail of 5 Hz moves 0.16 rad of phase in that time); lock-stepped,
    # the driver commands once per step, as each step uses only the newest command.
    clock = [
        "-p", "clock_mode:=simulated", "-p", f"real_time_factor:={1.0 if real_time else 0.0}", "-p", "lockstep:=true",
        "-p", "publish_rate_hz:=200.0",
    ]
    sim_args = ["--ros-args", "-r", f"__ns:={namespace}", *clock]
    for parameter in design_parameters(design) + model_parameters(summary["settings"]):
        sim_args += ["-p", parameter]
    driver_args = [
        "--ros-args", "-r", f"__ns:={namespace}", "-p", "use_sim_time:=true", "-p", "publish_rate_hz:=200.0",
        "-p", f"amplitude_rad:={design['amplitude_rad']!r}", "-p", f"frequency_hz:={design['frequency_hz']!r}",
    ]
    bag_folder = run_folder / "replay"
    for count in range(2, 1000):  # a second replay goes into replay_2, and so on
        if not bag_folder.exists():
            break
        bag_folder = run_folder / f"replay_{count}"
    rclpy.init()
    started = []
    bag = None
    try:
        bag = BagWriter(bag_folder, flush_period_s=1.0) if record else None
        recorder = ReplayRecorder(namespace, bag)
        executor = events_executor()
        executor.add_node(recorder)
        if recorder.recorder is not None:
            recorder.recorder.discover()
        began = time.monotonic()
        started.append(processes.start("ucika_sim", "simulator", *sim_args, log_path=run_folder / "replay_simulator.log"))
        started.append(processes.start("ucika_sim", "tail_driver", *driver_args, log_path=run_folder / "replay_tail_driver.log"))
        deadline = time.monotonic() + timeout_s
        swim_started = None
        while recorder.last_stamp_s < duration and time.monotonic() < deadline and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if swim_started is None and recorder.samples:
                swim_started = time.monotonic()
            if any(process.poll() is not None for process in started):
                raise RuntimeError(f"a replay process exited early; see the replay_*.log files in {run_folder}")
        swum = time.monotonic() - (swim_started or began)
        executor.shutdown()
        recorder.destroy_node()
    finally:
        for process in started:
            processes.stop(process)
        if bag is not None:
            bag.close()
        rclpy.try_shutdown()
    return {
        "bag": str(bag_folder) if record else None,
        "simulated_s": recorder.last_stamp_s,
        "wall_s": swum,
        "real_time_factor": recorder.last_stamp_s / swum if swum > 0 else math.nan,
        "live_mean_speed_mps": recorder.mean_speed(steady_start, duration),
        "episode_mean_speed_mps": summary["best_metrics"]["mean_speed"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ucika-replay", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_folder", help="a run folder written by the optimiser")
    parser.add_argument("--real-time", action="store_true", help="swim in real time instead of as fast as possible")
    parser.add_argument("--namespace", default="/replay", help="namespace of the replayed nodes (default /replay)")
    args = parser.parse_args(argv)
    try:
        result = replay(args.run_folder, args.real_time, args.namespace)
    except (OSError, ValueError, RuntimeError, KeyError) as error:
        print(f"ucika-replay: error: {error}", file=sys.stderr)
        return 1
    print(
        f"replayed {result['simulated_s']:.1f} s of the best design into {result['bag']}: mean speed "
        f"{result['live_mean_speed_mps']:.4f} m/s live, {result['episode_mean_speed_mps']:.4f} m/s in the episode"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
