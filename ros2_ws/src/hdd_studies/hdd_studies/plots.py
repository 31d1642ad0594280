"""Figures of the Section 5 study (Figs. 3 and 4 analogues)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - backend first

from hdd_common.scenario import StepScenario  # noqa: E402


def plot_run(trace, scenario: StepScenario, path: str | Path, title: str | None = None) -> None:
    """Output and demand (top) and f_V against f_hat (bottom) of one run, as PNG.

    ``scenario`` needs ``disturbance``, ``nn`` and ``amplitude_um`` (a spin-stand scenario
    will do); ``title`` replaces the default '<amplitude> um step'.
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    t_ms = trace.t * 1e3
    ax1.plot(t_ms, trace.d, 'k--', lw=1, label='demand d')
    ax1.plot(t_ms, trace.y, lw=1.2, label=f'y ({scenario.disturbance}, nn={scenario.nn})')
    ax1.set_ylabel('position (um)')
    ax1.legend(loc='lower right', fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(t_ms, trace.f_true, lw=1, label='f_V (true)')
    if scenario.nn != 'off':
        ax2.plot(t_ms, trace.f_hat, '--', lw=1.2, label='f_hat (NN)')
    ax2.set_xlabel('time (ms)')
    ax2.set_ylabel('force (V)')
    ax2.legend(loc='lower right', fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(title if title is not None else f'{scenario.amplitude_um:g} um step')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_study(runs: dict, amplitude_um: float, path: str | Path, window_ms: float = 10.0) -> None:
    """Fig. 3/4 analogue for one step size.

    Parameters
    ----------
    runs : dict
        ``{'nominal': trace, 'uncompensated': trace, 'nn': trace}`` for this amplitude.
    amplitude_um : float
        Step height in um (for the title).
    path : path-like
        PNG to write.
    window_ms : float
        Time span shown, in ms.
    """
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    nn = runs['nn']
    t_ms = nn.t * 1e3
    sel = t_ms <= window_ms
    ax1.plot(t_ms[sel], nn.d[sel], 'k--', lw=1, label='demand')
    ax1.plot(t_ms[sel], nn.y[sel], '-', lw=1.4, label='NN-compensated')
    ax1.plot(t_ms[sel], runs['uncompensated'].y[sel], ':', lw=1.6, label='not NN-compensated')
    ax1.plot(t_ms[sel], runs['nominal'].y[sel], '-.', lw=1.2, label='nominal (f_V = 0)')
    ax1.set_ylabel('output y (um)')
    ax1.legend(loc='lower right', fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(f'(a) {amplitude_um:g} um step, PID (13) with/without NN')
    ax2.plot(t_ms[sel], nn.f_true[sel], '-', lw=1, color='0.6', label='f_V (true)')
    ax2.plot(t_ms[sel], nn.f_hat[sel], '--', lw=1.4, color='k', label='f_hat (estimate)')
    ax2.set_xlabel('time (ms)')
    ax2.set_ylabel('disturbance (V)')
    ax2.legend(loc='lower right', fontsize=8)
    ax2.grid(alpha=0.3)
    ax2.set_title('(b) f_V and its NN estimate')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
