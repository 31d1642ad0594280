"""Recorder node: writes one run of the graph into a rosbag2 MCAP bag, in lockstep with the plant.

Console script ``recorder_node``::

    recorder_node --ros-args -p bag_path:=bags/run1

That is all it needs: what the run is (plant model, scenario, plant parameters, controller,
NN configuration, run id) comes from the run's own announcements, the description messages
of the plant, the controller and the NN (:mod:`hdd_common.describe`), which are recorded into
the bag as well and from which the bag metadata is written. Scenario and NN parameters, if
given, are *expectations*: an announcement that differs ends the recorder before step 0 with
one line naming the field (``recorder: invalid parameter nn='off': run <id> announces nn
'paper-sim'``) and exit code 2, and no bag.

Identity. The recorder joins exactly one run: the first whose hello probe it sees once that
plant's description has arrived (or the one named by ``run_id``). The plant's measurement is
pinned to the hello's publisher; its other writers (``/clock``, plant truth, run end, plant
description) must belong to the same DDS participant. Each peer output (``u_linear``,
``u_nn``, ``nn_state``) is pinned to the publisher whose hello answer for this run arrived
first, and the peer's description must come from that publisher's participant. A message of
any other publisher, and anything of another run (another plant's hello or description, a
peer of another graph), is never written: it is counted per topic in ``foreign``. A
well-formed message of the run that is stale, repeated, out of order or beyond the run is
counted in ``ignored``; one that does not decode, carries a non-finite number or an unknown
``frame_id`` in ``malformed``. The counts are stored in the bag's ``hdd_servo.run`` record;
no such message ever stops the recording.

Lockstep. The plant (``wait_for_recorder:=true``) probes with hellos until every required
peer answered. The recorder answers (a ``RecorderAck`` with ``frame_id 'hello/<run id>'``)
only when it has the plant's description of its run, the controller's and (with the NN) the
NN's, every peer output has delivered a hello answer for this run here (a message received
proves its writer sends to the recorder: matching is not symmetric in time), and every
per-sample topic has a matched publisher. The plant's /clock and plant_truth writers are
covered by creating the measurement subscription last (:meth:`RecorderNode.create_endpoints`).
During the run it acknowledges sample k (``RecorderAck`` stamped t_k) as soon as every
per-sample message of k (measurement, u_linear, [u_nn, nn_state,] plant_truth, /clock) is
written; the plant waits for ack(k-1) before integrating step k and for the ack of the last
sample before announcing the run end, so nothing is dropped.

The bag is created when the run starts and finalised (MCAP summary, statistics,
``metadata.yaml``) on the run end, on SIGINT or SIGTERM, when the plant's publisher vanishes,
and after ``timeout_s`` without a message of the run (``startup_timeout_s`` before the run
starts); an existing bag path is refused with a one-line error and exit code 2 before anything
is created. The bag is written in MCAP chunks of at most ``chunk_duration_s`` simulated
seconds (default 0.1) or ``chunk_size_bytes`` (default 1 MiB), each written to the file when
it closes: an acknowledgement means the sample is in the writer (the open chunk), not on
disk, so a SIGKILL, which allows no finalising, loses at most the open chunk, and
``scripts/bag.py recover`` rebuilds a finalised bag from the rest. With ``max_bag_size_bytes``
or ``max_bag_duration_s`` the bag is split into ``NAME_0.mcap``, ``NAME_1.mcap``, ... as
``ros2 bag record --max-bag-size / --max-bag-duration`` splits, each file a complete MCAP
once the next one is opened. The ``ignored``/``foreign``/``malformed`` counts so far are
written after every chunk in which they changed (an MCAP metadata record
``hdd_servo.counts``), so a recovered bag keeps them.

Exit codes: 0 the run was recorded completely; 130 stopped by SIGINT/SIGTERM (the bag holds
every sample up to the stop); 1 the plant vanished, the timeout expired or the recording
failed (the bag is still finalised); 2 an invalid parameter, an existing bag path or an
announcement that contradicts an expectation (one line ``recorder: invalid parameter ...``,
no bag).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hdd_bag import bag as hbag
from hdd_common import registry, wire
from hdd_common import topics as tp
from hdd_common.describe import (
    RunDescription,
    config_to_json,
    description_token,
    run_description,
)
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from hdd_common.params import ParameterError, ParamSpec, require, require_positive_finite
from hdd_common.params_yaml import ros_overrides
from hdd_common.scenario import DISTURBANCES
from hdd_common.stamps import step_to_sec_nanosec
from hdd_lockstep import pairing
from hdd_lockstep.pairing import check_token_param
from hdd_ros.node import shutdown
from hdd_ros.params import check_params_files, declare_parameters
from hdd_ros.qos import create_publisher, create_subscription, qos_for
from hdd_ros.take import participant
from hdd_ros.waiter import InputWaiter

PEER_TOPICS = tuple(t for t in tp.SAMPLE_ORDER if t.publisher in ('controller', 'nn'))
"""Per-sample outputs of the controller and the NN: each answers the plant's hello and is
pinned to the publisher that answered."""
PLANT_TOPICS = tuple(t for t in tp.ALL_TOPICS if t.publisher == 'plant')
"""The plant's writers: the measurement is pinned to the hello's GID, the others to its
participant."""
_PLANT_WRITERS = frozenset(t.name for t in PLANT_TOPICS if t is not tp.MEASUREMENT)
SCENARIO_EXPECTATIONS = ('amplitude_um', 'disturbance', 'duration_s', 'ts_s', 'step_time_s')
"""Scenario fields a recorder can be told to expect (both plant models have them)."""


def recorder_parameters(bag_path: str | Path, scenario: Any = None, nn_config: Any = None, *,
                        run_id: str | None = None, timeout_s: float | None = None,
                        startup_timeout_s: float | None = None,
                        chunk_duration_s: float | None = None,
                        chunk_size_bytes: int | None = None,
                        compression: str | None = None,
                        max_bag_size_bytes: int | None = None,
                        max_bag_duration_s: float | None = None) -> list[str]:
    """``--ros-args`` parameter overrides (``['-p', 'name:=value', ...]``) of a recorder.

    Parameters
    ----------
    bag_path : path-like
        New bag directory (the only required parameter).
    scenario : StepScenario or SpinStandScenario, optional
        Expectations: the run's plant model, ``amplitude_um``, ``disturbance``, ``nn``,
        ``duration_s``, ``ts_s`` and ``step_time_s`` must be these (else exit 2 before step
        0). None: record whatever run is announced.
    nn_config : add-on configuration, optional
        Expectation: the NN announces exactly this configuration (e.g. an ``RbfConfig``).
    run_id : str, optional
        Join only this run (the orchestrator's choice, as the nodes get it).
    timeout_s : float, optional
        Seconds without a message of the run before the recorder gives up (default: the
        node's, 30 s).
    startup_timeout_s : float, optional
        Seconds to wait for the run to start (default: the node's, 120 s).
    chunk_duration_s, chunk_size_bytes, compression : optional
        The bag's MCAP chunking (default: the node's, 100 ms of simulated time, 1 MiB,
        ``'none'``); see :class:`hdd_bag.bag.McapBagStorage`.
    max_bag_size_bytes, max_bag_duration_s : optional
        Split the bag into several files by size or simulated duration (default: the
        node's, 0 = no split).
    """
    p: dict[str, Any] = {'bag_path': str(bag_path)}
    if run_id:
        p['run_id'] = run_id
    if scenario is not None:
        p['plant_model'] = hbag.scenario_dict(scenario)['plant_model']
        p.update({'amplitude_um': float(scenario.amplitude_um),
                  'disturbance': scenario.disturbance, 'nn': scenario.nn,
                  'duration_s': float(scenario.duration_s), 'ts_s': float(scenario.ts_s),
                  'step_time_s': float(scenario.step_time_s)})
    if nn_config is not None:
        p['nn_config_json'] = config_to_json(registry.config_dict(nn_config))
    optional = {'timeout_s': timeout_s, 'startup_timeout_s': startup_timeout_s,
                'chunk_duration_s': chunk_duration_s}
    p.update({k: float(v) for k, v in optional.items() if v is not None})
    if chunk_size_bytes is not None:
        p['chunk_size_bytes'] = int(chunk_size_bytes)
    if compression is not None:
        p['compression'] = str(compression)
    if max_bag_size_bytes is not None:
        p['max_bag_size_bytes'] = int(max_bag_size_bytes)
    if max_bag_duration_s is not None:
        p['max_bag_duration_s'] = float(max_bag_duration_s)
    return ros_overrides(p)


def recorder_command(bag_path: str | Path, scenario: Any = None, nn_config: Any = None, *,
                     run_id: str | None = None, timeout_s: float | None = None,
                     startup_timeout_s: float | None = None,
                     python: str | None = None, run_token: str | None = None,
                     namespace: str = '', **storage: Any) -> list[str]:
    """argv of a recorder process (``python -m hdd_bag.recorder_node ...``).

    Check the path first with :func:`hdd_bag.bag.check_new_bag_path` to fail before any
    process starts; the recorder checks again and exits 2 if the path exists.

    Parameters
    ----------
    bag_path, scenario, nn_config, run_id, timeout_s, startup_timeout_s
        See :func:`recorder_parameters`.
    python : str, optional
        Interpreter (default ``sys.executable``).
    run_token : str, optional
        Record only the run paired by this token (default: the node's,
        :data:`hdd_lockstep.pairing.TOKEN_ENV`).
    namespace : str
        The graph's namespace (``-r __ns:=NS``; '' : the root).
    **storage
        ``chunk_duration_s``, ``chunk_size_bytes``, ``compression``, ``max_bag_size_bytes``,
        ``max_bag_duration_s`` (see :func:`recorder_parameters`).
    """
    args = recorder_parameters(bag_path, scenario, nn_config, run_id=run_id,
                               timeout_s=timeout_s, startup_timeout_s=startup_timeout_s,
                               **storage)
    if run_token is not None:
        args += ros_overrides({'run_token': run_token})
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    return [python or sys.executable, '-m', 'hdd_bag.recorder_node', '--ros-args', *args]


@dataclasses.dataclass(frozen=True)
class Expectations:
    """What the recorder was told to expect (None / empty: anything)."""

    run_id: str = ''
    plant_model: str = ''
    scenario: dict = dataclasses.field(default_factory=dict)
    nn: str = ''
    nn_config: dict | None = None
    nn_config_text: str = ''
    run_token: str = ''

    def check_plant(self, f: Any) -> None:
        """Compare a plant description frame with the expectations.

        Raises
        ------
        ParameterError
            ``parameter NAME=VALUE: run <id> announces NAME <announced>`` for the first
            field that differs.
        """
        rid = f.run_id
        if self.plant_model and self.plant_model != f.plant_model:
            raise _mismatch('plant_model', self.plant_model, rid, f.plant_model)
        announced = json.loads(f.scenario_json)
        for name, want in self.scenario.items():
            got = announced.get(name)
            if got != want:
                raise _mismatch(name, want, rid, got)
        if not f.use_nn and self.nn not in ('', 'off'):
            raise _mismatch('nn', self.nn, rid, 'off')
        if not f.use_nn and self.nn_config is not None:
            raise ParameterError(f'parameter nn_config_json={self.nn_config_text!r}: run '
                                 f'{rid} runs without the NN add-on')

    def check_nn(self, rid: str, f: Any) -> None:
        """Compare an NN description frame with the expectations (see :meth:`check_plant`)."""
        announced = json.loads(f.config_json)
        kind = announced.get('kind') or registry.LEGACY_COMPENSATOR
        if self.nn in registry.compensators():  # a kind: any configuration of it
            if kind != self.nn:
                raise _mismatch('nn', self.nn, rid, kind)
        elif self.nn and self.nn != f.name:
            raise _mismatch('nn', self.nn, rid, f.name)
        if self.nn_config is not None:
            want = self.nn_config.get('kind') or registry.LEGACY_COMPENSATOR
            if kind != want:
                raise ParameterError(f'parameter nn_config_json: run {rid} announces kind '
                                     f'{kind!r}, expected {want!r}')
            for name, want in self.nn_config.items():
                if name == 'kind':
                    continue
                got = announced.get(name)
                if _plain(got) != _plain(want):
                    raise ParameterError(f'parameter nn_config_json: run {rid} announces '
                                         f'{name} {got!r}, expected {want!r}')


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


def _mismatch(name: str, want: Any, rid: str, got: Any) -> ParameterError:
    return ParameterError(f'parameter {name}={want!r}: run {rid} announces {name} {got!r}')


class RecorderNode(Node):
    """The recorder's node: parameters, raw subscriptions and the acknowledgement publisher;
    :class:`_Loop` records.

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).
    """

    PARAMETERS = (
        ParamSpec('bag_path', '', 'bag directory to create (must not exist); required'),
        ParamSpec('run_id', '',
                  'join only the run with this id; empty: the first run whose start '
                  'handshake the recorder sees'),
        ParamSpec('run_token', pairing.default_token(),
                  'record only a run paired by this token (default: the environment variable '
                  f'{pairing.TOKEN_ENV}); empty: only a run without one'),
        ParamSpec('plant_model', '',
                  'expected plant model, a registered one (empty: any)'),
        ParamSpec('amplitude_um', math.nan,
                  'expected step height / sine amplitude of the demand, um (NaN: any)'),
        ParamSpec('disturbance', '',
                  f'expected plant disturbance switch, one of {", ".join(DISTURBANCES)} '
                  '(empty: any)'),
        ParamSpec('nn', '',
                  "expected add-on configuration name (or kind), 'off' for a run without the "
                  'add-on (empty: any)'),
        ParamSpec('nn_config_json', '',
                  'expected add-on configuration, a JSON object of its fields (and its '
                  "'kind'; none: an RBF configuration); each field given must equal the "
                  'announced one (empty: any)'),
        ParamSpec('duration_s', math.nan, 'expected simulated duration, s (NaN: any)'),
        ParamSpec('ts_s', math.nan, 'expected sample period, s (NaN: any)'),
        ParamSpec('step_time_s', math.nan, 'expected time of the demand step, s (NaN: any)'),
        ParamSpec('timeout_s', 30.0,
                  'wall-clock seconds without any message of the run after which the '
                  "recorder finalises the bag and exits 1 (longer than the plant's)"),
        ParamSpec('chunk_duration_s', hbag.DEFAULT_CHUNK_DURATION_S,
                  'simulated seconds one MCAP chunk spans at most; a chunk is written to the '
                  'file when it closes, so a SIGKILL loses at most this much of the run'),
        ParamSpec('chunk_size_bytes', hbag.DEFAULT_CHUNK_SIZE_BYTES,
                  'uncompressed bytes after which a chunk closes at the next sample'),
        ParamSpec('compression', 'none', "MCAP chunk compression, 'none' or 'zstd'"),
        ParamSpec('max_bag_size_bytes', 0,
                  'split the bag into NAME_0.mcap, NAME_1.mcap, ... once a file holds this '
                  'many bytes, at the next sample (0: no split; else at least '
                  f'{hbag.MIN_SPLIT_SIZE_BYTES}), as ros2 bag record --max-bag-size'),
        ParamSpec('max_bag_duration_s', 0.0,
                  'split the bag once a file spans this many simulated seconds (0: no '
                  'split), as ros2 bag record --max-bag-duration'),
        ParamSpec('startup_timeout_s', 120.0,
                  'wall-clock seconds to wait for a run to start before the recorder '
                  "finalises an empty bag and exits 1 (longer than the plant's)"),
    )

    def __init__(self, **kwargs) -> None:
        # No executor spins this node (the loop drives its own wait set): no parameter
        # services, they would leave clients hanging.
        kwargs.setdefault('start_parameter_services', False)
        super().__init__('recorder', **kwargs)
        self.subs: dict[str, Any] = {}
        self.ack_pub = None
        self.storage_options: dict[str, Any] = {}

    # -- configuration ----------------------------------------------------------------------
    def read_config(self) -> tuple[Path, Expectations, tuple[float, float]]:
        """Declare the parameters; return validated ``(bag_path, expectations,
        (timeout_s, startup_timeout_s))``.

        Raises
        ------
        ParameterError
            One line naming the parameter and its value (an existing bag path included).
        """
        g = declare_parameters(self, self.PARAMETERS)
        require(bool(g['bag_path']), 'bag_path', g['bag_path'],
                'the bag directory to create (required)')
        try:
            path = hbag.check_new_bag_path(g['bag_path'])
        except hbag.BagPathError as exc:
            raise ParameterError(f'parameter bag_path={g["bag_path"]!r}: {exc}') from None
        require_positive_finite(g, 'timeout_s', 'startup_timeout_s', 'chunk_duration_s')
        require(g['chunk_size_bytes'] > 0, 'chunk_size_bytes', g['chunk_size_bytes'],
                'a positive number of bytes')
        require(g['compression'] in hbag.COMPRESSIONS, 'compression', g['compression'],
                "'none' or 'zstd'")
        size, duration = g['max_bag_size_bytes'], g['max_bag_duration_s']
        require(size == 0 or size >= hbag.MIN_SPLIT_SIZE_BYTES, 'max_bag_size_bytes', size,
                f'0 (no split) or at least {hbag.MIN_SPLIT_SIZE_BYTES} bytes')
        require(math.isfinite(duration) and duration >= 0.0, 'max_bag_duration_s', duration,
                '0 (no split) or positive and finite simulated seconds')
        self.storage_options = {'chunk_duration_s': float(g['chunk_duration_s']),
                                'chunk_size_bytes': int(g['chunk_size_bytes']),
                                'compression': g['compression'],
                                'max_bag_size_bytes': int(size),
                                'max_bag_duration_s': float(duration)}
        models = tuple(registry.plants())
        require(g['plant_model'] in ('', *models), 'plant_model', g['plant_model'],
                f"one of {', '.join(models)} or empty")
        require(g['disturbance'] in ('', *DISTURBANCES), 'disturbance', g['disturbance'],
                f'one of {", ".join(DISTURBANCES)} or empty')
        scenario = {}
        for name in SCENARIO_EXPECTATIONS:
            v = g[name]
            if isinstance(v, str):
                if v:
                    scenario[name] = v
            elif not math.isnan(v):
                require(math.isfinite(v), name, v, 'finite (NaN: no expectation)')
                scenario[name] = v
        nn = g['nn']
        if nn not in ('', 'off', 'custom'):
            names = registry.compensator_names()
            require(nn in names, 'nn', nn, f"one of {', '.join(names)}, 'custom', 'off' or empty")
        text = g['nn_config_json']
        nn_config = None
        if text:
            try:
                nn_config = json.loads(text)
            except json.JSONDecodeError:
                nn_config = None
            require(isinstance(nn_config, dict), 'nn_config_json', text,
                    "a JSON object of an add-on configuration's fields")
            kind = nn_config.get('kind') or registry.LEGACY_COMPENSATOR
            try:
                cls = registry.compensator(kind).config_type
            except registry.RegistryError as exc:
                raise ParameterError(f'parameter nn_config_json={text!r}: {exc}') from None
            names = {f.name for f in dataclasses.fields(cls)} | {'kind'}
            unknown = sorted(set(nn_config) - names)
            require(not unknown, 'nn_config_json', text,
                    f'{cls.__name__} fields only ({unknown[0] if unknown else ""!r} is not one)')
            require(nn != 'off', 'nn_config_json', text, "empty when nn is 'off'")
        exp = Expectations(run_id=g['run_id'], plant_model=g['plant_model'], scenario=scenario,
                           nn=nn, nn_config=nn_config, nn_config_text=text,
                           run_token=check_token_param(g['run_token']))
        return path, exp, (g['timeout_s'], g['startup_timeout_s'])

    # -- graph ------------------------------------------------------------------------------
    def create_endpoints(self) -> None:
        """Raw subscriptions of every topic of a run, and the ack publisher.

        The measurement subscription is created last, on purpose: DDS announces a
        participant's readers to the others in creation order over a reliable channel, so
        once a hello probe arrives on it the plant has matched every earlier reader too
        (/clock, plant_truth), and none of its first messages can be lost.
        """
        plant = [t for t in tp.SAMPLE_ORDER if t.publisher == 'plant' and t is not tp.MEASUREMENT]
        order = (*tp.DESCRIPTION_TOPICS, tp.RUN_END, *plant, *PEER_TOPICS, tp.MEASUREMENT)
        for t in order:
            self.subs[t.name] = create_subscription(self, t)
        self.ack_pub = create_publisher(self, tp.RECORDER_ACK)

    def offered_qos(self, topic: str, participants: set[bytes] | None = None) -> list:
        """rosbags QoS profiles offered by the live publishers of ``topic`` (those of
        ``participants`` only, if given).

        The RMW reports a remote publisher's history as ``unknown`` with depth 0; those two
        are filled in from the graph's profile (:func:`hdd_common.ros.qos_for`), so a player
        can recreate the publishers.
        """
        try:
            infos = self.get_publishers_info_by_topic(self.resolved(topic))
        except Exception:  # noqa: BLE001 - graph query is best effort
            infos = []
        graph = hbag.qos_from_rclpy(qos_for(hbag.TOPICS_BY_NAME[topic]))
        out = []
        for info in infos:
            if participants is not None and _info_participant(info) not in participants:
                continue
            q = hbag.qos_from_rclpy(info.qos_profile)
            if q.history.name in ('UNKNOWN', 'SYSTEM_DEFAULT'):
                q = q._replace(history=graph.history, depth=graph.depth)
            out.append(q)
        return out

    def has_publisher(self, topic: str, part: bytes) -> bool:
        """Whether a publisher of ``topic`` of participant ``part`` is in the graph."""
        try:
            infos = self.get_publishers_info_by_topic(self.resolved(topic))
        except Exception:  # noqa: BLE001 - graph query is best effort
            return self.count_publishers(self.resolved(topic)) > 0
        return any(_info_participant(i) == part for i in infos)

    def resolved(self, topic: str) -> str:
        """The name a graph topic (by its root name) has in this node's namespace."""
        return self.resolve_topic_name(topic.lstrip('/'))


def _info_participant(info) -> bytes:
    return bytes(bytearray(info.endpoint_gid))[:12]


class _Loop:
    """The recording loop over a wait set of the recorder's subscriptions (no executor: each
    wake-up takes every available message of every topic)."""

    POLL_S = 0.1
    GRAPH_CHECK_S = 0.5
    DRAIN_S = 0.3

    def __init__(self, node: RecorderNode, path: Path, expect: Expectations, timeout_s: float,
                 startup_timeout_s: float, should_stop: Callable[[], bool]) -> None:
        self.node = node
        self.path = path
        self.expect = expect
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.should_stop = should_stop
        self.log = node.get_logger()
        self.subs = list(node.subs.items())
        self.names = [n for n, _ in self.subs]
        self.codecs = [wire.codec(hbag.TOPICS_BY_NAME[n].type) for n in self.names]
        # The lockstep nodes' wait primitive; the recorder takes raw and judges each message
        # itself, because it records every publisher's run, not one pinned input.
        self.waiter = InputWaiter(node, [(hbag.TOPICS_BY_NAME[n], s) for n, s in self.subs])
        self.counts = {k: {} for k in hbag.COUNT_KINDS}
        self.writer: hbag.RunBagWriter | None = None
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
        self.expected = tuple(t.name for t in hbag.per_sample_topics(self.use_nn))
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
                      f'{self.path}')

    def _open(self, desc: RunDescription | None) -> None:
        self.writer = hbag.RunBagWriter(self.path, desc, recorder='hdd_bag.recorder_node',
                                        **self.node.storage_options)
        # the writer's counts are the loop's: written after every chunk in which they change
        for kind, per in self.counts.items():
            setattr(self.writer, kind, per)
        self.writer.open()
        self.writer.add_topic(tp.RECORDER_ACK,
                              [hbag.qos_from_rclpy(qos_for(tp.RECORDER_ACK))])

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

    def finalise(self, status: str) -> hbag.RunBagWriter:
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


class _StopFlag:
    """Set by SIGINT/SIGTERM; the loop polls it (no exception at an arbitrary point)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum, _frame) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder_node`` (see the module docstring for the exit codes)."""
    stop = _StopFlag()
    argv = sys.argv if args is None else args
    try:  # before rcl parses them (its own error is a log line plus a traceback)
        check_params_files('recorder', argv)
        for a, b in zip(argv, argv[1:], strict=False):
            if a in ('-p', '--param') and b.endswith(':=') and b.count(':=') == 1:
                # rcl refuses an empty override with a log line of its own
                raise ParameterError(f'parameter {b[:-2]}=\'\': an empty value (give '
                                     f"{b}\"''\" for an empty string)")
    except ParameterError as exc:
        sys.stderr.write(f'recorder: invalid {exc}\n')
        return EXIT_USAGE
    # Own handlers, not rclpy's: the loop finishes the message in hand, drains what already
    # arrived and finalises the bag instead of being interrupted mid-write.
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - an unreadable parameter file, bad --ros-args
        sys.stderr.write(f'recorder: invalid arguments: {" ".join(str(exc).split())}\n')
        return EXIT_USAGE
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    loop = None
    status = 'error'
    code = None
    try:
        node = RecorderNode()
        try:
            path, expect, (timeout_s, startup_s) = node.read_config()
        except ParameterError as exc:
            sys.stderr.write(f'recorder: invalid {exc}\n')
            return EXIT_USAGE
        node.create_endpoints()
        node.get_logger().info(f'waiting for a run to record into {path}'
                               + (f' (run {expect.run_id})' if expect.run_id else ''))
        loop = _Loop(node, path, expect, timeout_s, startup_s, lambda: bool(stop))
        try:
            status = loop.run()
        except ParameterError as exc:
            sys.stderr.write(f'recorder: invalid {exc}\n')
            status, code = 'error', EXIT_USAGE
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 'interrupted'
    except Exception as exc:  # noqa: BLE001 - finalise the bag whatever went wrong
        sys.stderr.write(f'recorder: error: {type(exc).__name__}: {exc}\n')
        status = 'error'
    finally:
        if loop is not None and code != EXIT_USAGE:
            try:
                w = loop.finalise(status)
                odd = {k: sum(v.values()) for k, v in loop.counts.items()}
                sys.stderr.write(f'recorder: {w.complete_samples} samples ({status}) in '
                                 f'{w.path}; ignored {odd["ignored"]}, foreign '
                                 f'{odd["foreign"]}, malformed {odd["malformed"]}\n')
            except Exception as exc:  # noqa: BLE001 - report, keep the exit code path
                sys.stderr.write(f'recorder: error finalising the bag: {exc}\n')
                status = 'error'
        elif loop is not None and loop.writer is not None and loop.writer.is_open:
            loop.writer.close('error')  # pragma: no cover - expectations fail before the bag
        if loop is not None:
            loop.waiter.destroy()
        # The bag is closed; a hung DDS teardown must not keep the process alive.
        shutdown(node, 'recorder', code if code is not None else
                 EXIT_OK if status == 'complete' else EXIT_FAILURE)
        for s, h in previous.items():
            signal.signal(s, h)
    if code is not None:
        return code
    if status == 'complete':
        return EXIT_OK
    if status == 'interrupted' and stop:
        return EXIT_INTERRUPTED
    return EXIT_FAILURE


if __name__ == '__main__':
    sys.exit(main())
