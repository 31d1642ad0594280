"""QoS profiles, message classes and endpoints of the graph's topics (:mod:`hdd_common.topics`).

Reliable keep-last for everything the loop depends on, transient local for the run end and the
descriptions; every endpoint by its relative name, so a node's namespace moves it.
"""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hdd_common import topics

__all__ = ['create_publisher', 'create_subscription', 'latched_qos', 'lockstep_qos',
           'message_type', 'qos_for']


def lockstep_qos(reader: bool = False) -> QoSProfile:
    """Reliable, keep-last :data:`~hdd_common.topics.LOCKSTEP_QOS_DEPTH`, volatile.

    Used for every per-sample topic (and ``/clock``): reliable so no sample is lost, keep-last
    so a slow reader never blocks the publisher. A reader (``reader=True``) keeps
    :data:`~hdd_common.topics.LOCKSTEP_READER_DEPTH`: its history is shared by every writer of
    the topic, pinned or not.
    """
    depth = topics.LOCKSTEP_READER_DEPTH if reader else topics.LOCKSTEP_QOS_DEPTH
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=depth, durability=DurabilityPolicy.VOLATILE)


def latched_qos(reader: bool = False) -> QoSProfile:
    """Reliable, keep-last 1, transient local: a node that subscribes late still gets it.

    A reader keeps 10: several graphs' announcements may share the topic.
    """
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10 if reader else 1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_for(topic: topics.Topic, reader: bool = False) -> QoSProfile:
    """The QoS profile of one topic of the graph (of its subscriptions with ``reader``)."""
    return latched_qos(reader) if topic in topics.LATCHED_TOPICS else lockstep_qos(reader)


def message_type(topic: topics.Topic) -> type:
    """Import the message class of ``topic`` (e.g. ``sensor_msgs/msg/JointState``)."""
    pkg, sub, name = topic.type.split('/')
    return getattr(importlib.import_module(f'{pkg}.{sub}'), name)



def create_publisher(node: Node, topic: topics.Topic):
    """A publisher of ``topic`` with its message class and QoS, by its relative name (so a
    node's namespace, ``-r __ns:=/drive1``, moves it)."""
    return node.create_publisher(message_type(topic), topic.relative, qos_for(topic))


def create_subscription(node: Node, topic: topics.Topic):
    """A raw subscription of ``topic`` by its relative name (never called back: nothing spins
    these nodes)."""
    return node.create_subscription(message_type(topic), topic.relative, _ignore,
                                    qos_for(topic, reader=True), raw=True)


def _ignore(_msg: Any) -> None:
    """Subscription callback that is never called (no executor spins these nodes)."""

