"""``ucika-replay RUN_FOLDER``: swim a run's best design live and record it.

Starts a ``simulator`` and a ``tail_driver`` for the best design (from the
run's summary.json) in their own namespace, as ``ros2 run`` would, and records
their topics (the fish drawn too: ``/tf``, ``/tf_static``, ``robot_description``,
``markers``) into ``RUN_FOLDER/replay`` (an MCAP bag; ``replay_2`` and so on for later replays) until the episode's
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
import struct
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import SetBool
from ucika_sim import visual_topics as vt
from ucika_sim.bag import BagWriter
from ucika_sim.design import DESIGN_FIELDS
from ucika_sim.node_runner import events_executor
from ucika_sim.recording import TopicRecorder

from . import processes

#: Steps (and publishing) of the replay: 200 Hz keeps the extrapolation of each tail command
#: within 5 ms (a fast tail of 5 Hz moves 0.16 rad of phase in that time).
STEP_RATE_HZ = 200.0
#: Wall time for the replayed nodes' publishers to discover the recording once it has seen them [s].
DISCOVERY_SETTLE_S = 0.3
#: The replayed nodes' topics in the bag, and their types (beside /clock).
TOPICS = {
    "pose": "geometry_msgs/msg/PoseStamped",
    "twist": "geometry_msgs/msg/TwistStamped",
    "odom": "nav_msgs/msg/Odometry",
    "joint_states": "sensor_msgs/msg/JointState",
    "fin_wrench": "geometry_msgs/msg/WrenchStamped",
    "tail_command": "ucika_msgs/msg/TailCommand",
    "motor_state": "ucika_msgs/msg/MotorState",
    vt.DESCRIPTION_TOPIC: "std_msgs/msg/String",
    vt.MARKERS_TOPIC: "visualization_msgs/msg/MarkerArray",
    vt.TF_TOPIC: "tf2_msgs/msg/TFMessage",
    vt.TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
}
#: Topics whose messages start with their own stamp (a Header): the swim's time, read from the bytes.
STAMPED = ("pose", "twist", "odom", "joint_states", "fin_wrench", "tail_command", "motor_state")
#: Latched topics are subscribed transient local, so their one message is kept whoever comes first.
LATCHED = (vt.DESCRIPTION_TOPIC, vt.TF_STATIC_TOPIC)


def header_stamp_ns(raw: bytes) -> int:
    """The stamp that starts a serialized message (a Header's, or Clock's ``clock``) [ns], without decoding it."""
    sec, nanosec = struct.unpack_from("<iI", raw, 4)  # after the 4-byte CDR encapsulation header
    return sec * 1_000_000_000 + nanosec


class ReplayRecorder(Node):
    """Follows the replay on its poses and, given a bag, records its topics and /clock, byte for byte.

    Each message is logged at its own stamp, simulated time, so ``ros2 bag
    play`` plays the bag at the speed the fish swam. Only what is stamped
    within the episode is recorded, each /clock once; :attr:`done` once every
    topic has reached the episode's end."""

    def __init__(self, namespace: str, duration_s: float, step_s: float, bag=None):
        super().__init__("replay_recorder")
        self.pose_topic = f"{namespace}/pose"
        self.command_topic = f"{namespace}/tail_command"
        self.end_s = duration_s - 0.5 * step_s  # the last step's stamp, whatever its rounding
        self.keep_until_s = duration_s + 0.5 * step_s
        self.last_stamp_s = {}  # topic: newest stamp recorded
        self.samples = []  # (stamp_s, x) of the poses
        self.recorder = None
        self.clock_ns = 0  # the newest /clock: the log time of what carries no stamp of its own
        if bag is not None:
            # Subscribed before the replayed nodes start, so their first messages are recorded too.
            def resolved(name):
                return name if name.startswith("/") else f"{namespace}/{name}"  # /tf and /tf_static are global

            known = {resolved(name): type_name for name, type_name in TOPICS.items()}
            known["/clock"] = "rosgraph_msgs/msg/Clock"
            self.stamped = {resolved(name) for name in STAMPED} | {"/clock"}
            self.recorder = TopicRecorder(
                self, bag, list(known), accept=self._accept, known_types=known, log_time=self._log_time,
                request_qos={resolved(name): vt.LATCHED_QOS for name in LATCHED},
            )
        else:
            self.stamped = {self.pose_topic}
            self.create_subscription(PoseStamped, self.pose_topic, lambda raw: self._accept(self.pose_topic, raw), 1000, raw=True)

    def _log_time(self, topic: str, raw: bytes) -> int:
        return header_stamp_ns(raw) if topic in self.stamped else self.clock_ns

    def _accept(self, topic: str, raw: bytes) -> bool:
        if topic not in self.stamped:  # the fish drawn: kept while the episode lasts
            return self.clock_ns * 1e-9 <= self.keep_until_s
        stamp = header_stamp_ns(raw) * 1e-9
        if stamp > self.keep_until_s or (topic == "/clock" and stamp <= self.last_stamp_s.get(topic, -1.0)):
            return False  # past the episode, or a /clock said again while the simulator waits for the tail
        if topic == "/clock":
            self.clock_ns = header_stamp_ns(raw)
        self.last_stamp_s[topic] = max(stamp, self.last_stamp_s.get(topic, stamp))
        if topic == self.pose_topic:
            pose = deserialize_message(raw, PoseStamped)
            self.samples.append((stamp, pose.pose.position.x))
        return True

    @property
    def simulated_s(self) -> float:
        return self.last_stamp_s.get(self.pose_topic, 0.0)

    @property
    def done(self) -> bool:
        """The swim reached the episode's end on every recorded topic (on the poses when not recording)."""
        if self.last_stamp_s.get(self.pose_topic, -1.0) < self.end_s:
            return False
        # Every topic that has a publisher (motor_state only with the motor-driven tail) reached the end too.
        return all(stamp >= self.end_s for stamp in self.last_stamp_s.values())

    def hold(self, executor, service: str, paused: bool, deadline: float, processes_: list):
        """Pause or resume the replayed simulator through its ``pause`` service."""
        client = self.create_client(SetBool, service)
        while not client.service_is_ready():
            _spin_a_little(executor, deadline, processes_, f"the simulator's {service} service")
        future = client.call_async(SetBool.Request(data=paused))
        while not future.done():
            _spin_a_little(executor, deadline, processes_, f"an answer of {service}")
        self.destroy_client(client)

    def wait_for_publishers(self, executor, deadline: float, processes_: list):
        """Until the recording's subscriptions are matched to every publisher the graph shows, the swim's own among them."""
        subscriptions = self.recorder.subscriptions

        def matched():
            if any(subscription.get_publisher_count() < self.count_publishers(topic) for topic, subscription in subscriptions.items()):
                return False
            return all(subscriptions[topic].get_publisher_count() for topic in (self.pose_topic, self.command_topic, "/clock"))

        while not matched():
            _spin_a_little(executor, deadline, processes_, "the replayed nodes' publishers")
        # Matching is one-sided until the publishers have discovered this subscriber too.
        settled = time.monotonic() + DISCOVERY_SETTLE_S
        while time.monotonic() < settled:
            _spin_a_little(executor, deadline, processes_, "the replayed nodes' publishers")

    def mean_speed(self, start_s: float, end_s: float) -> float:
        """Mean forward speed between the poses nearest to start_s and end_s [m/s]."""
        if len(self.samples) < 2:
            return math.nan
        first = min(self.samples, key=lambda sample: abs(sample[0] - start_s))
        last = min(self.samples, key=lambda sample: abs(sample[0] - end_s))
        return (last[1] - first[1]) / (last[0] - first[0]) if last[0] > first[0] else math.nan


