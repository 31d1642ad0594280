"""Markdown report and figures of the spin-stand study (Tables 3, 4 and Figs. 7-15 analogues)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - backend first
import numpy as np  # noqa: E402

from hdd_studies.spinstand.config import PAPER  # noqa: E402
from hdd_studies.spinstand.loops import LOOPS  # noqa: E402

__all__ = ['FIGURE_NAMES', 'json_summary', 'write_figures', 'write_report']

#: Fig. 11-15 analogues of the Section 6 loop, by configuration.
FIGURE_NAMES = {
    'linear': 'fig11_linear', 'table2-node5': 'fig12_node5',
    'table2-nodes235': 'fig13_nodes235', 'table2-nodes145': 'fig14_nodes145',
    'table2-all9': 'fig15_all9',
}


def _fmt(x, nd: int = 1) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return 'n/a' if x is None or math.isnan(x) else ('inf' if x > 0 else '-inf')
    return f'{x:.{nd}f}'


def _clean(x):
    """JSON-safe copy: non-finite floats -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


JSON_LOOP_KEYS = ('crossover_hz', 'phase_margin_deg', 'gain_margin_db')
JSON_CONFIG_KEYS = ('er_peak_db', 'er_bandwidth_hz', 'er_10hz_db', 'psd_30hz_db',
                    'pes_3sigma_um', 'adaptation_time_ms')


def _json_loop(lp: dict) -> dict:
    cfgs = {}
    for c, row in lp['configs'].items():
        cfgs[c] = {**{k: row[k] for k in JSON_CONFIG_KEYS},
                   **{k: v for k, v in row.items() if k not in JSON_CONFIG_KEYS}}
    return {**{k: lp[k] for k in JSON_LOOP_KEYS},
            **{k: v for k, v in lp.items() if k not in (*JSON_LOOP_KEYS, 'configs')},
            'configs': cfgs}


def json_summary(summary: dict) -> dict:
    """The --json document: acceptance keys first, then everything else per loop/config;
    ``readings``: the Section 6 loop under every reading (the default first)."""
    readings = {r: _json_loop(lp) for r, lp in summary.get('readings', {}).items()}
    loops = {}
    for name, lp in summary['loops'].items():
        cfgs = {}
        for c, row in lp['configs'].items():
            cfgs[c] = {**{k: row[k] for k in JSON_CONFIG_KEYS},
                       **{k: v for k, v in row.items() if k not in JSON_CONFIG_KEYS}}
        loops[name] = {**{k: lp[k] for k in JSON_LOOP_KEYS},
                       **{k: v for k, v in lp.items() if k not in (*JSON_LOOP_KEYS,
                                                                    'configs')},
                       'configs': cfgs}
    return _clean({'loops': loops, 'readings': readings, 'runtime_s': summary['runtime_s'],
                   'runtime_per_loop_s': summary['runtime_per_loop_s'],
                   'sensitivity': summary.get('sensitivity'), 'config': summary['config']})


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------

def _er_axes(ax, cv, c, label, analytic=True):
    ax.semilogx(cv['f_er'][c], cv['er_db'][c], 'o-', ms=2.5, lw=1, label=label)
    if analytic:
        ax.semilogx(cv['f_analytic'], cv['s_analytic_db'], 'k--', lw=0.7,
                    label='|1/(1+L)|, linear plant')
    ax.axhline(-3.0, color='grey', lw=0.5, ls=':')
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('error rejection (dB)')
    ax.grid(alpha=0.3, which='both')


def _fft_axes(ax, cv, c, label):
    f, a = cv['f_spec'], cv['amp'][c]
    ax.semilogx(f[1:], 20.0 * np.log10(a[1:]), lw=0.8, label=label)
    for fp in (30.0, 830.0, 1850.0):
        if fp < f[-1]:
            ax.axvline(fp, color='grey', lw=0.5, ls=':')
    ax.set_xlabel('frequency (Hz)')
    ax.set_ylabel('|FFT| of position error (dB re 1 um)')
    ax.grid(alpha=0.3, which='both')


