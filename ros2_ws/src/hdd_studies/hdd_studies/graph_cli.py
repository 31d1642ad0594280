"""The command line of ``scripts/run_graph.py``: one scenario on the distributed graph.

Its flags (the Section 5 scenario flags of :mod:`hdd_studies.section5.cli`, the spin-stand
ones of :mod:`hdd_studies.spinstand.cli`, the graph's own), their checks, the run (recorded,
served live, across network namespaces if asked) and the lines it prints. No ROS imports
beyond the orchestrator's.
"""

from __future__ import annotations

import argparse
import contextlib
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
)
from hdd_bringup.scenario_run import run_scenario
from hdd_common.cli import OneLineParser, exit_on_failure
from hdd_lockstep import pairing
from hdd_studies.analysis import format_spinstand
from hdd_studies.section5.cli import (
    add_scenario_arguments,
    format_metrics,
    scenario_from_args,
    write_outputs,
)
from hdd_studies.spinstand.cli import (
    SPINSTAND_DEFAULTS,
    SPINSTAND_ONLY,
    add_spinstand_arguments,
    describe_spinstand,
    spinstand_from_args,
    write_spinstand_outputs,
)

__all__ = ['PROG', 'build_parser', 'parse_args', 'run']

PROG = 'run_graph.py'


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/run_graph.py``: scenario, spin stand, graph; ``doc``, the
    script's docstring, gives the description (its first paragraph)."""
    p = OneLineParser(prog=PROG, description=doc.split('\n\n')[0])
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
    g.add_argument('--compose', action='store_true',
                   help='run plant, controller and NN as nodes of one process (each its own '
                        'node, parameters and topics; a recorder stays a process of its own): '
                        'less time per sample, on one host only; not with '
                        '--hosts netns (docs/topics.md, When to compose)')
    g.add_argument('--cleanup', action='store_true',
                   help='only remove the network namespaces left by --hosts netns runs whose '
                        'orchestrator is gone (e.g. killed with SIGKILL), and exit')
    g.add_argument('--bag', type=Path, metavar='PATH',
                   help='record the run into a new rosbag2 MCAP bag directory (refused if it '
                        'exists); the recorder joins the lockstep, so no sample is dropped')
    g.add_argument('--foxglove', nargs='?', const='8765', metavar='[HOST:]PORT',
                   help='serve the run live over the Foxglove WebSocket protocol (default '
                        '127.0.0.1:8765; docs/foxglove.md); the loop never waits for it')
    return p


def parse_args(p: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv``; with ``--spinstand`` the shared scenario flags default to the spin
    stand's values (:data:`hdd_studies.spinstand.cli.SPINSTAND_DEFAULTS`)."""
    args = p.parse_args(argv)
    if args.spinstand:
        p.set_defaults(**SPINSTAND_DEFAULTS)
        args = p.parse_args(argv)
    return args


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), then run the scenario.

    Returns
    -------
    int
        Exit code: 0 success, 1 a node failed or the namespaces could not be made, 130
        interrupted (the last two through :func:`hdd_common.cli.exit_on_failure`).
    """
    if args.cleanup:
        return _cleanup()
    if args.spinstand:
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
    if args.compose and args.hosts != 'local':
        p.error('--compose: one process on one host, not with --hosts netns')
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
                    namespace=args.namespace, run_token=args.run_token,
                    compose=args.compose)
    with contextlib.ExitStack() as stack:
        # Under a namespace a domain is shared by design (each graph its own namespace and
        # run token); without one an explicit domain is reserved like the default one.
        if args.domain_id is not None and not args.namespace:
            try:
                stack.enter_context(reserve_domain_id([args.domain_id]))
            except GraphError:
                print(f'{PROG}: error: --domain-id {args.domain_id} is reserved by '
                      'another run on this machine', file=sys.stderr)
                return 1
        if args.foxglove is not None:  # the live view (hdd_bag.live_view, docs/foxglove.md)
            from hdd_bag.live_view import ViewError, graph_view
            with exit_on_failure(PROG, (ViewError,), prefix='--foxglove: '):
                graph_kw['domain_id'] = stack.enter_context(
                    graph_view(args.foxglove, args.domain_id, args.hosts,
                               namespace=args.namespace)).domain_id
        if args.hosts == 'netns':
            with exit_on_failure(PROG, (netns.NetnsError,), prefix='--hosts netns: ',
                                 interrupted='interrupted; every namespace was removed'):
                why = netns.unavailable()
                if why is not None:
                    raise netns.NetnsError(why)
                netns.sweep_stale()
                graph_kw['placement'] = stack.enter_context(
                    netns.NetnsHosts(discovery=args.discovery or 'subnet'))
        return _run(args, scenario, graph_kw)


def _cleanup() -> int:
    """``--cleanup``: the namespaces of netns runs that are gone, removed; one line."""
    why = netns.unavailable()
    if why is not None:
        print(f'{PROG}: nothing to clean up: {why}')
        return 0
    with exit_on_failure(PROG, (netns.NetnsError,), prefix='--cleanup: '):
        gone = netns.sweep_stale()
    print(f"{PROG}: removed {len(gone)} network namespace(s) of runs that are gone"
          + (f": {', '.join(gone)}" if gone else ''))
    return 0


def _run(args, scenario, graph_kw) -> int:
    with exit_on_failure(PROG, (GraphError,),
                         interrupted='interrupted; every node process was stopped'):
        if args.bag is not None:
            from hdd_studies.section5.graph_study import run_recorded
            run = run_recorded(scenario, args.bag, **graph_kw)
        else:
            run = run_scenario(scenario, **graph_kw)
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
          + (', composed (one process)' if args.compose else '')
          + (f", hosts netns ({graph_kw['placement'].discovery} discovery)"
             if 'placement' in graph_kw else ''))
    if args.bag is not None:
        print(f'bag: {args.bag}')
    return 0
