"""The scenario flags and run outputs of ``scripts/simulate.py`` and ``scripts/run_graph.py``.

Both take the same scenario flags and write the same outputs, so they are defined once here.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from hdd_common import registry
from hdd_common.cli import PLOT_SUFFIXES, check_output_path
from hdd_common.cli import finite as _finite
from hdd_common.scenario import DISTURBANCES, StepScenario


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """Add the scenario and output flags (``--amplitude`` ... ``--plot``) to ``p``."""
    p.add_argument('--amplitude', type=_finite('--amplitude'), default=1.0, metavar='UM',
                   help='step height of the demand in um, step at --step-time (default 1.0)')
    p.add_argument('--disturbance', choices=DISTURBANCES, default='full',
                   help="plant disturbance: 'none' (f_V = 0, the paper's nominal), 'bias', "
                        "'friction' or 'full' (default)")
    p.add_argument('--nn', default='off', metavar='NAME',
                   help="adaptive add-on: 'off', a registered kind (its default "
                        "configuration) or a named configuration of one, e.g. 'paper-sim' "
                        '(RBF); scripts/parts.py lists them (default off)')
    p.add_argument('--controller', default='', metavar='KIND',
                   help="linear controller: a registered kind with its default parameters "
                        "(default: the plant model's, 'pid' for Section 5; scripts/parts.py "
                        'lists them)')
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


def check_outputs(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """:func:`check_output_path` of ``--json``, ``--trace`` (CSV) and ``--plot`` (a figure)."""
    check_output_path(p, '--json', args.json)
    check_output_path(p, '--trace', args.trace, suffixes=('.csv',))
    check_output_path(p, '--plot', args.plot, suffixes=tuple(PLOT_SUFFIXES), image=True)


def check_addon(p: argparse.ArgumentParser, name: str) -> None:
    """``--nn NAME`` must name a registered add-on that builds: else one line (an unknown
    name lists the known ones; a broken plug-in gets the registry's line naming its
    package)."""
    known = ('off', *registry.compensator_names())
    if name not in known and registry.broken('compensator', name) is None:
        p.error(f'argument --nn: invalid choice: {name!r} (choose from '
                f"{', '.join(map(repr, known))})")
    try:
        cfg = registry.resolve_config(name)
        if cfg is not None:
            registry.build_compensator(cfg)
    except registry.RegistryError as exc:
        p.error(f'--nn {name}: {exc}')


def check_controller(p: argparse.ArgumentParser, kind: str) -> None:
    """``--controller KIND`` must name a registered controller kind ('' : the plant's)."""
    if kind and kind not in registry.controllers():
        line = registry.broken('controller', kind)
        p.error(f'--controller {kind}: {line}' if line else
                f'argument --controller: invalid choice: {kind!r} (choose from '
                f"{', '.join(map(repr, registry.controllers()))})")


def controller_from_args(args: argparse.Namespace, ts_s: float):
    """The ``--controller`` object with its default parameters at ``ts_s`` (None: the plant
    model's default kind)."""
    if not args.controller:
        return None
    return registry.controller(args.controller).build({'ts_s': ts_s})


def scenario_from_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> StepScenario:
    """Build the scenario, turning a validation error into a one-line usage error."""
    if args.substeps is not None and args.substeps < 1:
        p.error(f'--substeps must be at least 1, got {args.substeps}')
    check_outputs(p, args)
    check_addon(p, args.nn)
    check_controller(p, args.controller)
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
    from hdd_studies.section5.loop import trace_metrics, write_trace_csv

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
        from hdd_studies.plots import Curve, step_figure
        step_figure([Curve(trace, scenario)], args.plot)
    return metrics


def format_metrics(metrics: dict) -> str:
    """One human-readable line of the step metrics."""
    ts = metrics['settling_time_s']
    ts_txt = 'not settled' if math.isinf(ts) else f'{ts * 1e3:.2f} ms'
    return (f"settling {ts_txt}, overshoot {metrics['overshoot']:.3f}, "
            f"steady-state error {metrics['steady_state_error_um']:+.4f} um, "
            f"{metrics['steps']} samples")
