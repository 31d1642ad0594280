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
* ``inprocess_step_us``: :func:`hdd_studies.section5.loop.simulate` per sample, same scenario;
* ``--hosts netns`` (root): also ``netns_pingpong_rtt_us`` and ``netns_graph_step_us``, the
  same two measurements with every process in a network namespace of its own (one veth-bridge
  hop, DDS over UDPv4 only; ``hdd_bringup.netns``), interleaved with the loopback ones;
* ``--soak [N]`` (alone): N samples (default 10^6) through the graph with the streamed trace
  and the NN weights; ``soak_rss_growth_mb`` per node from 10 % to 100 % of the run (target
  under 5 MB each) and ``soak_trace_equals_inprocess``;
* ``map_section5_s``: the Section 5 cells of a 40 x 40 design map (1,600 runs of a 1 um step,
  600 samples each, :func:`hdd_studies.design.maps.section5_performance`), goal under 30 s;
  ``batched_peng_run_samples_per_s`` (and ``scalar_peng_run_samples_per_s``, one VcmPlant per
  run as BatchPeng did before hdd_plant.batch): the Peng plant open loop, 1,600 runs
  (``--design-only`` runs just these);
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
import contextlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from hdd_bringup.graph import GraphError, NodeGraph, install_sigterm_handler, run_scenario
from hdd_common.cli import OneLineParser, check_output_path
from hdd_common.scenario import StepScenario
from hdd_studies.section5.loop import simulate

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
    from hdd_common.stamps import stamp_of
    from hdd_ros.qos import create_publisher, create_subscription
    from hdd_ros.waiter import InputWaiter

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

    from hdd_common.stamps import stamp_of
    from hdd_interfaces.msg import Control, Measurement
    from hdd_ros.qos import lockstep_qos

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

def pingpong(n: int, executor: bool = False, placement=None) -> float:
    """Round-trip time in us of ``n`` ping-pongs between two processes (placed by
    ``placement``, e.g. in two network namespaces, if given)."""
    suffix = '-executor' if executor else ''
    me = [sys.executable, str(Path(__file__).resolve())]
    with NodeGraph(placement=placement) as g:
        g.start('pong', me + ['--role', 'pong' + suffix, '--n', str(n)])
        g.start('ping', me + ['--role', 'ping' + suffix, '--n', str(n)])
        result = g.wait(timeout_s=120.0 + n * 0.01)
        if not result.ok:
            raise GraphError('ping-pong failed:\n' + result.describe(), result)
        return json.loads(result.processes['ping'].stdout.strip().splitlines()[-1])['rtt_us']


def graph_step(scenario: StepScenario, placement=None) -> dict:
    """The plant's summary of one graph run (``step_us`` etc.)."""
    return run_scenario(scenario, placement=placement).summary


def inprocess_step(scenario: StepScenario) -> float:
    """Wall time per sample of the in-process loop, us."""
    t0 = time.perf_counter()
    simulate(scenario)
    return (time.perf_counter() - t0) / scenario.n_steps * 1e6


def spinstand_study() -> float:
    """Wall time of the default spin-stand study (no figures), s."""
    from hdd_studies.spinstand.study import StudyConfig, run_study

    t0 = time.perf_counter()
    run_study(StudyConfig(), None)
    return time.perf_counter() - t0


MAP_SECTION5_TARGET_S = 30.0


def map_section5(grid: int = 40) -> float:
    """Wall time of the Section 5 cells of a grid x grid design map (1 um steps of 60 ms), s."""
    from hdd_nn.rbf import named_config
    from hdd_studies.design.maps import grid_axes, section5_performance

    cfg = named_config('paper-sim')
    gammas, sigmas = grid_axes(cfg, grid)
    t0 = time.perf_counter()
    section5_performance(cfg, gammas, sigmas)
    return time.perf_counter() - t0


