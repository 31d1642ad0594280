"""Replay as ``ros2 bag play``: a bag's messages republished in sample order with their
recorded stamps and ``/clock`` (``scripts/replay.py BAG``; :mod:`hdd_bag.replay`)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from hdd_bag import bag as hbag
from hdd_bag.replay_env import ReplayError, _domain
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.stamps import NS_PER_S, ns_to_step, step_to_ns, step_to_sec_nanosec

SAMPLE_ORDER = tp.SAMPLE_ORDER  # a sample's messages, as the plant and its peers publish them
DEFAULT_TOPICS = tuple(t.name for t in (*SAMPLE_ORDER, tp.RUN_END) if t is not tp.RECORDER_ACK)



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


#: How long discovery must add no subscriber on any republished topic before the first sample
#: goes out (s).
DISCOVERY_SETTLE_S = 0.3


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
    until every subscription discovered on any republished topic is matched too and discovery
    added none for :data:`DISCOVERY_SETTLE_S` (a reader's first samples would be lost
    otherwise); returns the topic waited on.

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
    _wait_settled(node, pubs, end)
    return name


def _wait_settled(node, pubs: dict[str, object], end: float) -> None:
    # A subscriber's endpoints are announced one by one: the one on another topic may be
    # discovered after its measurement reader matched. Wait until the discovered readers on
    # every topic are matched and none was added for DISCOVERY_SETTLE_S (or until ``end``).
    last, since = None, time.monotonic()
    while time.monotonic() < end:
        seen = tuple(node.count_subscribers(t) for t in pubs)
        if seen != last:
            last, since = seen, time.monotonic()
        elif (time.monotonic() - since >= DISCOVERY_SETTLE_S
              and all(p.get_subscription_count() >= c
                      for p, c in zip(pubs.values(), seen, strict=True))):
            return
        time.sleep(0.02)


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
