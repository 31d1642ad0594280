"""Heat maps of the Gamma x sigma design maps (:mod:`hdd_studies.design.maps`), and the whole
job of ``scripts/map.py``: compute the maps, draw one figure per metric, write the grid.

Each figure is a log-log grid of cells, lambda_max(Gamma) across and sigma up, coloured by one
metric, with

* the Theorem 1 limit (white line with a black edge; the cells to its left are certified),
* the linearised stability limit (red dashed; the spectral radius of the linearised loop
  with the add-on reaches 1 there, stable to its left), the exact per-sigma limit of
  :func:`hdd_studies.design.certificate.linear_stability_gain_limit`,
* the configuration's own point (orange star),
* grey cells where the metric has no finite value (a run that diverged or never settled),

each with an entry in a legend below the axes, off the cells. The colour scales are diverging
so that neighbouring cells stay apart however the values spread:

* a performance metric is coloured against its value at the smallest Gamma of the grid (the
  add-on practically off), white there, green better and purple worse, each side scaled to
  its own extreme; ratios on a log scale (settling time, bandwidth), differences on a linear
  one (overshoot in %, error rejection in dB);
* the spectral radius rho is drawn as rho - 1 on a signed log scale (green stable, purple
  unstable), since the stable cells lie between 1 - 1e-8 and 1 - 1e-2.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.patheffects as pe  # noqa: E402 - backend first
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, Normalize  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from matplotlib.transforms import offset_copy  # noqa: E402

from hdd_nn.rbf import RbfConfig, resolve_config  # noqa: E402
from hdd_studies.design.maps import compute_maps, grid_axes  # noqa: E402
from hdd_studies.plots import save_figure  # noqa: E402

__all__ = ['METRICS', 'CentredNorm', 'MapMetric', 'MapRun', 'build_map_figure', 'make_maps',
           'map_figure']

BAD_COLOR = '0.62'
"""Colour of the cells without a finite value (grey: outside the diverging colour map)."""
THEOREM1_LABEL = 'Theorem 1 limit (certified to its left)'
LINEAR_LABEL = 'linearised stability limit: spectral radius 1 (stable to its left)'
_CMAP = 'PRGn'  # purple - white - green, colour-blind safe; "better" is always green


@dataclass(frozen=True)
class MapMetric:
    """How one metric of the maps is shown.

    Parameters
    ----------
    title : str
        What the cells show.
    unit : str
        Units of the shown values.
    scale : float
        Shown value = stored value x ``scale`` (s -> ms, fraction -> %).
    better : str
        ``'lower'`` or ``'higher'``: which side of the reference is coloured green.
    kind : str
        ``'log'`` (ratios to the reference on a log scale), ``'linear'`` (differences) or
        ``'symlog'`` (the spectral radius as rho - 1, signed log around 0).
    missing : str
        What a cell without a finite value means (its legend entry).
    resolution : float
        Each side of the colour bar spans at least this much (a relative change for
        ``'log'``, shown units for ``'linear'``), and at least a quarter of the other side,
        so that differences too small to matter stay pale instead of taking a full colour.
    """

    title: str
    unit: str
    scale: float
    better: str
    kind: str
    missing: str
    resolution: float = 0.0


METRICS = {
    'settling_time_s': MapMetric('2 % settling time of a 1 um step', 'ms', 1e3, 'lower', 'log',
                                 'not settled within the 60 ms run (or diverged)', 0.05),
    'overshoot': MapMetric('overshoot of a 1 um step', '% of the step', 100.0, 'lower',
                           'linear', 'diverged (no finite output)', 1.0),
    'error_rejection_10hz_db': MapMetric('error rejection at 10 Hz, linearised loop', 'dB', 1.0,
                                         'lower', 'linear', 'no finite value', 0.5),
    'bandwidth_3db_hz': MapMetric('-3 dB error-rejection bandwidth, linearised loop', 'Hz', 1.0,
                                  'higher', 'log', 'no -3 dB crossing on the frequency grid',
                                  0.02),
    'spectral_radius': MapMetric('spectral radius rho of the linearised loop with the add-on',
                                 'dimensionless', 1.0, 'lower', 'symlog', 'no finite value'),
}
"""Every metric a map draws, by its key in :mod:`hdd_studies.design.maps`."""


class CentredNorm(Normalize):
    """A diverging norm: ``center`` -> 0.5, ``vmin`` -> 0, ``vmax`` -> 1, each side on its own
    scale; with one side only (``vmin == center`` or ``center == vmax``) that side -> [0, 1]
    (:attr:`half` says which, for the half colour map that goes with it).

    Parameters
    ----------
    center, vmin, vmax : float
        ``vmin <= center <= vmax``, ``vmin < vmax``.
    kind : str
        ``'linear'``: (v - center) per side; ``'log'``: log(v / center) per side (all
        positive); ``'symlog'``: center 0, sign(v) log10(1 + |v| / floor) per side.
    floor : float
        The ``'symlog'`` scale's linear threshold (> 0).
    """

    def __init__(self, center: float, vmin: float, vmax: float, kind: str = 'linear',
                 floor: float = 1.0):
        if not (vmin <= center <= vmax and vmin < vmax):
            raise ValueError(f'CentredNorm: need vmin <= center <= vmax, vmin < vmax, got '
                             f'{vmin!r}, {center!r}, {vmax!r}')
        if kind not in ('linear', 'log', 'symlog'):
            raise ValueError(f'CentredNorm: kind must be linear, log or symlog, got {kind!r}')
        if kind == 'log' and vmin <= 0.0:
            raise ValueError(f'CentredNorm: a log norm needs vmin > 0, got {vmin!r}')
        if kind == 'symlog' and (center != 0.0 or not floor > 0.0):
            raise ValueError('CentredNorm: a symlog norm is centred on 0 with a floor > 0')
        super().__init__(vmin, vmax)
        self.center, self.kind, self.floor = float(center), kind, float(floor)

    def _u(self, v):
        v = np.asarray(v, dtype=float)
        if self.kind == 'linear':
            return v - self.center
        if self.kind == 'log':
            with np.errstate(divide='ignore', invalid='ignore'):
                return np.log(v / self.center)
        return np.sign(v) * np.log10(1.0 + np.abs(v) / self.floor)

    def _u_inv(self, u):
        u = np.asarray(u, dtype=float)
        if self.kind == 'linear':
            return u + self.center
        if self.kind == 'log':
            return self.center * np.exp(u)
        return np.sign(u) * self.floor * (10.0 ** np.abs(u) - 1.0)

    @property
    def half(self) -> str:
        """``'both'``, ``'upper'`` (no value below the centre) or ``'lower'``."""
        return ('upper' if self.vmin >= self.center else
                'lower' if self.vmax <= self.center else 'both')

    def _frame(self) -> tuple[float, float, float]:
        """(centre's colour, colour length per unit below it, above it)."""
        lo, hi = -float(self._u(self.vmin)), float(self._u(self.vmax))
        if self.half == 'upper':
            return 0.0, 1.0, 1.0 / hi
        if self.half == 'lower':
            return 1.0, 1.0 / lo, 1.0
        return 0.5, 0.5 / lo, 0.5 / hi

    def __call__(self, value, clip=None):
        result, is_scalar = self.process_value(value)
        v = np.ma.getdata(result).astype(float)
        mask = np.ma.getmaskarray(result) | ~np.isfinite(v)
        u = self._u(np.where(mask, self.center, v))
        c, below, above = self._frame()
        t = c + u * np.where(u < 0.0, below, above)
        out = np.ma.masked_array(t, mask=mask)
        return out[0] if is_scalar else out

    def inverse(self, value):
        t = np.asarray(value, dtype=float)
        c, below, above = self._frame()
        return self._u_inv((t - c) / np.where(t < c, below, above))


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges of a log-spaced axis: geometric midpoints, half a step beyond the ends."""
    c = np.log(np.asarray(centres, dtype=float))
    mid = 0.5 * (c[1:] + c[:-1])
    return np.exp(np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]]))


def _reference(v: np.ndarray) -> float:
    """The value at the smallest Gamma (first column): its median over sigma."""
    col = v[:, 0][np.isfinite(v[:, 0])]
    if col.size:
        return float(np.median(col))
    finite = v[np.isfinite(v)]
    return float(np.median(finite)) if finite.size else 1.0


def _norm(metric: MapMetric, v: np.ndarray) -> tuple[CentredNorm, float]:
    """The colour norm of the shown values ``v`` and its reference (the white value)."""
    finite = v[np.isfinite(v)]
    if metric.kind == 'symlog':
        ref, kind = 0.0, 'symlog'
        nonzero = np.abs(finite[finite != 0.0])
        floor = 0.5 * float(nonzero.min()) if nonzero.size else 1e-12
        res = 0.0
    else:
        ref, floor = _reference(v), 1.0
        positive = ref > 0.0 and bool(np.all(finite > 0.0))
        kind = 'log' if metric.kind == 'log' and positive else 'linear'  # ratios need > 0
        if kind == 'log':
            res = math.log1p(metric.resolution)
        else:
            res = metric.resolution if metric.kind == 'linear' else 0.0
    lo = min(float(finite.min()), ref) if finite.size else ref
    hi = max(float(finite.max()), ref) if finite.size else ref
    if not hi > lo:  # no spread at all: one nominal side above
        hi = 2.0 * ref if kind == 'log' else ref + max(res, 0.1 * abs(ref), 1e-12)
    # Each side (a side without cells is left out) spans at least the resolution and a
    # quarter of the other side, on its own scale.
    probe = CentredNorm(ref, lo, hi, kind, floor)
    u_lo, u_hi = -float(probe._u(lo)), float(probe._u(hi))
    least = max(res, 0.25 * max(u_lo, u_hi))
    if u_lo > 0.0:
        lo = float(probe._u_inv(-max(u_lo, least)))
    if u_hi > 0.0:
        hi = float(probe._u_inv(max(u_hi, least)))
    return CentredNorm(ref, lo, hi, kind, floor), ref


def _side_ticks(norm: CentredNorm, a: float, b: float) -> list[float]:
    """Round values in ``[a, b]``, one side of the norm's centre."""
    if norm.kind == 'symlog':
        sign = -1.0 if b <= 0.0 else 1.0
        top = max(abs(a), abs(b))
        return [sign * 10.0 ** e for e in range(math.floor(math.log10(norm.floor)),
                                                math.ceil(math.log10(top)) + 1)]
    if norm.kind == 'log' and b / a >= 10.0:
        return [m * 10.0 ** e for e in range(math.floor(math.log10(a)),
                                             math.ceil(math.log10(b)) + 1)
                for m in (1.0, 2.0, 5.0)]
    return list(MaxNLocator(4).tick_values(a, b))


def _ticks(norm: CentredNorm) -> tuple[list[float], list[str]]:
    """Colour-bar ticks: the ends, the centre and round values between, none crowded."""
    lo, c, hi = norm.vmin, norm.center, norm.vmax
    fixed = sorted({lo, c, hi})
    cands = [*(_side_ticks(norm, lo, c) if lo < c else []),
             *(_side_ticks(norm, c, hi) if c < hi else [])]
    pos = [float(norm(x)) for x in fixed]
    gap = 0.07 * (pos[-1] - pos[0])  # of the bar's length
    ticks = list(fixed)
    for x in cands:
        if lo < x < hi:
            t = float(norm(x))
            if all(abs(t - p) > gap for p in pos):
                ticks.append(x)
                pos.append(t)
    ticks.sort()

    def fmt(x: float, digits: int) -> str:
        if norm.kind == 'symlog' and x != 0.0 and x not in (lo, hi):
            e = round(math.log10(abs(x)))
            return f'${"-" if x < 0 else ""}10^{{{e}}}$'
        return f'{x:.{digits}g}' if x != 0.0 else '0'
    for digits in range(3, 8):  # as many digits as tell the ticks apart
        labels = [fmt(x, digits) for x in ticks]
        if len(set(labels)) == len(labels):
            break
    return ticks, labels


def _colorbar_label(key: str, metric: MapMetric, norm: CentredNorm) -> str:
    """What the colours show, with units: the quantity, the white value and the sides drawn."""
    if metric.kind == 'symlog':
        head = f'rho - 1 of the linearised loop with the add-on ({metric.unit})'
        white = 'white: rho = 1'
        below, above = 'green: stable (rho < 1)', 'purple: unstable (rho > 1)'
    else:
        head = f'{metric.title} ({metric.unit})'
        white = f'white: {norm.center:.3g} {metric.unit}, as at the smallest Gamma'
        less, more = ('shorter', 'longer') if key == 'settling_time_s' else ('smaller', 'larger')
        low, high = ('green', 'purple') if metric.better == 'lower' else ('purple', 'green')
        below, above = f'{low} {less}', f'{high} {more}'
    sides = {'both': (below, above), 'upper': (above,), 'lower': (below,)}[norm.half]
    return f'{head}\n{white}; ' + ', '.join(sides)


def build_map_figure(key: str, gammas: np.ndarray, sigmas: np.ndarray, values: np.ndarray,
                     stability: dict[str, np.ndarray], config: RbfConfig, *,
                     loop: str = ''):
    """One heat map as a matplotlib ``Figure`` (the caller closes it).

    Parameters
    ----------
    key : str
        The metric, a key of :data:`METRICS`.
    gammas, sigmas : ndarray
        The grid's axes (:func:`hdd_studies.design.maps.grid_axes`): lambda_max(Gamma) in
        V/um per sample, sigma per sample.
    values : ndarray, shape (n_sigma, n_gamma)
        The metric per cell, in its stored units (s, fraction, dB, Hz, spectral radius).
    stability : dict
        :func:`hdd_studies.design.maps.stability_maps` of the same grid.
    config : RbfConfig
        The configuration the grid scales (its point is marked).
    loop : str
        Loop name for the title.

    Returns
    -------
    matplotlib.figure.Figure
        One axes of cells (a ``QuadMesh`` with a :class:`CentredNorm`), its colour bar and a
        legend below the axes with every line and the grey cells, if any.
    """
    metric = METRICS[key]
    shown = np.asarray(values, dtype=float) * metric.scale
    if metric.kind == 'symlog':
        shown = shown - 1.0
    shown = np.where(np.isfinite(shown), shown, np.nan)
    norm, ref = _norm(metric, shown)
    cmap = plt.get_cmap(_CMAP if metric.better == 'higher' else _CMAP + '_r')
    if norm.half != 'both':  # one side only: the half of the map from white to that side
        part = np.linspace(0.5, 1.0, 128) if norm.half == 'upper' else np.linspace(0, 0.5, 128)
        cmap = ListedColormap(cmap(part), name=f'{cmap.name}_{norm.half}')
    cmap = cmap.with_extremes(bad=BAD_COLOR)
    fig, ax = plt.subplots(figsize=(7.6, 6.4), layout='constrained')
    xe, ye = _edges(gammas), _edges(sigmas)
    mesh = ax.pcolormesh(xe, ye, shown, shading='flat', cmap=cmap, norm=norm)
    cb = fig.colorbar(mesh, ax=ax, pad=0.02)
    ticks, labels = _ticks(norm)
    cb.set_ticks(ticks, labels=labels)
    cb.ax.tick_params(labelsize=8)
    cb.set_label(_colorbar_label(key, metric, norm), fontsize=8.5)
    stroke = [pe.Stroke(linewidth=4.0, foreground='k'), pe.Normal()]
    gcert = np.asarray(stability['max_certified_gamma'], dtype=float)
    glin = np.where(np.isfinite(stability['linear_limit_gamma']),
                    stability['linear_limit_gamma'], np.nan)
    ax.plot(gcert, sigmas, '-', color='w', lw=2.2, path_effects=stroke,
            label=THEOREM1_LABEL + _off_grid(gcert, xe))
    ax.plot(glin, sigmas, '--', color='red', lw=2.2,
            path_effects=[pe.Stroke(linewidth=4.0, foreground='w'), pe.Normal()],
            label=LINEAR_LABEL + _off_grid(glin, xe))
    g0 = max(config.gamma)
    ax.plot([g0], [config.sigma], marker='*', ms=17, color='orange', mec='k', ls='none',
            label=f"{config.name}'s own point: " + r'$\lambda_{max}(\Gamma)$' + f' = {g0:.3g}, '
                  + r'$\sigma$' + f' = {config.sigma:.3g}')
    handles, names = ax.get_legend_handles_labels()
    n_bad = int(np.count_nonzero(~np.isfinite(shown)))
    if n_bad:
        handles.append(Patch(facecolor=BAD_COLOR, edgecolor='0.3', lw=0.5))
        names.append(f'{metric.missing} ({n_bad} cells)')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(r'$\lambda_{max}(\Gamma)$, the add-on gain (V/um per sample)')
    ax.set_ylabel(r'forgetting factor $\sigma$ (per sample)')
    where = f' on the {loop} loop' if loop else ''
    ax.set_title(f'{config.name}{where}: {metric.title}', fontsize=10)
    # The legend below the axes, clear of the tick labels and the axis label.
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    below_in = (ax.bbox.y0 - ax.xaxis.get_tightbbox(renderer).y0) / fig.dpi + 0.08
    ax.legend(handles, names, loc='upper left', bbox_to_anchor=(0.0, 0.0),
              bbox_transform=offset_copy(ax.transAxes, fig=fig, y=-below_in, units='inches'),
              fontsize=8, borderaxespad=0.0, ncol=1, frameon=False)
    return fig


def _off_grid(limit: np.ndarray, x_edges: np.ndarray) -> str:
    """' (beyond the grid)' / ' (left of the grid)' for a limit line that no cell shows."""
    lim = limit[np.isfinite(limit)]
    if lim.size and np.all(lim > x_edges[-1]):
        return ' - beyond the grid'
    if lim.size and np.all(lim < x_edges[0]):
        return ' - left of the grid'
    return ''


def map_figure(path: str | Path, key: str, gammas: np.ndarray, sigmas: np.ndarray,
               values: np.ndarray, stability: dict[str, np.ndarray], config: RbfConfig, *,
               loop: str = '') -> Path:
    """Write :func:`build_map_figure` to ``path`` (.png, .pdf or .svg); returns ``path``."""
    return save_figure(build_map_figure(key, gammas, sigmas, values, stability, config,
                                        loop=loop), path)


@dataclass(frozen=True)
class MapRun:
    """What :func:`make_maps` did.

    Parameters
    ----------
    doc : dict
        The grid as written to ``--json`` (``None`` for non-finite values).
    figures : list of Path
        One figure per metric.
    n_certified, n_stable : int
        Cells certified by Theorem 1, cells whose linearised loop is stable.
    elapsed_s : float
        Wall time of the maps (not of the figures).
    """

    doc: dict
    figures: list[Path]
    n_certified: int
    n_stable: int
    elapsed_s: float

    def summary(self) -> str:
        """The one line ``scripts/map.py`` prints."""
        d = self.doc
        n = len(d['sigma'])
        return (f'{d["loop"]} / {d["nn"]}: {n} x {n} cells in {self.elapsed_s:.1f} s; '
                f'{self.n_certified} certified, {self.n_stable} linearly stable; figures in '
                f'{self.figures[0].parent}')


def _jsonable(a) -> list:
    a = np.asarray(a, dtype=float)
    return [[None if not math.isfinite(x) else x for x in row] for row in np.atleast_2d(a)]


def make_maps(loop_name: str, config_name: str, grid: int, out_dir: str | Path,
              json_path: str | Path | None = None, runner=None) -> MapRun:
    """Compute the maps of a configuration on a loop, write one figure per metric and the grid.

    Parameters
    ----------
    loop_name : str
        ``'section5'`` (simulated step cells) or a Section 6 loop (linearised cells).
    config_name : str
        An RBF configuration name (:func:`hdd_nn.rbf.resolve_config`).
    grid : int
        N x N cells (N >= 2).
    out_dir : path-like
        Directory of the figures ``<loop>_<config>_<metric>.png`` (created).
    json_path : path-like, optional
        Where to write the grid as JSON.
    runner : optional
        Where the cells are computed (:func:`hdd_studies.design.maps.compute_maps`; default
        here).

    Returns
    -------
    MapRun
    """
    cfg = resolve_config(config_name)
    gammas, sigmas = grid_axes(cfg, grid)
    t0 = time.perf_counter()
    stab, perf = compute_maps(loop_name, cfg, gammas, sigmas, runner)
    elapsed = time.perf_counter() - t0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = [map_figure(out / f'{loop_name}_{config_name}_{key}.png', key, gammas, sigmas,
                          values, stab, cfg, loop=loop_name)
               for key, values in (*perf.items(), ('spectral_radius', stab['spectral_radius']))]
    doc = {'loop': loop_name, 'nn': config_name, 'gamma_max_v_per_um': gammas.tolist(),
           'sigma': sigmas.tolist(), 'paper_point': [max(cfg.gamma), cfg.sigma],
           'rows': 'sigma', 'columns': 'gamma_max', 'elapsed_s': elapsed,
           'certified': stab['certified'].tolist(),
           'spectral_radius': _jsonable(stab['spectral_radius']),
           'max_certified_gamma': _jsonable(stab['max_certified_gamma'])[0],
           'linear_limit_gamma': _jsonable(stab['linear_limit_gamma'])[0]}
    doc.update({k: _jsonable(v) for k, v in perf.items()})
    if json_path is not None:
        Path(json_path).write_text(json.dumps(doc) + '\n')
    return MapRun(doc, figures, int(np.count_nonzero(stab['certified'])),
                  int(np.count_nonzero(stab['spectral_radius'] < 1.0)), elapsed)
