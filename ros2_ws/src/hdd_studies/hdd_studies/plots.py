"""The one step-response figure (the paper's Figs. 3 and 4), for the in-process study, the bag
analysis and every ``--plot`` (see ``docs/reproduction.md``).

A control engineer reads the transient first, so every quantity gets two panels side by side:
the transient, from a tenth of :data:`TRANSIENT_MS` before the step to :data:`TRANSIENT_MS`
after it, on a linear time axis (left, titled with that span), and the whole run (right). For a
step demand the whole run is drawn against the time after the step on a log axis, so the first
tenth of a millisecond and the last tens of milliseconds both get room: the transient, the
settling and any late drift. Rows: the output y against the demand d, with the +-2 % settling
band of :func:`hdd_common.metrics.step_metrics` and each run's settling instant; the
disturbance f_V against the NN's estimate f_hat; the controls, u_L on the left axis and, when
an add-on ran, u_NL on an axis of its own (right), since it is a hundredth of u_L; and, when an
add-on ran, its weights. Legends sit beside the panels, off the data. Runs of a sine demand
(the spin stand) keep a linear whole-run axis and get no settling marks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - backend first
import numpy as np  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402
from matplotlib.transforms import offset_copy  # noqa: E402

from hdd_common.metrics import SETTLING_BAND, step_metrics  # noqa: E402
from hdd_common.trace import Trace  # noqa: E402

TRANSIENT_MS = 5.0
"""Span of the zoomed panels after the step, ms."""

CASE_ORDER = ('nn', 'uncompensated', 'nominal')
CASE_STYLE = {  # the paper's Fig. 3/4 line styles
    'nn': dict(ls='-', lw=1.5),
    'uncompensated': dict(ls=':', lw=1.8),
    'nominal': dict(ls='-.', lw=1.2),
}
CASE_LABEL = {'nn': 'NN-compensated', 'uncompensated': 'not NN-compensated',
              'nominal': 'nominal (f_V = 0)'}
BAND_LABEL = f'\u00b1{100 * SETTLING_BAND:g} % settling band'
"""Legend entry of the settling band (one step height; several add theirs)."""
SETTLED_PREFIX = 'settled'
"""Legend entries of the settling instants start with this: ``settled, <run>: <t> ms``."""

_LEGEND_GAP_IN = 0.08  # inches between the outermost axis labels and a legend


def case_of(scenario) -> str:
    """Study case of a scenario: ``nn`` (add-on on), ``nominal`` (f_V = 0, no add-on) or
    ``uncompensated`` (disturbed plant, no add-on)."""
    if scenario.nn != 'off':
        return 'nn'
    return 'nominal' if scenario.disturbance == 'none' else 'uncompensated'


def is_step(scenario) -> bool:
    """Whether a scenario's demand is a step of ``amplitude_um`` at ``step_time_s``.

    A :class:`hdd_common.scenario.StepScenario` is; a spin-stand scenario is when its
    ``demand`` is ``'step'`` (not ``'sine'`` or ``'none'``).
    """
    return (getattr(scenario, 'demand', 'step') == 'step'
            and hasattr(scenario, 'amplitude_um') and hasattr(scenario, 'step_time_s'))


@dataclass(frozen=True)
class Curve:
    """One run in the figure.

    Parameters
    ----------
    trace : Trace
        Its samples.
    scenario : StepScenario or SpinStandScenario
        Needs ``nn``, ``disturbance``, ``amplitude_um`` and ``step_time_s``.
    label : str
        Legend entry (default: its case, :data:`CASE_LABEL`).
    open_loop : bool
        An open-loop replay: its y and u_L are another run's, so only its add-on is drawn.
    """

    trace: Trace
    scenario: object
    label: str = ''
    open_loop: bool = False

    @property
    def case(self) -> str:
        return case_of(self.scenario)

    @property
    def name(self) -> str:
        return self.label or CASE_LABEL[self.case]

    @property
    def step_time_ms(self) -> float:
        """Time of the demand step (0 without one), ms."""
        return 1e3 * float(getattr(self.scenario, 'step_time_s', 0.0) or 0.0)

    def settling_time_s(self) -> float:
        """Settling time of its step (:func:`hdd_common.metrics.step_metrics`), s."""
        sc = self.scenario
        return float(step_metrics(self.trace.t, self.trace.y, sc.amplitude_um,
                                  sc.step_time_s)['settling_time_s'])


TimeAxis = Callable[[Curve], tuple[np.ndarray, np.ndarray]]
"""A curve -> (x in ms, mask of the samples drawn) of one column's time axis."""


