"""Intra-process delivery between the nodes of one composed process, as rclcpp's.

In a composed process (:mod:`hdd_bringup.compose`) a message from one node to another would
cross Fast DDS's whole stack twice: a publish into the reader's history (12-25 us) and a take
out of it (about 10 us), per message and reader. A :class:`LocalBus` hands the serialized
message and its publisher's GID to every subscription of the same topic in the process
instead, like rclcpp's ``use_intra_process_comms``:

* every node keeps its own publishers and subscriptions, so the ROS graph (and with it a
  recorder, ``ros2 topic``, discovery and pairing) sees the same endpoints as in separate
  processes;
* a publisher writes through DDS too whenever a subscription that the bus does not serve may
  read the topic (another DDS participant among the topic's subscriptions, or more of this
  process's than the bus has queues; looked up when the number of matched readers changes),
  so a recorder or a stranger's reader gets every message;
* a subscription takes its local messages, and its DDS messages too whenever its wait set
  reported them (a stranger's publisher, a recorder's acknowledgement): a DDS copy of a
  message that came through the bus already (same publisher GID) is dropped;
* only the per-sample (volatile) topics go through the bus: the latched ones keep DDS's
  transient-local history for readers that join late.

The bus lives on one thread (the hub's, :mod:`hdd_ros.cooperative`), so it takes no locks.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from time import monotonic
from typing import Any

from rclpy.publisher import Publisher
from rclpy.serialization import serialize_message

from hdd_common import topics
from hdd_ros.take import participant, publisher_gid

__all__ = ['EXTERNAL_CHECK_EVERY', 'BusPublisher', 'LocalBus']

EXTERNAL_CHECK_EVERY = 16
"""Writes between two looks at a publisher's matched reader count (2-5 us a look)..."""

EXTERNAL_CHECK_S = 0.005
"""... or wall seconds since the last look, whichever comes first (a reader that matches
during the handshake, whose hellos are 50 ms apart, gets the next one)."""


class LocalBus:
    """The topics of one process: per topic the local subscriptions' queues and publishers.

    A topic is keyed by its domain and resolved name, so nodes in other namespaces or domains
    never share one. A queue keeps at most :data:`~hdd_common.topics.LOCKSTEP_READER_DEPTH`
    messages, as the subscription's own history does (keep-last).

    Attributes
    ----------
    dds_ready : set of int
        Subscription pointers whose DDS history a wait reported non-empty and that have not
        found it empty since (the hub adds, :meth:`hdd_ros.waiter.InputWaiter.take_raw`
        removes).
    """

    def __init__(self) -> None:
        self._queues: dict[tuple[int, str], list[deque]] = {}
        self._gids: dict[tuple[int, str], set[bytes]] = {}
        self._participants: set[bytes] = set()
        self._generation = 0  # a new endpoint: the publishers look at their readers again
        self.dds_ready: set[int] = set()

    @staticmethod
    def eligible(topic: topics.Topic) -> bool:
        """Whether ``topic`` goes through the bus (the per-sample, volatile topics)."""
        return topic not in topics.LATCHED_TOPICS

    @staticmethod
    def _key(node: Any, name: str) -> tuple[int, str]:
        return node.context.get_domain_id(), name

    def _join(self, node: Any) -> None:
        """Count ``node``'s DDS participant as local (the GID of any of its publishers: every
        rclpy node has ``/parameter_events``, or the caller's first)."""
        for pub in node.publishers:
            part = participant(publisher_gid(pub))
            if part not in self._participants:
                self._participants.add(part)
                self._generation += 1
            return

    def subscribe(self, node: Any, subscription: Any) -> deque:
        """The local queue of ``subscription`` (of ``node``): ``(serialized, GID)`` items."""
        q: deque = deque(maxlen=topics.LOCKSTEP_READER_DEPTH)
        self._queues.setdefault(self._key(node, subscription.topic_name), []).append(q)
        self._join(node)
        self._generation += 1
        return q

    def writer(self, node: Any, publisher: Any, every: int = EXTERNAL_CHECK_EVERY
               ) -> tuple[Callable[[bytes], None], list[deque]]:
        """The write of one serialized message by ``publisher`` (of ``node``): into every local
        queue of its topic, and through DDS while another process may read it (looked at every
        ``every`` writes, the first included, or :data:`EXTERNAL_CHECK_S`); and the topic's
        local queues (a live list)."""
        key = self._key(node, publisher.topic_name)
        gid = publisher_gid(publisher)
        self._gids.setdefault(key, set()).add(gid)
        self._join(node)
        self._generation += 1
        queues = self._queues.setdefault(key, [])
        dds = publisher.handle.publish_raw
        count = publisher.get_subscription_count
        name = publisher.topic_name
        left = 0
        looked = -math.inf
        seen = (-1, -1)  # (matched readers, generation) of the last look
        external = True

        def write(buf: bytes) -> None:
            nonlocal left, looked, seen, external
            item = (buf, gid)
            for q in queues:
                q.append(item)
            t = monotonic()
            if left == 0 or t - looked > EXTERNAL_CHECK_S:
                left, looked = every, t
                now = (count(), self._generation)
                if now != seen:
                    external, sure = self._external(node, name, now[0], len(queues))
                    seen = now if sure else (-1, -1)
                    if not sure:
                        left = 1  # the graph is behind the match: look again next time
            left -= 1
            if external:
                dds(buf)

        return write, queues

    def _external(self, node: Any, name: str, matched: int, on_bus: int
                  ) -> tuple[bool, bool]:
        """Whether a subscription that the bus does not serve may read topic ``name`` (one of
        another process, or one of this process without a queue: ``on_bus`` queues serve the
        topic), and whether the answer is settled (the graph shows every matched reader) or
        must be asked again."""
        infos = node.get_subscriptions_info_by_topic(name)
        local = 0
        for info in infos:
            if participant(bytes(info.endpoint_gid)) not in self._participants:
                return True, True
            local += 1
        if local > on_bus:  # a subscription of a composed node that takes from DDS only
            return True, True
        if matched > local:  # matched before the graph shows it: assume a stranger, ask again
            return True, False
        return False, True

    def owners(self, node: Any, subscription: Any) -> set[bytes]:
        """The GIDs of the local publishers of ``subscription``'s topic, whose DDS copies are
        dropped: the bus's own set, which grows as publishers join."""
        return self._gids.setdefault(self._key(node, subscription.topic_name), set())


class BusPublisher(Publisher):
    """An rclpy publisher whose every publish goes through a :class:`LocalBus` once attached
    (a message object is serialized first), so that its DDS copies can be told apart."""

    bus_write: Callable[[bytes], None] | None = None
    local_readers: list[deque] | tuple = ()

    def attach(self, bus: LocalBus, node: Any) -> None:
        """Write through ``bus`` from now on (``node``: the publisher's node)."""
        self.bus_write, self.local_readers = bus.writer(node, self)

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message of the publisher's type, or serialized bytes)."""
        if self.bus_write is None:
            super().publish(msg)
        else:
            self.bus_write(msg if isinstance(msg, bytes) else serialize_message(msg))
