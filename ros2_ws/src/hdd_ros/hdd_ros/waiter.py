"""The lockstep primitive: a hand-driven rcl wait set over raw subscriptions.

:class:`InputWaiter` takes every message with its publisher's GID (:mod:`hdd_ros.take`),
decodes it with the topic's codec (:mod:`hdd_common.wire`), pins a subscription to the
publisher that joined the run and counts everything it does not use; its
:meth:`InputWaiter.wait_stamped` waits for the message stamped k on several subscriptions.
The executor rebuilds its wait set on every spin and costs about twice as much. Under a
:class:`hdd_ros.cooperative.Hub` (nodes composed on one thread) a wait parks the node in the
hub instead of blocking the thread, and the per-sample topics come through the hub's
intra-process bus (:mod:`hdd_ros.local`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition

from hdd_common import topics, wire
from hdd_ros.cooperative import active_hub
from hdd_ros.take import RawTaker

__all__ = ['REMOTE_CHECK_EVERY', 'InputWaiter', 'LockstepTimeoutError']

REMOTE_CHECK_EVERY = 16
"""Takes between two looks at a bus subscription's matched publishers (2-5 us a look)."""


class LockstepTimeoutError(RuntimeError):
    """A required input did not arrive within the wall-clock timeout.

    Attributes
    ----------
    topics : tuple of str
        The topics still missing.
    step : int or None
        The awaited sample index (None during the start handshake).
    """

    def __init__(self, missing: Sequence[str], step: int | None, timeout_s: float,
                 what: str = '', hint: str = '') -> None:
        self.topics = tuple(missing)
        self.step = step
        self.timeout_s = timeout_s
        where = f'for step {step}' if step is not None else (what or 'before the run')
        super().__init__(f'timeout: no message on {", ".join(self.topics)} {where} within '
                         f'{timeout_s:g} s (wall)' + (f'; {hint}' if hint else ''))


