"""The ``recorder`` node and ``ucika-record``: record any swim into a bag, like ``ros2 bag record -s mcap``.

    ucika-record -o swim /pose /joint_states      # these topics
    ucika-record -o swim                          # every topic, also ones that appear later
    ros2 run ucika_sim recorder --ros-args -p output:=swim -p topics:="['/pose']"

The bag is the project's rosbag2 MCAP layout (see :mod:`ucika_sim.bag`),
each topic with its publishers' offered QoS, flushed every
``flush_period_s``, so a killed recorder leaves a bag that
``ucika-bag recover`` repairs with every flushed message. Ctrl-C or SIGTERM
closes the bag and prints one line saying what it holds.
"""

from __future__ import annotations

import argparse
import re
import sys
import time

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ucika_sim.bag import BagError, BagWriteError, BagWriter, salvageable_message_count
from .node_runner import NodeStartupError, events_executor, quiet_at_shutdown, run_node
from .parameters import StrictParameters, float_descriptor, int_descriptor
from .recording import DEFAULT_QUEUE_DEPTH, TopicRecorder


def default_bag_name() -> str:
    """rosbag2's default: ``rosbag2_<date>-<time>`` in the working directory."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


#: The exit code of a recorder stopped by a write failure (a full disk): what was flushed is kept.
EXIT_DISK_FAULT = 1


class RecorderNode(StrictParameters, Node):
    """Records topics, raw, into a bag folder until it is stopped (or a write fails: :attr:`exit_code`)."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        self.exit_code = None
        self.declare("output", "", ParameterDescriptor(description="bag folder to create ('' = rosbag2_<date>-<time>)", read_only=True))
        self.declare_parameter(
            "topics",
            Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="topics to record (unset or empty: every topic that is not hidden)", read_only=True),
        )
        self.declare("exclude", "", ParameterDescriptor(description="regular expression of topics not to record", read_only=True))
        self.declare("include_hidden", False, ParameterDescriptor(description="with all topics, also hidden ones (/_...)", read_only=True))
        self.declare("discovery_period_s", 0.1, float_descriptor("the graph is polled for new topics this often [s]", 0.01, 60.0, read_only=True))
        self.declare("flush_period_s", 1.0, float_descriptor("the bag is flushed to disk this often [s]", 0.01, 3600.0, read_only=True))
        self.declare("queue_depth", DEFAULT_QUEUE_DEPTH, int_descriptor("reader queue per topic [messages]", 1, 100000, read_only=True))
        output = self.get_parameter("output").value or default_bag_name()
        try:
            topics = list(self.get_parameter("topics").value) or None
        except ParameterUninitializedException:  # not given: every topic
            topics = None
        try:  # what the recorder will refuse is refused before a bag folder is made
            re.compile(self.get_parameter("exclude").value)
            for topic in topics or []:
                self.resolve_topic_name(topic)
        except Exception as error:
            raise NodeStartupError("recorder", str(error).split(", at ")[0]) from None
        try:
            self.bag = BagWriter(output, flush_period_s=self.get_parameter("flush_period_s").value)
        except (BagError, OSError, ValueError) as error:  # ValueError: a name that is no folder ("/", "..")
            raise NodeStartupError("recorder", f"output = {output!r}: {error}") from None
        try:
            self.recorder = TopicRecorder(
                self,
                self.bag,
                topics,
                exclude=self.get_parameter("exclude").value,
                include_hidden=self.get_parameter("include_hidden").value,
                queue_depth=self.get_parameter("queue_depth").value,
                hold_until_clock=self.get_parameter("use_sim_time").value,
                on_write_error=self._write_failed,
            )
        except Exception as error:
            self.bag.close()
            raise NodeStartupError("recorder", str(error)) from None
        self._discover()
        # On steady time: with use_sim_time, a paused /clock must not stop the discovery of topics.
        self.create_timer(self.get_parameter("discovery_period_s").value, quiet_at_shutdown(self, self._discover), clock=Clock(clock_type=ClockType.STEADY_TIME))
        what = ", ".join(topics) if topics else "every topic"
        self.get_logger().info(f"recording {what} into {self.bag.folder}")

    def _discover(self):
        for topic in self.recorder.discover():
            self.get_logger().info(f"subscribed to {topic}")
        self.recorder.release_held()

    def _write_failed(self, error: BagWriteError):
        """The first failed write stops the recording: the executor ends spinning and the bag keeps what was flushed."""
        if self.exit_code is None:
            self.exit_code = EXIT_DISK_FAULT

    def destroy_node(self):
        if self.bag.failure is not None:
            self.bag.close()  # leaves the file as a killed writer would, for recover
            # Counted on disk: the writer's last flush undercounts, chunks that fill up reach the file between flushes.
            print(
                f"recorder: disk fault: {self.bag.file_path}: {self.bag.failure.strerror or self.bag.failure}; "
                f"{salvageable_message_count(self.bag.file_path)} of the {self.recorder.received} messages "
                f"received are on disk; ucika-bag recover {self.bag.folder} keeps them",
                file=sys.stderr,
            )
        elif not self.bag.closed:
            try:
                self.recorder.release_held()
                if self.recorder.held_count():
                    count = self.recorder.write_held_at_zero()
                    print(f"recorder: no /clock came: {count} messages are logged at time 0", file=sys.stderr)
                self.bag.close()
            except (BagError, OSError) as error:
                print(f"recorder: {error}", file=sys.stderr)
            else:
                print(f"recorded {self.bag.message_count} messages on {len(self.recorder.subscriptions)} topics into {self.bag.folder}"
                      + "".join(f"; not the {kind} messages on {topic}" for topic, kind in self.recorder.unrecorded_types), file=sys.stderr)
        super().destroy_node()


