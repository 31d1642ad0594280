#!/usr/bin/env python3
"""Sweep the Section 5 adaptation gain Gamma and print the settling/overshoot grid (Markdown).

The paper gives no Gamma for Section 5; this is the sweep behind the value chosen for
``hdd_nn.rbf.PAPER_SIM_GAMMA`` (see docs/reproduction.md).
"""

from __future__ import annotations

import math
import sys

from hdd_common.cli import OneLineParser
from hdd_studies.section5.reproduction import AMPLITUDES_UM, gamma_sweep


def _floats(p: OneLineParser, flag: str, text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(',')]
    except ValueError:
        p.error(f'{flag}: not a comma-separated list: {text!r}')
    bad = [v for v in vals if not math.isfinite(v) or v <= 0.0]
    if bad:
        p.error(f'{flag}: values must be positive, got {bad[0]!r}')
    return vals


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='tune_gamma.py', description=__doc__)
    p.add_argument('--central', default='0.004,0.006,0.008,0.01,0.012,0.014,0.02',
                   help='central-node gains, V/um per sample, comma separated')
    p.add_argument('--ratio', default='0.3,0.5,1,1.5,2',
                   help='off-centre / central gain ratios, comma separated')
    args = p.parse_args(argv)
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


if __name__ == '__main__':
    sys.exit(main())
