"""The master's side of the lockstep protocol (plant, replay's open-loop drive): run id,
description, pairing, the start handshake, probes during the run, the run end."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node

from hdd_common import topics, wire
from hdd_ros.node import NodeError, domain_id
from hdd_ros.qos import create_publisher, create_subscription
from hdd_ros.take import GID_SIZE, participant
from hdd_ros.waiter import InputWaiter, LockstepTimeoutError

__all__ = ['LockstepMaster']


class LockstepMaster:
    """The master's side of the protocol: run id, description, pairing, run end.

    Creates the measurement, plant-description and run-end publishers, a subscription of
    every required input (pinned, during the handshake, to the publisher whose hello answer
    for this run arrived first) and one of the plant descriptions in its namespace (another
    master there is a collision). Pairing (:mod:`hdd_lockstep.pairing`): with a ``token`` only
    answers carrying it count; without one the first answer per input is pinned. Either way a
    second answer for an input from another publisher, during the handshake or at any time
    of the run (:meth:`check_mid_run` keeps probing, so a late peer answers too), is a
    collision that stops the run. ``docs/topics.md`` has the protocol.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the endpoints.
    inputs : sequence of Topic
        Inputs the loop waits for; each is a required peer of the handshake.
    run_id : str
        The run's id.
    description : sequence
        The :data:`~hdd_common.wire.PLANT_DESCRIPTION` fields after ``run_id``.
    passive : iterable of str
        Inputs that do not wake the loop (see :class:`InputWaiter`).
    pinned : mapping of int to bytes
        Inputs pinned in advance (index -> GID of a peer the caller started itself, from the
        ROS graph): another publisher answering the run there is foreign, not a collision.
    token : str
        The run token ('': a run paired without one).
    """

    HELLO_PERIOD_S = 0.05
    PROBE_PERIOD_S = 0.25  # wall seconds between the probes during the run
    COLLISION_CHECK_EVERY = 1000  # samples between checks for another master mid-run

    def __init__(self, node: Node, inputs: Sequence[topics.Topic], *, run_id: str,
                 description: Sequence[Any], passive: Iterable[str] = (),
                 pinned: Mapping[int, bytes] | None = None, token: str = '') -> None:
        self.node = node
        self.run_id = run_id
        self.token = token
        self.pub_meas = create_publisher(node, topics.MEASUREMENT)
        self.pub_desc = create_publisher(node, topics.PLANT_DESCRIPTION)
        self.pub_end = create_publisher(node, topics.RUN_END)
        self._desc = wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *description, frame_id=token)
        subs = [(t, create_subscription(node, t)) for t in inputs]
        self.waiter = InputWaiter(node, subs, passive=passive)
        self._prepinned = dict(pinned or {})
        self.waiter.pins.update(self._prepinned)
        desc_sub = create_subscription(node, topics.PLANT_DESCRIPTION)
        self._others = InputWaiter(node, [(topics.PLANT_DESCRIPTION, desc_sub)])
        self.other_runs: dict[str, str] = {}  # run id -> participant, other masters seen
        self.handshake_s = math.nan
        self.hellos = 0
        self.collided = False  # the run stopped on a collision (see announce_end)
        self._next_probe = math.inf

    def other_masters(self) -> list[tuple[str, str]]:
        """Drain the plant descriptions: ``(run id, participant hex)`` of masters first seen
        now in this namespace (this master's own description excluded)."""
        new = []
        while (r := self._others.take(0)) is not None:
            f, gid = r
            if f.run_id != self.run_id and f.run_id not in self.other_runs:
                self.other_runs[f.run_id] = participant(gid).hex()
                new.append((f.run_id, self.other_runs[f.run_id]))
        return new

    def _collision(self, run_id: str, part: str) -> NodeError:
        return NodeError(f'collision: another plant runs {run_id} (participant {part}) on '
                         f'{self._where()}; one graph per namespace and domain: start this '
                         'one under another namespace (-r __ns:=/NAME) or ROS_DOMAIN_ID')

    def _where(self) -> str:
        ns = self.node.get_namespace()
        return f'ROS_DOMAIN_ID {domain_id()}' + (f' namespace {ns}' if ns != '/' else '')

    def _probe(self) -> None:
        self.pub_meas.publish(wire.MEASUREMENT.hello(self.run_id, self.hellos,
                                                     token=self.token))
        self.hellos += 1

    def handshake(self, startup_timeout_s: float,
                  unmatched: Callable[[], list[str]] = list) -> None:
        """Publish the description, then probe with hellos until every input answered once
        for this run (so all matched), and until ``unmatched()`` is empty.

        Raises
        ------
        NodeError
            Another master in the namespace, two publishers answering for one input, or
            ``unmatched()`` not empty at the deadline.
        LockstepTimeoutError
            An input that never answered, naming it.
        """
        waiter = self.waiter
        self.pub_desc.publish(self._desc)
        t_start = time.monotonic()
        deadline = t_start + startup_timeout_s
        need = set(range(len(waiter.names)))
        answered: set[int] = set()
        while True:
            for rid, part in self.other_masters():
                raise self._collision(rid, part)
            now = time.monotonic()
            if answered == need:
                missing = unmatched()
                if not missing:
                    break
                if now >= deadline:
                    raise NodeError(f"timeout: no matched subscription on {', '.join(missing)}"
                                    f' within {startup_timeout_s:g} s (wall) of the start '
                                    'handshake; does the recorder record them?')
                waiter.wait(min(0.005, deadline - now), only=())  # SIGINT-aware poll
                continue
            if now >= deadline:
                missing = [waiter.shown[i] for i in sorted(need - answered)]
                hint = (f'is every peer running on {self._where()}, '
                        + (f'with run_token {self.token!r}?' if self.token
                           else 'without a run_token?'))
                raise LockstepTimeoutError(missing, None, startup_timeout_s,
                                           what='answering the start handshake', hint=hint)
            self._probe()
            next_hello = min(now + self.HELLO_PERIOD_S, deadline)
            while time.monotonic() < next_hello and answered != need:
                for i in waiter.wait(next_hello - time.monotonic(), need):
                    self._answers(i, answered)
        self.handshake_s = time.monotonic() - t_start
        self.node.get_logger().info(
            f'run {self.run_id}: every peer answered after {self.hellos} hello(s), '
            f'{self.handshake_s:.2f} s; step 0')
        # From now on a second answer to this run, whenever it comes, is a collision.
        waiter.on_foreign = self._foreign
        self._next_probe = time.monotonic() + self.PROBE_PERIOD_S

    def _is_answer(self, i: int, buf: bytes) -> tuple[bool, str]:
        """(an answer to this run, its token) of an undecoded message on input ``i``."""
        try:
            f = self.waiter._codecs[i].decode(buf)
        except wire.WireError:
            return False, ''
        return wire.hello_run_id(f.frame_id) == self.run_id, wire.hello_token(f.frame_id)

    def _second_answer(self, i: int, pin: bytes, gid: bytes) -> NodeError:
        name = self.waiter.shown[i]
        self.collided = True
        return NodeError(f'collision: two publishers answered run {self.run_id} on {name} '
                         f'({self._who(name, pin)} and {self._who(name, gid)}) on '
                         f'{self._where()}; pair the run with a run_token, or give each graph '
                         'its own namespace or ROS_DOMAIN_ID')

    def _who(self, topic: str, gid: bytes) -> str:
        """``node /ns/name, participant HEX`` of a publisher of ``topic`` (the node's name as
        the ROS graph reports it, if it does)."""
        node = ''
        try:
            for info in self.node.get_publishers_info_by_topic(topic):
                if bytes(bytearray(info.endpoint_gid))[:GID_SIZE] == gid[:GID_SIZE]:
                    ns = info.node_namespace.rstrip('/')
                    node = f'node {ns}/{info.node_name}, '
                    break
        except Exception:  # noqa: BLE001 - a graph query is best effort
            pass
        return f'{node}participant {participant(gid).hex()}'


    def _answers(self, i: int, answered: set[int]) -> None:
        waiter = self.waiter
        name = waiter.names[i]
        while (r := waiter.take_raw(i)) is not None:
            buf, gid = r
            pin = waiter.pins.get(i)
            if pin is not None and gid != pin and i in self._prepinned:
                waiter.foreign[name] += 1
                continue
            try:
                f = waiter._codecs[i].decode(buf)
            except wire.WireError:
                waiter.malformed[name] += 1
                continue
            rid = wire.hello_run_id(f.frame_id)
            if rid is None:  # a sample before the run: of a stranger, or stale
                if pin is not None and gid != pin:
                    waiter.foreign[name] += 1
                else:
                    waiter.ignored[name] += 1
                continue
            if rid != self.run_id:
                waiter.foreign[name] += 1  # an answer to another master's probe
                continue
            if wire.hello_token(f.frame_id) != self.token:
                waiter.foreign[name] += 1  # a peer of another pairing: never pinned
                continue
            if pin is not None and gid != pin:
                # A second publisher answering this run: two graphs (or two peers of one
                # role) in one namespace. Never let it in; refuse to start.
                raise self._second_answer(i, pin, gid)
            waiter.pins[i] = gid
            answered.add(i)

    def _foreign(self, i: int, buf: bytes, gid: bytes) -> None:
        """During the run: a message of an unpinned publisher on input ``i``; an answer to
        this run (with its token) is a collision."""
        if i in self._prepinned:
            return
        mine, token = self._is_answer(i, buf)
        if mine and token == self.token:
            raise self._second_answer(i, self.waiter.pins[i], gid)

    def check_mid_run(self, k: int) -> None:
        """Once per sample: a probe every :attr:`PROBE_PERIOD_S` (wall), so that a peer that
        joins late answers and is seen; every :attr:`COLLISION_CHECK_EVERY` samples, log a
        master that appeared in the namespace (its messages never reach the loop: every input
        is pinned)."""
        if time.monotonic() >= self._next_probe:
            self._probe()
            self._next_probe = time.monotonic() + self.PROBE_PERIOD_S
        if k % self.COLLISION_CHECK_EVERY == 0:
            for rid, part in self.other_masters():
                self.node.get_logger().warning(
                    f'another plant runs {rid} (participant {part}) on {self._where()}; its '
                    'messages are ignored')

    def announce_end(self, n: int, last_stamp: tuple[int, int], timeout_s: float,
                     reason: str = '') -> None:
        """Publish the run end (transient local) and wait until every subscriber has it.

        ``reason`` (``header.frame_id``, e.g. ``'collision'``) marks a run the plant stopped
        after ``n`` samples: every peer and the recorder of the run then end with it.
        """
        self.pub_end.publish(wire.RUN_END.encode(*last_stamp, self.run_id, n, frame_id=reason))
        # Transient local keeps it for late joiners; wait until the current ones have it.
        if not self.pub_end.wait_for_all_acked(Duration(seconds=timeout_s)):
            self.node.get_logger().warning('run end not acknowledged by every subscriber '
                                           f'within {timeout_s:g} s')