def main(args=None):
    return run_node(RecorderNode, args, make_executor=events_executor)


def record_main(argv=None) -> int:
    """``ucika-record [topics...] -o BAG``: the recorder node with these parameters."""
    parser = argparse.ArgumentParser(prog="ucika-record", description=__doc__.splitlines()[0])
    parser.add_argument("topics", nargs="*", help="topics to record (none: every topic, also ones that appear later)")
    parser.add_argument("-o", "--output", default="", help="bag folder to create (default rosbag2_<date>-<time>)")
    parser.add_argument("-e", "--exclude", default="", help="regular expression of topics not to record")
    parser.add_argument("--include-hidden-topics", action="store_true", help="with all topics, also hidden ones")
    parser.add_argument("--flush-period", type=float, default=1.0, metavar="S", help="flush the bag every S seconds (default 1)")
    parser.add_argument("--use-sim-time", action="store_true", help="log times from /clock")
    argv = list(sys.argv[1:] if argv is None else argv)
    # What follows --ros-args is rcl's: argparse would take `x:=y` of `-p x:=y` for a topic.
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    args, unknown = parser.parse_known_args(argv[:split])
    if unknown:
        parser.error(f"unrecognised arguments: {' '.join(unknown)} (ROS arguments go after --ros-args)")
    extra = argv[split + 1:]
    def quoted(text: str) -> str:  # a YAML string, whatever it looks like (123, true, ~)
        return "'" + text.replace("'", "''") + "'"

    parameters = [f"flush_period_s:={args.flush_period!r}"]
    if args.output:
        parameters.append(f"output:={quoted(args.output)}")
    if args.exclude:
        parameters.append(f"exclude:={quoted(args.exclude)}")
    if args.include_hidden_topics:
        parameters.append("include_hidden:=true")
    if args.use_sim_time:
        parameters.append("use_sim_time:=true")
    if args.topics:
        parameters.append("topics:=[" + ",".join(quoted(topic) for topic in args.topics) + "]")
    ros_arguments = ["--ros-args", *[item for parameter in parameters for item in ("-p", parameter)]]
    return main(["ucika-record", *ros_arguments, *extra])


if __name__ == "__main__":
    sys.exit(main())