def _absolute_time(c: Curve) -> tuple[np.ndarray, np.ndarray]:
    return c.trace.t * 1e3, np.ones(c.trace.t.shape, dtype=bool)


def _time_after_step(c: Curve) -> tuple[np.ndarray, np.ndarray]:
    x = c.trace.t * 1e3 - c.step_time_ms
    return x, x > 0.0  # a log axis: the samples from one period after the step


def step_figure(curves: Sequence[Curve], path: str | Path, *, title: str | None = None,
                transient_ms: float = TRANSIENT_MS) -> Path:
    """Write the step-response figure of one or more runs (normally of one step height).

    Parameters
    ----------
    curves : sequence of Curve
        The runs to overlay, drawn in :data:`CASE_ORDER`.
    path : path-like
        Figure file (.png, .pdf or .svg).
    title : str, optional
        Figure title (default: the step heights).
    transient_ms : float
        Span of the left-hand panels after the step time, ms.

    Returns
    -------
    Path
        ``path``.
    """
    return save_figure(build_step_figure(curves, title=title, transient_ms=transient_ms), path)


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write a figure to ``path`` (its suffix picks the format) and close it, even on error.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (closed afterwards).
    path : path-like
        Figure file (.png, .pdf or .svg).
    dpi : int
        Resolution of a raster file.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    try:
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def build_step_figure(curves: Sequence[Curve], *, title: str | None = None,
                      transient_ms: float = TRANSIENT_MS):
    """The :func:`step_figure` as a matplotlib ``Figure`` (the caller closes it).

    Parameters
    ----------
    curves, title, transient_ms
        As for :func:`step_figure`.

    Returns
    -------
    matplotlib.figure.Figure
        Columns: the transient (linear time) and the whole run (time after the step on a log
        axis when every run is a step, :func:`is_step`; linear time otherwise). The u_NL of the
        controls row lies on a twin axis (``ax.twinx()``) of the u_L panel when both are drawn.
    """
    if not curves:
        raise ValueError('step_figure: no runs to draw')
    if not (transient_ms > 0 and np.isfinite(transient_ms)):
        raise ValueError(f'step_figure: transient_ms must be positive, got {transient_ms!r}')
    curves = sorted(curves, key=lambda c: CASE_ORDER.index(c.case))
    nn = [c for c in curves if c.case == 'nn']
    closed = [c for c in curves if not c.open_loop]
    steps = all(is_step(c.scenario) for c in curves)
    rows = 3 + (1 if nn else 0)
    fig = plt.figure(figsize=(12.0, 2.5 * rows + 0.8))
    gs = fig.add_gridspec(rows, 2, width_ratios=(1.0, 1.6))
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    color = {id(c): colors[i % len(colors)] for i, c in enumerate(curves)}
    t_step_ms = curves[0].step_time_ms
    zoom = (t_step_ms - 0.1 * transient_ms, t_step_ms + transient_ms)
    whole: TimeAxis = _time_after_step if steps else _absolute_time
    whole_span = _span(curves, whole)

    def row_axes(row: int) -> tuple:
        left, right = fig.add_subplot(gs[row, 0]), fig.add_subplot(gs[row, 1])
        return left, right

    def both(axes, draw) -> None:
        for ax, time in zip(axes, (_absolute_time, whole), strict=True):
            draw(ax, time)
        _format_columns(axes, zoom, whole_span, steps, t_step_ms)

    # (a) output and demand, the settling band and instants
    axes = row_axes(0)
    settle = {id(c): c.settling_time_s() for c in closed if is_step(c.scenario)}

    def output(ax, time) -> None:
        for c in closed:
            x, sel = time(c)
            ax.plot(x[sel], c.trace.y[sel], color=color[id(c)], label=c.name,
                    **CASE_STYLE[c.case])
        ref = closed[0] if closed else curves[0]
        x, sel = time(ref)
        ax.plot(x[sel], ref.trace.d[sel], 'k--', lw=1.0, label='demand d')
        _settling_marks(ax, [c for c in closed if id(c) in settle], settle, color,
                        offset_ms=0.0 if time is _time_after_step else None)
        ax.set_ylabel('output y (um)')
    both(axes, output)
    _autoscale_window(axes[0], zoom)
    legends = [axes[1]]

    # (b) disturbance and estimate
    axes = row_axes(1)

    def disturbance(ax, time) -> None:
        for c in curves:
            x, sel = time(c)
            if not c.open_loop and np.isfinite(c.trace.f_true).any():
                ax.plot(x[sel], c.trace.f_true[sel], '-', lw=1.0, color=color[id(c)],
                        alpha=0.45, label=f'f_V, {c.name}')
            if c.case == 'nn':
                ax.plot(x[sel], c.trace.f_hat[sel], '--', lw=1.4, color=color[id(c)],
                        label=f'f_hat, {c.name}')
        ax.set_ylabel('f_V, f_hat (V)' if nn else 'f_V (V)')
    both(axes, disturbance)
    _autoscale_window(axes[0], zoom)
    legends.append(axes[1])

    # (c) controls: u_L on the left axis, u_NL on its own (right) axis
    axes = row_axes(2)
    twin = bool(nn) and bool(closed)
    twins = tuple(ax.twinx() for ax in axes) if twin else axes

    def controls(ax, time) -> None:
        tw = twins[axes.index(ax)]
        for c in closed:
            x, sel = time(c)
            ax.plot(x[sel], c.trace.u_linear[sel], lw=1.1, color=color[id(c)],
                    label=f'u_L, {c.name}', ls=CASE_STYLE[c.case]['ls'])
        for c in nn:
            x, sel = time(c)
            tw.plot(x[sel], c.trace.u_nn[sel], lw=1.8, color=color[id(c)], ls=(0, (1, 1)),
                    label=f'u_NL, {c.name}')
        if twin:
            ax.set_ylabel('linear u_L (V)')
            tw.set_ylabel('add-on u_NL (V)')
        else:
            ax.set_ylabel('add-on u_NL (V)' if nn else 'u_L (V)')
    both(axes, controls)
    _autoscale_window(axes[0], zoom)
    if twin:
        _autoscale_window(twins[0], zoom)
    legends.append(axes[1])

    if nn:  # (d) weights of every add-on, whole run
        ax = fig.add_subplot(gs[3, :])
        styles = ('-', '--', '-.', ':')
        for i, c in enumerate(nn):
            x, sel = whole(c)
            w = c.trace.weights
            for j in range(w.shape[1]):
                ax.plot(x[sel], w[sel, j], styles[i % len(styles)], lw=1.1,
                        color=colors[j % len(colors)],
                        label=f'w{j + 1}' + (f', {c.name}' if len(nn) > 1 else ''))
        ax.set_ylabel('NN weight (V)')
        _format_whole(ax, whole_span, steps)
        ax.set_title('add-on weights, whole run', fontsize=9)
        legends.append(ax)
    amps = sorted({float(c.scenario.amplitude_um) for c in curves})
    fig.suptitle(title or ', '.join(f'{a:g} um' for a in amps) + ' step')
    fig.tight_layout()
    # Every legend in one column beside the panels, clear of the u_NL axis' labels.
    gap_in = _LEGEND_GAP_IN + (_right_labels_in(fig, axes[1], twins[1]) if twin else 0.0)
    for ax in legends:
        handles, labels = _handles(ax, twins[1] if ax is axes[1] else None)
        n = len(labels)
        ax.legend(handles, labels, loc='upper left', bbox_to_anchor=(1.0, 1.0),
                  bbox_transform=offset_copy(ax.transAxes, fig=fig, x=gap_in, units='inches'),
                  fontsize=7, borderaxespad=0.0, ncol=1 + (n > 12))
    fig.tight_layout()
    return fig


