"""The command line of ``scripts/spinstand.py``: the Section 6 study's flags (its knobs,
:class:`hdd_studies.spinstand.config.StudyConfig`), the study run, its report, figures and JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from hdd_common.cli import OneLineParser, check_output_dir, check_output_path
from hdd_nn.rbf import READINGS
from hdd_plant.spinstand import MEASUREMENTS, PIVOT_SCALINGS
from hdd_studies.cluster import add_cluster_arguments, cluster_of
from hdd_studies.engine import add_engine_argument, engine_from_args
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.progress import Progress
from hdd_studies.spinstand.report import json_summary, write_figures, write_report
from hdd_studies.spinstand.study import run_study

__all__ = ['QUICK', 'build_parser', 'run']

QUICK = dict(n_freqs=12, refine=2, spectrum_seeds=2, step_runs=8)


def _number(kind: str, cast=float, low=None):
    def parse(text: str):
        try:
            v = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f'{kind} must be {"an integer" if cast is int else "a number"}, '
                f'got {text!r}') from None
        if cast is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f'{kind} must be finite, got {text!r}')
        if low is not None and v < low:
            raise argparse.ArgumentTypeError(f'{kind} must be >= {low}, got {text!r}')
        return v
    return parse


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/spinstand.py``, their defaults :class:`StudyConfig`'s; ``doc``,
    the script's docstring, is the description."""
    d = StudyConfig()
    p = OneLineParser(prog='spinstand.py', description=doc,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--out', type=Path, default=Path('results/spinstand'), metavar='DIR',
                   help='output directory for report.md and the PNGs (default '
                        'results/spinstand; created)')
    p.add_argument('--json', type=Path, metavar='PATH',
                   help='also write the numbers as JSON: per loop crossover_hz, '
                        'phase_margin_deg, gain_margin_db; per configuration er_peak_db, '
                        'er_bandwidth_hz, er_10hz_db, psd_30hz_db, pes_3sigma_um (and more)')
    p.add_argument('--loops', default=','.join(d.loops), metavar='LIST',
                   help=f'comma-separated loops from {", ".join(LOOPS)} '
                        f'(default {",".join(d.loops)})')
    p.add_argument('--n-freqs', type=_number('--n-freqs', int, 2), default=d.n_freqs,
                   metavar='N', help=f'log-spaced sweep points (default {d.n_freqs})')
    p.add_argument('--f-min', type=_number('--f-min', float, 1e-3), default=d.f_min_hz,
                   metavar='HZ', help=f'lowest sweep frequency (default {d.f_min_hz:g})')
    p.add_argument('--f-max', type=_number('--f-max', float, 1e-3), default=d.f_max_hz,
                   metavar='HZ', help=f'highest sweep frequency of the 33 kHz loop (default '
                                      f'{d.f_max_hz:g}; the 10 kHz loop stops at 4 kHz)')
    p.add_argument('--refine', type=_number('--refine', int, 0), default=d.refine,
                   metavar='N', help='refinement points around each maximum (default '
                                     f'{d.refine}; 0: none)')
    p.add_argument('--amplitude', type=_number('--amplitude', float, 1e-6),
                   default=d.amplitude_um, metavar='UM',
                   help=f'sine amplitude of the demand in um (default {d.amplitude_um:g})')
    p.add_argument('--settle', type=_number('--settle', float, 1e-6), default=d.settle_s,
                   metavar='S', help=f'transient dropped before every window in s (default '
                                     f'{d.settle_s:g})')
    p.add_argument('--periods', type=_number('--periods', int, 1), default=d.min_periods,
                   metavar='N', help='whole periods at the lowest frequency (default '
                                     f'{d.min_periods})')
    p.add_argument('--sweep-seeds', type=_number('--sweep-seeds', int, 1),
                   default=d.sweep_seeds, metavar='N',
                   help=f'disturbance realisations per sweep point (default {d.sweep_seeds})')
    p.add_argument('--spectrum-seeds', type=_number('--spectrum-seeds', int, 1),
                   default=d.spectrum_seeds, metavar='N',
                   help=f'realisations of the d = 0 runs (default {d.spectrum_seeds})')
    p.add_argument('--resolution', type=_number('--resolution', float, 1e-3),
                   default=d.spectrum_resolution_hz, metavar='HZ',
                   help='spectrum resolution in Hz (default '
                        f'{d.spectrum_resolution_hz:g})')
    p.add_argument('--step-runs', type=_number('--step-runs', int, 1), default=d.step_runs,
                   metavar='N', help=f'step responses per configuration (default '
                                     f'{d.step_runs})')
    p.add_argument('--step-amplitude', type=_number('--step-amplitude', float, 1e-6),
                   default=d.step_amplitude_um, metavar='UM',
                   help=f'step height in um (default {d.step_amplitude_um:g})')
    p.add_argument('--seed', type=_number('--seed', int, 0), default=d.seed, metavar='N',
                   help=f'base seed of all disturbance realisations (default {d.seed})')
    p.add_argument('--pivot-scaling', choices=PIVOT_SCALINGS, default=d.pivot_scaling,
                   help="how Peng's bias and friction carry over to the spin-stand actuator: "
                        "'torque' (same accelerations) or 'volt' (same f_V in volts; "
                        f"default {d.pivot_scaling})")
    p.add_argument('--quick', action='store_true',
                   help='smoke test: ' + ', '.join(f'{k}={v}' for k, v in QUICK.items())
                        + ' (overrides those flags)')
    p.add_argument('--readings', default=','.join(d.readings), metavar='LIST',
                   help='comma-separated readings of Table 1 and the controller input the '
                        f"Section 6 loop runs under, default first ({', '.join(READINGS)}; "
                        'default %(default)s)')
    p.add_argument('--measurement', choices=MEASUREMENTS, default=d.measurement,
                   help="Section 6 position measurement: 'ldv' (the paper's stand, default) "
                        "or 'pes' (the benchmark's PES with run-out and demodulation noise)")
    p.add_argument('--no-track-bias', action='store_true',
                   help='Section 6 without the quasi-static actuator bias at the test track')
    p.add_argument('--no-drift', action='store_true',
                   help='Section 6 without the low-frequency torque drift')
    p.add_argument('--sensitivity', action='store_true',
                   help='also the earlier short sensitivity runs (equal-volt friction etc.)')
    p.add_argument('--no-sensitivity', action='store_true', help='(the default; kept)')
    p.add_argument('--no-figures', action='store_true', help='skip the PNGs')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    add_cluster_arguments(p)
    add_engine_argument(p)
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), run the study on the cluster of
    ``--scheduler`` (else an embedded one, :mod:`hdd_studies.cluster`), write its report,
    figures and JSON, and print the report's path; exit code 0 (an unreachable scheduler: one
    line, 1)."""
    check_output_dir(p, '--out', args.out)
    if args.json is not None and args.json.parent.resolve() != args.out.resolve():
        check_output_path(p, '--json', args.json)  # (inside --out: once --out exists)
    loops = tuple(x for x in args.loops.split(',') if x)
    bad = [x for x in loops if x not in LOOPS]
    if bad or not loops:
        p.error(f'--loops: unknown loop(s) {", ".join(bad) or "(none given)"}; '
                f'choose from {", ".join(LOOPS)}')
    kw = dict(loops=loops, n_freqs=args.n_freqs, f_min_hz=args.f_min, f_max_hz=args.f_max,
              refine=args.refine, amplitude_um=args.amplitude, settle_s=args.settle,
              min_periods=args.periods, sweep_seeds=args.sweep_seeds,
              spectrum_seeds=args.spectrum_seeds, spectrum_resolution_hz=args.resolution,
              step_runs=args.step_runs, step_amplitude_um=args.step_amplitude, seed=args.seed,
              pivot_scaling=args.pivot_scaling,
              sensitivity=args.sensitivity and not args.no_sensitivity,
              readings=tuple(x for x in args.readings.split(',') if x),
              measurement=args.measurement, track_bias=not args.no_track_bias,
              drift=not args.no_drift)
    if args.quick:
        kw.update(QUICK)
    try:
        cfg = StudyConfig(**kw)
    except ValueError as exc:
        p.error(str(exc))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        p.error(f'--out: cannot create {str(args.out)!r}: {exc.strerror}')
    check_output_path(p, '--json', args.json)
    engine_from_args(p, args)
    t0 = time.perf_counter()
    with cluster_of(args, 'spinstand.py', quiet=args.quiet) as runner:
        res = run_study(cfg, Progress(not args.quiet), runner)
    figures = [] if args.no_figures else write_figures(res['curves'], res['summary'], args.out)
    report = write_report(res['summary'], args.out, figures)
    if args.json is not None:
        args.json.write_text(json.dumps(json_summary(res['summary']), indent=2) + '\n')
    print(f'report: {report} (study {res["summary"]["runtime_s"]:.1f} s, total '
          f'{time.perf_counter() - t0:.1f} s)')
    return 0
