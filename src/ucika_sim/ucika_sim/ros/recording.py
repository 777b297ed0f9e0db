"""Recording live topics into a bag: the machinery of ``ucika-record``, the recorder node and the replay.

What ``ros2 bag record -s mcap`` does, for machines without rosbag2: the
graph is polled for the named topics (or all of them), each topic is
subscribed once a publisher offers it, with a QoS that every publisher's
offer can serve, and each message's serialized bytes go into the bag as they
came off the wire (``raw=True``: no decoding, no re-encoding). The offered QoS
profiles of the publishers are what the bag records for the topic, so
``ros2 bag play`` republishes with them. Log times are the node's clock, so
a recorder on simulated time (``use_sim_time``) logs simulated time.
"""

from __future__ import annotations

import re
from typing import Callable, Dict, Iterable, List, Optional

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ucika_sim.bag import BagWriteError, BagWriter, QosProfile, message_class

#: Reader queue of every recorded topic: deep enough that a busy recorder drops nothing.
DEFAULT_QUEUE_DEPTH = 1000
#: What a recorder on simulated time keeps of the messages that come before the first /clock [bytes].
HELD_BYTES_CAP = 256 << 20


def is_hidden(topic: str) -> bool:
    """A hidden topic (a name part starting with ``_``), which ``ros2 bag record -a`` leaves out."""
    return any(part.startswith("_") for part in topic.split("/"))


