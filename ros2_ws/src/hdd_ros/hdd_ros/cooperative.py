"""Several lockstep nodes on one thread: each node's loop a greenlet, one wait set for all.

In a composed process (:mod:`hdd_bringup.compose`) every node would otherwise block in a thread
of its own: each sample then costs a futex wake-up and a GIL hand-over per delivery, several
times the Python work itself. A :class:`Hub` therefore runs the nodes as greenlets of one
thread: a node that would block in :meth:`hdd_ros.waiter.InputWaiter.wait` *parks* instead
(:meth:`Hub.park`), and the hub resumes it when its input is there. The nodes' per-sample
topics go through the hub's intra-process bus (:class:`hdd_ros.local.LocalBus`): a message
published by one node is in the next node's local queue at once, so in the lockstep a sample
passes through the nodes without a wait. What comes from other processes (a recorder's
acknowledgement, the latched topics, a stranger's messages) is seen by one rcl wait on every
parked node's subscriptions and signal guard together, made whenever no node can go on from
the bus and every :attr:`Hub.WAIT_EVERY` rounds in any case. The nodes run exactly the code
they run as processes; only the place where they block, and the transport between them,
move.

Every node keeps its own context and participant: a parked node is resumed with subscriptions
of its own to take from and whether its guard fired, or with nothing at its deadline. The
hub's wait set belongs to a context of its own (no node, so no DDS participant), which rclpy's
SIGINT/SIGTERM handler shuts down with the others: the hub then resumes every parked node,
whose wait raises ``ExternalShutdownException`` as it would in a process of its own.

``greenlet`` is optional: without it :data:`AVAILABLE` is False and the composed process runs
its nodes in threads.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from hdd_ros.local import LocalBus

try:
    import greenlet
except ImportError as exc:  # the composed process falls back to threads
    greenlet = None
    AVAILABLE = False
    UNAVAILABLE_REASON = f'greenlet is not importable ({exc})'
else:
    AVAILABLE = True
    UNAVAILABLE_REASON = ''

__all__ = ['AVAILABLE', 'UNAVAILABLE_REASON', 'Hub', 'active_hub']


def active_hub() -> Hub | None:
    """The hub the calling code runs under (a node's greenlet of a :class:`Hub`), else None."""
    if greenlet is None:
        return None
    return getattr(greenlet.getcurrent(), 'hdd_hub', None)


_NONE: frozenset[int] = frozenset()


class _Entities:
    """What a member waits on: subscription handles and pointers, the local queues of those
    that go through the hub's bus (with their pointers) and its guard (handle and pointer);
    made once per index set."""

    __slots__ = ('bus_pointers', 'guard', 'guard_pointer', 'handles', 'local', 'pointers',
                 'queues')

    def __init__(self, handles, pointers, guard, queues) -> None:
        self.handles, self.pointers = tuple(handles), frozenset(pointers)
        self.local = tuple((p, q) for p, q in zip(pointers, queues, strict=True)
                           if q is not None)
        self.queues = tuple(q for _, q in self.local)
        self.bus_pointers = frozenset(p for p, _ in self.local)
        self.guard, self.guard_pointer = guard, guard.pointer

    def ready(self, dds_ready: set[int]) -> frozenset[int]:
        """Pointers of the bus subscriptions with a local message or a DDS one reported."""
        if not dds_ready and len(self.queues) == 1:  # the lockstep's case, without a loop
            return self.bus_pointers if self.queues[0] else _NONE
        return frozenset(p for p, q in self.local if q or p in dds_ready)


class Hub:
    """Runs callables as greenlets of the calling thread, parking them on their inputs.

    Two ways to resume a parked member:

    * **from the bus** (:class:`hdd_ros.local.LocalBus`, :attr:`bus`): a member whose local
      queues hold a message (published by another member) is resumed without a wait, as its
      own wait set would have reported it; in the lockstep a sample passes through the nodes
      that way;
    * **after a wait**: when no member can go on from the bus, and every
      :data:`WAIT_EVERY` rounds even if one can, one rcl wait on every parked member's
      subscriptions and guards resumes each member with a ready subscription, a fired guard
      or a passed deadline. That wait is what sees a message from another process (a
      recorder's acknowledgement, a stranger's publisher: :attr:`LocalBus.dds_ready`) and a
      signal.

    The callers treat a reported subscription as one to *try* (:meth:`InputWaiter.wait`'s
    callers take until nothing is left). A signal also shuts every context down: a member
    that keeps going from the bus meets it at the next wait, or sooner when a DDS write or
    take, or its look at a topic's readers or publishers (every 16 writes or takes), fails on
    the shut-down context, which the nodes already report as an interruption.

    Parameters
    ----------
    context : rclpy.context.Context
        An initialised context of the hub's own (no node needed): its wait set waits on every
        parked node's subscriptions and guards. Its shutdown (a signal) resumes every node.

    Attributes
    ----------
    bus : hdd_ros.local.LocalBus
        The intra-process delivery of the members' endpoints (made while they run under the
        hub: :func:`active_hub`).
    waits : int
        rcl waits so far.
    rounds : int
        Scheduling rounds so far (resumptions from the bus and waits).
    """

    WAIT_EVERY = 64  # rounds between two waits while the bus keeps every member going
    # (a wait that finds nothing new costs tens of us, as much as half a composed sample; in
    # the lockstep a round resumes the plant or its peers, two rounds to a sample)

    def __init__(self, context: Any) -> None:
        if greenlet is None:
            raise RuntimeError(UNAVAILABLE_REASON)
        self._context = context
        self._root = greenlet.getcurrent()
        self._members: list[Any] = []
        self._parked: dict[Any, tuple[_Entities, float]] = {}  # member -> (entities, deadline)
        self._ws = None
        self._ws_size = (-1, -1)
        self.bus = LocalBus()
        self.waits = 0
        self.rounds = 0

    def spawn(self, run: Callable[[], Any]) -> Any:
        """A new member running ``run()``; it starts at the next :meth:`run_for`. Returns its
        greenlet (``dead`` once ``run`` returned or raised; an exception propagates out of
        :meth:`run_for`, so ``run`` should catch its own)."""
        g = greenlet.greenlet(run, parent=self._root)
        g.hdd_hub = self
        self._members.append(g)
        return g

    @staticmethod
    def entities(handles: Sequence[Any], pointers: Sequence[int], guard: Any,
                 queues: Sequence[Any] | None = None) -> _Entities:
        """The argument of :meth:`park` for these subscription ``handles`` (their
        ``pointers``, in order), their local ``queues`` (None for one not on the bus; default
        none on it) and ``guard`` (a guard-condition handle); keep and reuse it."""
        return _Entities(handles, pointers, guard,
                         [None] * len(pointers) if queues is None else queues)

    def park(self, entities: _Entities, timeout_s: float) -> tuple[frozenset[int], bool]:
        """Block the calling member until one of its subscriptions (``entities``) has data,
        its guard fired (a signal fires every node's) or ``timeout_s`` passed; the other
        members run meanwhile.

        Returns
        -------
        ready : frozenset of int
            Pointers of the subscriptions to take from; empty at the deadline.
        guard_fired : bool
        """
        me = greenlet.getcurrent()
        if getattr(me, 'hdd_hub', None) is not self:
            raise RuntimeError('Hub.park called outside a member of this hub')
        self._parked[me] = (entities, time.monotonic() + max(0.0, timeout_s)
                            if math.isfinite(timeout_s) else math.inf)
        return self._root.switch()

    def alive(self) -> bool:
        """Whether a member has not finished yet."""
        return any(not g.dead for g in self._members)

    def run_for(self, seconds: float) -> None:
        """Schedule the members for about ``seconds`` (less once every member finished).

        New members start first; then, round by round, the members that can go on from the
        bus are resumed in the order they were spawned, or, when there are none (or every
        :data:`WAIT_EVERY` rounds), one wait (at most until the earliest deadline, or the end
        of ``seconds``; none if a member can go on) resumes each member with something to do.
        """
        end = time.monotonic() + seconds
        for g in self._members:
            if not g.dead and not g and g not in self._parked:  # not started yet
                g.switch()
        parked = self._parked
        members = self._members
        dds_ready = self.bus.dds_ready
        while parked:
            now = time.monotonic()
            if now >= end:
                return
            self.rounds += 1
            runnable = [g for g in members if g in parked and (
                any(parked[g][0].queues)
                or (dds_ready and not dds_ready.isdisjoint(parked[g][0].bus_pointers)))]
            if runnable and self.rounds % self.WAIT_EVERY:
                for g in runnable:
                    e = parked.pop(g)[0]
                    g.switch((e.ready(dds_ready), False))
                continue
            timeout = 0.0 if runnable else min(end, min(p[1] for p in parked.values())) - now
            ready, fired = self._wait(timeout)
            now = time.monotonic()
            self.waits += 1
            for g in [g for g in members if g in parked]:
                e, deadline = parked[g]
                if ready:
                    dds_ready |= ready & e.bus_pointers
                mine = (e.pointers - e.bus_pointers) & ready | e.ready(dds_ready)
                guard = e.guard_pointer in fired
                if mine or guard or now >= deadline:
                    del parked[g]
                    g.switch((mine, guard))

    def _wait(self, timeout_s: float) -> tuple[frozenset[int], set[int]]:
        """One rcl wait on every parked member's subscriptions and guards.

        A signal shuts every context down and fires every node's guard (each stays fired
        until a wait takes it), so the parked members all wake here.
        """
        parked = [p[0] for p in self._parked.values()]
        if not self._context.ok():  # a signal shut every context down: resume them all
            return frozenset(), {e.guard_pointer for e in parked}
        size = (sum(len(e.handles) for e in parked), len(parked))
        if size[0] > self._ws_size[0] or size[1] > self._ws_size[1]:
            # Grown only: which members are parked varies from wait to wait, and a new wait
            # set costs several waits; unused slots stay empty.
            size = (max(size[0], self._ws_size[0]), max(size[1], self._ws_size[1]))
            try:
                self._ws = _rclpy.WaitSet(size[0], size[1], 0, 0, 0, 0, self._context.handle)
            except _rclpy.RCLError:  # the hub's context was shut down meanwhile
                return frozenset(), {e.guard_pointer for e in parked}
            self._ws_size = size
        ws = self._ws
        ws.clear_entities()
        for e in parked:
            for h in e.handles:
                ws.add_subscription(h)
            ws.add_guard_condition(e.guard)
        ws.wait(max(0, int(timeout_s * 1e9)))
        return (frozenset(ws.get_ready_entities('subscription')),
                set(ws.get_ready_entities('guard_condition')))

    def close(self) -> None:
        """Drop the wait set (before the hub's context is shut down)."""
        self._ws = None
        self._ws_size = (-1, -1)
