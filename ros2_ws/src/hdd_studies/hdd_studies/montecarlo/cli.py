"""The command line of ``scripts/montecarlo.py``: the flags, the run on a cluster, the table it
prints, the JSON and the box plots."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hdd_common.cli import OneLineParser, check_output_dir, check_output_path, integer
from hdd_studies.cluster import add_cluster_arguments, cluster_of
from hdd_studies.montecarlo.runs import (
    DEFAULT_COMPENSATORS,
    METRICS,
    MonteCarloConfig,
    check_compensators,
)
from hdd_studies.montecarlo.tolerance import Tolerance, parse_tolerance

__all__ = ['build_parser', 'format_summary', 'run']


def _tolerance(text: str) -> Tolerance:
    try:
        return parse_tolerance(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/montecarlo.py``; ``doc``, the script's docstring, is the
    description."""
    d = MonteCarloConfig()
    p = OneLineParser(prog='montecarlo.py', description=doc,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--loop', choices=tuple(METRICS), default='section5',
                   help='Section 5 (Peng VCM, PID, step metrics) or Section 6 (spin stand, '
                        'error rejection); default section5')
    p.add_argument('--compensators', metavar='A,B,...',
                   help="registered add-on names, 'linear' for none (default section5: "
                        f"{','.join(DEFAULT_COMPENSATORS['section5'])}; section6: "
                        f"{','.join(DEFAULT_COMPENSATORS['section6'])})")
    p.add_argument('--runs', type=integer('--runs', 1), default=d.runs, metavar='N',
                   help=f'drives in the population (default {d.runs})')
    p.add_argument('--tolerance', type=_tolerance, default=d.tolerance, metavar='SPEC',
                   help="uniform spreads in percent, e.g. 'gain=10,freq=5,damping=30,"
                        "friction=50,bias=50' (keys left out keep these defaults; 'none': "
                        'the nominal drive)')
    p.add_argument('--seed', type=integer('--seed', 0), default=d.seed, metavar='S',
                   help=f'seed of the population (default {d.seed})')
    p.add_argument('--chunk', type=integer('--chunk', 1), default=d.chunk_drives, metavar='N',
                   help=f'drives per task (default {d.chunk_drives}; the results do not '
                        'depend on it)')
    p.add_argument('--json', type=Path, metavar='PATH',
                   help='write the result (configuration, statistics, every run) as JSON')
    p.add_argument('--out', type=Path, default=Path('results/montecarlo'), metavar='DIR',
                   help='directory of the box plots (default results/montecarlo; created)')
    p.add_argument('--no-figures', action='store_true', help='skip the PNGs')
    p.add_argument('--quiet', action='store_true', help='no progress bar, no cluster line')
    add_cluster_arguments(p)
    return p


def _fmt(v, scale: float) -> str:
    return '-' if v is None else f'{v * scale:.3g}'


def format_summary(result: dict) -> str:
    """The table ``scripts/montecarlo.py`` prints: per compensator and metric the percentiles
    (5/50/95) and their paired differences, and the unstable fraction."""
    from hdd_studies.montecarlo.plots import LABELS

    cfg = result['config']
    lines = [f'{cfg["loop"]}: {cfg["runs"]} drives x {len(cfg["compensators"])} compensators, '
             f'tolerance {cfg["tolerance_spec"]}, seed {cfg["seed"]}; '
             f'{result["runtime_s"]:.1f} s on {result["workers"]} worker(s), '
             f'{result["runs_per_s"]:.1f} runs/s']
    for name, row in result['summary'].items():
        parts = [f'unstable {row["unstable_fraction"]:.1%}']
        if 'unsettled_fraction' in row:
            parts.append(f'unsettled {row["unsettled_fraction"]:.1%}')
        lines.append(f'{name}: ' + ', '.join(parts))
        for m, q in row['metrics'].items():
            _, unit, scale = LABELS.get(m, (m, '', 1.0))
            text = f'  {m} [{unit}] p5/p50/p95 ' + '/'.join(_fmt(q[k], scale)
                                                           for k in ('p5', 'p50', 'p95'))
            if 'paired_difference' in row:
                dq = row['paired_difference'][m]
                text += ', vs linear ' + '/'.join(_fmt(dq[k], scale)
                                                  for k in ('p5', 'p50', 'p95'))
            lines.append(text)
    return '\n'.join(lines)


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), run the study on the cluster of
    ``--scheduler`` (else an embedded one), print its table, write the JSON and plots; exit
    code 0 (an unreachable scheduler: one line, 1)."""
    from hdd_studies.montecarlo.study import run_montecarlo

    check_output_dir(p, '--out', args.out)
    check_output_path(p, '--json', args.json)
    comps = tuple(x.strip() for x in args.compensators.split(',')) if args.compensators \
        else DEFAULT_COMPENSATORS[args.loop]
    if not all(comps):
        p.error(f'--compensators: empty name in {args.compensators!r}')
    bad = check_compensators(args.loop, comps)
    if bad:
        p.error(f'--compensators: {bad[0]}')
    try:
        cfg = MonteCarloConfig(loop=args.loop, compensators=comps, runs=args.runs,
                               tolerance=args.tolerance, seed=args.seed,
                               chunk_drives=args.chunk)
    except ValueError as exc:
        p.error(str(exc))
    t0 = time.perf_counter()
    with cluster_of(args, 'montecarlo.py', quiet=args.quiet) as runner:
        bar = None
        if not args.quiet:
            from tqdm import tqdm
            bar = tqdm(total=len(cfg.chunks()), unit='task', desc=f'montecarlo {cfg.loop}',
                       mininterval=1.0)

        def progress(done: int, total: int) -> None:
            if bar is not None:
                bar.update(done - bar.n)

        try:
            res = run_montecarlo(cfg, runner, progress)
        finally:
            if bar is not None:
                bar.close()
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=1) + '\n')
    print(format_summary(res))
    if not args.no_figures:
        from hdd_studies.montecarlo.plots import write_plots
        figs = write_plots(res, args.out)
        print(f'figures: {figs[0].parent} ({len(figs)} PNG)')
    print(f'total {time.perf_counter() - t0:.1f} s')
    return 0
