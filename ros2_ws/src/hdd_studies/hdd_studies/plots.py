"""The one step-response figure (the paper's Figs. 3 and 4), for the in-process study, the bag
analysis and every ``--plot`` (see ``docs/reproduction.md``).

A control engineer reads the transient first, so every quantity gets two panels side by side:
the first :data:`TRANSIENT_MS` after the step (left) and the whole run (right). Rows: the
output y against the demand d; the disturbance f_V against the NN's estimate f_hat; the
controls u_L and u_NL; and, when an add-on ran, its weights. Legends sit beside the panels,
off the data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - backend first
import numpy as np  # noqa: E402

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


def case_of(scenario) -> str:
    """Study case of a scenario: ``nn`` (add-on on), ``nominal`` (f_V = 0, no add-on) or
    ``uncompensated`` (disturbed plant, no add-on)."""
    if scenario.nn != 'off':
        return 'nn'
    return 'nominal' if scenario.disturbance == 'none' else 'uncompensated'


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


def _columns(fig, gs, row: int, sharey: bool = False):
    left = fig.add_subplot(gs[row, 0])
    right = fig.add_subplot(gs[row, 1], sharey=left if sharey else None)
    return left, right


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
    fig = build_step_figure(curves, title=title, transient_ms=transient_ms)
    path = Path(path)
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path


def build_step_figure(curves: Sequence[Curve], *, title: str | None = None,
                      transient_ms: float = TRANSIENT_MS):
    """The :func:`step_figure` as a matplotlib ``Figure`` (the caller closes it)."""
    if not curves:
        raise ValueError('step_figure: no runs to draw')
    if not (transient_ms > 0 and np.isfinite(transient_ms)):
        raise ValueError(f'step_figure: transient_ms must be positive, got {transient_ms!r}')
    curves = sorted(curves, key=lambda c: CASE_ORDER.index(c.case))
    nn = [c for c in curves if c.case == 'nn']
    closed = [c for c in curves if not c.open_loop]
    rows = 3 + (1 if nn else 0)
    fig = plt.figure(figsize=(11.5, 2.45 * rows + 0.7))
    gs = fig.add_gridspec(rows, 2, width_ratios=(1.0, 1.6))
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    color = {id(c): colors[i % len(colors)] for i, c in enumerate(curves)}
    t_step_ms = 1e3 * float(getattr(curves[0].scenario, 'step_time_s', 0.0) or 0.0)
    zoom = (t_step_ms - 0.1 * transient_ms, t_step_ms + transient_ms)

    def both(axes, draw):
        for ax in axes:
            draw(ax)
            ax.grid(alpha=0.3)
        axes[0].set_xlim(*zoom)
        if axes[0].get_subplotspec().is_first_row():
            axes[0].set_title(f'first {transient_ms:g} ms after the step', fontsize=9)
            axes[1].set_title('whole run', fontsize=9)

    def legend(ax):
        ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)

    # (a) output and demand
    axes = _columns(fig, gs, 0)

    def output(ax):
        for c in closed:
            t = c.trace.t * 1e3
            ax.plot(t, c.trace.y, color=color[id(c)], label=c.name, **CASE_STYLE[c.case])
        ref = closed[0] if closed else curves[0]
        ax.plot(ref.trace.t * 1e3, ref.trace.d, 'k--', lw=1.0, label='demand d')
        ax.set_ylabel('output y (um)')
    both(axes, output)
    legend(axes[1])
    _autoscale_window(axes[0], zoom)

    # (b) disturbance and estimate
    axes = _columns(fig, gs, 1)

    def disturbance(ax):
        for c in curves:
            t = c.trace.t * 1e3
            if not c.open_loop and np.isfinite(c.trace.f_true).any():
                ax.plot(t, c.trace.f_true, '-', lw=1.0, color=color[id(c)], alpha=0.45,
                        label=f'f_V, {c.name}')
            if c.case == 'nn':
                ax.plot(t, c.trace.f_hat, '--', lw=1.4, color=color[id(c)],
                        label=f'f_hat, {c.name}')
        ax.set_ylabel('f_V, f_hat (V)' if nn else 'f_V (V)')
    both(axes, disturbance)
    legend(axes[1])
    _autoscale_window(axes[0], zoom)

    # (c) controls
    axes = _columns(fig, gs, 2)

    def controls(ax):
        for c in curves:
            t = c.trace.t * 1e3
            if not c.open_loop:
                ax.plot(t, c.trace.u_linear, lw=1.1, color=color[id(c)],
                        label=f'u_L, {c.name}', **{k: v for k, v in CASE_STYLE[c.case].items()
                                                   if k == 'ls'})
            if c.case == 'nn':
                ax.plot(t, c.trace.u_nn, lw=1.6, color=color[id(c)], alpha=0.6,
                        ls=(0, (1, 1)), label=f'u_NL, {c.name}')
        ax.set_ylabel('u_L, u_NL (V)' if nn else 'u_L (V)')
    both(axes, controls)
    legend(axes[1])
    _autoscale_window(axes[0], zoom)

    if nn:  # (d) weights of every add-on, whole run
        ax = fig.add_subplot(gs[3, :])
        styles = ('-', '--', '-.', ':')
        for i, c in enumerate(nn):
            w = c.trace.weights
            for j in range(w.shape[1]):
                ax.plot(c.trace.t * 1e3, w[:, j], styles[i % len(styles)], lw=1.1,
                        color=colors[j % len(colors)],
                        label=f'w{j + 1}' + (f', {c.name}' if len(nn) > 1 else ''))
        ax.set_ylabel('NN weight (V)')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper left', bbox_to_anchor=(1.005, 1.0), fontsize=7,
                  ncol=1 + (sum(c.trace.weights.shape[1] for c in nn) > 12),
                  borderaxespad=0.0)
    for ax in fig.axes:
        ax.set_xlabel('time (ms)', fontsize=8, labelpad=1)
    amps = sorted({float(c.scenario.amplitude_um) for c in curves})
    fig.suptitle(title or ', '.join(f'{a:g} um' for a in amps) + ' step')
    fig.tight_layout()
    return fig


def _autoscale_window(ax, window: tuple[float, float]) -> None:
    """Scale y to the data inside the zoom window (matplotlib scales to the whole line)."""
    lo, hi = np.inf, -np.inf
    for line in ax.get_lines():
        x, y = (np.asarray(v, dtype=float) for v in line.get_data())
        sel = (x >= window[0]) & (x <= window[1]) & np.isfinite(y)
        if sel.any():
            lo, hi = min(lo, y[sel].min()), max(hi, y[sel].max())
    if np.isfinite(lo) and np.isfinite(hi):
        pad = 0.06 * (hi - lo) if hi > lo else max(abs(hi), 1e-9) * 0.1
        ax.set_ylim(lo - pad, hi + pad)
