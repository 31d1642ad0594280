#!/usr/bin/env python3
"""Run one scenario on the distributed graph: plant, controller and NN as separate processes.

Section 5 (default): takes the same scenario flags as ``simulate.py`` and writes the same
outputs (``--json``, ``--trace``, ``--plot``). ``--spinstand``: one Section 6 spin-stand
scenario (sine, step or d = 0 demand; spin-stand plant with the disk disturbances, the Section 6
controller, a Table 2 NN set), the one ``hdd_studies.spinstand.loops.stepwise_run`` computes in
process. The trace is built from the values that crossed the wire. The nodes run on a private
ROS_DOMAIN_ID with localhost discovery; every process is stopped on success, on failure and on
Ctrl-C/SIGTERM. ``--hosts netns`` (root only) runs each node and the recorder in a network
namespace of its own, as separate hosts joined by a private bridge, DDS over UDPv4 only,
discovering each other by multicast (``--discovery subnet``) or static peers (``static``); every
namespace is removed at the end (``hdd_bringup.netns``, ``docs/deployment.md``). Exit status: 0
success, 1 a node failed (or the namespaces could not be made), 2 usage error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from pathlib import Path

from hdd_bag import bag as hbag
from hdd_bag.bag import BagPathError, check_new_bag_path
from hdd_bringup import netns
from hdd_bringup.graph import (
    GraphError,
    check_namespace,
    install_sigterm_handler,
    reserve_domain_id,
    run_scenario,
)
from hdd_common import registry
from hdd_common.cli import OneLineParser
from hdd_lockstep import pairing
from hdd_plant.spinstand import DEMAND_KINDS, PIVOT_SCALINGS, SpinStandScenario
from hdd_studies.analysis import format_spinstand, spinstand_metrics
from hdd_studies.section5.cli import (
    add_scenario_arguments,
    check_addon,
    check_controller,
    check_outputs,
    format_metrics,
    scenario_from_args,
    write_outputs,
)

SPIN = SpinStandScenario()
# With --spinstand the shared scenario flags default to the spin stand's values.
SPINSTAND_DEFAULTS = {'amplitude': SPIN.amplitude_um, 'duration': SPIN.duration_s,
                      'ts': SPIN.ts_s, 'step_time': SPIN.step_time_s}
SPINSTAND_ONLY = ('demand', 'frequency', 'seed', 'pivot_scaling', 'rro', 'windage', 'noise')
DISK = (('rro', 'repeatable run-out in the measured position'),
        ('windage', 'windage torque noise'), ('noise', 'position measurement noise'))


def add_spinstand_arguments(p: argparse.ArgumentParser) -> None:
    """The ``--spinstand`` switch and the flags only a spin-stand scenario has.

    The others (``--amplitude``, ``--duration``, ``--ts``, ``--step-time``, ``--disturbance``,
    ``--nn``, ``--substeps`` and the outputs) are the Section 5 flags of
    :func:`hdd_studies.section5.cli.add_scenario_arguments`, with spin-stand defaults.
    """
    s = p.add_argument_group(
        'spin stand (Section 6)',
        'with --spinstand: the plant is the simulated spin stand (docs/spinstand.md), the '
        'controller the Section 6 one, --nn takes a Table 2 set (table2-*), and --amplitude, '
        f'--duration, --ts, --step-time default to {SPIN.amplitude_um:g} um, '
        f'{SPIN.duration_s:g} s, 1/33000 s, {SPIN.step_time_s:g} s')
    s.add_argument('--spinstand', action='store_true',
                   help='run one spin-stand scenario instead of a Section 5 step')
    s.add_argument('--demand', choices=DEMAND_KINDS,
                   help=f"demand d(k): 'sine' (--amplitude sin(2 pi --frequency t)), 'step' "
                        f"(--amplitude from --step-time) or 'none' (default {SPIN.demand})")
    s.add_argument('--frequency', type=float, metavar='HZ',
                   help=f'sine frequency of the demand (default {SPIN.frequency_hz:g})')
    s.add_argument('--seed', type=int, metavar='N',
                   help=f'seed of the disturbance realisation (default {SPIN.seed})')
    s.add_argument('--pivot-scaling', choices=PIVOT_SCALINGS,
                   help="how Peng's bias and friction carry over to the spin-stand actuator "
                        f"(default {SPIN.pivot_scaling})")
    for name, what in DISK:
        s.add_argument(f'--{name}', action=argparse.BooleanOptionalAction,
                       help=f'{what} (default on)')


def spinstand_from_args(p: argparse.ArgumentParser,
                        args: argparse.Namespace) -> SpinStandScenario:
    """Build the spin-stand scenario, turning a validation error into a one-line usage error."""
    check_outputs(p, args)
    check_addon(p, args.nn)
    check_controller(p, args.controller)
    kw = {f: getattr(args, a) for a, f in (('demand', 'demand'), ('frequency', 'frequency_hz'),
                                           ('seed', 'seed'), ('pivot_scaling', 'pivot_scaling'),
                                           ('rro', 'rro'), ('windage', 'windage'),
                                           ('noise', 'noise'))
          if getattr(args, a) is not None}
    try:
        sc = SpinStandScenario(amplitude_um=args.amplitude, duration_s=args.duration,
                               step_time_s=args.step_time, ts_s=args.ts, nn=args.nn,
                               disturbance=args.disturbance, **kw)
        if args.substeps is not None:
            sc.plant_params(substeps=args.substeps)  # validates --substeps for this plant
    except ValueError as exc:
        p.error(str(exc))
    tuned = registry.resolve_config(sc.nn).ts_s if sc.nn != 'off' else None
    if tuned not in (None, sc.ts_s):
        p.error(f'--nn {sc.nn} is tuned for --ts {tuned!r}, not {sc.ts_s!r} (the spin stand '
                'takes a Table 2 set, table2-*)')
    return sc


def describe_spinstand(sc: SpinStandScenario, sep: str = ', ') -> str:
    """Label of a spin-stand scenario: demand and NN, ``sep``, disturbances and seed."""
    demand = {'sine': f'sine {sc.amplitude_um:g} um at {sc.frequency_hz:g} Hz',
              'step': f'step {sc.amplitude_um:g} um at {sc.step_time_s:g} s',
              'none': 'd = 0'}[sc.demand]
    disk = ', '.join(n for n, _ in DISK if getattr(sc, n)) or 'none'
    return (f'spin stand: {demand}, nn {sc.nn}{sep}disturbance {sc.disturbance} '
            f'({sc.pivot_scaling}), disk {disk}, seed {sc.seed}')


def write_spinstand_outputs(trace, sc: SpinStandScenario, args: argparse.Namespace,
                            extra: dict) -> dict:
    """``--json``, ``--trace`` (the CSV of ``simulate.py``) and ``--plot`` of a spin-stand
    run; returns the metrics."""
    from hdd_studies.section5.loop import write_trace_csv

    metrics = dict(spinstand_metrics(trace, sc), **extra)
    if args.trace is not None:
        write_trace_csv(trace, args.trace)
    if args.json is not None:
        out = dict(metrics, scenario=dataclasses.asdict(sc))
        args.json.write_text(json.dumps(out, indent=2, allow_nan=True) + '\n')
    if args.plot is not None:
        from hdd_studies.plots import Curve, step_figure
        step_figure([Curve(trace, sc)], args.plot, title=describe_spinstand(sc, sep='\n'))
    return metrics


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='run_graph.py', description=__doc__.split('\n\n')[0])
    add_scenario_arguments(p)
    add_spinstand_arguments(p)
    g = p.add_argument_group('graph')
    g.add_argument('--timeout', type=float, default=10.0, metavar='S',
                   help="nodes' wall-clock timeout for each input of a sample (default 10)")
    g.add_argument('--startup-timeout', type=float, default=60.0, metavar='S',
                   help='wall-clock limit for the start handshake (default 60)')
    g.add_argument('--domain-id', type=int, metavar='ID',
                   help='ROS_DOMAIN_ID to use, reserved like the default one: refused if '
                        "another of this project's runs on this machine holds it (nodes "
                        'started by hand reserve nothing; the plant still refuses to share a '
                        'namespace with another plant); with --namespace it is shared, not '
                        'reserved. Default: reserve a free one')
    g.add_argument('--log-dir', type=Path, metavar='DIR',
                   help="keep the nodes' output, parameter file and trace here")
    g.add_argument('--namespace', default='', metavar='NS',
                   help='run the whole graph, recorder included, under this ROS namespace '
                        '(e.g. /drive1): graphs under different namespaces share a '
                        'ROS_DOMAIN_ID without seeing each other')
    g.add_argument('--run-token', metavar='TOKEN',
                   help='pair the nodes by this run token (default: a fresh one; docs/'
                        "topics.md, Pairing); '' pairs them without one, as nodes by hand")
    g.add_argument('--hosts', choices=('local', 'netns'), default='local',
                   help="'local': every process on this host, localhost discovery (default); "
                        "'netns': each node and the recorder in a network namespace of its own "
                        '(needs root), DDS over UDPv4 between them')
    g.add_argument('--discovery', choices=('subnet', 'static'),
                   help="with --hosts netns: 'subnet' (multicast on the bridge, default) or "
                        "'static' (ROS_STATIC_PEERS, multicast off)")
    g.add_argument('--cleanup', action='store_true',
                   help='only remove the network namespaces left by --hosts netns runs whose '
                        'orchestrator is gone (e.g. killed with SIGKILL), and exit')
    g.add_argument('--bag', type=Path, metavar='PATH',
                   help='record the run into a new rosbag2 MCAP bag directory (refused if it '
                        'exists); the recorder joins the lockstep, so no sample is dropped')
    g.add_argument('--foxglove', nargs='?', const='8765', metavar='[HOST:]PORT',
                   help='serve the run live over the Foxglove WebSocket protocol (default '
                        '127.0.0.1:8765; docs/foxglove.md); the loop never waits for it')
    args = p.parse_args(argv)
    if args.cleanup:
        return _cleanup()
    if args.spinstand:
        p.set_defaults(**SPINSTAND_DEFAULTS)
        args = p.parse_args(argv)
        scenario = spinstand_from_args(p, args)
    else:
        given = [f"--{a.replace('_', '-')}" for a in SPINSTAND_ONLY
                 if getattr(args, a) is not None]
        if given:
            p.error(f"{', '.join(given)}: only with --spinstand")
        scenario = scenario_from_args(p, args)
    for flag in ('timeout', 'startup_timeout'):
        if not getattr(args, flag) > 0.0:
            p.error(f'--{flag.replace("_", "-")} must be positive, got {getattr(args, flag)}')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        p.error(f'--domain-id must lie in [0, 232], got {args.domain_id}')
    if args.discovery is not None and args.hosts != 'netns':
        p.error('--discovery: only with --hosts netns')
    if args.namespace:
        try:
            check_namespace(args.namespace)
        except GraphError as exc:
            p.error(f'--namespace: {exc}')
    if args.run_token is not None:
        try:
            pairing.check_token(args.run_token)
        except ValueError as exc:
            p.error(f'--run-token: {exc}')
    if args.log_dir is not None and args.log_dir.exists() and not args.log_dir.is_dir():
        p.error(f'--log-dir {str(args.log_dir)!r}: is a file, not a directory')
    if args.bag is not None:
        try:
            check_new_bag_path(args.bag)  # before any process starts
        except BagPathError as exc:
            p.error(str(exc))
    install_sigterm_handler()
    graph_kw = dict(substeps=args.substeps, timeout_s=args.timeout,
                    startup_timeout_s=args.startup_timeout, domain_id=args.domain_id,
                    log_dir=args.log_dir, controller=args.controller,
                    namespace=args.namespace, run_token=args.run_token)
    with contextlib.ExitStack() as stack:
        # Under a namespace a domain is shared by design (each graph its own namespace and
        # run token); without one an explicit domain is reserved like the default one.
        if args.domain_id is not None and not args.namespace:
            try:
                stack.enter_context(reserve_domain_id([args.domain_id]))
            except GraphError:
                print(f'run_graph.py: error: --domain-id {args.domain_id} is reserved by '
                      'another run on this machine', file=sys.stderr)
                return 1
        if args.foxglove is not None:  # the live view (hdd_bag.live_view, docs/foxglove.md)
            from hdd_bag.live_view import ViewError, graph_view
            try:
                graph_kw['domain_id'] = stack.enter_context(
                    graph_view(args.foxglove, args.domain_id, args.hosts,
                               namespace=args.namespace)).domain_id
            except ViewError as exc:
                print(f'run_graph.py: error: --foxglove: {exc}', file=sys.stderr)
                return exc.exit_code
        try:
            if args.hosts == 'netns':
                why = netns.unavailable()
                if why is not None:
                    print(f'run_graph.py: error: --hosts netns: {why}', file=sys.stderr)
                    return 1
                netns.sweep_stale()
                graph_kw['placement'] = stack.enter_context(
                    netns.NetnsHosts(discovery=args.discovery or 'subnet'))
        except netns.NetnsError as exc:
            print(f'run_graph.py: error: --hosts netns: {exc}', file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print('run_graph.py: interrupted; every namespace was removed', file=sys.stderr)
            return 130
        return _run(args, scenario, graph_kw)


def _cleanup() -> int:
    """``--cleanup``: the namespaces of netns runs that are gone, removed; one line."""
    why = netns.unavailable()
    if why is not None:
        print(f'run_graph.py: nothing to clean up: {why}')
        return 0
    try:
        gone = netns.sweep_stale()
    except netns.NetnsError as exc:
        print(f'run_graph.py: error: --cleanup: {exc}', file=sys.stderr)
        return 1
    print(f"run_graph.py: removed {len(gone)} network namespace(s) of runs that are gone"
          + (f": {', '.join(gone)}" if gone else ''))
    return 0


def _run(args, scenario, graph_kw) -> int:
    try:
        if args.bag is not None:
            from hdd_studies.section5.graph_study import run_recorded
            run = run_recorded(scenario, args.bag, **graph_kw)
        else:
            run = run_scenario(scenario, **graph_kw)
    except GraphError as exc:
        print(f'run_graph.py: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('run_graph.py: interrupted; every node process was stopped', file=sys.stderr)
        return 130
    s = run.summary
    if args.spinstand:
        metrics = write_spinstand_outputs(run.trace, scenario, args, extra={'graph': s})
        print(f'{describe_spinstand(scenario)}: {format_spinstand(metrics)}')
    else:
        metrics = write_outputs(run.trace, scenario, args, extra={'graph': s})
        print(f'{scenario.amplitude_um:g} um, disturbance {scenario.disturbance}, '
              f'nn {scenario.nn}: ' + format_metrics(metrics))
    odd = {kind: sum(s[kind].values()) for kind in ('ignored', 'foreign', 'malformed')}
    rec = ''
    if args.bag is not None:
        counts = hbag.recorded_counts(args.bag)
        rec = (f"; recorder ignored {counts['ignored']}, foreign {counts['foreign']}, "
               f"malformed {counts['malformed']}")
    print(f"graph: run {s['run_id']}, {s['samples']} samples in {s['loop_wall_s']:.2f} s, "
          f"{s['step_us']:.0f} us/sample, messages ignored {odd['ignored']}, foreign "
          f"{odd['foreign']}, malformed {odd['malformed']}{rec}, ROS_DOMAIN_ID={run.domain_id}"
          + (f', namespace {args.namespace}' if args.namespace else '')
          + (f", run_token {s['run_token']}" if s.get('run_token') else '')
          + (f", hosts netns ({graph_kw['placement'].discovery} discovery)"
             if 'placement' in graph_kw else ''))
    if args.bag is not None:
        print(f'bag: {args.bag}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
