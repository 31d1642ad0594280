"""The command line of ``scripts/bench.py``: its flags, and one run of the benchmark (the loop
figures interleaved, the design-tool figures, or the soak) with its targets, printed and
written as JSON. What each figure measures: :mod:`hdd_studies.bench`.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import platform
import statistics
from pathlib import Path

from hdd_bringup.graph import GraphError, install_sigterm_handler
from hdd_bringup.pingpong import peer, pingpong
from hdd_common import jit
from hdd_common.cli import OneLineParser, check_output_path, exit_on_failure
from hdd_common.scenario import StepScenario
from hdd_studies.bench.figures import (
    BATCHED_RSPS_TARGET,
    COMPILED_INPROCESS_SPS_TARGET,
    COMPILED_MAP_SECTION5_TARGET_S,
    COMPILED_SPINSTAND_TARGET_S,
    COMPOSED_RATIO_TARGET,
    INPROCESS_SPS_TARGET,
    MAP_SECTION5_TARGET_S,
    RATIO_TARGET,
    SPINSTAND_TARGET_S,
    SPS_TARGET,
    batched_closed_loop,
    batched_peng,
    compile_times,
    graph_step,
    inprocess_step,
    map_section5,
    montecarlo_runs,
    recorded_graph_step,
    spinstand_study,
)
from hdd_studies.bench.soak import SOAK_RSS_TARGET_MB, soak
from hdd_studies.engine import default_engine

__all__ = ['build_parser', 'run']


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/bench.py`` (``--role`` and ``--n`` hidden: one ping-pong peer);
    ``doc``, the script's docstring, gives the description (its first paragraph)."""
    p = OneLineParser(prog='bench.py', description=doc.split('\n\n')[0])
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
                   help='only the design-tool and batched-engine figures (map_section5_s, '
                        'batched Peng, the batched closed loop, compile_s) on both engines')
    p.add_argument('--montecarlo-only', action='store_true',
                   help='only montecarlo_runs_per_s (Section 5 Monte Carlo study on embedded '
                        'Dask clusters of 1 and 2 workers)')
    p.add_argument('--role', help=argparse.SUPPRESS)
    p.add_argument('--n', type=int, default=10000, help=argparse.SUPPRESS)
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), then run what they ask for.

    Returns
    -------
    int
        Exit code: 0; a failed graph run or ``--hosts netns`` set-up ends the program with one
        line and 1, Ctrl-C/SIGTERM during the loop figures with 130
        (:func:`hdd_common.cli.exit_on_failure`).
    """
    if args.role:
        return peer(args.role, args.n)
    if args.soak is not None and not 1000 <= args.soak <= 10**8:
        p.error(f'--soak must lie in [1000, 100000000] samples, got {args.soak}')
    if args.samples < 1000 or args.repeats < 1:
        p.error('--samples must be at least 1000 and --repeats at least 1')
    check_output_path(p, '--json', args.json)
    if args.hosts == 'netns' and args.soak is not None:
        p.error('--hosts netns: not with --soak')
    install_sigterm_handler()
    if args.montecarlo_only:
        return _emit(montecarlo_runs(), args.json)
    if args.design_only:
        out = _design()
        out['targets'] = _design_targets(out)
        return _emit(out, args.json)
    if args.soak is not None:
        with exit_on_failure('bench.py', (GraphError,)):
            out = soak(args.soak)
        out['targets'] = {f'every node grows < {SOAK_RSS_TARGET_MB:g} MB from 10 % to 100 %':
                          all(v < SOAK_RSS_TARGET_MB for v in out['soak_rss_growth_mb'].values()),
                          'trace equals the in-process run': out['soak_trace_equals_inprocess']}
        return _emit(out, args.json)
    ts = 1e-4
    scenario = StepScenario(nn='paper-sim', duration_s=args.samples * ts, ts_s=ts)
    runs: dict[str, list[float]] = {'pingpong_rtt_us': [], 'pingpong_executor_rtt_us': [],
                                    'graph_step_us': [], 'composed_graph_step_us': [],
                                    'graph_one_peer_step_us': [], 'recorded_graph_step_us': [],
                                    'graph_plant_cpu_us': [], 'composed_plant_cpu_us': [],
                                    'inprocess_step_us': [], 'inprocess_python_step_us': []}
    ignored = []
    with contextlib.ExitStack() as stack:
        with exit_on_failure('bench.py', (GraphError,), prefix='--hosts netns: ',
                             interrupted='interrupted while setting up --hosts netns'):
            net = _netns_hosts(stack, args.discovery) if args.hosts == 'netns' else None
        if net is not None:
            runs.update({'netns_pingpong_rtt_us': [], 'netns_graph_step_us': []})
        return _bench(args, scenario, runs, ignored, net)


def _design() -> dict:
    """The design-tool and batched-engine figures, on the default engine and on the Python
    one, and the kernels' compile cost (where numba is installed)."""
    out = {'map_section5_s': map_section5(),
           'map_section5_python_s': map_section5(engine='python'),
           'batched_run_samples_per_s': batched_closed_loop(),
           'batched_python_run_samples_per_s': batched_closed_loop('python'), **batched_peng()}
    if jit.AVAILABLE:
        times = compile_times()
        out['compile_s'] = {'first': times['compile_first_s'],
                            'cached': times['compile_cached_s'],
                            'python_engine': times['compile_python_s']}
    return out


