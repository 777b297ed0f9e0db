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

from ucika_sim.bag import BagWriter, QosProfile, message_class

#: Reader queue of every recorded topic: deep enough that a busy recorder drops nothing.
DEFAULT_QUEUE_DEPTH = 1000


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
        self._refused: set = set()
        for topic, type_name in (known_types or {}).items():
            topic = node.resolve_topic_name(topic)
            request = (request_qos or {}).get(topic, QoSProfile(depth=self.queue_depth, reliability=ReliabilityPolicy.RELIABLE))
            self.subscriptions[topic] = node.create_subscription(
                message_class(type_name), topic, self._writer_for(topic, type_name), request, raw=True
            )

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
            if topic in self.subscriptions or topic in self._refused or not self.wanted(topic):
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
            added.append(topic)
        return added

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
                bag.write_raw(topic, raw, clock.now().nanoseconds if log_time is None else log_time(topic, raw))

        return record
