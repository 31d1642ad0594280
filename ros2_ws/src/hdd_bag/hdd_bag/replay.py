"""Replay a recorded run: republish it as ``ros2 bag play`` does, or drive a live NN node with
its measurements.

``scripts/replay.py BAG`` (console script ``replay_bag``) republishes on the environment's
``ROS_DOMAIN_ID`` with the environment's discovery settings, as ``ros2 bag play`` does;
``--private-domain`` republishes on a private ``ROS_DOMAIN_ID`` reserved the way
``run_graph.py`` reserves one (:func:`hdd_bringup.graph.reserve_domain_id`, localhost discovery,
:func:`graph_environment`), ``--domain-id N`` on domain N, used as it is, *without* a
reservation (it is the domain of someone else's graph or tools, which may hold the reservation
themselves). The drive (``--drive nn``) runs on a private reserved domain unless
``--domain-id`` is given.

The republish sends the bag's messages in sample order (measurement, /clock, plant_truth,
u_linear, u_nn, nn_state of each sample, the run end last) with their recorded stamps and a
``/clock`` message per sample at the recorded simulated time, on the graph's topics and QoS,
as the serialized bytes stored in the bag; ``--start-offset S`` starts at the first sample at
or after S s, ``--loop`` starts again at the end until interrupted, ``--topics`` chooses the
topics, ``--foxglove [[HOST:]PORT]`` also serves them over the Foxglove WebSocket protocol
(:mod:`hdd_bag.foxglove_view`). It first waits (``--wait-timeout``, default 30 s) until the
measurement topic has ``--wait-subscribers`` subscribers (default 1; with ``--foxglove`` a
Foxglove client subscribed to the measurements counts too) and every subscriber discovered on
a republished topic is matched, saying so in one line, and fails with one line and exit 1 if
none came: nothing is reported as replayed that nobody received. Pacing:

* default, as fast as the subscribers take it: after every ``--window`` samples (default 10)
  each publisher waits until all its matched reliable subscriptions acknowledged what it sent
  (``Publisher.wait_for_all_acked``), so no more than a window is ever in flight and a
  subscriber with the graph's keep-last depth (:data:`~hdd_common.topics.LOCKSTEP_QOS_DEPTH`)
  loses nothing unless its application falls that many samples behind (DDS acknowledges
  reception, not the application's take). The replay process gives its writers a 1 ms
  heartbeat period (a Fast DDS default profile, unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is
  set already), since acknowledgements only come on heartbeats (default 3 s);
* ``--rate R``: sample k goes out at wall time (t_k - t_start) / R after the start (R = 1 is
  real time).

``scripts/replay.py BAG --drive nn --out NEW_BAG [--config NAME | --config-json JSON]`` is a
master of the lockstep protocol (:class:`hdd_common.ros.LockstepMaster`): it picks a run id,
announces a ``PlantDescription`` with ``plant_model 'replay'`` (its ``scenario_json`` names the
source bag and run), starts an ``nn_node`` with the recorded (or the given) RBF configuration
and that run id (or, with ``--use-running-node``, takes the one that joins), pins the NN's
outputs to the node whose hello answers came first, and checks that the NN description of the
run from that node's participant equals the requested configuration. Then, open loop,
measurement(k) exactly as recorded, wait for u_nn(k) and nn_state(k) of the pinned node (any
other publisher's messages are counted and never used), next sample; the run end last.
``NEW_BAG`` holds both descriptions, the measurements, /clock and the node's outputs (same
format as the recorder's; ``plant_model 'replay'``, ``hdd_servo.run.extra.replay_of``). With the
recorded configuration the recorded u_NL is reproduced exactly (tests check 1e-12). A drive
that fails before its first sample leaves no bag; one that fails later leaves a bag whose run
status is ``error`` (the message in ``extra.error``), which the analysis refuses.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from hdd_bag import bag as hbag
from hdd_bag.foxglove_view import FoxgloveView, ViewError, parse_endpoint
from hdd_bringup.processes import die_with, stop_groups
from hdd_common import registry, wire
from hdd_common import topics as tp
from hdd_common.describe import (
    config_to_json,
    new_run_id,
    run_description,
    to_jsonable,
)
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK
from hdd_common.stamps import NS_PER_S, ns_to_step, step_to_ns, step_to_sec_nanosec
from hdd_lockstep import pairing

SAMPLE_ORDER = tp.SAMPLE_ORDER  # a sample's messages, as the plant and its peers publish them
DEFAULT_TOPICS = tuple(t.name for t in (*SAMPLE_ORDER, tp.RUN_END) if t is not tp.RECORDER_ACK)


class ReplayError(RuntimeError):
    """The replay could not be done (one line for the user)."""


# --------------------------------------------------------------------------------------------
# the domain
# --------------------------------------------------------------------------------------------

@contextlib.contextmanager
def replay_domain(domain_id: int | None = None) -> Iterator[int]:
    """Run the ``with`` block on a ROS domain: a reserved private one (default) or
    ``domain_id`` (shared, not reserved). This process's environment is set as
    :func:`hdd_bringup.graph.ros_environment` sets a graph process's (localhost discovery) and
    restored afterwards; processes started inside inherit it."""
    from hdd_bringup.graph import reserve_domain_id

    with contextlib.ExitStack() as stack:
        did = domain_id if domain_id is not None else stack.enter_context(reserve_domain_id())
        with graph_environment(did):
            yield did


@contextlib.contextmanager
def graph_environment(domain_id: int) -> Iterator[None]:
    """This process's ROS environment as a graph process's on ``domain_id``
    (:func:`hdd_bringup.graph.ros_environment`: localhost discovery, ``ROS_LOCALHOST_ONLY``
    unset) for the ``with`` block, restored afterwards."""
    from hdd_bringup.graph import ros_environment

    env = ros_environment(domain_id)
    keys = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY',
            'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER')
    old = {k: os.environ.get(k) for k in keys}
    for k in keys:
        if k in env:
            os.environ[k] = env[k]
        else:
            os.environ.pop(k, None)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def environment_domain_id() -> int:
    """The environment's ``ROS_DOMAIN_ID`` (0 if unset, as ROS 2 takes it): where ``ros2 bag
    play`` publishes.

    Raises
    ------
    ValueError
        ``ROS_DOMAIN_ID`` is set to something other than a domain id (0..232).
    """
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    try:
        did = int(text) if text else 0
    except ValueError:
        did = -1
    if not 0 <= did <= 232:
        raise ValueError(f'ROS_DOMAIN_ID={text!r} in the environment is not a domain id '
                         '(0..232)')
    return did


def _domain() -> str:
    return os.environ.get('ROS_DOMAIN_ID', '0') or '0'


# --------------------------------------------------------------------------------------------
# reading the bag raw
# --------------------------------------------------------------------------------------------

def raw_messages(path: str | Path, topics: Iterable[str] | None = None
                 ) -> dict[str, list[tuple[int, bytes]]]:
    """``topic -> [(log_time_ns, cdr_bytes), ...]`` of a bag, in bag order (no decoding)."""
    from rosbags.highlevel import AnyReader

    want = set(topics) if topics is not None else None
    out: dict[str, list[tuple[int, bytes]]] = {}
    with AnyReader([Path(path)]) as r:
        conns = [c for c in r.connections if want is None or c.topic in want]
        if conns:  # an empty selection would mean "all" to rosbags
            for c, t_ns, raw in r.messages(connections=conns):
                out.setdefault(c.topic, []).append((t_ns, bytes(raw)))
    return out


def sample_schedule(msgs: dict[str, list[tuple[int, bytes]]], ts_s: float,
                    topics: Iterable[str] = DEFAULT_TOPICS
                    ) -> tuple[list[list[tuple[str, bytes]]], list[tuple[str, bytes]]]:
    """Messages grouped by sample, in the loop's order within a sample.

    ``plant_truth(k)`` belongs to sample k (its stamp) but is published, as by the plant,
    after measurement(k+1); here it is simply placed after sample k's measurement and clock,
    which keeps the stamps in order. Stamps come from the messages themselves (decoded with
    :mod:`hdd_common.wire`); handshake messages are left out.

    Returns
    -------
    samples : list of list of (topic, bytes)
        ``samples[k]`` are sample k's messages. A missing ``/clock`` message is synthesised
        from the sample's stamp.
    tail : list of (topic, bytes)
        Messages after the last sample (the run end).
    """
    wanted = list(topics)
    per_k: dict[int, dict[str, bytes]] = {}
    for name in wanted:
        if name == tp.RUN_END.name or name not in hbag.TOPICS_BY_NAME:
            continue
        for _t_ns, data in msgs.get(name, []):
            f = hbag.decode(name, data)
            if getattr(f, 'frame_id', ''):
                continue
            per_k.setdefault(ns_to_step(hbag.frame_time_ns(f), ts_s), {})[name] = data
    n = max(per_k) + 1 if per_k else 0
    order = [t.name for t in SAMPLE_ORDER]
    samples = []
    for k in range(n):
        got = per_k.get(k, {})
        if tp.CLOCK.name in wanted and tp.CLOCK.name not in got:
            got[tp.CLOCK.name] = wire.CLOCK.encode(*step_to_sec_nanosec(k, ts_s))
        samples.append([(name, got[name]) for name in order if name in got])
    tail = [(tp.RUN_END.name, d) for _, d in msgs.get(tp.RUN_END.name, [])
            if tp.RUN_END.name in wanted]
    return samples, tail


# --------------------------------------------------------------------------------------------
# rclpy plumbing
# --------------------------------------------------------------------------------------------

FAST_HEARTBEAT_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hdd_replay_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>1000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def use_fast_heartbeat() -> Path | None:
    """Make this process's Fast DDS writers send heartbeats every 1 ms (before rclpy starts
    its participant); returns the profile file written, None if the user set one."""
    if os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        return None
    import tempfile
    fd, name = tempfile.mkstemp(prefix='hdd_replay_', suffix='.xml')
    with os.fdopen(fd, 'w') as fh:
        fh.write(FAST_HEARTBEAT_XML)
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = name
    return Path(name)


def _init(args=None):
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(args=args, context=ctx)
    return ctx


def _publishers(node, names: Iterable[str]) -> dict[str, object]:
    from hdd_ros.qos import create_publisher

    return {n: create_publisher(node, hbag.TOPICS_BY_NAME[n]) for n in names}


def _wait_until(cond: Callable[[], bool], timeout_s: float, poll_s: float = 0.02) -> bool:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(poll_s)
    return True


def wait_for_subscribers(node, pubs: dict[str, object], n: int, timeout_s: float,
                         view=None) -> str:
    """Wait until the measurement publisher (or the first one) has ``n`` matched
    subscriptions -- or, with a Foxglove ``view``, a client subscribed to its channel --, then
    until every subscription discovered on any republished topic is matched too (its first
    samples would be lost otherwise); returns the topic waited on.

    Raises
    ------
    ReplayError
        Fewer than ``n`` subscribers (and no Foxglove client) within ``timeout_s``.
    """
    name = tp.MEASUREMENT.name if tp.MEASUREMENT.name in pubs else next(iter(pubs))
    first = pubs[name]
    end = time.monotonic() + timeout_s
    if not _wait_until(lambda: first.get_subscription_count() >= n
                       or (view is not None and view.subscribed(name) > 0), timeout_s):
        raise ReplayError(f'no subscriber on {name} within {timeout_s:g} s on ROS_DOMAIN_ID '
                          f'{_domain()} (found {first.get_subscription_count()}, need {n}); '
                          'nothing was published')
    _wait_until(lambda: all(p.get_subscription_count() >= node.count_subscribers(t)
                            for t, p in pubs.items()), max(0.0, end - time.monotonic()))
    return name


def start_sample(n_samples: int, ts_s: float, start_offset_s: float) -> int:
    """The first sample republished with ``--start-offset`` (as ``ros2 bag play
    --start-offset``: the first whose time t_k is not before the offset).

    Raises
    ------
    ValueError
        An offset that is negative, not finite, or not before the last sample.
    """
    if not (math.isfinite(start_offset_s) and start_offset_s >= 0):
        raise ValueError(f'--start-offset must be >= 0 and finite, got {start_offset_s!r}')
    want = round(start_offset_s * NS_PER_S)
    k0 = next((k for k in range(n_samples) if step_to_ns(k, ts_s) >= want), n_samples)
    if k0 >= n_samples:
        last = step_to_ns(max(n_samples - 1, 0), ts_s) / NS_PER_S
        raise ValueError(f'--start-offset {start_offset_s:g} s is past the last sample of the '
                         f'bag (t = {last:g} s)')
    return k0


def republish(path: str | Path, *, rate: float | None = None,
              topics: Iterable[str] = DEFAULT_TOPICS, wait_subscribers: int = 1,
              wait_timeout_s: float = 30.0, timeout_s: float = 30.0, window: int = 10,
              progress: Callable[[str], None] | None = None, start_offset_s: float = 0.0,
              loop: bool = False, view=None) -> tuple[int, int]:
    """Republish a bag's run in sample order (see the module docstring) on this process's
    ROS domain, as ``ros2 bag play`` plays a bag.

    Parameters
    ----------
    path : path-like
        The bag.
    rate : float, optional
        Real-time factor (sample k at (t_k - t_start) / rate after the start); None: as fast
        as the subscribers take it.
    topics : iterable of str
        Topics to publish (default all but the recorder's acks).
    wait_subscribers : int
        Wait (up to ``wait_timeout_s``) until the measurement topic has this many
        subscriptions (or, with ``view``, a Foxglove client subscribed to it); 0: publish
        whether anyone listens or not.
    wait_timeout_s : float
        Wall limit of the subscriber wait.
    timeout_s : float
        Wall limit of each acknowledgement wait.
    window : int
        Without ``rate``: samples sent between two acknowledgement waits (1 ..
        LOCKSTEP_QOS_DEPTH // 2).
    start_offset_s : float
        Start at the first sample whose time is not before this (s of simulated time).
    loop : bool
        Republish again from the start (offset) when the end is reached, until interrupted.
    view : FoxgloveView, optional
        Also hand every message republished to this Foxglove server, with its stamp as the
        log time (:mod:`hdd_bag.foxglove_view`; never waits for a client).

    Returns
    -------
    (int, int)
        Samples published (over every pass), and the subscribers matched on the measurement
        topic (or the first topic) at the start.

    Raises
    ------
    ReplayError
        No subscriber within the wait, an acknowledgement that did not come, or a
        ``start_offset_s`` past the last sample.
    ValueError
        A bad ``window``.
    """
    from rclpy.duration import Duration
    from rclpy.node import Node

    if not 1 <= window <= tp.LOCKSTEP_QOS_DEPTH // 2:
        raise ValueError(f'window must lie in 1..{tp.LOCKSTEP_QOS_DEPTH // 2}, got {window}')
    rec = hbag.read_bag(path, topics=())
    if rec.scenario is None:
        raise ReplayError(f'bag {str(path)!r} holds no run')
    ts_s = rec.scenario.ts_s
    topics = list(topics)
    msgs = raw_messages(path, topics)
    samples, tail = sample_schedule(msgs, ts_s, topics)
    try:
        k0 = start_sample(len(samples), ts_s, start_offset_s) if samples else 0
    except ValueError as exc:  # the bag holds fewer samples than its scenario announced
        raise ReplayError(str(exc)) from None
    tail_t = [hbag.frame_time_ns(hbag.decode(name, data)) for name, data in tail]
    ctx = _init()
    node = None
    try:
        node = Node('replay', context=ctx, start_parameter_services=False)
        names = [n for n in topics if any(n == m for s in samples for m, _ in s)
                 or any(n == m for m, _ in tail)]
        if not names:
            raise ReplayError(f'bag {str(path)!r} has no message on {", ".join(topics)}')
        pubs = _publishers(node, names)
        matched = 0
        if wait_subscribers > 0:
            first = wait_for_subscribers(node, pubs, wait_subscribers, wait_timeout_s, view)
            matched = pubs[first].get_subscription_count()
        ack_timeout = Duration(seconds=timeout_s)
        sent = 0
        while True:
            t0 = time.monotonic()
            t_start = step_to_ns(k0, ts_s)
            for k in range(k0, len(samples)):
                t_k = step_to_ns(k, ts_s)
                if rate is not None:
                    delay = t0 + (t_k - t_start) / NS_PER_S / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                for name, data in samples[k]:
                    pubs[name].publish(data)
                    if view is not None:
                        view.log(name, data, t_k)
                sent += 1
                if rate is None and ((k + 1) % window == 0 or k + 1 == len(samples)):
                    _wait_acked(pubs, ack_timeout, timeout_s, f'sample {k}')
                if progress is not None and sent % 1000 == 0:
                    progress(f'{sent} samples' + (f' ({k + 1}/{len(samples)})' if loop
                                                  else f'/{len(samples) - k0}'))
            for (name, data), t_ns in zip(tail, tail_t, strict=True):
                pubs[name].publish(data)
                if view is not None:
                    view.log(name, data, t_ns)
            # everything delivered before the publishers go away (also after a --rate replay)
            _wait_acked(pubs, ack_timeout, timeout_s, 'the last samples were')
            if not loop:
                return sent, matched
    finally:
        if node is not None:
            node.destroy_node()
        ctx.try_shutdown()


def _wait_acked(pubs: dict[str, object], ack_timeout, timeout_s: float, what: str) -> None:
    for p in pubs.values():
        if not p.wait_for_all_acked(ack_timeout):
            raise ReplayError(f'{p.topic_name}: {what} not acknowledged within '
                              f'{timeout_s:g} s')


# --------------------------------------------------------------------------------------------
# driving a live NN node
# --------------------------------------------------------------------------------------------

def nn_node_parameters(config: dict, ts_s: float, run_id: str | None = None,
                       run_token: str | None = None) -> list[str]:
    """``-p`` overrides that make an ``nn_node`` run exactly ``config`` (a recorded add-on
    configuration dict: its fields and ``kind``, an RBF configuration without one).

    The kind is passed as ``kind`` and a known configuration name as ``config`` (so the node's
    ``ts_s`` check applies); every field is passed explicitly, so the node runs the recorded
    values even if the named configuration changed since (recorded configurations without
    the newer fields, e.g. the RBF's reading labels, take their defaults). With ``run_id``
    the node joins that run only.
    """
    from hdd_common.params_yaml import ros_overrides

    cfg = registry.config_from_dict(config)
    part = registry.compensator_for(cfg)
    name = cfg.name or ''
    p: dict[str, object] = {'kind': part.name,
                            'config': name if name in part.configs else 'custom',
                            'ts_s': float(ts_s)}
    for spec in part.params:
        v = getattr(cfg, spec.name)
        p[spec.name] = list(v) if isinstance(v, tuple) else v
    if run_id:
        p['run_id'] = run_id
    if run_token is not None:
        p['run_token'] = run_token
    return ros_overrides(p)


def nn_node_command(config: dict, ts_s: float, *, run_id: str | None = None,
                    timeout_s: float = 10.0, startup_timeout_s: float = 60.0,
                    python: str | None = None, run_token: str | None = None) -> list[str]:
    """argv of an ``nn_node`` process running ``config`` (see :func:`nn_node_parameters`)."""
    return [python or sys.executable, '-m', 'hdd_nn.nn_node', '--ros-args',
            *nn_node_parameters(config, ts_s, run_id, run_token),
            '-p', f'timeout_s:={float(timeout_s)!r}',
            '-p', f'startup_timeout_s:={float(startup_timeout_s)!r}']


def drive_config(recorded: dict | None, name: str | None = None,
                 config_json: str | None = None, law: str | None = None) -> dict:
    """The add-on configuration to drive with, validated, as a dict of its fields.

    Parameters
    ----------
    recorded : dict or None
        The bag's ``hdd_servo.nn_config`` (its ``kind``; none: an RBF configuration).
    name : str, optional
        A registered add-on kind or named configuration (``--nn`` names) instead of the
        recorded one.
    config_json : str, optional
        JSON object text, or the path of a JSON file, of the configuration's fields (and
        ``kind``); fields not given come from ``name``/the recorded configuration.
    law : str, optional
        Weight-law direction override (an add-on with a ``law`` field, the RBF's).

    Returns
    -------
    dict
        The configuration's fields, and ``kind`` unless it is an RBF configuration given
        without one.

    Raises
    ------
    ValueError
        One line naming the bad value.
    """
    if name is not None:
        base = registry.config_dict(registry.resolve_config(name))
    elif recorded is not None:
        base = dict(recorded)
    else:
        base = None
    if config_json is not None:
        text = config_json
        if not text.lstrip().startswith('{'):
            try:
                text = Path(text).read_text()
            except OSError as exc:
                raise ValueError(f'--config-json: cannot read {config_json!r} '
                                 f'({exc.strerror})') from None
        try:
            extra = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f'--config-json: not JSON ({exc.msg}): {config_json!r}') from None
        if not isinstance(extra, dict):
            raise ValueError(f'--config-json must be a JSON object, got {config_json!r}')
        kind = extra.get('kind') or (base or {}).get('kind') or registry.LEGACY_COMPENSATOR
        names = {f.name for f in dataclasses.fields(registry.compensator(kind).config_type)}
        unknown = sorted(set(extra) - names - {'kind'})
        if unknown:
            raise ValueError(f'--config-json: unknown field {unknown[0]!r} (fields: '
                             f'{", ".join(sorted(names))})')
        if base is not None and extra.get('kind', base.get('kind')) != base.get('kind'):
            base = None  # another kind: its own fields only
        base = {**(base or {}), **extra}
        if 'name' not in extra and (name is not None or recorded is not None):
            base['name'] = 'custom'
    if base is None:
        raise ValueError('the bag was recorded without the NN add-on: give --config NAME or '
                         '--config-json')
    kind = base.get('kind') or registry.LEGACY_COMPENSATOR
    part = registry.compensator(kind)
    if law is not None:
        if 'law' not in {f.name for f in dataclasses.fields(part.config_type)}:
            raise ValueError(f'--law {law!r}: the {part.title} add-on has no weight law')
        base['law'] = law
    try:
        cfg = part.from_dict(base)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'invalid {part.title} configuration: {exc}') from None
    out = to_jsonable(cfg)
    if 'kind' in base or kind != registry.LEGACY_COMPENSATOR:
        out['kind'] = kind
    return out


def config_difference(announced: dict, requested: dict) -> tuple[str, object, object] | None:
    """The first parameter field in which two configuration dicts of one add-on kind differ,
    as ``(field, announced, requested)`` (``kind`` first); None if they compute the same
    (``name`` and ``ts_s`` are labels)."""
    kinds = [d.get('kind') or registry.LEGACY_COMPENSATOR for d in (announced, requested)]
    if kinds[0] != kinds[1]:
        return 'kind', kinds[0], kinds[1]
    for f in (p.name for p in registry.compensator(kinds[0]).params):
        a, r = announced.get(f), requested.get(f)
        if isinstance(a, (list, tuple)) or isinstance(r, (list, tuple)):
            a = list(a) if a is not None else None
            r = list(r) if r is not None else None
        if a != r:
            return f, a, r
    return None


@dataclasses.dataclass
class DriveResult:
    """Outcome of :func:`drive_nn`."""

    out_bag: Path
    samples: int
    status: str
    max_abs_du_v: float | None
    """max |u_NL(new) - u_NL(recorded)| (None if the source bag has no u_nn)."""
    max_abs_dfhat_v: float | None
    node_returncode: int | None
    run_id: str = ''
    counts: dict = dataclasses.field(default_factory=dict)


def compare_with_source(src: hbag.RecordedRun, u_nn: np.ndarray, f_hat: np.ndarray
                        ) -> tuple[float | None, float | None]:
    """max |u_NL - recorded u_NL| and max |f_hat - recorded f_hat| over the samples both
    have (None: the source bag has no NN)."""
    if not src.messages.get(tp.U_NN.name):
        return None, None
    a = np.array([float(m.u_v) for _, m in src.messages[tp.U_NN.name]])
    fa = np.array([float(m.f_hat_v) for _, m in src.messages.get(tp.NN_STATE.name, [])])
    m = min(a.size, u_nn.size)
    du = float(np.max(np.abs(a[:m] - u_nn[:m]))) if m else math.nan
    m = min(fa.size, f_hat.size)
    dfh = float(np.max(np.abs(fa[:m] - f_hat[:m]))) if m else math.nan
    return du, dfh


def drive_nn(path: str | Path, out: str | Path, config: dict, *,
             start_node: bool = True, timeout_s: float = 30.0,
             progress: Callable[[str], None] | None = None) -> DriveResult:
    """Feed a bag's measurements to a live NN node, open loop, and record its outputs.

    Runs on this process's ROS domain (see :func:`replay_domain`).

    Parameters
    ----------
    path : path-like
        Source bag (any run: its measurements are what the node gets).
    out : path-like
        New bag for the descriptions, measurements, /clock and the node's u_nn, nn_state
        and the run end.
    config : dict
        RBF configuration (see :func:`drive_config`); the NN description of the run must
        announce exactly it.
    start_node : bool
        Start an ``nn_node`` process with ``config`` and the run's id (stopped at the end);
        False: use the one that joins the run.
    timeout_s : float
        Wall limit for the handshake and for each sample's outputs.

    Returns
    -------
    DriveResult

    Raises
    ------
    ReplayError
        The drive failed (one line); a bag is left only if it failed after the handshake,
        with run status ``error``.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.logging import LoggingSeverity
    from rclpy.node import Node

    from hdd_ros.node import NodeError
    from hdd_ros.qos import create_publisher, create_subscription
    from hdd_ros.take import participant
    from hdd_ros.waiter import InputWaiter, LockstepTimeoutError

    src = hbag.read_bag(path, topics=[tp.U_NN.name, tp.NN_STATE.name])
    sc = src.scenario
    if sc is None:
        raise ReplayError(f'bag {str(path)!r} holds no run')
    if src.open_loop:
        raise ReplayError(f'bag {str(path)!r} is itself an open-loop replay; drive its '
                          f'source {src.scenario_dict.get("replay_of")!r} instead')
    out = hbag.check_new_bag_path(out)
    meas = []
    for _, d in raw_messages(path, [tp.MEASUREMENT.name]).get(tp.MEASUREMENT.name, []):
        f = wire.MEASUREMENT.decode(d)
        if not f.frame_id:
            meas.append((d, f))
    n = len(meas)
    if n == 0:
        raise ReplayError(f'bag {str(path)!r} has no measurements')
    ts_s = sc.ts_s
    run_id = new_run_id()
    # The node the drive starts is paired by a fresh token; a running one by the shell's.
    token = pairing.new_token() if start_node else pairing.default_token()
    scen = {k: v for k, v in (src.scenario_dict or {}).items() if k != 'plant_model'}
    scen.update(source_plant_model=src.plant_model, replay_of=str(path),
                source_run_id=src.run_id, drive='nn')
    if n != sc.n_steps:
        scen['duration_s'] = n * ts_s
    description = ('replay', float(ts_s), n, True, False, config_to_json(scen),
                   config_to_json(src.plant or {}))
    proc = None
    ctx = _init()
    node = master = desc_waiter = writer = None
    status = 'error'
    error = ''
    got_u: list[float] = []
    got_f: list[float] = []
    try:
        node = Node('replay_driver', context=ctx, start_parameter_services=False)
        # the replay reports on stdout; its node logs warnings (another master on the
        # domain) and nothing else
        node.get_logger().set_level(LoggingSeverity.WARN)
        deadline = time.monotonic() + timeout_s
        known: dict[int, bytes] = {}
        if start_node:
            # A name of its own, so that its publishers are known before the handshake: the
            # outputs are pinned to them; no other node's message is ever used.
            node_name = f'replay_nn_{run_id[:8]}'
            proc = subprocess.Popen(
                [*nn_node_command(config, ts_s, run_id=run_id, timeout_s=timeout_s,
                                  startup_timeout_s=timeout_s, run_token=token),
                 '-r', f'__node:={node_name}'],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                start_new_session=True, preexec_fn=die_with(os.getpid()))
            known = _own_publishers(node, node_name, proc, deadline)
        master = _drive_master(node, run_id, description, known, token)
        waiter = master.waiter
        pub_clock = create_publisher(node, tp.CLOCK)
        desc_waiter = InputWaiter(node, [(tp.NN_DESCRIPTION,
                                          create_subscription(node, tp.NN_DESCRIPTION))])
        # handshake (in short rounds, to notice a node that exited)
        while True:
            try:
                master.handshake(min(1.0, max(0.05, deadline - time.monotonic())))
                break
            except LockstepTimeoutError:
                if proc is not None and proc.poll() is not None:
                    raise _node_failed(proc) from None
                if time.monotonic() >= deadline:
                    raise ReplayError(f'no NN node answered run {run_id} within '
                                      f'{timeout_s:g} s on ROS_DOMAIN_ID {_domain()}'
                                      ) from None
            except NodeError as exc:
                raise ReplayError(str(exc)) from None
        pin = participant(waiter.pins[0])
        if participant(waiter.pins[1]) != pin:
            raise ReplayError(f'u_nn and nn_state of run {run_id} come from two participants '
                              f'({pin.hex()}, {participant(waiter.pins[1]).hex()})')
        nn_desc = _nn_description(desc_waiter, run_id, pin, deadline)
        if nn_desc is None:
            raise ReplayError(f'no NN description of run {run_id} from participant '
                              f'{pin.hex()} within {timeout_s:g} s')
        announced = json.loads(nn_desc[0].config_json)
        diff = config_difference(announced, config)
        if diff is not None:
            raise ReplayError(f'the NN node of run {run_id} (participant {pin.hex()}) '
                              f'announces {diff[0]} {diff[1]!r}, requested {diff[2]!r}')
        # the run starts: from here on a failure leaves a bag that says so
        plant_buf = wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *description, frame_id=token)
        plant_f = wire.PLANT_DESCRIPTION.decode(plant_buf)
        writer = hbag.RunBagWriter(
            out, run_description(plant_f, None, nn_desc[0]),
            expected_topics=(tp.MEASUREMENT, tp.U_NN, tp.NN_STATE, tp.CLOCK),
            recorder='hdd_bag.replay --drive nn')
        writer.extra = {'replay_of': str(path), 'source_run_id': src.run_id, 'drive': 'nn',
                        'node': 'started' if start_node else 'running',
                        'nn_participant': pin.hex()}
        writer.open()
        for t in (tp.PLANT_DESCRIPTION, tp.NN_DESCRIPTION, tp.MEASUREMENT, tp.CLOCK, tp.U_NN,
                  tp.NN_STATE, tp.RUN_END):
            writer.add_topic(t)
        writer.write_raw(tp.PLANT_DESCRIPTION.name, plant_buf, plant_f)
        writer.write_raw(tp.NN_DESCRIPTION.name, nn_desc[1], nn_desc[0])
        # lockstep, open loop: measurement(k) as recorded, wait for u_nn(k) and nn_state(k)
        for k, (data, f) in enumerate(meas):
            stamp = step_to_sec_nanosec(k, ts_s)
            if (f.sec, f.nanosec) != stamp:
                raise ReplayError(f'measurement {k} of {str(path)!r} is stamped '
                                  f'{f.sec}.{f.nanosec:09d}, not t_{k}')
            clock = wire.CLOCK.encode(*stamp)
            master.pub_meas.publish(data)
            pub_clock.publish(clock)
            master.check_mid_run(k)
            writer.write_raw(tp.MEASUREMENT.name, data, f)
            writer.write_raw(tp.CLOCK.name, clock)
            try:
                got = waiter.wait_stamped({0: stamp, 1: stamp}, timeout_s, k)
            except LockstepTimeoutError as exc:
                raise ReplayError(str(exc)) from None
            u, st = got[0], got[1]
            writer.write_raw(tp.U_NN.name, wire.CONTROL.encode(*stamp, u.u_v), u)
            writer.write_raw(tp.NN_STATE.name,
                             wire.NN_STATE.encode(*stamp, st.f_hat_v, list(st.weights_v)), st)
            got_u.append(u.u_v)
            got_f.append(st.f_hat_v)
            if progress is not None and (k + 1) % 1000 == 0:
                progress(f'{k + 1}/{n} samples')
        last = step_to_sec_nanosec(n - 1, ts_s)
        master.announce_end(n, last, timeout_s)
        writer.write_raw(tp.RUN_END.name, wire.RUN_END.encode(*last, run_id, n))
        status = 'complete'
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 'interrupted'
        raise
    except ReplayError as exc:
        error = str(exc)
        raise
    except Exception as exc:
        error = f'{type(exc).__name__}: {exc}'
        raise
    finally:
        du, dfh = compare_with_source(src, np.array(got_u), np.array(got_f))
        counts = master.waiter.counts() if master is not None else {}
        if writer is not None and writer.is_open:
            for kind, per in counts.items():
                getattr(writer, kind).update({k: v for k, v in per.items() if v})
            writer.extra.update(max_abs_du_v=du, max_abs_dfhat_v=dfh)
            if error:
                writer.extra['error'] = error
            writer.close(status)
        if desc_waiter is not None:
            desc_waiter.destroy()
        if master is not None:
            master.waiter.destroy()
        if node is not None:
            node.destroy_node()
        ctx.try_shutdown()
        rc = _stop_node(proc, timeout_s if status == 'complete' else 1.0)
    return DriveResult(Path(out), writer.complete_samples, status, du, dfh, rc, run_id, counts)


def _drive_master(node, run_id: str, description: tuple, known: dict[int, bytes],
                  token: str = ''):
    """The drive's :class:`hdd_common.ros.LockstepMaster`, with the inputs of ``known``
    (index -> GID of the node the drive started) pinned before the handshake.

    For those inputs another publisher answering the run is not a collision but a foreign
    message, counted and never used: the drive knows which node is its own (a free foreign
    NN node on a shared domain joins the first run it sees, this one too). Inputs not in
    ``known`` (``--use-running-node``) keep the master's rule: the first answer pins, a
    second publisher answering the run is a collision.
    """
    from hdd_lockstep.master import LockstepMaster

    return LockstepMaster(node, [tp.U_NN, tp.NN_STATE], run_id=run_id, description=description,
                          pinned=known, token=token)


def _node_failed(proc: subprocess.Popen) -> ReplayError:
    tail = proc.stderr.read().strip().splitlines()[-1:]
    return ReplayError(f'nn_node exited with {proc.returncode} before the run'
                       + (f': {tail[0]}' if tail else ''))


def _own_publishers(node, node_name: str, proc: subprocess.Popen,
                    deadline: float) -> dict[int, bytes]:
    """GIDs of the u_nn and nn_state publishers of the node named ``node_name`` (subscription
    indices 0 and 1 of the driver's waiter), from the ROS graph."""
    gids: dict[int, bytes] = {}
    while len(gids) < 2:
        for i, t in enumerate((tp.U_NN, tp.NN_STATE)):
            for info in node.get_publishers_info_by_topic(t.name):
                if info.node_name == node_name:
                    gids[i] = bytes(bytearray(info.endpoint_gid))
        if len(gids) == 2:
            break
        if proc.poll() is not None:
            raise _node_failed(proc)
        if time.monotonic() >= deadline:
            raise ReplayError(f'the nn_node started for the drive ({node_name}) did not '
                              f'appear on ROS_DOMAIN_ID {_domain()} in time')
        time.sleep(0.02)
    return gids


def _nn_description(waiter, run_id: str, part: bytes, deadline: float):
    """``(frame, bytes)`` of the NN description of ``run_id`` from participant ``part``."""
    from hdd_ros.take import participant

    while True:
        while (r := waiter.take_raw(0)) is not None:
            buf, gid = r
            try:
                f = wire.NN_DESCRIPTION.decode(buf)
            except wire.WireError:
                continue
            if f.run_id == run_id and participant(gid) == part:
                return f, buf
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        waiter.wait(min(left, 0.1))


def _stop_node(proc: subprocess.Popen | None, grace_s: float) -> int | None:
    """Let the NN node end by itself within ``grace_s``, else stop it; its exit code."""
    if proc is None:
        return None
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        stop_groups([proc], grace_s=10.0)
    proc.stderr.close()
    return proc.wait()


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """``replay.py BAG [--rate R] | BAG --drive nn --out NEW_BAG [...]``; the exit code."""
    from hdd_common.cli import OneLineParser

    p = OneLineParser(prog='replay.py', description=(
        'Republish a recorded run in sample order with /clock, as ros2 bag play plays a bag: '
        "on the environment's ROS_DOMAIN_ID, or with --private-domain on a private, reserved "
        'ROS_DOMAIN_ID (printed). Or drive a live NN node with its measurements (open loop) '
        'and record the outputs, on a private, reserved ROS_DOMAIN_ID. --domain-id N uses N '
        'for either.'))
    p.add_argument('bag', type=Path, metavar='BAG', help='recorded bag directory')
    p.add_argument('--domain-id', type=int, metavar='N', default=None,
                   help='share ROS_DOMAIN_ID N (0..232) with other processes instead of a '
                        'private domain; N is then used as it is, not reserved (the '
                        "reservation, the domain_coordinator port, is its owner's)")
    p.add_argument('--private-domain', action='store_true',
                   help='republish on a private, reserved ROS_DOMAIN_ID instead of the '
                        "environment's (nobody else hears it; for a test or a --foxglove view)")
    p.add_argument('--loop', action='store_true',
                   help='republish again from the start when the end is reached, until '
                        'interrupted (as ros2 bag play --loop)')
    p.add_argument('--start-offset', type=float, metavar='S', default=0.0,
                   help='start S seconds of simulated time into the run (as ros2 bag play '
                        '--start-offset; default 0)')
    p.add_argument('--foxglove', nargs='?', const='8765', metavar='[HOST:]PORT', default=None,
                   help='also serve the republished topics over the Foxglove WebSocket '
                        'protocol (default 127.0.0.1:8765; docs/foxglove.md); a Foxglove '
                        'client subscribed to the measurements counts as a subscriber')
    p.add_argument('--rate', type=float, metavar='R', default=None,
                   help='real-time factor (1 = real time); default: as fast as the '
                        'subscribers acknowledge')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', default=None,
                   help=f'topics to republish (default: {" ".join(DEFAULT_TOPICS)})')
    p.add_argument('--window', type=int, default=10, metavar='N',
                   help='without --rate: samples between acknowledgement waits (default 10, '
                        f'at most {tp.LOCKSTEP_QOS_DEPTH // 2})')
    p.add_argument('--wait-subscribers', type=int, default=1, metavar='N',
                   help='republish once the measurement topic has N subscribers (default 1; '
                        '0: publish even if nobody listens)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='seconds to wait for the subscribers; none by then: one line, exit 1 '
                        '(default 30)')
    p.add_argument('--drive', choices=('nn',), default=None,
                   help="'nn': feed the measurements to an NN node, lockstep, open loop")
    p.add_argument('--out', type=Path, metavar='NEW_BAG',
                   help='with --drive: bag for the node outputs (must not exist)')
    p.add_argument('--config', metavar='NAME', default=None,
                   help='with --drive: an add-on kind or named configuration (as --nn of '
                        'simulate.py) instead of the recorded one')
    p.add_argument('--config-json', metavar='JSON', default=None,
                   help="with --drive: add-on configuration fields (and 'kind') as a JSON "
                        'object or file, over the recorded (or --config) one')
    p.add_argument('--law', choices=('descent', 'printed'), default=None,
                   help='with --drive: weight-law direction override')
    p.add_argument('--use-running-node', action='store_true',
                   help='with --drive: use the nn_node that joins the run (do not start one); '
                        'its announced configuration must be the requested one')
    p.add_argument('--timeout', type=float, default=30.0, metavar='S',
                   help='wall seconds to wait for the NN node / each acknowledgement or '
                        'sample (default 30)')
    args = p.parse_args(argv)
    try:  # unfinished, missing, empty, truncated: one line, exit 2, before anything starts
        hbag.check_bag(args.bag)
    except hbag.BagReadError as exc:
        p.error(str(exc))
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        p.error(f'--rate must be positive and finite, got {args.rate!r}')
    for flag in ('timeout', 'wait_timeout'):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v > 0):
            p.error(f'--{flag.replace("_", "-")} must be positive and finite, got {v!r}')
    if not 1 <= args.window <= tp.LOCKSTEP_QOS_DEPTH // 2:
        p.error(f'--window must lie in 1..{tp.LOCKSTEP_QOS_DEPTH // 2}, got {args.window}')
    if args.wait_subscribers < 0:
        p.error(f'--wait-subscribers must be >= 0, got {args.wait_subscribers}')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        p.error(f'--domain-id must lie in [0, 232], got {args.domain_id}')
    try:
        rec = hbag.read_bag(args.bag, topics=())
    except hbag.BagReadError as exc:  # unfinished, missing, empty, truncated
        p.error(str(exc))
    except (ValueError, KeyError) as exc:
        p.error(f'{str(args.bag)!r}: {exc}')
    if rec.scenario is None:
        p.error(f'{str(args.bag)!r}: the bag holds no run (status '
                f'{rec.run.get("status")!r})')
    if args.drive is None:
        for flag in ('out', 'config', 'config_json', 'law'):
            if getattr(args, flag) is not None:
                p.error(f'--{flag.replace("_", "-")} needs --drive nn')
        if args.use_running_node:
            p.error('--use-running-node needs --drive nn')
        topics = args.topics or list(DEFAULT_TOPICS)
        bad = [t for t in topics if t not in hbag.TOPICS_BY_NAME]
        if bad:
            p.error(f'--topics: not a topic of the graph: {bad[0]!r}')
        domain = _republish_domain(p, args)
        try:
            start_sample(rec.scenario.n_steps, rec.scenario.ts_s, args.start_offset)
            endpoint = None if args.foxglove is None else parse_endpoint(args.foxglove)
        except (ValueError, ViewError) as exc:
            p.error(f'--foxglove: {exc}' if isinstance(exc, ViewError) else str(exc))
    else:
        for flag in ('private_domain', 'loop', 'foxglove'):
            if getattr(args, flag) not in (None, False):
                p.error(f'--{flag.replace("_", "-")}: only when republishing (not with '
                        '--drive)')
        if args.start_offset != 0.0:
            p.error('--start-offset: only when republishing (not with --drive)')
        if args.out is None:
            p.error('--drive nn needs --out NEW_BAG')
        try:
            hbag.check_new_bag_path(args.out)
        except hbag.BagPathError as exc:
            p.error(f'--out: {exc}')
        if args.config is not None:
            names = registry.compensator_names()
            if args.config not in names:
                p.error(f'--config must be one of {", ".join(names)}, got {args.config!r}')
        try:
            cfg = drive_config(rec.nn_config_dict, args.config, args.config_json, args.law)
        except ValueError as exc:
            p.error(str(exc))
    try:
        if args.drive is None:
            with domain as (did, how):
                return _republish_cli(args, rec, topics, f'ROS_DOMAIN_ID {did} ({how})',
                                      endpoint)
        with replay_domain(args.domain_id) as did:
            where = (f'ROS_DOMAIN_ID {did} ' + ('(shared)' if args.domain_id is not None
                                                else '(private)'))
            return _drive_cli(args, rec, cfg, where)
    except ReplayError as exc:
        sys.stderr.write(f'replay.py: error: {exc}\n')
        return EXIT_FAILURE
    except KeyboardInterrupt:
        sys.stderr.write('replay.py: interrupted\n')
        return EXIT_INTERRUPTED
    except Exception as exc:
        from rclpy.executors import ExternalShutdownException
        if isinstance(exc, ExternalShutdownException):
            sys.stderr.write('replay.py: interrupted\n')
            return EXIT_INTERRUPTED
        raise


