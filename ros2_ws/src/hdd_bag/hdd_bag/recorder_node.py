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
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hdd_bag import bag as hbag
from hdd_bag.recorder_config import (  # noqa: F401 - re-exported: the recorder's argv
    SCENARIO_EXPECTATIONS,
    Expectations,
    recorder_command,
    recorder_parameters,
)
from hdd_common import registry
from hdd_common import topics as tp
from hdd_common.describe import (
    RunDescription,
)
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from hdd_common.params import ParameterError, ParamSpec, require, require_positive_finite
from hdd_common.scenario import DISTURBANCES
from hdd_lockstep import pairing
from hdd_lockstep.pairing import check_token_param
from hdd_lockstep.recorder import PEER_TOPICS, RecorderSide
from hdd_ros.node import shutdown
from hdd_ros.params import check_params_files, declare_parameters
from hdd_ros.qos import create_publisher, create_subscription, qos_for


class RecorderNode(Node):
    """The recorder's node: parameters, raw subscriptions and the acknowledgement publisher;
    :class:`hdd_lockstep.recorder.RecorderSide` records into the sink it opens
    (:meth:`open_sink`).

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
        are filled in from the graph's profile (:func:`hdd_ros.qos.qos_for`), so a player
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

    def open_sink(self, path: Path, desc: RunDescription | None) -> hbag.RunBagWriter:
        """The bag the run is written into, open, with the acknowledgement topic."""
        w = hbag.RunBagWriter(path, desc, recorder='hdd_bag.recorder_node',
                              **self.storage_options)
        w.open()
        w.add_topic(tp.RECORDER_ACK, [hbag.qos_from_rclpy(qos_for(tp.RECORDER_ACK))])
        return w

    def resolved(self, topic: str) -> str:
        """The name a graph topic (by its root name) has in this node's namespace."""
        return self.resolve_topic_name(topic.lstrip('/'))


def _info_participant(info) -> bytes:
    return bytes(bytearray(info.endpoint_gid))[:12]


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
        loop = RecorderSide(node, str(path), expect, timeout_s, startup_s, lambda: bool(stop),
                            lambda desc: node.open_sink(path, desc))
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
