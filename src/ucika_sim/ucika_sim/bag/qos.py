"""Offered QoS profiles as rosbag2 stores them (rosbag2_storage/src/rosbag2_storage/qos.cpp).

Jazzy writes metadata version 9, where the policies are the lower-case words
of ``rmw_qos_*_policy_to_str`` (keep_last, reliable, volatile, automatic ...)
and each duration a ``{sec, nsec}`` map.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, List, Tuple

import yaml

from .metadata_yaml import dump_yaml

_DURATION_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as rmw reports it
_QOS_WORDS = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic',
                   'unknown', 'best_available'),
}


@dataclasses.dataclass(frozen=True)
class QosProfile:
    """An offered QoS profile as rosbag2 stores it (policy words of rmw_qos_*_to_str)."""

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: Tuple[int, int] = _DURATION_INFINITE
    lifespan: Tuple[int, int] = _DURATION_INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: Tuple[int, int] = _DURATION_INFINITE
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self):
        for policy, words in _QOS_WORDS.items():
            if getattr(self, policy) not in words:
                raise ValueError(f'QoS {policy} {getattr(self, policy)!r} is not one of {words}')

    @classmethod
    def from_any(cls, qos) -> 'QosProfile':
        """QosProfile, a dict of its fields, or an ``rclpy.qos.QoSProfile``."""
        if qos is None:
            return DEFAULT_QOS
        if isinstance(qos, QosProfile):
            return qos
        if isinstance(qos, dict):
            fields = dict(qos)
            for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                value = fields.get(key)
                if isinstance(value, dict):
                    fields[key] = (int(value['sec']), int(value['nsec']))
            return cls(**fields)
        if hasattr(qos, 'history') and hasattr(qos, 'reliability'):  # rclpy QoSProfile
            def word(policy):
                return getattr(qos, policy).name.lower()

            def duration(value):
                ns = int(value.nanoseconds)
                return (ns // 1_000_000_000, ns % 1_000_000_000)
            return cls(history=word('history'), depth=int(qos.depth),
                       reliability=word('reliability'), durability=word('durability'),
                       deadline=duration(qos.deadline), lifespan=duration(qos.lifespan),
                       liveliness=word('liveliness'),
                       liveliness_lease_duration=duration(qos.liveliness_lease_duration),
                       avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions))
        raise TypeError(f'cannot use {qos!r} as a QoS profile')

    def to_node(self) -> dict:
        """The map rosbag2's ``convert<rclcpp::QoS>::encode`` builds (version 9)."""
        def duration(value):
            return {'sec': int(value[0]), 'nsec': int(value[1])}
        return {
            'history': self.history,
            'depth': int(self.depth),
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': duration(self.deadline),
            'lifespan': duration(self.lifespan),
            'liveliness': self.liveliness,
            'liveliness_lease_duration': duration(self.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions),
        }


#: reliable / keep_last(10) / volatile, durations as rmw reports a default publisher's.
DEFAULT_QOS = QosProfile()


def qos_profiles_to_yaml(profiles: Iterable[QosProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata string (serialize_rclcpp_qos_vector)."""
    return dump_yaml([QosProfile.from_any(p).to_node() for p in profiles])


def parse_qos_yaml(text: str) -> List[dict]:
    """The profiles of an ``offered_qos_profiles`` string ([] when empty or not a list)."""
    if not text:
        return []
    value = yaml.safe_load(text)
    return value if isinstance(value, list) else []
