"""The spin-stand scenario flags and run outputs of ``scripts/run_graph.py --spinstand``.

The Section 5 flags they extend are :mod:`hdd_studies.section5.cli`'s; this module adds the
``--spinstand`` switch and the flags only a spin-stand scenario has, builds the scenario
(:class:`hdd_plant.spinstand.SpinStandScenario`), labels it and writes its outputs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from hdd_common import registry
from hdd_plant.spinstand import DEMAND_KINDS, PIVOT_SCALINGS, SpinStandScenario
from hdd_studies.analysis import spinstand_metrics
from hdd_studies.section5.cli import check_addon, check_controller, check_outputs

__all__ = ['DISK', 'SPIN', 'SPINSTAND_DEFAULTS', 'SPINSTAND_ONLY', 'add_spinstand_arguments',
           'describe_spinstand', 'spinstand_from_args', 'write_spinstand_outputs']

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