def _span(curves: Sequence[Curve], time: TimeAxis) -> tuple[float, float]:
    """Smallest and largest x of the samples drawn on a time axis, ms."""
    lo, hi = np.inf, -np.inf
    for c in curves:
        x, sel = time(c)
        if sel.any():
            lo, hi = min(lo, float(x[sel].min())), max(hi, float(x[sel].max()))
    return (lo, hi) if lo < hi else (lo, lo + 1.0) if np.isfinite(lo) else (0.1, 1.0)


def _format_columns(axes, zoom, whole_span, steps: bool, t_step_ms: float) -> None:
    """Grid, limits, scales, labels and (first row) titles of one row's two panels."""
    left, right = axes
    left.grid(alpha=0.3)
    left.set_xlim(*zoom)
    left.set_xlabel('time (ms)', fontsize=8, labelpad=1)
    _format_whole(right, whole_span, steps)
    if left.get_subplotspec().is_first_row():
        where = f', step at {t_step_ms:.3g} ms' if steps else ''
        left.set_title(f'transient: t = {zoom[0]:.3g} to {zoom[1]:.3g} ms{where}', fontsize=9)
        if steps:
            right.set_title(f'whole run, log time: {whole_span[0]:.3g} to {whole_span[1]:.3g} '
                            'ms after the step', fontsize=9)
        else:
            right.set_title(f'whole run: t = {whole_span[0]:.3g} to {whole_span[1]:.3g} ms',
                            fontsize=9)


