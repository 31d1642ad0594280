"""Command-line plumbing shared by ``scripts/simulate.py`` and ``scripts/run_graph.py``.

Both take the same scenario flags and write the same outputs, so they are defined once here.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from hdd_common.scenario import DISTURBANCES, StepScenario
from hdd_nn.rbf import CONFIG_NAMES

EXIT_USAGE = 2


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse API
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(EXIT_USAGE)


def _finite(kind: str, positive: bool = False):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{kind} must be a number, got {text!r}') from None
        if not math.isfinite(v) or (positive and v <= 0.0):
            cond = 'positive and finite' if positive else 'finite'
            raise argparse.ArgumentTypeError(f'{kind} must be {cond}, got {text!r}')
        return v
    return parse


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """Add the scenario and output flags (``--amplitude`` ... ``--plot``) to ``p``."""
    p.add_argument('--amplitude', type=_finite('--amplitude'), default=1.0, metavar='UM',
                   help='step height of the demand in um, step at --step-time (default 1.0)')
    p.add_argument('--disturbance', choices=DISTURBANCES, default='full',
                   help="plant disturbance: 'none' (f_V = 0, the paper's nominal), 'bias', "
                        "'friction' or 'full' (default)")
    p.add_argument('--nn', choices=('off', *CONFIG_NAMES), default='off',
                   help="adaptive RBF add-on configuration (default 'off')")
    p.add_argument('--duration', type=_finite('--duration', positive=True), default=0.06,
                   metavar='S', help='simulated duration in s (default 0.06)')
    p.add_argument('--ts', type=_finite('--ts', positive=True), default=1e-4, metavar='S',
                   help='sample period in s (default 1e-4)')
    p.add_argument('--step-time', type=_finite('--step-time'), default=1e-3, metavar='S',
                   help='time of the demand step in s (default 1e-3)')
    p.add_argument('--substeps', type=int, default=None, metavar='N',
                   help="plant integration sub-steps per sample (default: the plant's)")
    p.add_argument('--json', type=Path, metavar='PATH', help='write the step metrics as JSON')
    p.add_argument('--trace', type=Path, metavar='PATH',
                   help='write the per-sample trace as CSV (step, t, y, d, u_linear, u_nn, '
                        'f_true, f_hat)')
    p.add_argument('--plot', type=Path, metavar='PATH',
                   help='write the step response as a figure (.png, .pdf or .svg)')


PLOT_SUFFIXES = {'.png': b'\x89PNG', '.pdf': b'%PDF', '.svg': b'<'}
"""Figure formats and the first bytes of such a file."""


def check_output_path(p: argparse.ArgumentParser, flag: str, path: Path | None, *,
                      suffixes: Sequence[str] = (), image: bool = False) -> None:
    """A derived output (``--json``, ``--trace``, ``--plot``) may be overwritten, but only a
    file of its own kind in an existing directory: anything else is a one-line usage error.

    Parameters
    ----------
    p : ArgumentParser
        Reports the error (exit 2).
    flag : str
        The option, for the message (``'--plot'``).
    path : Path or None
        The value (None: not given).
    suffixes : sequence of str
        Allowed file name endings (empty: any).
    image : bool
        An existing file there must already be an image of its suffix's format.
    """
    if path is None:
        return
    if path.is_dir():
        p.error(f'{flag} {str(path)!r}: is a directory')
    if not path.parent.is_dir():
        p.error(f'{flag}: directory {str(path.parent)!r} does not exist')
    if suffixes and path.suffix.lower() not in suffixes:
        p.error(f"{flag} {str(path)!r}: must end in {', '.join(suffixes)}")
    if image and path.exists():
        with open(path, 'rb') as fh:
            head = fh.read(8).lstrip()
        if not head.startswith(PLOT_SUFFIXES[path.suffix.lower()]):
            p.error(f'{flag} {str(path)!r}: exists and is not a {path.suffix[1:]} image; '
                    'refusing to overwrite it')


def check_output_dir(p: argparse.ArgumentParser, flag: str, path: Path | None) -> None:
    """An output directory (``--out``): created if missing, never a file."""
    if path is None:
        return
    if path.exists() and not path.is_dir():
        p.error(f'{flag} {str(path)!r}: is a file, not a directory')
    parent = next((q for q in path.absolute().parents if q.exists()), None)
    if parent is not None and not parent.is_dir():
        p.error(f'{flag} {str(path)!r}: {str(parent)!r} is a file, not a directory')


def check_outputs(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """:func:`check_output_path` of ``--json``, ``--trace`` (CSV) and ``--plot`` (a figure)."""
    check_output_path(p, '--json', args.json)
    check_output_path(p, '--trace', args.trace, suffixes=('.csv',))
    check_output_path(p, '--plot', args.plot, suffixes=tuple(PLOT_SUFFIXES), image=True)


def scenario_from_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> StepScenario:
    """Build the scenario, turning a validation error into a one-line usage error."""
    if args.substeps is not None and args.substeps < 1:
        p.error(f'--substeps must be at least 1, got {args.substeps}')
    check_outputs(p, args)
    try:
        return StepScenario(amplitude_um=args.amplitude, disturbance=args.disturbance,
                            nn=args.nn, duration_s=args.duration, ts_s=args.ts,
                            step_time_s=args.step_time)
    except ValueError as exc:
        p.error(str(exc))
        raise  # unreachable: error() exits


def write_outputs(trace, scenario: StepScenario, args: argparse.Namespace,
                  extra: dict | None = None) -> dict:
    """Write ``--json``, ``--trace`` and ``--plot`` for a finished run; return the metrics."""
    from hdd_sim.loop import trace_metrics, write_trace_csv

    metrics = trace_metrics(trace, scenario)
    if extra:
        metrics.update(extra)
    if args.trace is not None:
        write_trace_csv(trace, args.trace)
    if args.json is not None:
        out = dict(metrics, scenario={
            'amplitude_um': scenario.amplitude_um, 'disturbance': scenario.disturbance,
            'nn': scenario.nn, 'duration_s': scenario.duration_s, 'ts_s': scenario.ts_s,
            'step_time_s': scenario.step_time_s})
        args.json.write_text(json.dumps(out, indent=2, allow_nan=True) + '\n')
    if args.plot is not None:
        from hdd_sim.plotting import plot_run
        plot_run(trace, scenario, args.plot)
    return metrics


def format_metrics(metrics: dict) -> str:
    """One human-readable line of the step metrics."""
    ts = metrics['settling_time_s']
    ts_txt = 'not settled' if math.isinf(ts) else f'{ts * 1e3:.2f} ms'
    return (f"settling {ts_txt}, overshoot {metrics['overshoot']:.3f}, "
            f"steady-state error {metrics['steady_state_error_um']:+.4f} um, "
            f"{metrics['steps']} samples")
