"""ROS 2 node ``foxglove_bridge``: chosen ROS topics, live in the Foxglove app.

A WebSocket server of the Foxglove SDK (``foxglove-sdk``), as the ROS
``foxglove_bridge`` package offers on a full ROS install: the app connects to
``ws://localhost:8765`` and sees each forwarded topic as a channel whose
schema is the ROS 2 message definition (``ros2msg``) and whose messages are
the CDR bytes exactly as published (``cdr``), so the app decodes them as ROS 2
messages. Topics are subscribed with ``raw=True``; nothing is deserialised.

Topics named in ``topics`` are looked for in the ROS graph every
``graph_poll_period_s``, so a topic that appears later (a node started after
the bridge) is forwarded from then on. The subscription takes the QoS its
publishers offer: transient local (latched, like ``robot_description``) when
they all offer it, best effort when any of them is best effort. When a client
subscribes to a latched topic, a fresh subscription of the bridge takes every
publisher's latched messages and sends them again, as a late ROS subscriber
would get them. A topic whose type is not installed here, or whose definition
cannot be found, is skipped with one warning.
"""

from __future__ import annotations

import threading

import foxglove
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ucika_sim.bag import message_class, message_definition
from .node_runner import NodeStartupError, run_node
from .parameters import StrictParameters
from .recording import subscription_qos

#: The simulator's state topics, its TF tree, robot description and markers.
DEFAULT_TOPICS = [
    "/tf",
    "/tf_static",
    "robot_description",
    "markers",
    "pose",
    "twist",
    "odom",
    "joint_states",
    "fin_wrench",
    "motor_state",
]

#: Messages a subscription keeps while the executor is busy: 0.5 s of a 200 Hz topic (10 lost
#: 12% of them on a busy machine, benchmarks/bench_foxglove.py).
QUEUE_DEPTH = 100
#: How long the subscription that replays a latched topic to a new client lives [s].
LATCHED_REPLAY_S = 5.0


def read_only(description: str, **ranges) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True, **ranges)


#: (name, default, descriptor) of every parameter; all are read at start only.
PARAMETERS = [
    ("address", "127.0.0.1", read_only(
        "address the WebSocket server binds to (127.0.0.1: this machine only; 0.0.0.0: every interface)")),
    ("port", 8765, read_only(
        "TCP port of the WebSocket server (0: any free port, logged at start)",
        integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)])),
    ("topics", list(DEFAULT_TOPICS), read_only("topics to forward, relative names resolved in the node's namespace")),
    ("graph_poll_period_s", 1.0, read_only(
        "how often the ROS graph is searched for topics not yet forwarded [s]",
        floating_point_range=[FloatingPointRange(from_value=0.05, to_value=60.0, step=0.0)])),
]


class _SubscribeListener(foxglove.ServerListener):
    """Tells the node, from the server's thread, which channels a client just subscribed to."""

    def __init__(self, on_subscribe):
        self._on_subscribe = on_subscribe

    def on_subscribe(self, client, channel) -> None:
        self._on_subscribe(channel.id)


class _Forwarded:
    """One ROS topic, how it is subscribed, and the Foxglove channel it is forwarded to."""

    def __init__(self, topic: str, msg_type, qos: QoSProfile, channel: foxglove.Channel):
        self.topic = topic
        self.msg_type = msg_type
        self.qos = qos
        self.channel = channel
        self.latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


