"""The reactive side of the lockstep protocol (controller, NN): join one run of the same
pairing, answer its probes, one output per measurement, end with the run."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from hdd_common import topics, wire
from hdd_common.exits import EXIT_OK
from hdd_common.params import ParameterError, ParamSpec, require_positive_finite
from hdd_common.stamps import stamp_of
from hdd_lockstep import pairing
from hdd_lockstep.pairing import check_token_param, description_token
from hdd_ros.node import LockstepNode, NodeError, wall_deadline
from hdd_ros.qos import create_publisher, create_subscription
from hdd_ros.take import participant
from hdd_ros.waiter import InputWaiter

__all__ = ['ReactiveNode']


class ReactiveNode(LockstepNode):
    """Base of the controller and NN nodes: one output per measurement, nothing else.

    The loop blocks on the measurement, run-end and plant-description subscriptions (no
    timers, no executor). The node joins exactly one run: the first whose hello it sees (or
    the one named by the ``run_id`` parameter) whose pairing is the node's (the same
    ``run_token``, or none on both sides: :mod:`hdd_lockstep.pairing`), once that plant's
    description has arrived and its ``ts_s`` is the node's. It then pins the measurement and
    the run end to that plant, announces its own description for the run, and answers that
    run's hellos on every output topic without touching the core; hellos of any other run are
    never answered. A measurement of the plant stamped with the next expected t_k goes to
    :meth:`on_sample`; anything else is ignored and counted. The node exits 0 on its run's
    end, 1 if the plant ends the run early (a collision), or stays silent for longer than
    ``startup_timeout_s`` before its first message or ``timeout_s`` afterwards.

    Subclasses set ``ts_s``, ``timeout_s``, ``startup_timeout_s``, ``join_run_id`` and
    ``run_token`` in :meth:`configure` (:meth:`peer_settings`) and call
    :meth:`create_peer_topics`.
    """

    PEER_PARAMS = (
        ParamSpec('timeout_s', 10.0,
                  'wall seconds without any message from the plant during the run after which '
                  'the node gives up and exits 1 (the plant is gone)'),
        ParamSpec('startup_timeout_s', 60.0,
                  'wall seconds to wait for the first message of the plant (its start '
                  'handshake) before giving up and exiting 1'),
        ParamSpec('run_id', '',
                  "join only the run with this id (an orchestrator's choice); empty: the "
                  'first run whose start handshake this node sees'),
        ParamSpec('run_token', pairing.default_token(),
                  'pair with the plant of this run token only (default: the environment '
                  f'variable {pairing.TOKEN_ENV}); empty: only a plant without one '
                  '(hdd_lockstep.pairing)'),
    )

    WARN_IGNORED = 5  # ignored measurements logged one by one; the rest are counted

    ts_s: float
    timeout_s: float
    startup_timeout_s: float
    join_run_id: str = ''
    run_token: str = ''

    def peer_settings(self, values: Mapping[str, Any]) -> None:
        """Take the peer parameters (timeouts, ``run_id``, ``run_token``) from ``values``.

        Raises
        ------
        ParameterError
            A timeout that is not positive and finite, or a malformed ``run_token``.
        """
        require_positive_finite(values, 'timeout_s', 'startup_timeout_s')
        self.timeout_s = values['timeout_s']
        self.startup_timeout_s = values['startup_timeout_s']
        self.join_run_id = values['run_id']
        self.run_token = check_token_param(values['run_token'])

    def create_peer_topics(self, outputs: Sequence[topics.Topic],
                           description: topics.Topic) -> list:
        """Create the subscriptions, the output publishers and the description publisher.

        Parameters
        ----------
        outputs : sequence of Topic
            Output topics (answers to the hello go to each).
        description : Topic
            The topic of this node's description.

        Returns
        -------
        list of Publisher
            The output publishers, in the order of ``outputs``.
        """
        subs = [(t, create_subscription(self, t))
                for t in (topics.MEASUREMENT, topics.RUN_END, topics.PLANT_DESCRIPTION)]
        self._waiter = InputWaiter(self, subs)
        pubs = [create_publisher(self, t) for t in outputs]
        self._outputs = [(p, wire.codec(t.type)) for p, t in zip(pubs, outputs, strict=True)]
        self._pub_desc = create_publisher(self, description)
        self._desc_codec = wire.codec(description.type)
        self.samples = 0
        self.run_id: str | None = None
        self.foreign_hellos = 0
        self._plants: dict[bytes, Any] = {}  # participant -> its latest description
        return pubs

    def description(self) -> tuple:
        """This node's description fields after ``run_id`` (subclass hook)."""
        raise NotImplementedError  # pragma: no cover

    def on_sample(self, sec: int, nanosec: int, y_um: float, d_um: float) -> None:
        """Compute and publish the outputs of one sample (subclass hook)."""
        raise NotImplementedError  # pragma: no cover

    def _on_hello(self, f: Any, gid: bytes) -> None:
        """A probe: join its run if free and paired like this node, answer it if it is this
        node's run."""
        rid = wire.hello_run_id(f.frame_id)
        waiter = self._waiter
        if self.run_id is None:
            if self.join_run_id and rid != self.join_run_id:
                self.foreign_hellos += 1
                return
            theirs = wire.hello_token(f.frame_id)
            desc = self._plants.get(participant(gid))
            if desc is not None and desc.run_id == rid and theirs != description_token(desc):
                theirs = None  # a probe and a description that disagree: no pairing
            if not pairing.token_matches(self.run_token, theirs):
                self.foreign_hellos += 1
                self._not_joining(rid, theirs)
                return
            if desc is None or desc.run_id != rid:
                return  # its description is still on the way; the plant probes again
            if desc.ts_s != self.ts_s:
                raise ParameterError(f'parameter ts_s={self.ts_s!r}: the plant of run {rid} '
                                     f'samples at ts_s={desc.ts_s!r}')
            self.run_id = rid
            waiter.pins[0] = gid
            self._plant = participant(gid)
            self._pub_desc.publish(self._desc_codec.encode(0, 0, rid, *self.description(),
                                                           frame_id=self.run_token))
            self.get_logger().info(f'joined run {rid}'
                                   + (f' (run_token {self.run_token})' if self.run_token
                                      else ''))
        elif rid != self.run_id or gid != waiter.pins[0]:
            self.foreign_hellos += 1  # serving a run already: never answer another plant
            return
        for pub, codec in self._outputs:
            pub.publish(codec.hello(rid, f.nanosec, token=self.run_token))

    def _not_joining(self, rid: str | None, theirs: str | None) -> None:
        """Say once per run why this node does not join it (another pairing)."""
        seen = self.__dict__.setdefault('_refused_runs', set())
        if rid in seen or len(seen) > 100:
            return
        seen.add(rid)
        what = ('a run_token that disagrees with its description' if theirs is None
                else f'run_token {theirs!r}' if theirs else 'no run_token')
        mine = f'run_token {self.run_token!r}' if self.run_token else 'no run_token'
        self.get_logger().info(f'not joining run {rid}: it is paired by {what}, this node by '
                               f'{mine}')

    def run(self) -> int:
        """The reactive loop (see the class docstring); returns the exit code."""
        waiter = self._waiter
        log = self.get_logger()
        k = 0
        sec, nanosec = stamp_of(0, self.ts_s)
        heard = False
        deadline = wall_deadline(self.startup_timeout_s)
        while True:
            ready = waiter.wait(min(deadline - time.monotonic(), 3600.0))
            if not ready:
                if time.monotonic() < deadline:
                    continue
                limit = self.timeout_s if heard else self.startup_timeout_s
                state = f'after sample {k - 1}' if k else 'before the run'
                raise NodeError(f'no message on {waiter.shown[0]} for {limit:g} s '
                                f'(wall) {state}: the plant is gone')
            progressed = False
            for i in ready:
                while (r := waiter.take(i)) is not None:
                    f, gid = r
                    if i == 2:  # a plant description
                        self._plants[participant(gid)] = f
                    elif i == 1:  # a run end
                        if self.run_id is None or f.run_id != self.run_id or (
                                participant(gid) != self._plant):
                            waiter.foreign[topics.RUN_END.name] += 1
                            continue
                        if f.frame_id:  # the plant stopped the run early
                            raise NodeError(f'the plant stopped run {self.run_id} after '
                                            f'{f.samples} samples: {f.frame_id}')
                        return self._end(f.samples)
                    elif f.frame_id:
                        if wire.hello_run_id(f.frame_id) is None:
                            waiter.malformed[topics.MEASUREMENT.name] += 1
                            continue
                        self._on_hello(f, gid)
                        progressed = progressed or self.run_id is not None
                    elif self.run_id is None:
                        waiter.foreign[topics.MEASUREMENT.name] += 1
                    elif f.sec == sec and f.nanosec == nanosec and wire.finite_frame(f):
                        self.on_sample(sec, nanosec, f.y_um, f.d_um)
                        self.samples += 1
                        k += 1
                        sec, nanosec = stamp_of(k, self.ts_s)
                        progressed = True
                        break  # the next measurement follows this answer: no take for it now
                    else:
                        waiter.ignored[topics.MEASUREMENT.name] += 1
                        if waiter.ignored[topics.MEASUREMENT.name] <= self.WARN_IGNORED:
                            log.warning(f'ignored a measurement stamped '
                                        f'{f.sec}.{f.nanosec:09d} while awaiting sample {k}'
                                        + (' (further ones are only counted)'
                                           if waiter.ignored[topics.MEASUREMENT.name]
                                           == self.WARN_IGNORED else ''))
            if progressed:
                heard = True
                deadline = wall_deadline(self.timeout_s)

    def progress(self) -> str:
        """``' after N samples of run R'`` once joined."""
        if getattr(self, 'run_id', None) is None:
            return ' before joining a run'
        return f' after {self.samples} samples of run {self.run_id}'

    def _end(self, n: int) -> int:
        if n != self.samples:
            raise NodeError(f'run {self.run_id} ended after {n} samples but {self.samples} '
                            'were processed')
        counts = self._waiter.counts()
        odd = {k: sum(v.values()) for k, v in counts.items()}
        self.get_logger().info(
            f'run {self.run_id} ended after {n} samples; ignored {odd["ignored"]}, foreign '
            f'{odd["foreign"]} (hellos of other runs {self.foreign_hellos}), malformed '
            f'{odd["malformed"]}')
        return EXIT_OK