def write_figures(curves: dict, summary: dict, out: Path) -> list[str]:
    """Write every PNG into ``out``; returns the file names."""
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for loop, cv in curves.items():
        if loop not in LOOPS:  # 'readings': the per-reading curves, drawn below
            continue
        spec = LOOPS[loop]
        pre = '' if loop == 'section6' else 's5_'
        lp = summary['loops'][loop]
        # Open loop (Fig. 7 analogue).
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
        f, lg = cv['loop_f'], cv['loop_l']
        a1.semilogx(f, 20 * np.log10(np.abs(lg)), lw=1)
        a1.axhline(0, color='k', lw=0.5)
        a1.axvline(lp['crossover_hz'], color='r', lw=0.6, ls='--',
                   label=f"crossover {lp['crossover_hz']:.0f} Hz")
        a1.set_ylabel('|L| (dB)')
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3, which='both')
        a2.semilogx(f, np.degrees(np.angle(lg)), lw=1)
        a2.axhline(-180, color='k', lw=0.5)
        a2.axhline(180, color='k', lw=0.5)
        a2.set_ylabel('arg L (deg)')
        a2.set_xlabel('frequency (Hz)')
        a2.grid(alpha=0.3, which='both')
        fig.suptitle(f"{loop}: open loop L = P C (linear plant): PM "
                     f"{lp['phase_margin_deg']:.1f} deg, GM {lp['gain_margin_db']:.2f} dB")
        fig.tight_layout()
        name = f'{pre}open_loop.png'
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
        # Per configuration: (a) |FFT|, (b) error rejection (Figs. 11-15 analogues).
        for c, label in zip(spec.configs, spec.labels, strict=True):
            fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 7))
            _fft_axes(a1, cv, c, label)
            a1.set_title(f'(a) |FFT| of the position error, d = 0: {label}', fontsize=9)
            _er_axes(a2, cv, c, f'{label}, 200 nm sine')
            a2.set_title('(b) error rejection (first harmonic of e = y - d)', fontsize=9)
            a2.legend(fontsize=7)
            fig.tight_layout()
            name = f"{pre}{FIGURE_NAMES.get(c, 'fig_' + c)}.png"
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
            names.append(name)
        # Overlays.
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 7))
        for c, label in zip(spec.configs, spec.labels, strict=True):
            _fft_axes(a1, cv, c, label)
            _er_axes(a2, cv, c, label, analytic=False)
        a1.legend(fontsize=7)
        a2.legend(fontsize=7)
        a1.set_title(f'{loop}: |FFT| of the position error (d = 0), all configurations',
                     fontsize=9)
        a2.set_title('error rejection, all configurations', fontsize=9)
        fig.tight_layout()
        name = f'{pre}overlay.png'
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
        # Steps (Figs. 8-10 analogues).
        n = len(spec.configs)
        fig, axes = plt.subplots(n, 1, figsize=(7, 2.0 * n), sharex=True)
        t_ms = cv['t_step_s'] * 1e3
        for ax, c, label in zip(axes, spec.configs, spec.labels, strict=True):
            av = cv['steps'][c]
            ax.fill_between(t_ms, av['lo'], av['hi'], color='0.8', label='envelope')
            ax.plot(t_ms, av['mean'], 'k', lw=1, label='average')
            ax.axhline(summary['config']['step_amplitude_um'], color='r', lw=0.5, ls='--')
            ax.set_ylabel('y (um)')
            ax.set_title(label, fontsize=8)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7, loc='lower right')
        axes[-1].set_xlim(-2.0, t_ms[-1])
        axes[-1].set_xlabel('time after the step (ms)')
        fig.suptitle(f"{loop}: {summary['config']['step_runs']} step responses per "
                     'configuration', fontsize=9)
        fig.tight_layout()
        name = f'{pre}steps.png'
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    if curves.get('readings'):
        names.append(_readings_figure(curves['readings'], summary, out))
    return names


