"""Box plots of a Monte Carlo result: one figure per metric, one box per compensator (whiskers
at the 5th and 95th percentiles, the median marked), beside the paired difference to the
linear loop. No ROS imports.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hdd_studies.plots import save_figure  # noqa: E402

__all__ = ['LABELS', 'write_plots']

LABELS = {
    'settling_time_s': ('2 % settling time', 'ms', 1e3),
    'overshoot': ('overshoot', '% of the step', 100.0),
    'steady_state_error_um': ('steady-state error', 'nm', 1e3),
    'er_10hz_db': ('error rejection at 10 Hz', 'dB', 1.0),
    'er_30hz_db': ('error rejection at 30 Hz', 'dB', 1.0),
    'er_peak_db': ('error rejection peak', 'dB', 1.0),
}
"""metric -> (title, unit shown, scale from the stored unit)."""


def _box(ax, data: list[np.ndarray], names: list[str]) -> None:
    keep = [(d[np.isfinite(d)], n) for d, n in zip(data, names, strict=True)]
    ax.boxplot([d if d.size else np.array([np.nan]) for d, _ in keep], whis=(5, 95),
               showfliers=True, flierprops={'markersize': 2})
    ax.set_xticks(range(1, len(keep) + 1), [n for _, n in keep], rotation=35, ha='right',
                  fontsize=8)
    ax.grid(True, axis='y', alpha=0.3)
    finite = np.concatenate([d for d, _ in keep]) if keep else np.array([])
    if finite.size:  # a rare far outlier (a drive that barely settles) would flatten the boxes
        lo, hi = np.percentile(finite, (0.5, 99.5))
        pad = 0.1 * (hi - lo) if hi > lo else max(abs(hi), 1e-12) * 0.1
        ax.set_ylim(lo - pad, hi + pad)


def write_plots(result: dict, out_dir: str | Path) -> list[Path]:
    """One PNG per metric of ``result`` (:func:`hdd_studies.montecarlo.study.run_montecarlo`)
    into ``out_dir``: ``montecarlo_<loop>_<metric>.png``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = result['config']
    names = list(cfg['compensators'])
    vals = {c: {m: np.array([np.nan if x is None else x for x in v], dtype=float)
                for m, v in d.items()} for c, d in result['values'].items()}
    paths = []
    for metric in next(iter(vals.values())):
        title, unit, scale = LABELS.get(metric, (metric, '', 1.0))
        has_lin = 'linear' in vals
        fig, axes = plt.subplots(1, 2 if has_lin else 1, figsize=(11 if has_lin else 6, 4.2),
                                 squeeze=False)
        _box(axes[0, 0], [vals[c][metric] * scale for c in names], names)
        axes[0, 0].set_title(f'{title}', fontsize=10)
        axes[0, 0].set_ylabel(unit)
        if has_lin:
            others = [c for c in names if c != 'linear']
            _box(axes[0, 1], [(vals[c][metric] - vals['linear'][metric]) * scale
                              for c in others], others)
            axes[0, 1].axhline(0.0, color='0.4', lw=0.8)
            axes[0, 1].set_title('paired difference to the linear loop (same drive)',
                                 fontsize=10)
            axes[0, 1].set_ylabel(unit)
        fig.suptitle(f'{cfg["loop"]}: {cfg["runs"]} drives, tolerance '
                     f'{cfg["tolerance_spec"]}, seed {cfg["seed"]} '
                     '(whiskers 5-95 %, axis 0.5-99.5 %)',
                     fontsize=9)
        fig.tight_layout()
        paths.append(save_figure(fig, out / f'montecarlo_{cfg["loop"]}_{metric}.png'))
    return paths
