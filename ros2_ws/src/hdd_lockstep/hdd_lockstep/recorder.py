"""The recorder's side of the lockstep protocol (``hdd_bag.recorder_node`` is its node): which
run it joins, which publishers it pins, when it answers the plant's hello and acknowledges a
sample; what it writes goes to a sink (the bag)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.describe import RunDescription, run_description
from hdd_common.stamps import step_to_sec_nanosec
from hdd_lockstep import pairing
from hdd_lockstep.pairing import description_token
from hdd_ros.take import participant
from hdd_ros.waiter import InputWaiter

__all__ = ['PEER_TOPICS', 'PLANT_TOPICS', 'RecorderSide']

PEER_TOPICS = tuple(t for t in tp.SAMPLE_ORDER if t.publisher in ('controller', 'nn'))
"""Per-sample outputs of the controller and the NN: each answers the plant's hello and is
pinned to the publisher that answered."""
PLANT_TOPICS = tuple(t for t in tp.ALL_TOPICS if t.publisher == 'plant')
"""The plant's writers: the measurement is pinned to the hello's GID, the others to its
participant."""
_PLANT_WRITERS = frozenset(t.name for t in PLANT_TOPICS if t is not tp.MEASUREMENT)


class RecorderSide:
    """The recorder's side of the lockstep protocol: join one run, pin its writers, answer its
    hello when the run is announced completely, acknowledge every sample once it is written.

    The loop runs over a wait set of the recorder's subscriptions (no executor: each wake-up
    takes every available message of every topic). What is written, and where, is the sink's
    business: ``open_sink(description)`` returns a writer with the interface of
    :class:`hdd_bag.writer.RunBagWriter` (``add_topic``, ``write_raw`` returning the samples it
    completed, ``accepts``, ``flush``, ``run_end_samples``, ``complete_samples``,
    ``status()``, ``close(status)``, ``is_open``, ``ts_s`` and the three count dicts).

    Parameters
    ----------
    node : rclpy.node.Node
        With ``subs`` (root topic name -> raw subscription), ``ack_pub``,
        ``offered_qos(topic, participants)``, ``has_publisher(topic, participant)``.
    label : str
        Where the run goes, for log lines (the bag path).
    expect
        Expectations: ``run_id``, ``run_token``, ``check_plant(frame)``,
        ``check_nn(run_id, frame)`` (raising the recorder's one-line error).
    timeout_s, startup_timeout_s : float
        Wall seconds without a message of the run, and before a run starts.
    should_stop : callable
        Polled: a signal arrived.
    open_sink : callable
        ``open_sink(description or None) -> writer`` (see above).
    """

    POLL_S = 0.1
    GRAPH_CHECK_S = 0.5
    DRAIN_S = 0.3

    def __init__(self, node: Any, label: str, expect: Any, timeout_s: float,
                 startup_timeout_s: float, should_stop: Callable[[], bool],
                 open_sink: Callable[[RunDescription | None], Any]) -> None:
        self.node = node
        self.label = label
        self.open_sink = open_sink
        self.expect = expect
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.should_stop = should_stop
        self.log = node.get_logger()
        self.subs = list(node.subs.items())
        self.names = [n for n, _ in self.subs]
        self.codecs = [wire.codec(tp.BY_NAME[n].type) for n in self.names]
        # The lockstep nodes' wait primitive; the recorder takes raw and judges each message
        # itself, because it records every publisher's run, not one pinned input.
        self.waiter = InputWaiter(node, [(tp.BY_NAME[n], s) for n, s in self.subs])
        self.counts = {k: {} for k in tp.COUNT_KINDS}
        self.writer: Any = None
        self.status = 'error'
        # before the run
        self.plants: dict[bytes, tuple[Any, bytes]] = {}  # participant -> description
        self.answers: dict[str, dict[str, bytes]] = {t.name: {} for t in PEER_TOPICS}
        self.peer_descs: dict[str, dict[tuple[bytes, str], tuple[Any, bytes]]] = {
            tp.CONTROLLER_DESCRIPTION.name: {}, tp.NN_DESCRIPTION.name: {}}
        self.refused: set[str] = set()  # runs that do not wait for a recorder
        # the joined run
        self.run_id: str | None = None
        self.plant_gid = b''
        self.plant_part = b''
        self.plant_desc: tuple[Any, bytes] | None = None
        self.use_nn = False
        self.expected: tuple[str, ...] = ()
        self.peer_names: tuple[str, ...] = ()
        self.pins: dict[str, bytes] = {}
        self.nn_checked = False
        self.pending_hello: int | None = None
        self.hello_answered = False
        self.done = False
        self.other_plants: set[str] = set()
        self.last_progress = time.monotonic()
        self.plant_stopped = ''  # the reason of a run end that stopped the run early

    # -- counting ----------------------------------------------------------------------------
    def _count(self, kind: str, name: str) -> None:
        d = self.counts[kind]
        d[name] = d.get(name, 0) + 1

    # -- the run's identity ------------------------------------------------------------------
    def _join(self, rid: str, gid: bytes) -> None:
        f, buf = self.plants[participant(gid)]
        self.expect.check_plant(f)
        self.run_id = rid
        self.plant_gid = gid
        self.plant_part = participant(gid)
        self.plant_desc = (f, buf)
        self.use_nn = bool(f.use_nn)
        self.expected = tuple(t.name for t in tp.per_sample_topics(self.use_nn))
        self.peer_names = tuple(t.name for t in PEER_TOPICS if t.name in self.expected)
        for name in self.peer_names:
            gid_answer = self.answers[name].get(rid)
            if gid_answer is not None:
                self.pins[name] = gid_answer
        self.log.info(f"joined run {rid} ({f.plant_model}, {f.n_samples} samples, NN "
                      f"{'on' if f.use_nn else 'off'}, plant participant "
                      f'{self.plant_part.hex()})')

    def _peer_desc(self, desc_topic: tp.Topic, output: tp.Topic) -> tuple[Any, bytes] | None:
        pin = self.pins.get(output.name)
        if pin is None:
            return None
        return self.peer_descs[desc_topic.name].get((participant(pin), self.run_id))

    def _ready(self) -> bool:
        """The run is announced completely, every peer output answered for this run here, and
        every per-sample topic has a matched publisher."""
        if self.run_id is None:
            return False
        if any(n not in self.pins for n in self.peer_names):
            return False
        if self._peer_desc(tp.CONTROLLER_DESCRIPTION, tp.U_LINEAR) is None:
            return False
        if self.use_nn:
            nn = self._peer_desc(tp.NN_DESCRIPTION, tp.U_NN)
            if nn is None:
                return False
            if not self.nn_checked:
                self.expect.check_nn(self.run_id, nn[0])
                self.nn_checked = True
        return all(self.node.subs[n].get_publisher_count() > 0 for n in self.expected)

    def _start(self) -> None:
        """Create the bag with the run's description and write the announcements into it."""
        ctrl = self._peer_desc(tp.CONTROLLER_DESCRIPTION, tp.U_LINEAR)
        nn = self._peer_desc(tp.NN_DESCRIPTION, tp.U_NN) if self.use_nn else None
        desc = run_description(self.plant_desc[0], ctrl[0], nn[0] if nn else None)
        self._open(desc)
        parts = {self.plant_part, *(participant(g) for g in self.pins.values())}
        w = self.writer
        for name in (*self.expected, tp.RUN_END.name, tp.PLANT_DESCRIPTION.name,
                     tp.CONTROLLER_DESCRIPTION.name,
                     *((tp.NN_DESCRIPTION.name,) if nn else ())):
            w.add_topic(name, self.node.offered_qos(name, parts))
        w.write_raw(tp.PLANT_DESCRIPTION.name, self.plant_desc[1], self.plant_desc[0])
        w.write_raw(tp.CONTROLLER_DESCRIPTION.name, ctrl[1], ctrl[0])
        if nn:
            w.write_raw(tp.NN_DESCRIPTION.name, nn[1], nn[0])
        w.flush()  # channels and descriptions are on file before step 0
        self.log.info(f'recording run {self.run_id} ({", ".join(self.expected)}) to '
                      f'{self.label}')

    def _open(self, desc: RunDescription | None) -> None:
        self.writer = self.open_sink(desc)
        # the writer's counts are the loop's: written after every chunk in which they change
        for kind, per in self.counts.items():
            setattr(self.writer, kind, per)

    def _answer_hello(self) -> None:
        self.node.ack_pub.publish(wire.RECORDER_ACK.hello(self.run_id, self.pending_hello,
                                                          token=self.expect.run_token))
        if not self.hello_answered:
            self.log.info(f'run {self.run_id}: announced and matched; answered the hello')
        self.hello_answered = True
        self.pending_hello = None

    # -- messages ----------------------------------------------------------------------------
    def _handle(self, i: int, buf: bytes, gid: bytes) -> bool:
        """One message; returns whether it belongs to the joined run."""
        name = self.names[i]
        try:
            f = self.codecs[i].decode(buf)
        except wire.WireError:
            if self.run_id is not None and self._is_run_writer(name, gid):
                self._count('malformed', name)
            else:
                self._count('foreign' if self.run_id is not None else 'malformed', name)
            return False
        if name == tp.PLANT_DESCRIPTION.name:
            return self._on_plant_description(f, buf, gid)
        if name in self.peer_descs:
            self.peer_descs[name][(participant(gid), f.run_id)] = (f, buf)
            if self.run_id is not None and f.run_id != self.run_id:
                self._count('foreign', name)
            return False
        fid = getattr(f, 'frame_id', '')
        if name == tp.RUN_END.name and fid and f.run_id == self.run_id \
                and self._is_run_writer(name, gid):  # the plant stopped the run early
            self.plant_stopped = fid
            self.log.error(f'the plant stopped run {self.run_id} after {f.samples} samples: '
                           f'{fid}')
            return True
        if fid:
            rid = wire.hello_run_id(fid)
            if rid is None:
                self._count('malformed' if self._is_run_writer(name, gid) else 'foreign', name)
                return False
            if name == tp.MEASUREMENT.name:
                return self._on_hello(rid, f, gid)
            if name in self.answers:
                self.answers[name].setdefault(rid, gid)
                if self.run_id is None:
                    return False
                if rid != self.run_id:
                    self._count('foreign', name)
                    return False
                pin = self.pins.setdefault(name, gid) if name in self.peer_names else None
                if pin != gid:
                    self._count('foreign', name)  # a second peer answering: the plant refuses
                    return False
                return True
            self._count('foreign', name)
            return False
        if self.run_id is None or not self._is_run_writer(name, gid):
            self._count('foreign', name)
            return False
        if name == tp.RUN_END.name:
            if f.run_id != self.run_id or self.writer is None or \
                    self.writer.run_end_samples is not None:
                self._count('foreign' if f.run_id != self.run_id else 'ignored', name)
                return False
        elif not wire.finite_frame(f):
            self._count('malformed', name)
            return True
        if self.writer is None or (name != tp.RUN_END.name and not self.writer.accepts(name, f)):
            self._count('ignored', name)
            return True
        for k in self.writer.write_raw(name, buf, f):
            ack = wire.RECORDER_ACK.encode(*step_to_sec_nanosec(k, self.writer.ts_s))
            self.node.ack_pub.publish(ack)
            self.writer.write_raw(tp.RECORDER_ACK.name, ack)
        if name == tp.RUN_END.name:
            self.log.info(f'run end: {self.writer.run_end_samples} samples announced, '
                          f'{self.writer.complete_samples} recorded')
        return True

    def _is_run_writer(self, name: str, gid: bytes) -> bool:
        """Whether ``gid`` is the writer of the joined run on topic ``name``."""
        if self.run_id is None:
            return False
        if name == tp.MEASUREMENT.name:
            return gid == self.plant_gid
        if name in self.pins:
            return gid == self.pins[name]
        if name in _PLANT_WRITERS:
            return participant(gid) == self.plant_part
        return False

    def _on_plant_description(self, f: Any, buf: bytes, gid: bytes) -> bool:
        part = participant(gid)
        self.plants[part] = (f, buf)
        if self.run_id is None:
            return False
        if part == self.plant_part and f.run_id == self.run_id:
            return True  # ours again (a late-joining reader gets the latched copy once)
        self._count('foreign', tp.PLANT_DESCRIPTION.name)
        if f.run_id not in self.other_plants:
            self.other_plants.add(f.run_id)
            self.log.warning(f'another plant announces run {f.run_id} (participant '
                             f'{part.hex()}) on this domain; its messages are not recorded')
        return False

    def _on_hello(self, rid: str, f: Any, gid: bytes) -> bool:
        if self.run_id is None:
            token = self.expect.run_token
            if (self.expect.run_id and rid != self.expect.run_id) or not pairing.token_matches(
                    token, wire.hello_token(f.frame_id)):
                self._count('foreign', tp.MEASUREMENT.name)
                return False
            entry = self.plants.get(participant(gid))
            if entry is None or entry[0].run_id != rid:
                return False  # its description is still on the way; the plant probes again
            if not pairing.token_matches(token, description_token(entry[0])):
                self._count('foreign', tp.MEASUREMENT.name)
                return False
            if not entry[0].wait_for_recorder:
                if rid not in self.refused:
                    self.refused.add(rid)
                    self.log.warning(f'run {rid} does not wait for a recorder '
                                     '(wait_for_recorder false); not joining it')
                return False
            self._join(rid, gid)
        elif rid != self.run_id or gid != self.plant_gid:
            self._count('foreign', tp.MEASUREMENT.name)
            return False
        self.pending_hello = f.nanosec
        return True

    # -- waiting -----------------------------------------------------------------------------
    def _take_all(self, ready: set[int] | None = None) -> int:
        """Take every message available (on the subscriptions in ``ready``, if given: the
        wait set is level-triggered, so the others are taken on the next wake-up); returns the
        number that belong to the run."""
        n = 0
        take = self.waiter.take_raw
        for i in range(len(self.subs)):
            if ready is not None and i not in ready:
                continue
            while (r := take(i)) is not None:
                if self._handle(i, *r):
                    n += 1
        w = self.writer
        if w is not None and w.run_end_samples is not None and w.status() == 'complete':
            self.done = True
        return n

    def _wait(self, timeout_s: float) -> set[int]:
        """Block until a subscription has data or ``timeout_s`` passed; the indices of the
        subscriptions with data."""
        return set(self.waiter.wait(timeout_s))

    def run(self) -> str:
        """The loop; returns the run status."""
        t0 = time.monotonic()
        last_msg = t0
        last_graph = t0
        run_end_at: float | None = None
        while True:
            if self.should_stop():
                self._drain()
                return 'interrupted'
            n = self._take_all(self._wait(self.POLL_S))
            now = time.monotonic()
            if self.should_stop():  # a signal that arrived during the wait wins
                continue
            if self.writer is None and self._ready():
                self._start()
            if self.pending_hello is not None and self.writer is not None:
                self._answer_hello()
            if self.done:
                return 'complete'
            if self.plant_stopped:
                self._drain()
                return 'collision' if self.plant_stopped.startswith('collision') else 'error'
            if n:
                last_msg = now
            w = self.writer
            if w is not None and w.run_end_samples is not None:
                run_end_at = run_end_at or now
                if now - run_end_at > min(self.timeout_s, 5.0):
                    self.log.error(f'run end announced {w.run_end_samples} samples but only '
                                   f'{w.complete_samples} arrived')
                    return 'interrupted'
            if self.run_id is None:
                if now - t0 > self.startup_timeout_s:
                    self.log.error(f'no run joined within {self.startup_timeout_s:g} s; '
                                   'finalising an empty bag')
                    return 'timeout'
                continue
            limit = self.timeout_s if self.hello_answered else self.startup_timeout_s
            if now - last_msg > limit:
                self.log.error(f'no message of run {self.run_id} for {limit:g} s; '
                               'finalising the bag')
                return 'timeout'
            if now - last_graph > self.GRAPH_CHECK_S and not n:
                last_graph = now
                if not self.node.has_publisher(tp.MEASUREMENT.name, self.plant_part):
                    self._drain()
                    if self.should_stop():  # Ctrl-C on the whole graph: the plant went first
                        return 'interrupted'
                    self.log.error('the plant vanished; finalising the bag')
                    return 'plant_lost'

    def _drain(self) -> None:
        """Take what already arrived (the last samples before a stop)."""
        end = time.monotonic() + self.DRAIN_S
        while time.monotonic() < end:
            self._wait(0.02)
            if not self._take_all():
                break

    def finalise(self, status: str) -> Any:
        """Close the bag (creating an empty one if the run never started) with ``status``
        and the counts; returns the writer."""
        if self.writer is None:
            desc = run_description(self.plant_desc[0]) if self.plant_desc else None
            self._open(desc)
        w = self.writer
        for kind, per in self.counts.items():
            getattr(w, kind).update(per)
        if w.is_open:
            w.close(status)
        return w