def _readings_figure(rc: dict, summary: dict, out: Path) -> str:
    """readings.png: the low-frequency error rejection, the analyser's spectrum at 8 Hz
    lines and the mean weights after the step of nodes (2,3,5), under every reading."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7, 9.5))
    colours = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for k, (r, cv) in enumerate(rc.items()):
        col = colours[k % len(colours)]
        for c, ls in (('linear', ':'), ('table2-nodes235', '--'), ('table2-all9', '-')):
            f, d = cv['f_er'][c], cv['er_db'][c]
            sel = f <= 300.0
            a1.semilogx(f[sel], d[sel], ls, color=col, lw=1,
                        label=f'{r}: {c.removeprefix("table2-")}')
        key = next(iter(cv.get('dsa', {})), None)
        if key is not None:
            for c, ls in (('linear', ':'), ('table2-all9', '-')):
                f, a = cv['dsa'][key][c]
                sel = (f > 0.0) & (f <= 200.0)
                a2.plot(f[sel], 20.0 * np.log10(a[sel]), ls, color=col, lw=1,
                        drawstyle='steps-mid', label=f'{r}: {c.removeprefix("table2-")}')
            a2.set_title(f'(b) analyser spectrum of the error, d = 0, {key} '
                         '(linear dotted, nine nodes solid)', fontsize=9)
        w = cv.get('weights', {}).get('table2-nodes235')
        if w is not None:
            t_ms = cv['t_step_s'] * 1e3
            a3.plot(t_ms, np.linalg.norm(w, axis=1) * 1e3, color=col, lw=1, label=r)
    a1.set_title('(a) error rejection, 200 nm sine (linear dotted, nodes 2,3,5 dashed, '
                 'nine nodes solid)', fontsize=9)
    a1.set_xlabel('frequency (Hz)')
    a1.set_ylabel('error rejection (dB)')
    a1.grid(alpha=0.3, which='both')
    a1.legend(fontsize=6, ncol=2)
    a2.axvline(30.0, color='grey', lw=0.5, ls=':')
    a2.set_xlabel('frequency (Hz)')
    a2.set_ylabel('|X| (dB re 1 um)')
    a2.grid(alpha=0.3)
    a2.legend(fontsize=6, ncol=2)
    a3.axvline(0.0, color='grey', lw=0.5, ls=':')
    a3.set_xlabel('time after the step (ms)')
    a3.set_ylabel('||mean w|| (mV)')
    a3.set_title(f"(c) mean weights of nodes (2,3,5) around the "
                 f"{summary['config']['step_amplitude_um']:g} um step", fontsize=9)
    a3.grid(alpha=0.3)
    a3.legend(fontsize=7)
    fig.suptitle('section6 under every reading of Table 1 and of the controller input',
                 fontsize=10)
    fig.tight_layout()
    name = 'readings.png'
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------

def write_report(summary: dict, out: Path, figures: list[str], how: str = '') -> Path:
    """Write ``out/report.md`` (tables with the paper's numbers beside ours)."""
    cfg = summary['config']
    lines = ['# Section 6 on a simulated spin stand: error rejection, PES spectra, steps', '']
    lines += [
        'Generated by `scripts/spinstand.py`; model and choices in `docs/spinstand.md`. '
        f"Runtime {summary['runtime_s']:.1f} s "
        f"({', '.join(f'{k} {v:.1f} s' for k, v in summary['runtime_per_loop_s'].items())}"
        + ('; the two loops in parallel processes' if cfg.get('processes', 1) > 1
           and len(summary['loops']) > 1 else '') + ').'
        + (f' {how}' if how else ''), '',
        f"Settings: sweep {cfg['n_freqs']} log points {cfg['f_min_hz']:g} Hz to "
        f"{cfg['f_max_hz']:g} Hz (10 kHz loop: up to 4 kHz) plus refinement around the maxima, "
        f"{cfg['amplitude_um'] * 1e3:g} nm sine, {cfg['settle_s'] * 1e3:g} ms transient "
        f"dropped, whole periods (>= {cfg['min_periods']} at {cfg['f_min_hz']:g} Hz), "
        f"{cfg['sweep_seeds']} realisation(s) per point; spectra from "
        f"{cfg['spectrum_seeds']} realisations, {cfg['spectrum_resolution_hz']:g} Hz "
        f"resolution (Hann, 50 % overlap); {cfg['step_runs']} step responses of "
        f"{cfg['step_amplitude_um']:g} um per configuration after "
        f"{cfg['step_pre_s'] * 1e3:g} ms of track following; base seed {cfg['seed']}.", '']
    if summary.get('readings'):
        lines += _readings(summary['readings'])
    s6 = summary['loops'].get('section6')
    if s6 is not None:
        lines += [f"## Details under the default reading ({s6.get('reading')})", '']
        lines += _section6(s6)
    if summary.get('sensitivity'):
        lines += _sensitivity(summary['sensitivity'])
    s5 = summary['loops'].get('section5')
    if s5 is not None:
        lines += _section5(s5)
    lines += ['## Figures', '']
    for name in figures:
        lines.append(f'![{name}]({name})')
        lines.append('')
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path


#: What each reading explains and what not, from the study's own numbers (issue 10, run of
#: 2026-12-15, LDV measurement, track bias and drift on); :func:`_reading_numbers` appends
#: the figures of the run the report is made from.
READING_NOTES = {
    'literal': (
        'The printed numbers in um (4.85, 8.80 um), the default by the rule of docs/nn.md (it '
        'neither diverges nor contradicts a printed number). Over the +-1 um the error '
        'spans (a few nm when following, 1 um after a step) the Gaussians are almost flat, '
        'so a set acts as one bias node of gain sum Gamma_ii (200, 320, 270, 580 x Ts): '
        'the 10 Hz improvement grows in that order '
        '(node 5 < (1,4,5) < (2,3,5) < all nine), which is the paper\'s "reduced for '
        'increasing number l", and the node sets differ only through their total gain. '
        'It does not reach the paper\'s size: no set gets 15 dB at 10 Hz, the 30 Hz line '
        'improves by a few dB at 8 Hz lines (20 dB in the paper), and the weights settle '
        'slower than the paper\'s 1-3 ms (measured below). The resonant peak '
        'moves by hundredths of a dB at '
        '200 nm (the paper: -1.1 to +1.6 dB); at 500 nm the larger sets lower it by some '
        'tenths of a dB (describing-function test).'),
    'reciprocal': (
        'sqrt(17)/20, sqrt(5.17)/20 um (0.206, 0.114 um), the reading before issue 10. The '
        'off-centre nodes are not excited by errors of a few nm, so every set acts as node 5 '
        'alone: the same improvement and the same adaptation time for all four sets. It '
        'explains neither the paper\'s differences between node sets nor their ordering.'),
    'product': (
        '"5.17" read as 5 x 17 (4.85, 2.17 um; Section 5\'s ratio sig_dy / sig_y = '
        '1/sqrt(5)). The sample-to-sample increments are far below 2.17 um too, so it gives '
        'the literal reading\'s numbers: it fits the typography, it explains nothing more.'),
    'ldv': (
        'Positions in the LDV\'s volts at 2 um/V (controller gain per um halved and plant '
        'gain doubled, so the linear loop is unchanged; widths 9.70, 17.6 um; Gamma per um '
        'halved). Halving Gamma per um against a doubled plant gain leaves the add-on\'s '
        'torque per um of error as it was, and doubling widths that are already flat changes '
        'nothing: the numbers are the literal reading\'s within half a dB (the readings after '
        'the default average 8 spectrum realisations, not 16). The unit of the controller '
        'input does not explain the gap to the paper.'),
    'ldv-reciprocal': (
        'The reciprocal widths in LDV volts (0.412, 0.227 um): still far narrower than the '
        'centre spread, so close to the reciprocal reading.'),
}


def _reading_numbers(lp: dict) -> str:
    """One sentence of the measured figures of one reading."""
    rows = lp['configs']
    nn = [c for c in rows if c != 'linear']
    key = next(iter(rows['linear']['dsa_30hz']), None)

    def short(c):  # '3 nodes (2,3,5)' -> '(2,3,5)'
        return '(' + rows[c]['label'].split('(')[-1]

    er = ', '.join(f"{short(c)} {_fmt(rows[c]['er_improvement_10hz_db'])}" for c in nn)
    lin30 = rows['linear']['dsa_30hz'][key]['db'] if key else None
    fft = ', '.join(_fmt(lin30 - rows[c]['dsa_30hz'][key]['db']) for c in nn) if key else 'n/a'
    ad = [rows[c]['adaptation_time_ms'] for c in nn]
    ad = [a for a in ad if math.isfinite(a)]
    pk = max(abs(rows[c]['er_peak_change_db']) for c in nn)
    return (f"Measured: ER improvement at 10 Hz {er} dB; 30 Hz line ({key}) "
            f"{fft} dB; ER peak within {pk:.2f} dB of the linear loop's; adaptation after "
            f"the step {_fmt(min(ad)) if ad else 'n/a'}-{_fmt(max(ad)) if ad else 'n/a'} ms.")


def _readings(readings: dict) -> list[str]:
    """Tables 3 and 4 under every reading, side by side with the paper's numbers."""
    t3, t4 = PAPER['table3'], PAPER['table4']
    names = list(readings)
    out = ['## Section 6 under each reading of the paper (default first)', '',
           'Readings of Table 1\'s widths and of the controller input (hdd_nn.rbf.READINGS, '
           'docs/nn.md). Default: **' + names[0] + '**, picked by the rule "the literal text '
           'unless it demonstrably fails (diverges, or contradicts another printed fact)", '
           'not by closeness to the paper\'s results.', '',
           '### Table 3 under each reading: ER peak (dB) / bandwidth -3 dB (Hz) / FFT 830 Hz / '
           'FFT 1850 Hz (dB)', '',
           '| configuration | paper | ' + ' | '.join(names) + ' |',
           '|---|---|' + '---|' * len(names)]
    first = readings[names[0]]['configs']
    for c in first:
        p = t3.get(c)
        cells = []
        for r in names:
            row = readings[r]['configs'][c]
            cells.append(f"{_fmt(row['er_peak_db'])} / {_fmt(row['er_bandwidth_hz'], 0)} / "
                         f"{_fmt(row['fft_830hz_db'])} / {_fmt(row['fft_1850hz_db'])}")
        out.append(f"| {first[c]['label']} | {p[0]:g} / {p[1]:g} / {p[2]:g} / {p[3]:g} | "
                   + ' | '.join(cells) + ' |')
    out += ['', '### Table 4 under each reading: improvement over the linear loop, ER at '
            '10 Hz / FFT at 30 Hz (dB)', '',
            '| observed improvement | paper | ' + ' | '.join(names) + ' |',
            '|---|---|' + '---|' * len(names)]
    cells235, cellsmax = [], []
    for r in names:
        rows = readings[r]['configs']
        r235 = rows['table2-nodes235']
        cells235.append(f"{_fmt(r235['er_improvement_10hz_db'])} / "
                        f"{_fmt(r235['fft_improvement_30hz_db'])}")
        cellsmax.append(f"{_fmt(max(x['er_improvement_10hz_db'] for x in rows.values()))} / "
                        f"{_fmt(max(x['fft_improvement_30hz_db'] for x in rows.values()))}")
    out += [f"| with active nodes (2,3,5) | {t4['nodes235'][0]:g} / {t4['nodes235'][1]:g} | "
            + ' | '.join(cells235) + ' |',
            f"| maximal | {t4['maximal'][0]:g} / {t4['maximal'][1]:g} | "
            + ' | '.join(cellsmax) + ' |', '',
            '### Adaptation time (ms): weights after the step / weights from rest / error '
            'after the step (paper: "within 1-3 ms", "2-3 ms without prior initialization")', '',
            '| configuration | ' + ' | '.join(names) + ' |', '|---|' + '---|' * len(names)]
    for c in first:
        if c == 'linear':
            continue
        cells = []
        for r in names:
            row = readings[r]['configs'][c]
            cells.append(f"{_fmt(row['adaptation_time_ms'])} / "
                         f"{_fmt(row['adaptation_time_from_rest_ms'])} / "
                         f"{_fmt(row['adaptation_time_error_ms'])}")
        out.append(f"| {first[c]['label']} | " + ' | '.join(cells) + ' |')
    lp0 = readings[names[0]]
    dff = lp0.get('df_frequencies_hz', [])
    out += ['', '### Describing-function test (default reading): error rejection (dB) '
            'against excitation amplitude', '',
            '| configuration | ' + ' | '.join(
                f'{f:.0f} Hz, {a}' for f in dff for a in first['linear']['df_er_db'][
                    f'{f:.1f}Hz']) + ' |',
            '|---|' + '---|' * (len(dff) * len(first['linear']['df_er_db'][f'{dff[0]:.1f}Hz'])
                                if dff else 0)]
    for row in first.values():
        vals = [v for f in dff for v in row['df_er_db'][f'{f:.1f}Hz'].values()]
        out.append(f"| {row['label']} | " + ' | '.join(_fmt(v, 2) for v in vals) + ' |')
    keys = list(first['linear']['dsa_30hz'])
    out += ['', '### "FFT at 30 Hz" at several analyser settings (default reading): '
            'improvement over the linear loop (dB), line read', '',
            '| configuration | ' + ' | '.join(
                f"{k} ({first['linear']['dsa_30hz'][k]['resolution_hz']:g} Hz lines, line at "
                f"{first['linear']['dsa_30hz'][k]['line_hz']:.1f} Hz)" for k in keys) + ' |',
            '|---|' + '---|' * len(keys)]
    for row in first.values():
        cells = [_fmt(first['linear']['dsa_30hz'][k]['db'] - row['dsa_30hz'][k]['db'])
                 + f" ({_fmt(row['dsa_30hz'][k]['db'])})" for k in keys]
        out.append(f"| {row['label']} | " + ' | '.join(cells) + ' |')
    out += ['', '### What each reading explains and what not', '']
    for r in names:
        out += [f'* **{r}**: ' + READING_NOTES.get(r, '') + ' ' + _reading_numbers(readings[r]),
                '']
    return out


def _section6(lp: dict) -> list[str]:
    pm = PAPER['margins']
    rows = lp['configs']
    t3 = PAPER['table3']
    out = ['## Section 6 loop (spin-stand plant, 10th-order controller, 33 kHz)', '',
           '### Linear loop (frequency response of the linear plant, friction and bias off)', '',
           '| | crossover (Hz) | phase margin (deg) | gain margin (dB) | min. gain margin (dB) '
           '| ER peak, analytic (dB) |',
           '|---|---|---|---|---|---|',
           f"| this model | {lp['crossover_hz']:.1f} | {lp['phase_margin_deg']:.2f} | "
           f"{lp['gain_margin_db']:.2f} (at {lp['phase_crossover_hz']:.0f} Hz) | "
           f"{lp['min_gain_margin_db']:.2f} | {lp['analytic_er_peak_db']:.2f} "
           f"(at {lp['analytic_er_peak_hz']:.0f} Hz) |",
           f"| paper | {pm['crossover_hz']:g} | {pm['phase_margin_deg']:g} | "
           f"{pm['gain_margin_db']:g} | - | {t3['linear'][0]:g} (measured, frequency not "
           'given) |', '',
           f"Closed-loop poles: largest modulus {lp['closed_loop_max_pole']:.5f} (stable). "
           'Crossover, phase margin, gain margin and the ER peak are calibration targets of '
           'the plant (docs/spinstand.md); everything below is a result.', '',
           '### Table 3 analogue: high-frequency characteristics (ours / paper)', '',
           '| nodes | active | ER peak (dB) | at (Hz) | ER hump < 4 kHz (dB) | bandwidth -3 dB '
           '(Hz) | FFT 830 Hz (dB) | FFT 1850 Hz (dB) |',
           '|---|---|---|---|---|---|---|---|']
    nodes = {'linear': ('0', 'NA'), 'table2-node5': ('1', '5'),
             'table2-nodes235': ('3', '2,3,5'), 'table2-nodes145': ('3', '1,4,5'),
             'table2-all9': ('9', '1,...,9')}
    for c, r in rows.items():
        p = t3.get(c)
        n, act = nodes.get(c, ('?', c))
        out.append(
            f"| {n} | {act} | {_fmt(r['er_peak_db'])} / {p[0]:g} | {r['er_peak_hz']:.0f} | "
            f"{_fmt(r['er_peak_below_4khz_db'])} | {_fmt(r['er_bandwidth_hz'])} / {p[1]:g} | "
            f"{_fmt(r['fft_830hz_db'])} / {p[2]:g} | {_fmt(r['fft_1850hz_db'])} / {p[3]:g} |")
    t4 = PAPER['table4']
    best_er = max(r['er_improvement_10hz_db'] for r in rows.values())
    best_fft = max(r['fft_improvement_30hz_db'] for r in rows.values())
    r235 = rows.get('table2-nodes235', {})
    out += ['', 'Change of the error-rejection peak against the linear loop (dB): '
            + ', '.join(f"{c} {r['er_peak_change_db']:+.2f}" for c, r in rows.items()
                        if c != 'linear') + '; paper: '
            + ', '.join(f'{c} {t3[c][0] - t3["linear"][0]:+.1f}' for c in rows
                        if c != 'linear') + '.', '',
            '### Table 4 analogue: low-frequency improvement (ours / paper)', '',
            '| observed improvement | error rejection at 10 Hz (dB) | FFT at 30 Hz (dB) |',
            '|---|---|---|',
            f"| with active nodes (2,3,5) | {_fmt(r235.get('er_improvement_10hz_db'))} / "
            f"{t4['nodes235'][0]:g} | {_fmt(r235.get('fft_improvement_30hz_db'))} / "
            f"{t4['nodes235'][1]:g} |",
            f"| maximal | {_fmt(best_er)} / {t4['maximal'][0]:g} | {_fmt(best_fft)} / "
            f"{t4['maximal'][1]:g} |", '']
    out += _lowfreq_table(rows)
    out += _step_table(rows)
    nn_rows = [r for c, r in rows.items() if c != 'linear']
    er10 = [r['er_improvement_10hz_db'] for r in nn_rows]
    f30 = [r['fft_improvement_30hz_db'] for r in nn_rows]
    dsa0 = (f" ({lp['dsa_settings'][0][0]:g} Hz / {lp['dsa_settings'][0][1]} lines)"
            if lp.get('dsa_settings') else '')
    out += ['### Reading the comparison', '',
            '* The absolute spectrum levels are not comparable with the paper: its DSA settings '
            '(window, line width, averaging, units behind the 2 um/V scaling) are not given, '
            'and the disturbance amplitudes here are the NSS benchmark\'s, not measured on the '
            'A*Star spin stand. Differences between configurations are comparable.',
            '* The add-on acts like a leaky integrator of gain about sum_i Gamma_ii s_i / Ts '
            'next to the controller\'s DC gain C(1) = 1.94 V/um: it lowers the error by '
            f"{_fmt(min(er10))}-{_fmt(max(er10))} dB at 10 Hz and {_fmt(min(f30))}-"
            f"{_fmt(max(f30))} dB on the 30 Hz line{dsa0}, and moves the resonant peak by at most "
            f"{max(abs(r['er_peak_change_db']) for r in nn_rows):.2f} dB. Whether the "
            'paper\'s 15-20 dB is reached is reported above, not tuned for.', '']
    return out


def _lowfreq_table(rows: dict) -> list[str]:
    out = ['### Low frequencies and noise', '',
           '| configuration | ER 10 Hz (dB) | FFT 30 Hz (dB re um) | PSD 30 Hz (dB re um^2/Hz) '
           '| PSD 830 Hz | PSD 1850 Hz | PES 3 sigma (nm) |',
           '|---|---|---|---|---|---|---|']
    for r in rows.values():
        out.append(f"| {r['label']} | {_fmt(r['er_10hz_db'])} | {_fmt(r['fft_30hz_db'])} | "
                   f"{_fmt(r['psd_30hz_db'])} | {_fmt(r.get('psd_830hz_db'))} | "
                   f"{_fmt(r.get('psd_1850hz_db'))} | {r['pes_3sigma_um'] * 1e3:.2f} |")
    return out + ['']


def _step_table(rows: dict) -> list[str]:
    out = ['### Averaged step responses (Figs. 8-10 analogues)', '',
           '| configuration | steady-state error of the average (nm) | overshoot | settling '
           '2 % (ms) | mean envelope width (nm) |', '|---|---|---|---|---|']
    for r in rows.values():
        st = r['step_settling_time_s']
        out.append(f"| {r['label']} | {r['step_steady_state_error_um'] * 1e3:.1f} | "
                   f"{r['step_overshoot']:.3f} | "
                   f"{'not within the record' if not math.isfinite(st) else f'{st * 1e3:.2f}'}"
                   f" | {r['step_envelope_width_um'] * 1e3:.1f} |")
    return out + ['']


def _sensitivity(sens: dict) -> list[str]:
    cfgs = list(next(iter(sens.values()))['configs'])[1:]
    out = ['### What the low-frequency improvement hangs on (Section 6, sensitivity)', '',
           'Improvement over the linear loop, error rejection at 10 Hz / FFT at 30 Hz (dB), '
           'under readings of the paper other than the documented one. Not used in the tables '
           'above; the paper: 15 / 20 (nodes 2,3,5), maximal 20 / 20.', '',
           '| reading | linear ER 10 Hz (dB) | ' + ' | '.join(cfgs) + ' |',
           '|---|---|' + '---|' * len(cfgs)]
    for v in sens.values():
        rows = v['configs']
        cells = [f"{rows[c]['er_improvement_10hz_db']:.1f} / "
                 f"{rows[c]['fft_improvement_30hz_db']:.1f}" for c in cfgs]
        out.append(f"| {v['label']} | {rows['linear']['er_10hz_db']:.1f} | "
                   + ' | '.join(cells) + ' |')
    return out + ['']


def _section5(lp: dict) -> list[str]:
    rows = lp['configs']
    out = ['## Section 5 loop (Peng plant, PID (13), 10 kHz)', '',
           f"Linear loop: crossover {lp['crossover_hz']:.1f} Hz, phase margin "
           f"{lp['phase_margin_deg']:.2f} deg, gain margin {lp['gain_margin_db']:.2f} dB "
           f"(at {lp['phase_crossover_hz']:.0f} Hz), analytic ER peak "
           f"{lp['analytic_er_peak_db']:.2f} dB at {lp['analytic_er_peak_hz']:.0f} Hz. The "
           'paper measures nothing on this loop; the disk disturbances are applied around the '
           'Peng plant (docs/spinstand.md).', '',
           '| configuration | ER peak (dB) | at (Hz) | change (dB) | bandwidth (Hz) | '
           'ER 10 Hz (dB) | improvement 10 Hz (dB) | FFT 30 Hz (dB) | improvement 30 Hz (dB) |',
           '|---|---|---|---|---|---|---|---|---|']
    for r in rows.values():
        out.append(f"| {r['label']} | {_fmt(r['er_peak_db'])} | {r['er_peak_hz']:.0f} | "
                   f"{r['er_peak_change_db']:+.2f} | {_fmt(r['er_bandwidth_hz'])} | "
                   f"{_fmt(r['er_10hz_db'])} | {_fmt(r['er_improvement_10hz_db'])} | "
                   f"{_fmt(r['fft_30hz_db'])} | {_fmt(r['fft_improvement_30hz_db'])} |")
    out.append('')
    out += _lowfreq_table(rows)
    out += _step_table(rows)
    return out
