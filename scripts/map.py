#!/usr/bin/env python3
"""Gamma x sigma design maps of the NN add-on on the Section 5 or Section 6 loop.

Per cell: Section 5 step settling time and overshoot (simulated, 1 um, 60 ms), Section 6
error rejection at 10 Hz and -3 dB bandwidth (linearised loop with the add-on), the spectral
radius of the linearised loop, and Theorem 1's verdict. Writes one heat map PNG per metric
(hdd_studies.design.map_figure: the Theorem 1 and linear stability limits as lines, the
configuration's own point marked, a legend for each) and, with --json, the grid. See
docs/certificate.md. The cells are computed on a Dask cluster: an embedded one of this
machine, or the one of --scheduler (docs/deployment.md).

Usage::

    python scripts/map.py --loop section5 --nn paper-sim --out results/map5
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hdd_common.cli import OneLineParser, check_output_dir, check_output_path
from hdd_nn.rbf import CONFIG_NAMES
from hdd_studies.cluster import add_cluster_arguments, cluster_of
from hdd_studies.design.loops import LOOP_NAMES
from hdd_studies.design.map_figure import make_maps
from hdd_studies.engine import add_engine_argument, engine_from_args


def _grid(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--grid must be an integer, got {text!r}') from None
    if v < 2 or v > 400:
        raise argparse.ArgumentTypeError(f'--grid must lie in 2..400, got {text!r}')
    return v


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='map.py', description=__doc__.split('\n\n')[0])
    p.add_argument('--loop', choices=LOOP_NAMES, required=True)
    p.add_argument('--nn', choices=CONFIG_NAMES, required=True)
    p.add_argument('--grid', type=_grid, default=40, metavar='N', help='N x N cells (40)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR')
    p.add_argument('--json', type=Path, metavar='PATH', help='write the grid as JSON')
    add_cluster_arguments(p)
    add_engine_argument(p)
    args = p.parse_args(argv)
    check_output_dir(p, '--out', args.out)
    check_output_path(p, '--json', args.json)
    engine_from_args(p, args)
    with cluster_of(args, 'map.py') as runner:
        run = make_maps(args.loop, args.nn, args.grid, args.out, args.json, runner)
    print(run.summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