def batched_peng(n_runs: int = 1600, n_steps: int = 600) -> dict:
    """Run-samples per second of the Peng plant, batched and one VcmPlant per run (old).

    Open loop, u a 20 mV random sequence (the pivot sticks, breaks away and reverses).
    """
    import numpy as np

    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams, VcmPlant

    u = 0.02 * np.random.default_rng(0).standard_normal((n_steps, n_runs))
    plant = BatchVcmPlant(PlantParams(), n_runs)
    t0 = time.perf_counter()
    for k in range(n_steps):
        plant.step(u[k])
    batched = n_runs * n_steps / (time.perf_counter() - t0)
    few = 50
    singles = [VcmPlant(PlantParams()) for _ in range(few)]
    t0 = time.perf_counter()
    for k in range(n_steps):
        for p, uk in zip(singles, u[k, :few].tolist(), strict=True):
            p.step(uk)
    scalar = few * n_steps / (time.perf_counter() - t0)
    return {'batched_peng_run_samples_per_s': batched,
            'scalar_peng_run_samples_per_s': scalar}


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

    from hdd_bringup.graph import load_trace, scenario_parameters
    from hdd_common.params_yaml import write_params_file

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
    p.add_argument('--hosts', choices=('local', 'netns'), default='local',
                   help="'netns' (root): also the ping-pong and the graph with every process "
                        'in a network namespace of its own, beside the loopback figures')
    p.add_argument('--discovery', choices=('subnet', 'static'), default='subnet',
                   help='discovery across the namespaces (default subnet: multicast)')
    p.add_argument('--design-only', action='store_true',
                   help='only the design-tool figures (map_section5_s, batched Peng)')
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
    if args.hosts == 'netns' and args.soak is not None:
        p.error('--hosts netns: not with --soak')
    install_sigterm_handler()
    if args.design_only:
        out = {'map_section5_s': map_section5(), **batched_peng()}
        out['targets'] = {f'map_section5_s < {MAP_SECTION5_TARGET_S:g} s':
                          out['map_section5_s'] < MAP_SECTION5_TARGET_S}
        text = json.dumps(out, indent=2)
        print(text)
        if args.json is not None:
            args.json.write_text(text + '\n')
        return 0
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
    with contextlib.ExitStack() as stack:
        try:
            net = _netns_hosts(stack, args.discovery) if args.hosts == 'netns' else None
        except (GraphError, KeyboardInterrupt) as exc:
            print(f'bench.py: error: --hosts netns: {str(exc) or "interrupted"}', file=sys.stderr)
            return 1
        if net is not None:
            runs.update({'netns_pingpong_rtt_us': [], 'netns_graph_step_us': []})
        return _bench(args, scenario, runs, ignored, net)


def _netns_hosts(stack: contextlib.ExitStack, discovery: str):
    """The namespaces of ``--hosts netns`` (one per process name used here), entered on
    ``stack``; GraphError with one line if they cannot be made."""
    from hdd_bringup import netns

    why = netns.unavailable()
    if why is not None:
        raise GraphError(why)
    netns.sweep_stale()
    try:
        return stack.enter_context(netns.NetnsHosts(
            hosts=('plant', 'controller', 'nn', 'ping', 'pong'), discovery=discovery))
    except netns.NetnsError as exc:
        raise GraphError(str(exc)) from None


def _count_odd(s: dict) -> int:
    return sum(sum(s[kind].values()) for kind in ('ignored', 'foreign', 'malformed'))


def _bench(args, scenario, runs, ignored, net) -> int:
    try:
        for r in range(args.repeats):
            runs['pingpong_rtt_us'].append(pingpong(args.samples))
            if net is not None:
                runs['netns_pingpong_rtt_us'].append(pingpong(args.samples, placement=net))
            s = graph_step(scenario)
            runs['graph_step_us'].append(s['step_us'])
            ignored.append(_count_odd(s))
            if net is not None:
                s = graph_step(scenario, placement=net)
                runs['netns_graph_step_us'].append(s['step_us'])
                ignored.append(_count_odd(s))
            if not args.no_executor:
                runs['pingpong_executor_rtt_us'].append(pingpong(args.samples // 4, True))
            runs['inprocess_step_us'].append(inprocess_step(scenario))
            print(f'run {r + 1}/{args.repeats}: ' + ', '.join(
                f'{k} {v[-1]:.1f}' for k, v in runs.items() if v), flush=True)
        study_s = None if args.no_spinstand else spinstand_study()
        design = {'map_section5_s': map_section5(), **batched_peng()}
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
    if net is not None:
        out['netns_graph_samples_per_s'] = 1e6 / med['netns_graph_step_us']
        out['netns_to_loopback_rtt'] = med['netns_pingpong_rtt_us'] / med['pingpong_rtt_us']
        out['netns_to_loopback_graph'] = med['netns_graph_step_us'] / med['graph_step_us']
    if study_s is not None:
        out['spinstand_study_s'] = study_s
        out['targets'][f'spin-stand study < {SPINSTAND_TARGET_S:g} s'] = (
            study_s < SPINSTAND_TARGET_S)
    out.update(design)
    out['targets'][f'map_section5_s < {MAP_SECTION5_TARGET_S:g} s'] = (
        design['map_section5_s'] < MAP_SECTION5_TARGET_S)
    out['runs'] = runs
    out['ignored_messages'] = ignored
    out['setup'] = {
        'samples': args.samples, 'repeats': args.repeats, 'scenario': 'Section 5, NN paper-sim',
        'cpus': os.cpu_count(), 'loadavg_after': os.getloadavg(),
        'python': platform.python_version(), 'machine': platform.machine(),
        'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
        'hosts': args.hosts if net is None else f'netns ({net.discovery} discovery)',
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