class FoxgloveBridgeNode(StrictParameters, Node):
    """Serves the chosen topics to Foxglove clients over the Foxglove WebSocket protocol."""

    def __init__(self, **node_options):
        super().__init__("foxglove_bridge", **node_options)
        for name, default, descriptor in PARAMETERS:
            self.declare(name, default, descriptor)
        self.wanted = self._resolve_topics(self.get_parameter("topics").value)
        self.forwarded: dict[str, _Forwarded] = {}
        self.skipped: dict[str, str] = {}  # topic -> type it was skipped for (warned once)
        self._by_channel_id: dict[int, _Forwarded] = {}
        self._resend_lock = threading.Lock()
        self._resend_ids: set[int] = set()

        self.foxglove_context = foxglove.Context()  # this node's channels only, not the SDK's global ones
        address = self.get_parameter("address").value
        try:
            self.server = foxglove.start_server(
                name="ucika_sim foxglove_bridge",
                host=address,
                port=self.get_parameter("port").value,
                server_listener=_SubscribeListener(self._client_subscribed),
                context=self.foxglove_context,
            )
        except RuntimeError as error:
            raise NodeStartupError(
                self.get_name(), f"no WebSocket server on {address}:{self.get_parameter('port').value}: {error}"
            ) from None
        self.get_logger().info(
            f"Foxglove WebSocket server listening on ws://{address}:{self.server.port}; "
            f"forwarding {', '.join(self.wanted)} as they appear"
        )
        # A client's subscription arrives on the server's thread; latched messages are re-sent from the executor.
        self._resend_guard = self.create_guard_condition(self._resend_latched)
        self._poll_graph()
        self.create_timer(self.get_parameter("graph_poll_period_s").value, self._poll_graph)

    def _resolve_topics(self, names: list[str]) -> list[str]:
        """The topics' full names, or NodeStartupError naming the first bad one."""
        if not names:
            raise NodeStartupError(self.get_name(), "topics is empty: name at least one topic to forward")
        resolved = set()
        for name in names:
            try:
                resolved.add(self.resolve_topic_name(name))
            except RuntimeError as error:  # rclpy's RCLError: rcl says what is wrong with the name
                reason = str(error).removeprefix("failed to resolve name: ").split(", at ")[0]
                raise NodeStartupError(self.get_name(), f"topics: {name!r} is not a topic name: {reason}") from None
        return sorted(resolved)

    def _poll_graph(self) -> None:
        in_graph = {name for name, _ in self.get_topic_names_and_types()}
        for topic in self.wanted:
            if topic in in_graph and topic not in self.forwarded:
                self._forward(topic)

    def _forward(self, topic: str) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return  # only subscribers so far: wait for a publisher, whose QoS the subscription must match
        types = sorted({info.topic_type for info in publishers})
        type_name = types[0]
        if self.skipped.get(topic) == type_name:
            return
        if len(types) > 1:
            self.get_logger().warning(f"{topic} has publishers of several types {types}; forwarding {type_name}")
        try:
            msg_type = message_class(type_name)
            encoding, definition = message_definition(type_name)
        except (ImportError, AttributeError, ValueError) as error:
            self._skip(topic, type_name, f"its type {type_name} is not installed here ({error})")
            return
        if encoding == "unknown":
            self._skip(topic, type_name, f"no message definition of {type_name} is installed")
            return
        # The recorder's rule: reliable and transient local only where every publisher of the type offers it.
        qos = subscription_qos([info.qos_profile for info in publishers if info.topic_type == type_name], QUEUE_DEPTH)
        channel = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=type_name, encoding=encoding, data=definition.encode("utf-8")),
            message_encoding="cdr",
            context=self.foxglove_context,
        )
        forwarded = _Forwarded(topic, msg_type, qos, channel)
        self._subscribe(forwarded)
        self.forwarded[topic] = forwarded
        self._by_channel_id[channel.id()] = forwarded
        self.skipped.pop(topic, None)
        self.get_logger().info(
            f"forwarding {topic} ({type_name}, {'latched, ' if forwarded.latched else ''}"
            f"{'reliable' if qos.reliability == ReliabilityPolicy.RELIABLE else 'best effort'})"
        )

    def _subscribe(self, forwarded: _Forwarded):
        """A raw subscription whose messages go, unchanged, to the channel's subscribed clients."""
        clock, channel = self.get_clock(), forwarded.channel
        return self.create_subscription(
            forwarded.msg_type, forwarded.topic,
            lambda data: channel.log(data, log_time=clock.now().nanoseconds), forwarded.qos, raw=True,
        )

    def _skip(self, topic: str, type_name: str, reason: str) -> None:
        self.skipped[topic] = type_name
        self.get_logger().warning(f"not forwarding {topic}: {reason}")

    def _client_subscribed(self, channel_id: int) -> None:
        with self._resend_lock:
            self._resend_ids.add(channel_id)
        self._resend_guard.trigger()

    def _resend_latched(self) -> None:
        with self._resend_lock:
            ids, self._resend_ids = self._resend_ids, set()
        for channel_id in ids:
            forwarded = self._by_channel_id.get(channel_id)
            if forwarded is not None and forwarded.latched:
                self._replay(forwarded)

    def _replay(self, forwarded: _Forwarded) -> None:
        """A fresh transient local subscription gets each publisher's latched messages, as a new ROS subscriber
        would; the other subscribed clients get them again too, which a latched topic allows."""
        subscription = self._subscribe(forwarded)
        timer = None

        def end():
            self.destroy_subscription(subscription)
            self.destroy_timer(timer)

        timer = self.create_timer(LATCHED_REPLAY_S, end)

    def destroy_node(self):
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
            self.server = None
        for forwarded in getattr(self, "forwarded", {}).values():
            forwarded.channel.close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(FoxgloveBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