def _republish_domain(p, args) -> contextlib.AbstractContextManager:
    """Where a republish runs, as a context yielding ``(domain id, how)``: the environment's
    ``ROS_DOMAIN_ID`` and discovery as they are (as ``ros2 bag play``), ``--domain-id N``
    (shared, localhost discovery) or ``--private-domain`` (reserved)."""
    if args.private_domain and args.domain_id is not None:
        p.error('--private-domain and --domain-id exclude each other')

    @contextlib.contextmanager
    def chosen():
        if args.private_domain or args.domain_id is not None:
            with replay_domain(args.domain_id) as did:
                yield did, 'private' if args.private_domain else 'shared'
        else:
            yield did_env, 'environment'

    did_env = None
    if not (args.private_domain or args.domain_id is not None):
        try:
            did_env = environment_domain_id()
        except ValueError as exc:
            p.error(str(exc))
    return chosen()


def _republish_cli(args, rec: hbag.RecordedRun, topics: list[str], where: str,
                   endpoint: tuple[str, int] | None) -> int:
    print(f'replay: republishing {args.bag} ({rec.label}) on {where}', flush=True)
    with contextlib.ExitStack() as stack:
        view = None
        if endpoint is not None:
            n_msgs = rec.scenario.n_steps * len(topics) + 16
            try:
                view = stack.enter_context(FoxgloveView(endpoint, backlog=n_msgs))
            except ViewError as exc:
                raise ReplayError(f'--foxglove: {exc}') from None
            print(f'replay: serving on {view.url} for Foxglove (docs/foxglove/layout.json)',
                  flush=True)
        if args.wait_subscribers:
            measured = tp.MEASUREMENT.name if tp.MEASUREMENT.name in topics else topics[0]
            print(f'replay: waiting up to {args.wait_timeout:g} s for '
                  f'{args.wait_subscribers} subscriber(s) on {measured} ({where})'
                  + (f' or a Foxglove client at {view.url}' if view is not None else '')
                  + '; --wait-subscribers 0 publishes without waiting', flush=True)
        profile = use_fast_heartbeat()
        try:
            n, matched = republish(args.bag, rate=args.rate, topics=topics,
                                   wait_subscribers=args.wait_subscribers,
                                   wait_timeout_s=args.wait_timeout, timeout_s=args.timeout,
                                   window=args.window, start_offset_s=args.start_offset,
                                   loop=args.loop, view=view,
                                   progress=lambda s: print(f'replay: {s}', flush=True))
        finally:
            if profile is not None:
                profile.unlink(missing_ok=True)
        print(f'replay: {n} samples of {args.bag} ({rec.label}) republished'
              + (f' to {matched} subscriber(s)' if args.wait_subscribers else ''))
        if view is not None:
            print(f'replay: {view.summary()}')
    return EXIT_OK


def _drive_cli(args, rec: hbag.RecordedRun, cfg: dict, where: str) -> int:
    print(f'replay: driving nn {registry.config_label(cfg)} open loop with {args.bag} '
          f'({rec.label}) on {where}', flush=True)
    res = drive_nn(args.bag, args.out, cfg, start_node=not args.use_running_node,
                   timeout_s=args.timeout,
                   progress=lambda s: print(f'replay: {s}', flush=True))
    line = f'replay: run {res.run_id}: {res.samples} samples, outputs in {res.out_bag}'
    if res.max_abs_du_v is not None:
        line += (f'; max |u_NL - recorded u_NL| = {res.max_abs_du_v:.3g} V, '
                 f'max |f_hat - recorded f_hat| = {res.max_abs_dfhat_v:.3g} V')
    print(line)
    foreign = sum(res.counts.get('foreign', {}).values())
    if foreign:
        print(f'replay: {foreign} message(s) of other publishers ignored')
    if res.node_returncode not in (None, 0):
        print(f'replay: warning: nn_node exited with {res.node_returncode}', file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