def _design_targets(design: dict) -> dict:
    out = {f'map_section5_s < {MAP_SECTION5_TARGET_S:g} s':
           design['map_section5_s'] < MAP_SECTION5_TARGET_S}
    if default_engine() == 'compiled':
        out[f'map_section5_s (compiled) < {COMPILED_MAP_SECTION5_TARGET_S:g} s'] = (
            design['map_section5_s'] < COMPILED_MAP_SECTION5_TARGET_S)
        out[f'batched (compiled) >= {BATCHED_RSPS_TARGET:g} run-samples/s'] = (
            design['batched_run_samples_per_s'] >= BATCHED_RSPS_TARGET)
    return out


def _emit(out: dict, json_path: Path | None) -> int:
    """Print the figures as JSON, and write them to ``json_path`` if given."""
    text = json.dumps(out, indent=2)
    print(text)
    if json_path is not None:
        json_path.write_text(text + '\n')
    return 0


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
    one_peer = dataclasses.replace(scenario, nn='off')
    with exit_on_failure('bench.py', (GraphError,), interrupted='interrupted'):
        for r in range(args.repeats):
            runs['pingpong_rtt_us'].append(pingpong(args.samples))
            if net is not None:
                runs['netns_pingpong_rtt_us'].append(pingpong(args.samples, placement=net))
            s = graph_step(scenario)
            runs['graph_step_us'].append(s['step_us'])
            runs['graph_plant_cpu_us'].append(s['step_cpu_us'])
            ignored.append(_count_odd(s))
            if net is not None:
                s = graph_step(scenario, placement=net)
                runs['netns_graph_step_us'].append(s['step_us'])
                ignored.append(_count_odd(s))
            # The composed graph, then the step breakdown: one peer (no NN), and every step
            # waiting for the recorder's acknowledgement too.
            for key, summary in (
                    ('composed_graph_step_us', lambda: graph_step(scenario, compose=True)),
                    ('graph_one_peer_step_us', lambda: graph_step(one_peer)),
                    ('recorded_graph_step_us', lambda: recorded_graph_step(scenario))):
                s = summary()
                runs[key].append(s['step_us'])
                if key == 'composed_graph_step_us':
                    runs['composed_plant_cpu_us'].append(s['step_cpu_us'])
                ignored.append(_count_odd(s))
            if not args.no_executor:
                runs['pingpong_executor_rtt_us'].append(pingpong(args.samples // 4, True))
            runs['inprocess_step_us'].append(inprocess_step(scenario))
            runs['inprocess_python_step_us'].append(inprocess_step(scenario, 'python'))
            print(f'run {r + 1}/{args.repeats}: ' + ', '.join(
                f'{k} {v[-1]:.1f}' for k, v in runs.items() if v), flush=True)
        study = {} if args.no_spinstand else {
            'spinstand_study_s': spinstand_study(),
            'spinstand_study_python_s': spinstand_study('python')}
        design = _design()
        mc = montecarlo_runs()
    med = {k: statistics.median(v) for k, v in runs.items() if v}
    out = dict(med)
    out['graph_samples_per_s'] = 1e6 / med['graph_step_us']
    out['graph_to_pingpong'] = med['graph_step_us'] / med['pingpong_rtt_us']
    out['composed_graph_samples_per_s'] = 1e6 / med['composed_graph_step_us']
    out['composed_to_graph'] = med['composed_graph_step_us'] / med['graph_step_us']
    out['one_peer_to_pingpong'] = med['graph_one_peer_step_us'] / med['pingpong_rtt_us']
    out['recorded_to_graph'] = med['recorded_graph_step_us'] / med['graph_step_us']
    out['plant_cpu_to_graph'] = med['graph_plant_cpu_us'] / med['graph_step_us']
    if 'pingpong_executor_rtt_us' in med:
        out['executor_to_waitset'] = med['pingpong_executor_rtt_us'] / med['pingpong_rtt_us']
    out['targets'] = {
        f'graph_step_us <= {RATIO_TARGET} x pingpong_rtt_us':
            out['graph_to_pingpong'] <= RATIO_TARGET,
        f'graph >= {SPS_TARGET:g} samples/s': out['graph_samples_per_s'] >= SPS_TARGET,
        f'composed_graph_step_us <= {COMPOSED_RATIO_TARGET} x graph_step_us':
            out['composed_to_graph'] <= COMPOSED_RATIO_TARGET,
        f'in-process >= {INPROCESS_SPS_TARGET:g} samples/s':
            1e6 / med['inprocess_step_us'] >= INPROCESS_SPS_TARGET,
    }
    out['inprocess_samples_per_s'] = 1e6 / med['inprocess_step_us']
    out['inprocess_python_samples_per_s'] = 1e6 / med['inprocess_python_step_us']
    out['engine'] = default_engine()
    if out['engine'] == 'compiled':
        out['targets'][f'in-process (compiled) >= {COMPILED_INPROCESS_SPS_TARGET:g} samples/s'] \
            = out['inprocess_samples_per_s'] >= COMPILED_INPROCESS_SPS_TARGET
    if net is not None:
        out['netns_graph_samples_per_s'] = 1e6 / med['netns_graph_step_us']
        out['netns_to_loopback_rtt'] = med['netns_pingpong_rtt_us'] / med['pingpong_rtt_us']
        out['netns_to_loopback_graph'] = med['netns_graph_step_us'] / med['graph_step_us']
    if study:
        out.update(study)
        study_s = study['spinstand_study_s']
        out['targets'][f'spin-stand study < {SPINSTAND_TARGET_S:g} s'] = (
            study_s < SPINSTAND_TARGET_S)
        if out['engine'] == 'compiled':
            out['targets'][f'spin-stand study (compiled) < {COMPILED_SPINSTAND_TARGET_S:g} s'] \
                = study_s < COMPILED_SPINSTAND_TARGET_S
    out.update(design)
    out.update(mc)
    out['targets'].update(_design_targets(design))
    out['runs'] = runs
    out['ignored_messages'] = ignored
    out['setup'] = {
        'samples': args.samples, 'repeats': args.repeats, 'scenario': 'Section 5, NN paper-sim',
        'cpus': os.cpu_count(), 'loadavg_after': os.getloadavg(),
        'python': platform.python_version(), 'machine': platform.machine(),
        'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
        'hosts': args.hosts if net is None else f'netns ({net.discovery} discovery)',
    }
    return _emit(out, args.json)
