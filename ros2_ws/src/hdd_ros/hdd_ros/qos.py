"""QoS profiles, message classes and endpoints of the graph's topics (:mod:`hdd_common.topics`).

Reliable keep-last for everything the loop depends on, transient local for the run end and the
descriptions; every endpoint by its relative name, so a node's namespace moves it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from hdd_common import topics
from hdd_ros.cooperative import active_hub
from hdd_ros.local import BusPublisher, LocalBus

__all__ = ['create_publisher', 'create_subscription', 'latched_qos', 'lockstep_qos',
           'message_type', 'qos_for', 'raw_writer', 'reader_check']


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
    node's namespace, ``-r __ns:=/drive1``, moves it). Made by a node composed under a hub,
    a per-sample topic's publisher writes through the hub's bus (:mod:`hdd_ros.local`)."""
    hub = active_hub()
    if hub is None or not LocalBus.eligible(topic):
        return node.create_publisher(message_type(topic), topic.relative, qos_for(topic))
    pub = node.create_publisher(message_type(topic), topic.relative, qos_for(topic),
                                publisher_class=BusPublisher)
    pub.attach(hub.bus, node)
    return pub


def create_subscription(node: Node, topic: topics.Topic):
    """A raw subscription of ``topic`` by its relative name (never called back: nothing spins
    these nodes)."""
    return node.create_subscription(message_type(topic), topic.relative, _ignore,
                                    qos_for(topic, reader=True), raw=True)


def raw_writer(publisher) -> Callable[[bytes], None]:
    """``publisher``'s write of one serialized message, for the per-sample loops.

    ``Publisher.publish(bytes)`` locks the handle and checks the argument's type before it
    calls the very same rcl publish of a serialized message; called directly that saves about
    5 us of a 12-25 us publish. The handle is destroyed only by the thread that publishes (the
    node's teardown). Anything without an rcl handle (a test double) keeps its ``publish``.
    """
    bus_write = getattr(publisher, 'bus_write', None)
    if bus_write is not None:
        return bus_write
    write = getattr(getattr(publisher, 'handle', None), 'publish_raw', None)
    return write if callable(write) else publisher.publish


READER_CHECK_EVERY = 16
"""Calls between two looks at a publisher's matched readers in :func:`reader_check`."""


def reader_check(publisher, every: int = READER_CHECK_EVERY) -> Callable[[], bool]:
    """A per-sample test whether ``publisher`` has a matched reader, asking rclpy every
    ``every`` calls (the first call included; 2-5 us a look, against about 0.3 us a call).

    For the optional per-sample topics (``/clock``, ``plant_truth``, ``nn_state``): a
    volatile writer delivers to matched readers only anyway, and a reader matched mid-run
    gets its first sample at most ``every`` samples later than it would otherwise, far less
    than discovery itself takes.
    """
    count = publisher.get_subscription_count
    local = getattr(publisher, 'local_readers', ())  # a bus publisher's local queues
    left = 0
    matched = False

    def check() -> bool:
        nonlocal left, matched
        if left == 0:
            matched = bool(local) or count() > 0
            left = every
        left -= 1
        return matched

    return check


def _ignore(_msg: Any) -> None:
    """Subscription callback that is never called (no executor spins these nodes)."""

