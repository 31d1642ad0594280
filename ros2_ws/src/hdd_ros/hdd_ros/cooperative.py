"""Several lockstep nodes on one thread: each node's loop a greenlet, one wait set for all.

In a composed process (:mod:`hdd_bringup.compose`) every node would otherwise block in a thread
of its own: each sample then costs a futex wake-up and a GIL hand-over per delivery, several
times the Python work itself. Fast DDS delivers between endpoints of one process synchronously
(the publishing call puts the sample into the reader's history), so when one node publishes,
the next node's input is there already. A :class:`Hub` therefore runs the nodes as greenlets
of one thread: a node that would block in :meth:`hdd_ros.waiter.InputWaiter.wait` *parks*
instead (:meth:`Hub.park`), and the hub waits once, on every parked node's subscriptions and
signal guard together, then resumes each node whose inputs (or guard, or deadline) are ready.
In the lockstep the hub need not even wait: it resumes a node on speculation once another has
made progress (:class:`Hub`). The nodes run exactly the code they run as processes; only the
place where they block moves.

Every node keeps its own context and participant: a parked node is resumed with subscriptions
of its own to take from (the ready ones after a wait, its first one on speculation) and
whether its guard fired, or with nothing at its deadline. The hub's wait set belongs to a context
of its own (no node, so no DDS participant), which rclpy's SIGINT/SIGTERM handler shuts down
with the others: the hub then resumes every parked node, whose wait raises
``ExternalShutdownException`` as it would in a process of its own.

``greenlet`` is optional: without it :data:`AVAILABLE` is False and the composed process runs
its nodes in threads.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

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


class _Entities:
    """What a member waits on: subscription handles, their pointers, its guard (handle and
    pointer) and the first pointer alone (the guess); made once per index set."""

    __slots__ = ('first', 'guard', 'guard_pointer', 'handles', 'pointers')

    def __init__(self, handles, pointers, guard) -> None:
        self.handles, self.pointers = tuple(handles), frozenset(pointers)
        self.first = frozenset(pointers[:1])
        self.guard, self.guard_pointer = guard, guard.pointer


class Hub:
    """Runs callables as greenlets of the calling thread, parking them on their inputs.

    Two ways to resume a parked member:

    * **after a wait**: one rcl wait on every parked member's subscriptions and guards; each
      member with a ready subscription, a fired guard or a passed deadline is resumed with
      what its own wait set would have reported;
    * **on speculation**: a member that parked before another one *made progress* (took a
      message, then parked again or finished) is resumed at once, as if the first of its
      subscriptions had data, without a wait. In the lockstep that is exactly what happened:
      the plant's measurement is in the peers' readers when they are resumed, their outputs in
      the plant's, so a sample passes through the nodes with no wait at all. A wrong guess
      costs the member one take that finds nothing (a few us, against about 20 us for a
      wait) and parks it again, without progress, so no member is resumed twice on one
      guess and a graph that waits for another process (a recorder's ack) falls back to waits.

    The callers treat a reported subscription as one to *try* (:meth:`InputWaiter.wait`'s
    callers take until nothing is left); a signal is noticed at the next wait, or by a take
    or publish that fails on the shut-down context, which the nodes already report as an
    interruption.

    Parameters
    ----------
    context : rclpy.context.Context
        An initialised context of the hub's own (no node needed): its wait set waits on every
        parked node's subscriptions and guards. Its shutdown (a signal) resumes every node.
    """

    def __init__(self, context: Any) -> None:
        if greenlet is None:
            raise RuntimeError(UNAVAILABLE_REASON)
        self._context = context
        self._root = greenlet.getcurrent()
        self._members: list[Any] = []
        # member -> (what it waits on, its deadline, the epoch it parked at)
        self._parked: dict[Any, tuple[_Entities, float, int]] = {}
        self._ws = None
        self._ws_size = (-1, -1)
        self._epoch = 0  # progress events: a member took something before it parked again
        self.waits = 0
        self.guesses = 0

    def spawn(self, run: Callable[[], Any]) -> Any:
        """A new member running ``run()``; it starts at the next :meth:`run_for`. Returns its
        greenlet (``dead`` once ``run`` returned or raised; an exception propagates out of
        :meth:`run_for`, so ``run`` should catch its own)."""
        g = greenlet.greenlet(run, parent=self._root)
        g.hdd_hub = self
        self._members.append(g)
        return g

    @staticmethod
    def entities(handles: Sequence[Any], pointers: Sequence[int], guard: Any) -> _Entities:
        """The argument of :meth:`park` for these subscription ``handles`` (their
        ``pointers``, in order) and ``guard`` (a guard-condition handle); keep and reuse it."""
        return _Entities(handles, pointers, guard)

    def park(self, entities: _Entities, timeout_s: float,
             progressed: bool = True) -> tuple[frozenset[int], bool]:
        """Block the calling member until one of its subscriptions (``entities``) has data,
        its guard fired (a signal fires every node's) or ``timeout_s`` passed; the other
        members run meanwhile. ``progressed``: the member took a message since it last parked.

        Returns
        -------
        ready : frozenset of int
            Pointers of the subscriptions to take from (ready after a wait, or the first one
            on speculation); empty at the deadline.
        guard_fired : bool
        """
        me = greenlet.getcurrent()
        if getattr(me, 'hdd_hub', None) is not self:
            raise RuntimeError('Hub.park called outside a member of this hub')
        if progressed:
            self._epoch += 1
        self._parked[me] = (entities, time.monotonic() + max(0.0, timeout_s)
                            if math.isfinite(timeout_s) else math.inf, self._epoch)
        return self._root.switch()

    def alive(self) -> bool:
        """Whether a member has not finished yet."""
        return any(not g.dead for g in self._members)

    def run_for(self, seconds: float) -> None:
        """Schedule the members for about ``seconds`` (less once every member finished).

        New members start first; then, round by round, the members to resume on speculation
        (class docstring) are resumed in the order they were spawned, or, when there are none,
        one wait (at most until the earliest deadline, or the end of ``seconds``) resumes each
        member with something to do.
        """
        end = time.monotonic() + seconds
        for g in self._members:
            if not g.dead and not g and g not in self._parked:  # not started yet
                g.switch()
                self._epoch += 1
        parked = self._parked
        members = self._members
        while parked:
            now = time.monotonic()
            if now >= end:
                return
            epoch = self._epoch
            guesses = [g for g in members if g in parked and parked[g][2] < epoch]
            if guesses and (self.guesses & 31 or self._context.ok()):
                self.guesses += 1
                for g in guesses:
                    e, deadline, _ = parked.pop(g)
                    g.switch((e.first if now < deadline else frozenset(), False))
                    if g.dead:
                        self._epoch += 1
                continue
            ready, fired = self._wait(min(end, min(p[1] for p in parked.values())) - now)
            now = time.monotonic()
            self.waits += 1
            for g in [g for g in members if g in parked]:
                e, deadline, _ = parked[g]
                mine = e.pointers & ready
                guard = e.guard_pointer in fired
                if mine or guard or now >= deadline:
                    del parked[g]
                    g.switch((mine, guard))
                    if g.dead:
                        self._epoch += 1

    def _wait(self, timeout_s: float) -> tuple[frozenset[int], set[int]]:
        """One rcl wait on every parked member's subscriptions and guards.

        A signal shuts every context down and fires every node's guard (each stays fired
        until a wait takes it), so the parked members all wake here.
        """
        parked = [p[0] for p in self._parked.values()]
        if not self._context.ok():  # a signal shut every context down: resume them all
            return frozenset(), {e.guard_pointer for e in parked}
        size = (sum(len(e.handles) for e in parked), len(parked))
        if size != self._ws_size:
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