def _spin_a_little(executor, deadline: float, processes_: list, what: str):
    if time.monotonic() > deadline or not rclpy.ok():
        raise RuntimeError(f"the replay timed out waiting for {what}")
    if any(process.poll() is not None for process in processes_):
        raise RuntimeError("a replay process exited early; see the replay_*.log files in the run folder")
    executor.spin_once(timeout_sec=0.02)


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
    # Lock-stepped, the driver commands once per step, as each step uses only the newest
    # command; the simulator's deep publisher history lets the recording fall behind and
    # catch up without losing a message, while the swim goes on at its own pace.
    clock = [
        "-p", "clock_mode:=simulated", "-p", f"real_time_factor:={1.0 if real_time else 0.0}", "-p", "lockstep:=true",
        "-p", f"publish_rate_hz:={STEP_RATE_HZ!r}", "-p", "publisher_depth:=1000",
    ]
    sim_args = ["--ros-args", "-r", f"__ns:={namespace}", *clock]
    for parameter in design_parameters(design) + model_parameters(summary["settings"]):
        sim_args += ["-p", parameter]
    driver_args = [
        "--ros-args", "-r", f"__ns:={namespace}", "-p", "use_sim_time:=true", "-p", f"publish_rate_hz:={STEP_RATE_HZ!r}",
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
        recorder = ReplayRecorder(namespace, duration, 1.0 / STEP_RATE_HZ, bag)
        executor = events_executor()
        executor.add_node(recorder)
        began = time.monotonic()
        deadline = began + timeout_s
        started.append(processes.start("ucika_sim", "simulator", *sim_args, log_path=run_folder / "replay_simulator.log"))
        if recorder.recorder is not None:
            # Held until the recording hears every publisher, so the bag starts at the first step.
            recorder.hold(executor, f"{namespace}/pause", True, deadline, started)
        started.append(processes.start("ucika_sim", "tail_driver", *driver_args, log_path=run_folder / "replay_tail_driver.log"))
        if recorder.recorder is not None:
            recorder.wait_for_publishers(executor, deadline, started)
            recorder.hold(executor, f"{namespace}/pause", False, deadline, started)
        swim_started = None
        while not recorder.done and time.monotonic() < deadline and rclpy.ok():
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
        "simulated_s": recorder.simulated_s,
        "wall_s": swum,
        "real_time_factor": recorder.simulated_s / swum if swum > 0 else math.nan,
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
