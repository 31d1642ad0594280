"""The command line of ``scripts/reproduce.py``: the Section 5 study, through the ROS 2 graph
(recorded) or in process, its report and the runs outside the paper's band.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hdd_common.cli import OneLineParser, check_output_dir, exit_on_failure
from hdd_studies.cluster import add_cluster_arguments, cluster_of
from hdd_studies.engine import add_engine_argument, engine_from_args

__all__ = ['build_parser', 'run']


def _outside_band(out: Path) -> list[str]:
    """Runs of the written study that miss the acceptance band of their paper statement."""
    from hdd_common.scenario import StepScenario
    from hdd_studies.section5.reproduction import StudyRun, check_claims

    runs = [StudyRun(r['case'], StepScenario(amplitude_um=r['amplitude_um'],
                                             disturbance=r['disturbance'], nn=r['nn']),
                     r, None)
            for r in json.loads((out / 'metrics.json').read_text())]
    return [f'{a:g} um {c}' for a, v in check_claims(runs).items() for c, ok in v.items()
            if not ok]


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/reproduce.py``; ``doc``, the script's docstring, gives the
    description (its first paragraph)."""
    p = OneLineParser(prog='reproduce.py', description=doc.split('\n\n')[0])
    p.add_argument('--out', type=Path, default=Path('results/sim_study'),
                   help='report directory (default results/sim_study)')
    p.add_argument('--bags', type=Path, metavar='DIR',
                   help='new directory for the bags (default bags/sim_study_<date-time>)')
    p.add_argument('--inprocess', action='store_true',
                   help='run the study with the in-process loop (on a Dask cluster: an '
                        'embedded one, or that of --scheduler) instead of through the ROS graph')
    add_cluster_arguments(p)
    add_engine_argument(p)
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), run the study, print its report.

    Returns
    -------
    int
        Exit code: 0; a failed graph run ends the program with one line and 1, Ctrl-C/SIGTERM
        with 130 (:func:`hdd_common.cli.exit_on_failure`).
    """
    check_output_dir(p, '--out', args.out)
    if not args.inprocess and (args.scheduler is not None or args.workers is not None):
        p.error('--scheduler and --workers apply to --inprocess (the graph runs its nodes)')
    if args.bags is not None and args.bags.exists():
        p.error(f'--bags: {str(args.bags)!r} exists already; refusing to overwrite it')
    if not args.inprocess and args.engine is not None:
        p.error('--engine applies to --inprocess (the graph runs its nodes)')
    if args.inprocess:
        engine_from_args(p, args)
    t0 = time.perf_counter()
    print('Section 5 study: nominal, uncompensated and NN-compensated steps of 0.1, 0.5, 1 um'
          + (' (in-process)' if args.inprocess else ' through the ROS 2 graph, recorded'),
          flush=True)
    if args.inprocess:
        from hdd_studies.section5.reproduction import run_study
        with cluster_of(args, 'reproduce.py') as cluster:
            run_study(args.out, progress=lambda s: print(s, flush=True),
                      how='Runs: in-process loop (`hdd_studies.section5.loop.simulate`), 60 ms, '
                          'Ts = 0.1 ms.', cluster=cluster)
        report = args.out / 'report.md'
    else:
        from hdd_bringup.graph import GraphError, install_sigterm_handler
        from hdd_studies.section5.graph_study import run_study_from_graph
        install_sigterm_handler()
        with exit_on_failure('reproduce.py', (GraphError,),
                             interrupted='interrupted; every node process was stopped'):
            report = run_study_from_graph(args.out, args.bags,
                                          progress=lambda s: print(s, flush=True))
    bad = _outside_band(args.out)
    if bad:
        print('outside the paper band: ' + ', '.join(bad))
    print(f'report: {report} ({time.perf_counter() - t0:.0f} s)')
    return 0