def _format_whole(ax, span: tuple[float, float], steps: bool) -> None:
    ax.grid(alpha=0.3, which='major')
    if steps:
        ax.set_xscale('log')
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f'{v:g}'))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.12, which='minor')
        ax.set_xlabel('time after the step (ms), log scale', fontsize=8, labelpad=1)
    else:
        ax.set_xlabel('time (ms)', fontsize=8, labelpad=1)
    ax.set_xlim(*span)


def _settling_marks(ax, curves: Sequence[Curve], settle: dict, color: dict,
                    offset_ms: float | None) -> None:
    """The +-2 % band around each step height and each run's settling instant.

    ``offset_ms`` None: absolute time (the instant at the step time plus the settling time);
    a number: time after the step (the settling time itself).
    """
    amps = sorted({float(c.scenario.amplitude_um) for c in curves})
    for a in amps:
        half = SETTLING_BAND * abs(a)
        ax.axhspan(a - half, a + half, facecolor='0.5', alpha=0.3, edgecolor='0.25', lw=0.6,
                   zorder=0.5, label=BAND_LABEL + (f' of {a:g} um' if len(amps) > 1 else ''))
    for c in curves:
        ts_ms = 1e3 * settle[id(c)]
        if not np.isfinite(ts_ms):
            ax.plot([], [], ' ', label=f'{c.name}: not settled within the run')
            continue
        x = ts_ms if offset_ms is not None else c.step_time_ms + ts_ms
        if offset_ms is not None and x <= 0.0:
            continue  # settled at the step itself: no instant on a log axis
        ax.axvline(x, color=color[id(c)], ls=(0, (5, 2)), lw=1.0, alpha=0.9,
                   label=f'{SETTLED_PREFIX}, {c.name}: {ts_ms:.2f} ms')


def _right_labels_in(fig, ax, twin) -> float:
    """Width of the twin axis' tick labels and label right of ``ax``, inches."""
    renderer = fig.canvas.get_renderer()
    bb = twin.yaxis.get_tightbbox(renderer)
    return max(0.0, (bb.x1 - ax.bbox.x1) / fig.dpi) if bb is not None else 0.0


def _handles(ax, twin) -> tuple[list, list]:
    """Legend handles and labels of a panel and, if given, its twin axis."""
    handles, labels = ax.get_legend_handles_labels()
    if twin is not None and twin is not ax:
        h, lab = twin.get_legend_handles_labels()
        handles, labels = handles + h, labels + lab
    return handles, labels


def _autoscale_window(ax, window: tuple[float, float]) -> None:
    """Scale y to the data inside the zoom window (matplotlib scales to the whole line).

    Only data lines count: the settling instants (``axvline``) span the axes, not the data.
    """
    lo, hi = np.inf, -np.inf
    for line in ax.get_lines():
        if line.get_transform() != ax.transData:
            continue
        x, y = (np.asarray(v, dtype=float) for v in line.get_data())
        if x.size == 0:
            continue
        sel = (x >= window[0]) & (x <= window[1]) & np.isfinite(y)
        if sel.any():
            lo, hi = min(lo, y[sel].min()), max(hi, y[sel].max())
    if np.isfinite(lo) and np.isfinite(hi):
        pad = 0.06 * (hi - lo) if hi > lo else max(abs(hi), 1e-9) * 0.1
        ax.set_ylim(lo - pad, hi + pad)
