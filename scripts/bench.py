#!/usr/bin/env python3
"""Speed of the distributed loop against its floor (a benchmark, not a test).

Measures, in one run and interleaved (so a change of machine load hits all of them alike):

* ``pingpong_rtt_us``: the raw two-process rclpy round trip with the loop's QoS, message type
  and wait primitive (a ``Measurement`` out, a ``Control`` back, hand-driven wait sets, the
  wire codec and publisher-GID takes, as in the nodes): the floor for one lockstep step;
* ``pingpong_executor_rtt_us``: the same round trip through ``SingleThreadedExecutor``
  (message objects, callbacks), for comparison;
* ``graph_step_us``: the plant/controller/NN graph's wall time per sample with the NN on
  (measured by the plant from step 0 to the last step, without start-up and handshake);
* ``inprocess_step_us``: :func:`hdd_sim.loop.simulate` per sample, same scenario;
* ``--soak [N]`` (alone): N samples (default 10^6) through the graph with the streamed trace
  and the NN weights; ``soak_rss_growth_mb`` per node from 10 % to 100 % of the run (target
  under 5 MB each) and ``soak_trace_equals_inprocess``;
* ``spinstand_study_s``: wall time of the full spin-stand study of ``scripts/spinstand.py``
  (both loops, the Section 6 loop under every reading, all configurations, sweeps, spectra,
  step averages, describing-function runs; figures excluded), once, after the loop figures
  (``--no-spinstand`` skips it).

Every loop figure is the median over ``--repeats`` runs. Targets (2-core machine):
graph_step_us at most 1.5 x pingpong_rtt_us, at least 3000 samples/s for the graph, at least
50,000 samples/s in-process, and the spin-stand study in under 120 s.

Usage::

    python scripts/bench.py --json results/bench.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from hdd_common.scenario import StepScenario
from hdd_sim.cli import OneLineParser, check_output_path
from hdd_sim.graph import GraphError, NodeGraph, install_sigterm_handler, run_scenario
from hdd_sim.loop import simulate

PING, PONG = '/bench/ping', '/bench/pong'
END_SEC = -7  # stamp of the "stop" message of the ping side
WARMUP = 200
RATIO_TARGET = 1.5
SPS_TARGET = 3000.0
INPROCESS_SPS_TARGET = 50000.0
SPINSTAND_TARGET_S = 120.0


# --------------------------------------------------------------------------------------------
# The ping-pong peers (run as separate processes: bench.py --role ...)
# --------------------------------------------------------------------------------------------

def _peer(role: str, n: int, ts_s: float = 1e-4) -> int:
    import rclpy
    from rclpy.node import Node

    from hdd_common import topics, wire
    from hdd_common.ros import InputWaiter, create_publisher, create_subscription, stamp_of

    rclpy.init()
    node = Node(f'bench_{role.replace("-", "_")}', start_parameter_services=False)
    try:
        ping = role.startswith('ping')
        out_t, in_t = (PING, PONG) if ping else (PONG, PING)
        executor = role.endswith('executor')
        meas_t = topics.Topic(PING, topics.MEASUREMENT.type, True, 'bench')
        ctrl_t = topics.Topic(PONG, topics.U_LINEAR.type, True, 'bench')
        out, inp = (meas_t, ctrl_t) if ping else (ctrl_t, meas_t)
        if executor:
            return _executor_peer(node, create_publisher(node, out), inp, ping, n, ts_s)
        pub = create_publisher(node, out)
        sub = create_subscription(node, inp)
        waiter = InputWaiter(node, [(inp, sub)])
        if not ping:
            while True:
                waiter.wait(60.0)
                while (r := waiter.take(0)) is not None:
                    f, gid = r
                    if f.sec == END_SEC:
                        return 0
                    waiter.pins[0] = gid  # as the peers do: the plant's writer only
                    pub.publish(wire.CONTROL.encode(f.sec, f.nanosec, -f.y_um))
        _await_match(pub, sub)
        # One round trip pins the replier (as the plant pins its peers), WARMUP more, then the
        # timed ones.
        pub.publish(wire.MEASUREMENT.encode(*stamp_of(0, ts_s), 0.0, 0.5))
        while (r := waiter.take(0)) is None:
            waiter.wait(10.0)
        waiter.pins[0] = r[1]
        for k in range(1, 1 + WARMUP + n):
            if k == 1 + WARMUP:
                t0 = time.perf_counter()
            st = stamp_of(k, ts_s)
            pub.publish(wire.MEASUREMENT.encode(st[0], st[1], float(k), 0.5))
            waiter.wait_stamped({0: st}, 10.0, k)
        dt = time.perf_counter() - t0
        pub.publish(wire.MEASUREMENT.encode(END_SEC, 0, 0.0, 0.0))
        pub.wait_for_all_acked()
        print(json.dumps({'rtt_us': dt / n * 1e6, 'n': n}))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _await_match(pub, sub, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        if time.monotonic() > end:
            raise RuntimeError('ping-pong peers did not match')
        time.sleep(0.01)
    time.sleep(0.2)  # both directions matched on both sides


def _executor_peer(node, pub, inp, ping: bool, n: int, ts_s: float) -> int:
    from rclpy.executors import SingleThreadedExecutor

    from hdd_common.ros import lockstep_qos, stamp_of
    from hdd_interfaces.msg import Control, Measurement

    state = {'got': None, 'stop': False}
    out = Control()

    def on_msg(m) -> None:
        if ping:
            state['got'] = m
            return
        if m.header.stamp.sec == END_SEC:
            state['stop'] = True
            return
        out.header.stamp = m.header.stamp
        out.u_v = -m.y_um
        pub.publish(out)

    sub = node.create_subscription(Control if ping else Measurement, inp.name, on_msg,
                                   lockstep_qos())
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if not ping:
        while not state['stop']:
            ex.spin_once(timeout_sec=60.0)
        return 0
    _await_match(pub, sub)
    msg = Measurement()
    for k in range(WARMUP + n):
        if k == WARMUP:
            t0 = time.perf_counter()
        st = stamp_of(k, ts_s)
        msg.header.stamp.sec, msg.header.stamp.nanosec = st
        msg.y_um, msg.d_um = float(k), 0.5
        state['got'] = None
        pub.publish(msg)
        while state['got'] is None or (state['got'].header.stamp.sec,
                                       state['got'].header.stamp.nanosec) != st:
            ex.spin_once(timeout_sec=10.0)
    dt = time.perf_counter() - t0
    msg.header.stamp.sec = END_SEC
    pub.publish(msg)
    pub.wait_for_all_acked()
    print(json.dumps({'rtt_us': dt / n * 1e6, 'n': n}))
    return 0


# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------

def pingpong(n: int, executor: bool = False) -> float:
    """Round-trip time in us of ``n`` ping-pongs between two processes."""
    suffix = '-executor' if executor else ''
    me = [sys.executable, str(Path(__file__).resolve())]
    with NodeGraph() as g:
        g.start('pong', me + ['--role', 'pong' + suffix, '--n', str(n)])
        g.start('ping', me + ['--role', 'ping' + suffix, '--n', str(n)])
        result = g.wait(timeout_s=120.0 + n * 0.01)
        if not result.ok:
            raise GraphError('ping-pong failed:\n' + result.describe(), result)
        return json.loads(result.processes['ping'].stdout.strip().splitlines()[-1])['rtt_us']


def graph_step(scenario: StepScenario) -> dict:
    """The plant's summary of one graph run (``step_us`` etc.)."""
    return run_scenario(scenario).summary