def subscription_qos(offers: Iterable[QoSProfile], depth: int) -> QoSProfile:
    """A QoS every offer can serve (rosbag2's ``adapt_request_to_offers``), keep_last ``depth``.

    Reliable only when every publisher is reliable, transient local only when
    every publisher is: a stricter request would match none of the others."""
    offers = list(offers)
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class TopicRecorder:
    """Subscribes ``node`` to topics as their publishers appear and writes every message into ``bag``.

    ``topics``: fully qualified names to record (None: every topic that is not
    hidden, unless ``include_hidden``); ``exclude``: a regular expression of
    names left out. Call :meth:`discover` from a timer to pick up topics that
    appear later. ``known_types`` (topic: ``pkg/msg/Type``) are subscribed at
    once, before any publisher exists, so nothing their publishers send first
    is missed; their channels are declared at the first message, with the
    offers of the publishers then, requested reliable (or as ``request_qos``
    says: transient local for a latched topic). ``accept(topic, raw)``, if given, sees each message first and
    says whether it is written (the replay keeps what is stamped within its
    episode, and follows the swim on it); ``log_time(topic, raw)``, if given,
    is its log time [ns] instead of the node's clock (the replay logs each
    message at its own stamp: simulated time).

    With ``hold_until_clock`` (a node on simulated time), what arrives before
    the first ``/clock`` is held, up to HELD_BYTES_CAP, and logged at the
    first simulated time the node sees (:meth:`release_held`): logged at 0, it
    would start the bag in 1970. A topic that gains a publisher of a second
    type after it was subscribed keeps its first type, and the other type's
    publishers are named once (:attr:`unrecorded_types`): a bag topic has one type.
    """

    def __init__(
        self,
        node: Node,
        bag: BagWriter,
        topics: Optional[Iterable[str]] = None,
        exclude: str = "",
        include_hidden: bool = False,
        queue_depth: int = DEFAULT_QUEUE_DEPTH,
        accept: Optional[Callable[[str, bytes], bool]] = None,
        known_types: Optional[Dict[str, str]] = None,
        log_time: Optional[Callable[[str, bytes], int]] = None,
        request_qos: Optional[Dict[str, QoSProfile]] = None,
        hold_until_clock: bool = False,
        on_write_error: Optional[Callable[[BagWriteError], None]] = None,
    ):
        self.node = node
        self.bag = bag
        self.topics = None if topics is None else [node.resolve_topic_name(t) for t in topics]
        self.exclude = re.compile(exclude) if exclude else None
        self.include_hidden = include_hidden
        self.queue_depth = int(queue_depth)
        self.accept = accept
        self.log_time = log_time
        self.subscriptions: Dict[str, object] = {}
        self.recorded_types: Dict[str, str] = {}
        #: (topic, type) pairs seen in the graph but not recorded, because the topic is recorded as another type.
        self.unrecorded_types: List[tuple] = []
        self._refused: set = set()
        self._holding = bool(hold_until_clock)
        self._held: List[tuple] = []  # (topic, raw) before the first /clock
        self._held_bytes = 0
        #: Messages that came before the first /clock beyond HELD_BYTES_CAP, so never recorded.
        self.dropped_before_clock = 0
        self.on_write_error = on_write_error
        #: Messages handed to the bag (held ones once released).
        self.received = 0
        for topic, type_name in (known_types or {}).items():
            topic = node.resolve_topic_name(topic)
            request = (request_qos or {}).get(topic, QoSProfile(depth=self.queue_depth, reliability=ReliabilityPolicy.RELIABLE))
            self.subscriptions[topic] = node.create_subscription(
                message_class(type_name), topic, self._writer_for(topic, type_name), request, raw=True
            )
            self.recorded_types[topic] = type_name

    def wanted(self, topic: str) -> bool:
        if self.exclude is not None and self.exclude.search(topic):
            return False
        if self.topics is not None:
            return topic in self.topics
        return self.include_hidden or not is_hidden(topic)

    def discover(self) -> List[str]:
        """Subscribe to every wanted topic that has a publisher now; returns the topics added."""
        added = []
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subscriptions:
                self._name_other_types(topic, types)
                continue
            if topic in self._refused or not self.wanted(topic):
                continue
            offers = [info.qos_profile for info in self.node.get_publishers_info_by_topic(topic)]
            if not offers:
                continue  # nobody offers it yet: its QoS is not known
            if len(types) != 1:
                self._refuse(topic, f"it has {len(types)} types ({', '.join(types)}); a bag topic has one")
                continue
            try:
                msg_type = message_class(types[0])
            except (ImportError, AttributeError, ValueError) as error:
                self._refuse(topic, f"its type {types[0]} is not installed here ({error})")
                continue
            self.bag.add_topic(topic, types[0], qos=self._offers(offers))
            self.subscriptions[topic] = self.node.create_subscription(
                msg_type, topic, self._writer_for(topic), subscription_qos(offers, self.queue_depth), raw=True
            )
            self.recorded_types[topic] = types[0]
            added.append(topic)
        return added

    def _name_other_types(self, topic: str, types):
        """A recorded topic whose graph now has publishers of another type: named once per type."""
        recorded = self.recorded_types.get(topic)
        for other in types:
            if recorded is not None and other != recorded and (topic, other) not in self.unrecorded_types:
                self.unrecorded_types.append((topic, other))
                publishers = [f"{info.node_namespace.rstrip('/')}/{info.node_name}" for info in self.node.get_publishers_info_by_topic(topic)
                              if info.topic_type == other]
                self.node.get_logger().warn(
                    f"not recording the {other} messages on {topic} (from {', '.join(publishers) or 'a publisher'}): "
                    f"the topic is recorded as {recorded}, and a bag topic has one type"
                )

    def release_held(self) -> int:
        """Once the node's clock runs (the first /clock), log what was held at its time; returns how many."""
        if not self._holding:
            return 0
        now = self.node.get_clock().now().nanoseconds
        if now == 0:
            return 0
        self._holding = False
        held, self._held, self._held_bytes = self._held, [], 0
        for topic, raw in held:
            self._write(topic, raw, now)
        if held or self.dropped_before_clock:
            dropped = f"; {self.dropped_before_clock} more beyond {HELD_BYTES_CAP >> 20} MiB were not kept" if self.dropped_before_clock else ""
            self.node.get_logger().info(f"{len(held)} messages that came before the first /clock are logged at its time, {now * 1e-9:.9f} s{dropped}")
        return len(held)

    def held_count(self) -> int:
        return len(self._held)

    def write_held_at_zero(self) -> int:
        """At the end, without any /clock: what was held is written at log time 0 rather than lost; returns how many."""
        held, self._held, self._held_bytes, self._holding = self._held, [], 0, False
        for topic, raw in held:
            self._write(topic, raw, 0)
        return len(held)

    def _write(self, topic: str, raw: bytes, time_ns: int):
        self.received += 1
        try:
            self.bag.write_raw(topic, raw, time_ns)
        except BagWriteError as error:  # a full disk: the recording stops, what was flushed is kept
            if self.on_write_error is None:
                raise
            self.on_write_error(error)

    def _hold(self, topic: str, raw: bytes):
        if self._held_bytes + len(raw) > HELD_BYTES_CAP:
            self.dropped_before_clock += 1
            return
        self._held.append((topic, bytes(raw)))
        self._held_bytes += len(raw)

    def _refuse(self, topic: str, reason: str):
        self._refused.add(topic)
        self.node.get_logger().warn(f"not recording {topic}: {reason}")

    @staticmethod
    def _offers(offers) -> List[QosProfile]:
        return [QosProfile.from_any(offer) for offer in offers]

    def _writer_for(self, topic: str, declare_type: Optional[str] = None):
        """The callback of one topic; with ``declare_type``, it declares the channel on its first message."""
        bag = self.bag
        clock = self.node.get_clock()
        accept = self.accept
        log_time = self.log_time
        pending = [declare_type] if declare_type else []

        def record(raw: bytes):
            if accept is None or accept(topic, raw):
                if pending:
                    offers = [info.qos_profile for info in self.node.get_publishers_info_by_topic(topic)]
                    bag.add_topic(topic, pending.pop(), qos=self._offers(offers))
                if log_time is None and self._holding:
                    self.release_held()
                    if self._holding:  # still no /clock
                        self._hold(topic, raw)
                        return
                self._write(topic, raw, clock.now().nanoseconds if log_time is None else log_time(topic, raw))

        return record
