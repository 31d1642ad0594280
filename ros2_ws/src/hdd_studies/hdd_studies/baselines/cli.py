"""The command line of ``scripts/baselines.py``: the comparison's flags, the add-ons named
on it, the run of :func:`hdd_studies.baselines.study.run_baseline_study`, its report, figures and
JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

from hdd_common import registry
from hdd_common.cli import OneLineParser, check_output_dir, check_output_path
from hdd_studies.baselines.config import BaselineStudyConfig
from hdd_studies.baselines.report import json_summary, write_figures, write_report
from hdd_studies.baselines.study import run_baseline_study
from hdd_studies.cluster import add_cluster_arguments, cluster_of
from hdd_studies.design.loops import LOOP_NAMES
from hdd_studies.engine import add_engine_argument, engine_from_args
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.progress import Progress

__all__ = ['QUICK', 'build_parser', 'run']

QUICK = dict(n_freqs=12, refine=2)


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/baselines.py``; ``doc``, the script's docstring, is the
    description."""
    p = OneLineParser(prog='baselines.py', description=doc,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--loop', choices=LOOP_NAMES, required=True)
    p.add_argument('--out', type=Path, default=Path('results/baselines'), metavar='DIR',
                   help='output directory for baselines_<loop>.md and the PNGs (default '
                        'results/baselines; created)')
    p.add_argument('--json', type=Path, metavar='P',
                   help='also write {"rows": [...], "gain_needed": [...]} as JSON')
    p.add_argument('--nn', default='', metavar='LIST',
                   help='further add-ons by registered name, comma-separated (kinds or named '
                        'configurations of hdd_servo.compensators, scripts/parts.py lists '
                        'them), measured beside the others')
    p.add_argument('--quick', action='store_true',
                   help='smoke test: ' + ', '.join(f'{k}={v}' for k, v in QUICK.items())
                   + ' for the Section 6 sweep')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    add_engine_argument(p)
    add_cluster_arguments(p)
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace,
        argv: list[str] | None = None) -> int:
    """Check the flags (one-line usage errors through ``p``), run the comparison, write its
    report (naming the command line ``argv``, default ``sys.argv[1:]``), figures and JSON;
    exit code 0."""
    check_output_dir(p, '--out', args.out)
    if args.json is not None and args.json.parent.resolve() != args.out.resolve():
        check_output_path(p, '--json', args.json, suffixes=('.json',))  # (inside --out: below)
    stand = StudyConfig(**QUICK) if args.quick else StudyConfig()
    extra = tuple(x for x in args.nn.split(',') if x)
    for name in extra:  # every name resolves through the registry, or one line
        try:
            c = registry.resolve_config(name)
        except ValueError as exc:
            p.error(f'--nn: {exc}')
        if c is None:
            p.error(f'--nn {name!r}: means no add-on; the linear loop is always in the study')
        ts = getattr(c, 'ts_s', None)
        if ts is not None and not math.isclose(ts, LOOPS[args.loop].ts_s, rel_tol=1e-9):
            p.error(f'--nn {name!r}: tuned for ts_s={ts!r}, the {args.loop} loop runs at '
                    f'{LOOPS[args.loop].ts_s!r}')
    cfg = BaselineStudyConfig(loop=args.loop, stand=stand, extra=extra)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        p.error(f'--out: cannot create {str(args.out)!r}: {exc.strerror}')
    check_output_path(p, '--json', args.json, suffixes=('.json',))
    engine_from_args(p, args)
    with cluster_of(args, 'baselines.py', quiet=args.quiet) as runner:
        res = run_baseline_study(cfg, Progress(not args.quiet), runner)
    figures = write_figures(res, args.out)
    how = 'scripts/baselines.py ' + ' '.join(shlex.quote(a) for a in (
        argv if argv is not None else sys.argv[1:]))
    report = write_report(res, args.out, figures, how)
    if args.json is not None:
        args.json.write_text(json.dumps(json_summary(res), indent=1) + '\n')
    print(f'report: {report} ({res["meta"]["runtime_s"]:.1f} s)')
    return 0
