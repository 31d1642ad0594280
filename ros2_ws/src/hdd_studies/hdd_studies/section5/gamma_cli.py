"""The command line of ``scripts/tune_gamma.py``: the Section 5 sweep of the adaptation gain
Gamma (:func:`hdd_studies.section5.reproduction.gamma_sweep`) as a Markdown grid of settling
time and overshoot.
"""

from __future__ import annotations

import argparse
import math

from hdd_common.cli import OneLineParser
from hdd_studies.section5.reproduction import AMPLITUDES_UM, gamma_sweep

__all__ = ['build_parser', 'run']


def _floats(p: OneLineParser, flag: str, text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(',')]
    except ValueError:
        p.error(f'{flag}: not a comma-separated list: {text!r}')
    bad = [v for v in vals if not math.isfinite(v) or v <= 0.0]
    if bad:
        p.error(f'{flag}: values must be positive, got {bad[0]!r}')
    return vals


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/tune_gamma.py``; ``doc``, the script's docstring, is the
    description."""
    p = OneLineParser(prog='tune_gamma.py', description=doc)
    p.add_argument('--central', default='0.004,0.006,0.008,0.01,0.012,0.014,0.02',
                   help='central-node gains, V/um per sample, comma separated')
    p.add_argument('--ratio', default='0.3,0.5,1,1.5,2',
                   help='off-centre / central gain ratios, comma separated')
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the lists (one-line usage errors through ``p``), sweep and print the grid; exit
    code 0."""
    centrals = _floats(p, '--central', args.central)
    ratios = _floats(p, '--ratio', args.ratio)
    amps = ' / '.join(f'{a:g}' for a in AMPLITUDES_UM)
    print(f'Settling time (ms) / overshoot for steps of {amps} um, full f_V, paper-sim nodes.\n')
    print('| ratio | ' + ' | '.join(f'Gamma_c = {g:g}' for g in centrals) + ' |')
    print('|---' * (len(centrals) + 1) + '|')
    for r in ratios:
        cells = []
        for g in centrals:
            rows = gamma_sweep([g], ratio=r)
            cells.append(' ; '.join(
                ('-' if math.isinf(m['settling_time_s']) else f"{m['settling_time_s'] * 1e3:.1f}")
                + f"/{m['overshoot']:.2f}" for m in rows))
        print(f'| {r:g} | ' + ' | '.join(cells) + ' |')
    return 0