class InputWaiter:
    """A hand-driven rcl wait set over raw subscriptions plus the SIGINT/SIGTERM guard.

    Every message is taken with its publisher's GID (:class:`RawTaker`) and decoded by the
    topic's codec (:mod:`hdd_common.wire`). A subscription can be *pinned* to the publisher
    that joined the run (:attr:`pins`): a message from any other publisher is never decoded,
    only counted in :attr:`foreign`.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscriptions.
    subscriptions : sequence of (Topic, Subscription)
        The topic and a subscription of it created with ``raw=True``.
    passive : iterable of str
        Topics that never wake the waiting thread: they are only drained (taken without
        blocking) at the end of every :meth:`wait_stamped`, unless awaited. The plant collects
        ``nn_state`` this way: it is published right after ``u_nn``, and a wake-up of its own
        would cost the loop a context switch per sample.

    Attributes
    ----------
    pins : dict of int to bytes
        Subscription index -> GID of the only publisher whose messages count.
    ignored : dict of str to int
        Per topic, well-formed messages of the pinned publisher that :meth:`wait_stamped`
        discarded: stale, future or duplicated stamps (never applied).
    foreign : dict of str to int
        Per topic, messages from a publisher other than the pinned one (never decoded).
    malformed : dict of str to int
        Per topic, messages that do not decode, or carry non-finite numbers or an unknown
        ``frame_id`` (never applied).
    late_hellos : int
        Handshake messages that arrived after the handshake (harmless, not counted as faults).
    shown : list of str
        The subscriptions' resolved names (with the node's namespace), for messages.
    on_foreign : callable or None
        ``on_foreign(index, buffer, gid)``, called for each message of a publisher other than
        the pinned one before it is dropped (the plant checks it for a second answer to its
        run: a collision).
    """

    def __init__(self, node: Node, subscriptions: Sequence[tuple[topics.Topic, Any]],
                 passive: Iterable[str] = ()) -> None:
        self._context = node.context
        self.topics = [t for t, _ in subscriptions]
        self.names = [t.name for t in self.topics]
        self._subs = [sub for _, sub in subscriptions]
        self._handles = [sub.handle for sub in self._subs]
        self._pointers = [h.pointer for h in self._handles]
        self._codecs = [wire.codec(t.type) for t in self.topics]
        passive = set(passive)
        self._passive = [i for i, n in enumerate(self.names) if n in passive]
        self._active = [i for i, n in enumerate(self.names) if n not in passive]
        self._guard = SignalHandlerGuardCondition(node.context)
        self._ws = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, node.context.handle)
        self._taker = RawTaker()
        self._entities: dict[tuple[int, ...], Any] = {}  # a hub's view of each index set
        # Composed under a hub: the per-sample topics come through its bus (hdd_ros.local).
        hub = active_hub()
        bus = hub.bus if hub is not None else None
        self._local = [bus.subscribe(node, sub) if bus is not None and bus.eligible(t)
                       else None for t, sub in subscriptions]
        self._owners = [bus.owners(node, sub) if q is not None else None
                        for q, (_, sub) in zip(self._local, subscriptions, strict=True)]
        self._dds_ready = bus.dds_ready if bus is not None else set()
        # Per bus subscription: a publisher of another process is matched (take from DDS at
        # every take, as a node process does), looked at every REMOTE_CHECK_EVERY takes.
        self._remote = [False] * len(self._subs)
        self._remote_left = [0] * len(self._subs)
        self._last = -1
        self.pins: dict[int, bytes] = {}
        self.ignored = dict.fromkeys(self.names, 0)
        self.foreign = dict.fromkeys(self.names, 0)
        self.malformed = dict.fromkeys(self.names, 0)
        self.late_hellos = 0
        self.shown = [getattr(sub, 'topic_name', n) for sub, n in zip(self._subs, self.names,
                                                                        strict=True)]
        self.on_foreign: Callable[[int, bytes, bytes], None] | None = None

    def destroy(self) -> None:
        """Release the guard condition (the wait set goes with the object)."""
        self._guard.destroy()

    def index(self, name: str) -> int:
        """Position of topic ``name`` in the wait set."""
        return self.names.index(name)

    def counts(self) -> dict[str, dict[str, int]]:
        """``{'ignored': ..., 'foreign': ..., 'malformed': ...}``, each per topic."""
        return {'ignored': dict(self.ignored), 'foreign': dict(self.foreign),
                'malformed': dict(self.malformed)}

    def take_raw(self, i: int) -> tuple[bytes, bytes] | None:
        """``(serialized message, publisher GID)`` from subscription ``i``, or None.

        On a hub's bus the messages of other processes come first (when a wait reported
        them, or while a publisher of another process is matched; DDS copies of local
        messages are dropped), then the local ones."""
        q = self._local[i]
        if q is None:
            return self._taker.take(self._pointers[i])
        pointer = self._pointers[i]
        left = self._remote_left[i]
        if left:
            self._remote_left[i] = left - 1
        else:
            self._remote_left[i] = REMOTE_CHECK_EVERY - 1
            self._remote[i] = self._subs[i].get_publisher_count() > len(self._owners[i])
        if self._remote[i] or pointer in self._dds_ready:
            owners = self._owners[i]
            while (r := self._taker.take(pointer)) is not None:
                if r[1] not in owners:
                    return r
            self._dds_ready.discard(pointer)
        return q.popleft() if q else None

    def take(self, i: int) -> tuple[Any, bytes] | None:
        """``(frame, publisher GID)`` of the next message of subscription ``i`` that is from
        its pinned publisher (if any) and decodes; None when there is none left. Everything
        else taken on the way is counted."""
        name = self.names[i]
        pin = self.pins.get(i)
        while (r := self.take_raw(i)) is not None:
            buf, gid = r
            if pin is not None and gid != pin:
                self.foreign[name] += 1
                if self.on_foreign is not None:
                    self.on_foreign(i, buf, gid)
                continue
            try:
                return self._codecs[i].decode(buf), gid
            except wire.WireError:
                self.malformed[name] += 1
        return None

    def wait(self, timeout_s: float, include: Iterable[int] = (),
             only: Sequence[int] | None = None) -> list[int]:
        """Block until an active subscription has data or ``timeout_s`` passed.

        Parameters
        ----------
        timeout_s : float
            Wall-clock limit (s).
        include : iterable of int
            Passive subscriptions to wait on this time as well.
        only : sequence of int, optional
            Wait on these subscriptions only (and the signal guard).

        Returns
        -------
        list of int
            Indices of the subscriptions with data (empty at the timeout). Under a
            :class:`~hdd_ros.cooperative.Hub` they are the ones to take from (their local
            queue or their DDS history); callers take until nothing is left.

        Raises
        ------
        ExternalShutdownException
            On SIGINT/SIGTERM (rclpy's handler triggers the guard and shuts the context down).
        """
        idx = (list(only) if only is not None
               else [*self._active, *(i for i in include if i in self._passive)])
        hub = active_hub()
        if hub is not None:  # composed on one thread: the other nodes run meanwhile
            # (a signal fires the guard of every parked node: no context check needed)
            key = tuple(idx)
            entities = self._entities.get(key)
            if entities is None:
                entities = self._entities[key] = hub.entities(
                    [self._handles[i] for i in idx], [self._pointers[i] for i in idx],
                    self._guard.handle, [self._local[i] for i in idx])
            ready, fired = hub.park(entities, timeout_s)
            if fired:
                raise ExternalShutdownException()
            return [i for i in idx if self._pointers[i] in ready]
        ws = self._ws
        ws.clear_entities()
        for i in idx:
            ws.add_subscription(self._handles[i])
        ws.add_guard_condition(self._guard.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        if ws.get_ready_entities('guard_condition') or not self._context.ok():
            raise ExternalShutdownException()
        ready = ws.get_ready_entities('subscription')
        return [i for i in idx if self._pointers[i] in ready]

    def wait_stamped(self, expected: Mapping[int, tuple[int, int]], timeout_s: float,
                     step: int | None = None,
                     on_message: Callable[[int, Any], None] | None = None,
                     ) -> dict[int, Any]:
        """Wait for one message with a given stamp on each of several subscriptions.

        Every message taken on the way that is not an awaited one (another stamp, or a second
        copy of an awaited stamp) is discarded and counted in :attr:`ignored`; messages of
        other publishers in :attr:`foreign`, undecodable or non-finite ones in
        :attr:`malformed`. Messages on subscriptions not in ``expected`` are handed to
        ``on_message`` (the plant collects ``nn_state`` that way) or discarded.

        Parameters
        ----------
        expected : mapping of int to (int, int)
            Subscription index -> awaited stamp ``(sec, nanosec)``.
        timeout_s : float
            Wall-clock limit for the whole wait.
        step : int, optional
            Sample index, for the timeout message.
        on_message : callable, optional
            ``on_message(index, frame)`` for messages on subscriptions not in ``expected``.

        Returns
        -------
        dict of int to frame
            The awaited message of every subscription in ``expected``.

        Raises
        ------
        LockstepTimeoutError
            Naming the topics still missing and the step.
        ExternalShutdownException
            On SIGINT/SIGTERM.
        """
        got: dict[int, Any] = {}
        deadline = time.monotonic() + timeout_s
        while len(got) < len(expected):
            pending = [i for i in expected if i not in got]
            # Sleep on the input that completed the previous sample only: the others have
            # usually arrived by then and are taken without a second wake-up (a context switch
            # and an rmw wait cost tens of us here).
            last = self._last
            only = [last] if last in pending and len(pending) > 1 else pending
            ready = self.wait(deadline - time.monotonic(), only=only)
            for i in pending:  # non-blocking for the ones not waited on
                if i in ready or i not in only:
                    self._drain(i, expected[i], got, on_message)
            if len(got) == len(expected):
                if len(pending) == 1:
                    self._last = pending[0]
                break
            if time.monotonic() >= deadline:
                missing = [self.shown[i] for i in expected if i not in got]
                raise LockstepTimeoutError(missing, step, timeout_s)
        for i in range(len(self._subs)):
            if i not in expected:
                self._drain(i, None, got, on_message)
        return got

    def _drain(self, i: int, stamp: tuple[int, int] | None, got: dict,
               on_message: Callable[[int, Any], None] | None) -> None:
        """Take the messages of subscription ``i`` up to the one stamped ``stamp`` (kept), or
        every message (``stamp`` None). Whatever follows the awaited message stays queued for
        the next wait: in the lockstep nothing does, and one take that finds nothing is the
        commonest cost of a sample otherwise."""
        name = self.names[i]
        while (r := self.take(i)) is not None:
            f = r[0]
            if f.frame_id:
                if wire.hello_run_id(f.frame_id) is not None:
                    self.late_hellos += 1
                else:
                    self.malformed[name] += 1
            elif not wire.finite_frame(f):
                self.malformed[name] += 1
            elif stamp is None:
                if on_message is not None:
                    on_message(i, f)
            elif f.sec == stamp[0] and f.nanosec == stamp[1] and i not in got:
                got[i] = f
                return
            else:
                self.ignored[name] += 1


