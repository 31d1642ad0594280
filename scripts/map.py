#!/usr/bin/env python3
"""Gamma x sigma design maps of the NN add-on on the Section 5 or Section 6 loop.

Per cell: Section 5 step settling time and overshoot (simulated, 1 um, 60 ms), Section 6
error rejection at 10 Hz and -3 dB bandwidth (linearised loop with the add-on), the spectral
radius of the linearised loop, and Theorem 1's verdict. Writes one heat map PNG per metric
(certified region and linear stability limit as contours, the configuration's own point
marked) and, with --json, the grid. See docs/certificate.md.

Usage::

    python scripts/map.py --loop section5 --nn paper-sim --out results/map5
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from hdd_common.cli import OneLineParser, check_output_dir, check_output_path
from hdd_nn.rbf import CONFIG_NAMES, resolve_config
from hdd_studies.design.loops import LOOP_NAMES, build_loop
from hdd_studies.design.maps import (
    grid_axes,
    section5_performance,
    section6_performance,
    stability_maps,
)

LABELS = {
    'settling_time_s': ('2 % settling time of a 1 um step (ms)', 1e3),
    'overshoot': ('overshoot of a 1 um step (fraction)', 1.0),
    'error_rejection_10hz_db': ('error rejection at 10 Hz, linearised (dB)', 1.0),
    'bandwidth_3db_hz': ('-3 dB error-rejection bandwidth, linearised (Hz)', 1.0),
    'spectral_radius': ('spectral radius of the linearised loop with the add-on', 1.0),
}


def _grid(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--grid must be an integer, got {text!r}') from None
    if v < 2 or v > 400:
        raise argparse.ArgumentTypeError(f'--grid must lie in 2..400, got {text!r}')
    return v


def _plot(path: Path, key: str, gammas, sigmas, values, stab, cfg) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    label, scale = LABELS[key]
    fig, ax = plt.subplots(figsize=(7.0, 5.2))
    v = np.where(np.isfinite(values), values * scale, np.nan)
    lo, hi = np.nanpercentile(v, [2.0, 90.0]) if np.any(np.isfinite(v)) else (0.0, 1.0)
    im = ax.pcolormesh(gammas, sigmas, v, shading='nearest', cmap='viridis', vmin=lo,
                       vmax=hi if hi > lo else lo + 1.0)
    # Colour scale clipped to the bulk of the cells: a few unstable cells would wash it out.
    fig.colorbar(im, ax=ax, label=label, extend='both')
    ax.plot(stab['max_certified_gamma'], sigmas, 'w-', lw=2.0,
            label='Theorem 1 limit (certified to the left)')
    lin = np.where(np.isfinite(stab['linear_limit_gamma']), stab['linear_limit_gamma'], np.nan)
    ax.plot(lin, sigmas, 'r--', lw=2.0, label='linearised stability limit')
    ax.contour(gammas, sigmas, stab['spectral_radius'], levels=[1.0], colors='r',
               linewidths=0.8)
    ax.plot([max(cfg.gamma)], [cfg.sigma], marker='*', ms=16, color='orange', mec='k',
            ls='none', label=f"paper's point ({cfg.name})")
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(gammas[0], gammas[-1])
    ax.set_ylim(sigmas[0], sigmas[-1])
    ax.set_xlabel('lambda_max(Gamma) (V/um per sample)')
    ax.set_ylabel('forgetting factor sigma (per sample)')
    ax.set_title(f'{cfg.name}: {label}', fontsize=10)
    ax.legend(loc='lower left', fontsize=8, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _jsonable(a):
    a = np.asarray(a, dtype=float)
    return [[None if not math.isfinite(x) else x for x in row] for row in np.atleast_2d(a)]


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='map.py', description=__doc__.split('\n\n')[0])
    p.add_argument('--loop', choices=LOOP_NAMES, required=True)
    p.add_argument('--nn', choices=CONFIG_NAMES, required=True)
    p.add_argument('--grid', type=_grid, default=40, metavar='N', help='N x N cells (40)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR')
    p.add_argument('--json', type=Path, metavar='PATH', help='write the grid as JSON')
    args = p.parse_args(argv)
    check_output_dir(p, '--out', args.out)
    check_output_path(p, '--json', args.json)
    cfg = resolve_config(args.nn)
    loop = build_loop(args.loop)
    gammas, sigmas = grid_axes(cfg, args.grid)
    t0 = time.perf_counter()
    stab = stability_maps(loop, cfg, gammas, sigmas)
    if args.loop == 'section5':
        perf = section5_performance(cfg, gammas, sigmas)
    else:
        perf = section6_performance(args.loop, cfg, gammas, sigmas)
    elapsed = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    for key, values in (*perf.items(), ('spectral_radius', stab['spectral_radius'])):
        _plot(args.out / f'{args.loop}_{args.nn}_{key}.png', key, gammas, sigmas, values,
              stab, cfg)
    n_cert = int(np.count_nonzero(stab['certified']))
    n_stable = int(np.count_nonzero(stab['spectral_radius'] < 1.0))
    print(f'{args.loop} / {args.nn}: {args.grid} x {args.grid} cells in {elapsed:.1f} s; '
          f'{n_cert} certified, {n_stable} linearly stable; figures in {args.out}')
    if args.json is not None:
        doc = {'loop': args.loop, 'nn': args.nn, 'gamma_max_v_per_um': gammas.tolist(),
               'sigma': sigmas.tolist(), 'paper_point': [max(cfg.gamma), cfg.sigma],
               'rows': 'sigma', 'columns': 'gamma_max', 'elapsed_s': elapsed,
               'certified': stab['certified'].tolist(),
               'spectral_radius': _jsonable(stab['spectral_radius']),
               'max_certified_gamma': _jsonable(stab['max_certified_gamma'])[0],
               'linear_limit_gamma': _jsonable(stab['linear_limit_gamma'])[0]}
        doc.update({k: _jsonable(v) for k, v in perf.items()})
        args.json.write_text(json.dumps(doc) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
