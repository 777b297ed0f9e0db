"""``ucika-replay RUN_FOLDER``: swim a run's best design live and record it.

Starts a ``simulator`` (held paused) and a ``tail_driver`` in their own
namespace, as ``ros2 run`` would, gives them the best design (from the run's
summary.json) through their parameter services, and records
their topics (the fish drawn too: ``/tf``, ``/tf_static``, ``robot_description``,
``markers``) into ``RUN_FOLDER/replay`` (an MCAP bag; ``replay_2`` and so on for later replays) until the episode's
duration has passed on the simulator's clock. By default the pair runs on
simulated time, lock-stepped and as fast as possible; ``--real-time`` swims
in real time instead. The tail driver sends each command ``LOOKAHEAD_S``
ahead of its stamp and the simulator buffers them by stamp, so the
lock-stepped swim needs no round trip per step. The main job starts the two
processes (:class:`ReplayProcesses`) while the optimiser runs, so their
start-up is not waited for afterwards. The exact bytes of every message are recorded
(raw subscriptions, ucika_sim.ros.recording), with each topic's offered QoS and
``/clock``; log times are simulated time, so ``ros2 bag play`` plays the bag
at the speed the fish swam.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import signal
import struct
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger
from ucika_sim.ros import visual_topics as vt
from ucika_sim.bag import BagWriter
from ucika_sim.physics.design import DESIGN_FIELDS
from ucika_sim.ros.node_runner import events_executor
from ucika_sim.ros.recording import TopicRecorder
from ucika_sim.ros.simulator_parameters import motor_parameter_values

from ucika_optimiser import processes

#: Steps (and publishing) of the replay: 200 Hz keeps the extrapolation of each tail command
#: within 5 ms (a fast tail of 5 Hz moves 0.16 rad of phase in that time).
STEP_RATE_HZ = 200.0
#: The tail driver sends each command this long before its stamp [s, simulated]: the lock-stepped
#: simulator steps through 20 buffered commands before it would wait for the driver.
LOOKAHEAD_S = 0.1
#: The simulator waits this long [s, wall] for a tail command before it steps without one; the
#: replay is a record of the design's swim, so a stalled driver (a loaded machine) is waited for.
LOCKSTEP_TIMEOUT_S = 30.0
#: The replay's simulator publishes asynchronously (rmw_fastrtps: a Fast DDS thread sends each
#: message): delivering every step of every topic to the recording then runs beside the swim's
#: Python thread instead of inside it (real-time factor with recording 4.26 against 3.64, same load).
SIMULATOR_ENV = {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS"}
#: Wall time for the replayed nodes' publishers to discover the recording once it has seen them [s].
DISCOVERY_SETTLE_S = 0.3
#: Seconds without an answer after which a request to a replayed node is sent again.
ANSWER_RETRY_S = 2.0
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


def pose_x(raw: bytes) -> float:
    """``pose.position.x`` of a serialized PoseStamped [m], read from the bytes (rclpy's deserialize_message
    costs more than all the rest of the recording's work on a pose)."""
    (length,) = struct.unpack_from("<I", raw, 12)  # header.frame_id's length, after the encapsulation and the stamp
    offset = 16 + length  # past the string and its NUL
    offset += -(offset - 4) % 8  # a double is aligned to 8 from the start of the CDR payload
    return struct.unpack_from("<d", raw, offset)[0]


class ReplayRecorder(Node):
    """Follows the replay on its poses and, given a bag, records its topics and /clock, byte for byte.

    Each message is logged at its own stamp, simulated time, so ``ros2 bag
    play`` plays the bag at the speed the fish swam. Only what is stamped
    within the episode is recorded, each /clock once; :attr:`done` once every
    topic has reached the episode's end."""

    def __init__(self, namespace: str, context=None):
        super().__init__("replay_recorder", context=context)
        self.namespace = namespace
        self.pose_topic = f"{namespace}/pose"
        self.command_topic = f"{namespace}/tail_command"
        self.end_s = self.keep_until_s = math.inf
        # Made now, so they have discovered the replayed nodes' services by the time the design is known.
        self.parameter_clients = {name: AsyncParameterClient(self, f"{namespace}/{name}") for name in ("simulator", "tail_driver")}
        self.pause_client = self.create_client(SetBool, f"{namespace}/pause")
        self.start_client = self.create_client(Trigger, f"{namespace}/tail_driver/start")
        self.last_stamp_s = {}  # topic: newest stamp recorded
        self.samples = []  # (stamp_s, x) of the poses
        self.recorder = None
        self.clock_ns = 0  # the newest /clock: the log time of what carries no stamp of its own
        self.stamped = {self.pose_topic}
        self.first_pose_wall_s = None  # time.monotonic() at the first pose
        self.finished = Future()  # done once every topic has reached the episode's end

    def set_episode(self, duration_s: float, step_s: float) -> None:
        """The swim to follow: ``duration_s`` of simulated time in steps of ``step_s``."""
        self.end_s = duration_s - 0.5 * step_s  # the last step's stamp, whatever its rounding
        self.keep_until_s = duration_s + 0.5 * step_s

    def record_into(self, bag) -> None:
        """Subscribe the recording (before the swim starts, so its first messages are recorded too)."""
        namespace = self.namespace

        def resolved(name):
            return name if name.startswith("/") else f"{namespace}/{name}"  # /tf and /tf_static are global

        known = {resolved(name): type_name for name, type_name in TOPICS.items()}
        known["/clock"] = "rosgraph_msgs/msg/Clock"
        self.stamped = {resolved(name) for name in STAMPED} | {"/clock"}
        self.recorder = TopicRecorder(
            self, bag, list(known), accept=self._accept, known_types=known, log_time=self._log_time,
            request_qos={resolved(name): vt.LATCHED_QOS for name in LATCHED},
        )

    def follow_poses(self) -> None:
        """Without a recording: only the poses, to measure the swim."""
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
            if not self.samples:
                self.first_pose_wall_s = time.monotonic()
            self.samples.append((stamp, pose_x(raw)))
        if stamp >= self.end_s and not self.finished.done() and self.done:
            self.finished.set_result(True)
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

    def call(self, executor, client, request, deadline: float, processes_: list):
        """Call a service of a replayed node and wait for its answer."""
        while not client.service_is_ready():
            _spin_a_little(executor, self.context, deadline, processes_, f"the {client.srv_name} service")
        return self._answer(executor, lambda: client.call_async(request), deadline, processes_, client.srv_name)

    def _answer(self, executor, send, deadline: float, processes_: list, what: str):
        """The answer to the request ``send()`` makes, sent again after ANSWER_RETRY_S without one.

        A server can be ready before it has discovered our response reader, and then its answer is
        lost (ros2/rmw_fastrtps#390); every request the replay makes is harmless to repeat."""
        future, asked_at = send(), time.monotonic()
        while not future.done():
            _spin_a_little(executor, self.context, deadline, processes_, f"an answer of {what}")
            if not future.done() and time.monotonic() - asked_at > ANSWER_RETRY_S:
                future, asked_at = send(), time.monotonic()
        return future.result()

    def set_parameters(self, executor, node: str, parameters: list, deadline: float, processes_: list):
        """Set a replayed node's parameters at once; RuntimeError with the node's reason if it refuses."""
        client = self.parameter_clients[node]
        while not client.services_are_ready():
            _spin_a_little(executor, self.context, deadline, processes_, f"the parameter services of {self.namespace}/{node}")
        what = f"{self.namespace}/{node}/set_parameters_atomically"
        result = self._answer(executor, lambda: client.set_parameters_atomically(parameters), deadline, processes_, what).result
        if not result.successful:
            raise RuntimeError(f"{self.namespace}/{node} refused the design: {result.reason}")

    def wait_for_publishers(self, executor, deadline: float, processes_: list):
        """Until the recording's subscriptions are matched to every publisher the graph shows, the swim's own among them."""
        subscriptions = self.recorder.subscriptions

        def matched():
            if any(subscription.get_publisher_count() < self.count_publishers(topic) for topic, subscription in subscriptions.items()):
                return False
            return all(subscriptions[topic].get_publisher_count() for topic in (self.pose_topic, self.command_topic, "/clock"))

        while not matched():
            _spin_a_little(executor, self.context, deadline, processes_, "the replayed nodes' publishers")
        # Matching is one-sided until the publishers have discovered this subscriber too.
        settled = time.monotonic() + DISCOVERY_SETTLE_S
        while time.monotonic() < settled:
            _spin_a_little(executor, self.context, deadline, processes_, "the replayed nodes' publishers")

    def mean_speed(self, start_s: float, end_s: float) -> float:
        """Mean forward speed between the poses nearest to start_s and end_s [m/s]."""
        if len(self.samples) < 2:
            return math.nan
        first = min(self.samples, key=lambda sample: abs(sample[0] - start_s))
        last = min(self.samples, key=lambda sample: abs(sample[0] - end_s))
        return (last[1] - first[1]) / (last[0] - first[0]) if last[0] > first[0] else math.nan


def _spin_a_little(executor, context, deadline: float, processes_: list, what: str):
    if time.monotonic() > deadline or not context.ok():
        raise RuntimeError(f"the replay timed out waiting for {what}")
    if any(process.poll() is not None for process in processes_):
        raise RuntimeError("a replay process exited early; see its replay_*.log file")
    executor.spin_once(timeout_sec=0.02)


def design_parameters(design: dict) -> list:
    return [Parameter(name, value=float(design[name])) for name in DESIGN_FIELDS if name in design]


def model_parameters(settings: dict) -> list:
    """Simulator parameters of the run's model options and motor (none for a run of the paper's model)."""
    parameters = []
    # the motor's fields in their parameters' units (the rotor inertia is a parameter in g cm^2)
    for name, value in {**settings.get("model", {}), **motor_parameter_values(settings.get("motor", {}))}.items():
        if isinstance(value, bool) or (isinstance(value, str) and name == "tail_model"):
            parameters.append(Parameter(name, value=value))
        else:
            parameters.append(Parameter(name, value=float(value)))
    return parameters


class ReplayProcesses:
    """The replay's ``simulator`` (started paused) and ``tail_driver`` (not commanding yet), before any design is known.

    :func:`replay` gives them the design through their parameter services;
    started early (the main job does while its optimiser runs), their start-up
    (imports, numba's cached kernels, discovery) is over by then."""

    def __init__(
        self, log_folder, real_time: bool = False, namespace: str = "/replay", log_prefix: str = "", lookahead_s: float = LOOKAHEAD_S
    ):
        self.namespace = namespace
        self.real_time = real_time
        log_folder = pathlib.Path(log_folder)
        # Lock-stepped, the driver commands once per step (as each step uses only the newest
        # command), LOOKAHEAD_S ahead; the simulator's deep publisher history lets the recording
        # fall behind and catch up without losing a message, while the swim goes on at its own pace.
        clock = [
            "-p", "clock_mode:=simulated", "-p", f"real_time_factor:={1.0 if real_time else 0.0}", "-p", "lockstep:=true",
            "-p", f"lockstep_timeout_s:={LOCKSTEP_TIMEOUT_S!r}",
            "-p", f"publish_rate_hz:={STEP_RATE_HZ!r}", "-p", "publisher_depth:=1000", "-p", "start_paused:=true",
        ]
        driver = [
            "-p", "use_sim_time:=true", "-p", f"publish_rate_hz:={STEP_RATE_HZ!r}", "-p", "autostart:=false",
            "-p", f"lookahead_s:={float(lookahead_s)!r}",
        ]
        self.started = []
        # A context of its own without rclpy's signal handlers: the caller (the main job) handles Ctrl-C.
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = None
        try:
            ros_args = ["--ros-args", "-r", f"__ns:={namespace}"]
            self.started.append(
                processes.start(
                    "ucika_sim", "simulator", *ros_args, *clock, log_path=log_folder / f"{log_prefix}replay_simulator.log", env=SIMULATOR_ENV
                )
            )
            self.started.append(
                processes.start("ucika_sim", "tail_driver", *ros_args, *driver, log_path=log_folder / f"{log_prefix}replay_tail_driver.log")
            )
            self.node = ReplayRecorder(namespace, context=self.context)
        except BaseException:
            self.stop()
            raise
        self.log_folder = log_folder

    def stop(self) -> None:
        """Stop the processes and this side's node; safe to call again."""
        processes.stop_all(self.started)
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        rclpy.try_shutdown(context=self.context)


def replay(
    run_folder, real_time: bool = False, namespace: str = "/replay", timeout_s: float = 600.0, record: bool = True,
    started: ReplayProcesses = None,
) -> dict:
    """Replay the best design of a run (recorded into a bag unless ``record`` is false); returns what was measured.

    ``started``: the replay's processes, started earlier (their ``real_time``
    and ``namespace`` count then); they are stopped when the replay ends.
    ``real_time_factor`` is simulated seconds per wall second from the first pose on."""
    run_folder = pathlib.Path(run_folder)
    summary = json.loads((run_folder / "summary.json").read_text())
    design = summary["best_design"]
    if design is None:
        if started is not None:
            started.stop()
        raise ValueError(f"{run_folder}: the run found no valid design to replay")
    episode = summary["settings"]["episode"]
    duration, steady_start = episode["duration_s"], episode["steady_start_s"]
    bag_folder = run_folder / "replay"
    for count in range(2, 1000):  # a second replay goes into replay_2, and so on
        if not bag_folder.exists():
            break
        bag_folder = run_folder / f"replay_{count}"
    bag = None
    # Ctrl-C during the swim: Python's KeyboardInterrupt would land inside a callback of the executor's
    # C++ loop (a FATAL traceback, the swim going on); a flag ends the loop instead, between callbacks.
    interrupted = threading.Event()
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous_handler = signal.signal(signal.SIGINT, lambda *_: interrupted.set()) if in_main_thread else None
    try:
        began = time.monotonic()
        deadline = began + timeout_s
        if started is None:
            started = ReplayProcesses(run_folder, real_time, namespace)
        recorder = started.node
        recorder.set_episode(duration, 1.0 / STEP_RATE_HZ)
        executor = events_executor(started.context)
        executor.add_node(recorder)
        running = started.started
        recorder.set_parameters(executor, "simulator", design_parameters(design) + model_parameters(summary["settings"]), deadline, running)
        recorder.set_parameters(
            executor, "tail_driver",
            [Parameter("amplitude_rad", value=float(design["amplitude_rad"])), Parameter("frequency_hz", value=float(design["frequency_hz"])),
             # The planar model's bias is the command's: the driver sends it, as it would to a real motor.
             Parameter("tail_bias_rad", value=float(summary["settings"].get("model", {}).get("tail_bias_rad", 0.0)))],
            deadline, running,
        )
        # Subscribed once the design is set: the latched drawing is the design's, not the start-up one's.
        if record:
            bag = BagWriter(bag_folder, flush_period_s=1.0)
            recorder.record_into(bag)
            # The simulator stays paused until the recording hears every publisher, so the bag starts at the first step.
            recorder.wait_for_publishers(executor, deadline, running)
        else:
            recorder.follow_poses()
        recorder.call(executor, recorder.start_client, Trigger.Request(), deadline, running)
        recorder.call(executor, recorder.pause_client, SetBool.Request(data=False), deadline, running)
        # The swim's messages are taken in the executor's C++ loop; it hands back only to check on the processes.
        while not recorder.finished.done() and time.monotonic() < deadline and started.context.ok() and not interrupted.is_set():
            executor.spin_until_future_complete(recorder.finished, timeout_sec=0.1)
            if any(process.poll() is not None for process in running) and not interrupted.is_set():
                raise RuntimeError(f"a replay process exited early; see the replay_*.log files in {started.log_folder}")
        if interrupted.is_set():
            raise KeyboardInterrupt
        swum = time.monotonic() - (recorder.first_pose_wall_s or began)
        executor.shutdown()
        measured = recorder.simulated_s, recorder.mean_speed(steady_start, duration)
    finally:
        if in_main_thread:
            signal.signal(signal.SIGINT, previous_handler)
        if started is not None:
            started.stop()
        if bag is not None:
            bag.close()
    simulated_s, live_mean_speed = measured
    return {
        "bag": str(bag_folder) if record else None,
        "simulated_s": simulated_s,
        "wall_s": swum,
        "real_time_factor": simulated_s / swum if swum > 0 else math.nan,
        "live_mean_speed_mps": live_mean_speed,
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
    except KeyboardInterrupt:
        print("ucika-replay: interrupted; the replay's processes are stopped and its bag closed", file=sys.stderr)
        return 130
    print(
        f"replayed {result['simulated_s']:.1f} s of the best design into {result['bag']}: mean speed "
        f"{result['live_mean_speed_mps']:.4f} m/s live, {result['episode_mean_speed_mps']:.4f} m/s in the episode"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