def inprocess_step(scenario: StepScenario) -> float:
    """Wall time per sample of the in-process loop, us."""
    t0 = time.perf_counter()
    simulate(scenario)
    return (time.perf_counter() - t0) / scenario.n_steps * 1e6


def spinstand_study() -> float:
    """Wall time of the default spin-stand study (no figures), s."""
    from hdd_sim.spinstand.study import StudyConfig, run_study

    t0 = time.perf_counter()
    run_study(StudyConfig(), None)
    return time.perf_counter() - t0


SOAK_RSS_TARGET_MB = 5.0


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def soak(n: int, poll_s: float = 0.5) -> dict:
    """Memory of every node over one long graph run (``--soak``).

    Samples each node's resident set every ``poll_s`` from step 0 (the plant's log line) to
    the end, and reports per node the growth from 10 % to 100 % of the loop's wall time, and
    whether the plant's trace (``.npz``, streamed) equals the in-process run bit for bit.
    """
    import numpy as np

    from hdd_sim.graph import load_trace, scenario_parameters, write_params_file

    sc = StepScenario(nn='paper-sim', duration_s=n * 1e-4, ts_s=1e-4)
    with NodeGraph() as g:
        trace = g.log_dir / 'trace.npz'
        params = scenario_parameters(sc, trace_path=trace, record_weights=True)
        pfile = write_params_file(g.log_dir / 'params.yaml', params)
        for name in params:
            g.start_node(name, params_files=[pfile])
        series: dict[str, list[tuple[float, int]]] = {name: [] for name in params}
        t_start = None
        err = g.log_dir / 'plant.err'
        while g.running() == list(params) or 'plant' in g.running():
            now = time.monotonic()
            if t_start is None and err.exists() and 'step 0' in err.read_text():
                t_start = now
            if t_start is not None:
                for name in params:
                    rss = _rss_kb(g.pid(name))
                    if rss is not None:
                        series[name].append((now, rss))
            if any(c not in (None, 0) for c in (p.popen.poll() for p in g._procs.values())):
                break
            time.sleep(poll_s)
        result = g.wait(timeout_s=120)
        if not result.ok or t_start is None:
            raise GraphError('soak run failed:\n' + result.describe(), result)
        tr, summary = load_trace(trace)
    t_end = max(t for pts in series.values() for t, _ in pts)
    growth = {}
    for name, pts in series.items():
        at10 = next(r for t, r in pts if t >= t_start + 0.1 * (t_end - t_start))
        growth[name] = (pts[-1][1] - at10) / 1024.0
    ref = simulate(sc)
    equal = all(np.array_equal(getattr(tr, c), getattr(ref, c))
                for c in ('y', 'u_linear', 'u_nn', 'f_hat', 'f_true')) and np.array_equal(
        tr.weights, ref.weights)
    return {'soak_samples': n, 'soak_rss_growth_mb': growth,
            'soak_rss_mb_at_end': {k: v[-1][1] / 1024.0 for k, v in series.items()},
            'soak_trace_equals_inprocess': bool(equal), 'soak_step_us': summary['step_us']}


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='bench.py', description=__doc__.split('\n\n')[0])
    p.add_argument('--json', type=Path, metavar='PATH', help='write the figures as JSON')
    p.add_argument('--samples', type=int, default=20000,
                   help='samples per graph run and round trips per ping-pong (default 20000)')
    p.add_argument('--repeats', type=int, default=3, help='runs of each measurement (median)')
    p.add_argument('--no-executor', action='store_true',
                   help='skip the executor ping-pong (reference figure only)')
    p.add_argument('--no-spinstand', action='store_true',
                   help='skip timing the spin-stand study')
    p.add_argument('--soak', type=int, nargs='?', const=1_000_000, metavar='N',
                   help='only the soak: N samples (default 10^6) through the graph, RSS growth '
                        'of every node and the trace against the in-process run')
    p.add_argument('--role', help=argparse.SUPPRESS)
    p.add_argument('--n', type=int, default=10000, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role:
        return _peer(args.role, args.n)
    if args.soak is not None and not 1000 <= args.soak <= 10**8:
        p.error(f'--soak must lie in [1000, 100000000] samples, got {args.soak}')
    if args.samples < 1000 or args.repeats < 1:
        p.error('--samples must be at least 1000 and --repeats at least 1')
    check_output_path(p, '--json', args.json)
    install_sigterm_handler()
    if args.soak is not None:
        try:
            out = soak(args.soak)
        except GraphError as exc:
            print(f'bench.py: error: {exc}', file=sys.stderr)
            return 1
        out['targets'] = {f'every node grows < {SOAK_RSS_TARGET_MB:g} MB from 10 % to 100 %':
                          all(v < SOAK_RSS_TARGET_MB for v in out['soak_rss_growth_mb'].values()),
                          'trace equals the in-process run': out['soak_trace_equals_inprocess']}
        text = json.dumps(out, indent=2)
        print(text)
        if args.json is not None:
            args.json.write_text(text + '\n')
        return 0
    ts = 1e-4
    scenario = StepScenario(nn='paper-sim', duration_s=args.samples * ts, ts_s=ts)
    runs: dict[str, list[float]] = {'pingpong_rtt_us': [], 'pingpong_executor_rtt_us': [],
                                    'graph_step_us': [], 'inprocess_step_us': []}
    ignored = []
    try:
        for r in range(args.repeats):
            runs['pingpong_rtt_us'].append(pingpong(args.samples))
            s = graph_step(scenario)
            runs['graph_step_us'].append(s['step_us'])
            ignored.append(sum(sum(s[kind].values()) for kind in ('ignored', 'foreign',
                                                                    'malformed')))
            if not args.no_executor:
                runs['pingpong_executor_rtt_us'].append(pingpong(args.samples // 4, True))
            runs['inprocess_step_us'].append(inprocess_step(scenario))
            print(f'run {r + 1}/{args.repeats}: ' + ', '.join(
                f'{k} {v[-1]:.1f}' for k, v in runs.items() if v), flush=True)
        study_s = None if args.no_spinstand else spinstand_study()
    except GraphError as exc:
        print(f'bench.py: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('bench.py: interrupted', file=sys.stderr)
        return 130
    med = {k: statistics.median(v) for k, v in runs.items() if v}
    out = dict(med)
    out['graph_samples_per_s'] = 1e6 / med['graph_step_us']
    out['graph_to_pingpong'] = med['graph_step_us'] / med['pingpong_rtt_us']
    if 'pingpong_executor_rtt_us' in med:
        out['executor_to_waitset'] = med['pingpong_executor_rtt_us'] / med['pingpong_rtt_us']
    out['targets'] = {
        f'graph_step_us <= {RATIO_TARGET} x pingpong_rtt_us':
            out['graph_to_pingpong'] <= RATIO_TARGET,
        f'graph >= {SPS_TARGET:g} samples/s': out['graph_samples_per_s'] >= SPS_TARGET,
        f'in-process >= {INPROCESS_SPS_TARGET:g} samples/s':
            1e6 / med['inprocess_step_us'] >= INPROCESS_SPS_TARGET,
    }
    out['inprocess_samples_per_s'] = 1e6 / med['inprocess_step_us']
    if study_s is not None:
        out['spinstand_study_s'] = study_s
        out['targets'][f'spin-stand study < {SPINSTAND_TARGET_S:g} s'] = (
            study_s < SPINSTAND_TARGET_S)
    out['runs'] = runs
    out['ignored_messages'] = ignored
    out['setup'] = {
        'samples': args.samples, 'repeats': args.repeats, 'scenario': 'Section 5, NN paper-sim',
        'cpus': os.cpu_count(), 'loadavg_after': os.getloadavg(),
        'python': platform.python_version(), 'machine': platform.machine(),
        'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
