"""JSON, Markdown tables and figures of the baseline comparison (docs/baselines.md)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 - backend first
import numpy as np  # noqa: E402

from hdd_nn.rbf import DEFAULT_READING  # noqa: E402
from hdd_studies.baselines.entries import row_key  # noqa: E402
from hdd_studies.spinstand.report import _clean, _fmt  # noqa: E402

__all__ = ['json_summary', 'write_figures', 'write_report']

_LOOP_TITLE = {'section5': 'Section 5 loop', 'section6': 'Section 6 loop'}

def json_summary(result: dict) -> dict:
    """``{'rows': [...], 'gain_needed': [...]}``, JSON-safe (non-finite numbers -> null)."""
    return {'rows': _clean(result['rows']), 'gain_needed': _clean(result['gain_needed'])}


def _default_rows(rows: list[dict]) -> list[dict]:
    """Rows of the default reading (Section 6) or all rows (Section 5), linear 'um' loop."""
    return [r for r in rows if r['reading'] in (None, DEFAULT_READING)
            and r['unit_um_per_unit'] == 1.0]


_LS = {'linear': '-', 'rbf': '-', 'leaky-integrator': '--', 'dob-y': ':', 'dob-e': '-.'}


def _ls(r: dict) -> str:
    return _LS[r['compensator'] + (f'-{r["dob_observed"]}' if r['dob_observed'] else '')]


def _colours(rows: list[dict]) -> dict[str, str]:
    """One colour per family: an RBF set and its matched integrator share it (solid /
    dashed), so do the add-ons at one needed gain; the linear loop is black."""
    fam: dict[str, str] = {}
    out = {}
    for r in rows:
        if r['compensator'] == 'linear':
            out[r['config']] = 'k'
            continue
        key = r['matched_to'] or (r['role'] if 'dB at' in r['role'] else r['config'])
        fam.setdefault(key, f'C{len(fam) % 10}')
        out[r['config']] = fam[key]
    return out


def _save(fig, out: Path, name: str) -> str:
    """Lay out, write ``out/name`` (PNG, the legends outside included) and close."""
    fig.tight_layout()
    fig.savefig(out / name, dpi=120, bbox_inches='tight')
    plt.close(fig)
    return name


def _legend(ax) -> None:
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)


def write_figures(result: dict, out: Path) -> list[str]:
    """The comparison's PNGs in ``out``; returns their file names."""
    loop = result['meta']['loop']
    if loop == 'section6':
        return [_er_figure(result, out), _prediction_figure(result, out)]
    return [_steps_figure(result, out), _prediction_figure(result, out)]


def _er_figure(result: dict, out: Path) -> str:
    """Error rejection over frequency: the Table 2 sets beside their matched integrators, and
    the add-ons at the gains of the paper's figures."""
    rows, cv = result['rows'], result['curves']
    fig, axes = plt.subplots(2, 1, figsize=(10.5, 8.0), sharex=True)
    panels = (
        [r for r in _default_rows(rows) if r['role'] in ('linear loop', 'paper configuration')
         or r['role'].startswith('matched to')],
        [r for r in _default_rows(rows) if r['role'] == 'linear loop' or 'dB at' in r['role']
         or r['compensator'] == 'dob'],
    )
    titles = (f'(a) Table 2 sets ({DEFAULT_READING} reading, solid) and the integrators of '
              'the same gain (dashed)', '(b) add-ons at the gains of the paper\'s 15 / 20 dB at '
              '10 Hz and at the gain of (2,3,5): RBF solid, integrator dashed, DOB observing y '
              'dotted, e dash-dotted')
    for ax, sel, title in zip(axes, panels, titles, strict=True):
        colour = _colours(sel)
        for r in sel:
            color, ls = colour[r['config']], _ls(r)
            f, db = cv['f_er'][row_key(r)], cv['er_db'][row_key(r)]
            g = '' if r['gain_ts'] is None else f', g = {r["gain_ts"]:.0f} Ts'
            ax.semilogx(f, db, color=color, ls=ls, lw=1.2 if r['compensator'] != 'linear'
                        else 1.8, label=f'{r["config"]} ({r["compensator"]}{g})')
        ax.axhline(-3.0, color='0.6', lw=0.7)
        ax.set_ylabel('error rejection |E|/A (dB)')
        ax.set_title(title, fontsize=9, loc='left')
        ax.grid(True, which='both', lw=0.3)
        _legend(ax)
    axes[-1].set_xlabel('frequency (Hz)')
    fig.suptitle('Section 6 loop: describing-function error rejection, 200 nm sine '
                 '(-3 dB line grey)', fontsize=10)
    return _save(fig, out, 'baselines_er_section6.png')


def _prediction_figure(result: dict, out: Path) -> str:
    """Measured against linearised improvement at 10 and 30 Hz, every row."""
    loop = result['meta']['loop']
    rows = [r for r in result['rows'] if r['compensator'] != 'linear' and r['linearised']]
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4.2))
    markers = {'rbf': 'o', 'leaky-integrator': 's', 'dob': '^'}
    for ax, hz in zip(axes, (10, 30), strict=True):
        top = 0.0
        for kind, mk in markers.items():
            sel = [r for r in rows if r['compensator'] == kind]
            x = [r[f'er_{hz}hz_improvement_pred_db'] for r in sel]
            y = [r[f'er_{hz}hz_improvement_db'] for r in sel]
            if sel:
                ax.plot(x, y, mk, ms=5, mfc='none', label=kind)
                top = max(top, *x, *y)
        ax.plot([0, top * 1.05], [0, top * 1.05], color='0.5', lw=0.8, label='measured = '
                'linearised')
        ax.set_xlabel(f'linearised improvement at {hz} Hz (dB)')
        ax.set_ylabel(f'measured improvement at {hz} Hz (dB)')
        ax.set_title(f'{hz} Hz', fontsize=9, loc='left')
        ax.grid(True, lw=0.3)
    _legend(axes[-1])
    fig.suptitle(f'{_LOOP_TITLE[loop]}: improvement of the error rejection over the linear '
                 'loop, describing function against |1 + PC| / |1 + P(C + N)|', fontsize=10)
    return _save(fig, out, f'baselines_prediction_{loop}.png')


def _steps_figure(result: dict, out: Path) -> str:
    """Section 5 step responses (full f_V) of the linear loop, the RBF sets, the integrators
    of the same gain and the DOBs, normalised by the step height."""
    rows, steps = result['rows'], result['curves']['steps']
    amps = sorted({k[-1] for k in steps})
    first = {r['matched_to'] for r in rows if r['matched_to']}
    keep = {'paper-sim', 's5-all9'} & first
    show = [r for r in rows if r['compensator'] == 'linear'
            or (r['compensator'] == 'rbf' and r['config'] in keep)
            or r['matched_to'] in keep
            or (r['compensator'] == 'dob' and r['config'].endswith(f'-{max_bw(rows)}hz'))]
    colour = _colours(show)
    fig, axes = plt.subplots(len(amps), 1, figsize=(10.5, 2.8 * len(amps)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, a in zip(axes, amps, strict=True):
        for r in show:
            t, y = steps[(*row_key(r), a)]
            color, ls = colour[r['config']], _ls(r)
            ax.plot(1e3 * t, y / a, color=color, ls=ls, lw=1.1,
                    label=f'{r["config"]} ({r["compensator"]})')
        ax.axhspan(0.98, 1.02, color='0.85', lw=0)
        ax.set_xlim(-0.5, 10.0)
        ax.set_ylim(0.6, 1.7)
        ax.set_ylabel(f'y / A, A = {a:g} um')
        ax.grid(True, lw=0.3)
    _legend(axes[0])
    axes[-1].set_xlabel('time after the step (ms)')
    fig.suptitle('Section 5 loop: steps with the full f_V (grey: the 2 % settling band; '
                 'dashed: the integrator of the same gain; DOB observing y dotted, e '
                 'dash-dotted)', fontsize=10)
    return _save(fig, out, 'baselines_steps_section5.png')


def max_bw(rows: list[dict]) -> str:
    """The largest DOB bandwidth of the rows, as its name ends ('300')."""
    bws = [r['dob_bandwidth_hz'] for r in rows if r['compensator'] == 'dob']
    return f'{max(bws):g}' if bws else ''


def _g(x) -> str:
    return 'n/a' if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else f'{x:.0f}'


def write_report(result: dict, out: Path, figures: list[str], how: str = '') -> Path:
    """``out/baselines_<loop>.md``: every row and the needed gains as tables."""
    meta, rows = result['meta'], result['rows']
    loop = meta['loop']
    plant = (f'spin stand, pivot scaling {meta["pivot_scaling"]}' if loop == 'section6'
             else "Peng's plant")
    lines = [f'# Baselines against the RBF add-on: {_LOOP_TITLE[loop]}', '',
             f'Generated by `{how or "scripts/baselines.py"}`; runtime {meta["runtime_s"]:.1f} '
             f's; {plant} (bias spring {meta["spring_hz"]:.0f} Hz), sine '
             f'{1e3 * meta["amplitude_um"]:.0f} nm, seed {meta["seed"]}, Theorem 1 by its '
             f'{meta["theorem1_test"]} test. Gains in Ts (g / Ts, V/um); a DOB\'s stability '
             'limit is its largest stable bandwidth. Keys and reading: docs/baselines.md.', '']
    if loop == 'section6':
        lines += ['| config | kind | reading | gain (Ts) | ER 10 Hz impr. (dB) meas / lin | '
                  'ER 30 Hz impr. (dB) meas / lin | FFT 30 Hz impr. (dB) | '
                  'peak change (dB) meas / lin | bandwidth (Hz) meas / lin | '
                  'stability limit (Ts) | Theorem 1 |',
                  '|---|---|---|---|---|---|---|---|---|---|---|']
        for r in rows:
            lines.append(
                f'| {r["config"]} | {r["compensator"]} | {r["reading"] or "-"} | '
                f'{_g(r["gain_ts"])} | {_fmt(r["er_10hz_improvement_db"], 2)} / '
                f'{_fmt(r["er_10hz_improvement_pred_db"], 2)} | '
                f'{_fmt(r["er_30hz_improvement_db"], 2)} / '
                f'{_fmt(r["er_30hz_improvement_pred_db"], 2)} | '
                f'{_fmt(r["fft_30hz_improvement_db"], 2)} | '
                f'{_fmt(r["peak_change_db"], 2)} / {_fmt(r["peak_change_pred_db"], 2)} | '
                f'{_fmt(r["bandwidth_hz"], 0)} / {_fmt(r["bandwidth_pred_hz"], 0)} | '
                f'{_limit(r)} | {_cert(r)} |')
    else:
        lines += ['| config | kind | gain (Ts) | settling (ms) 0.1 / 0.5 / 1 um | overshoot '
                  '0.1 / 0.5 / 1 um | ER 10 Hz impr. (dB) meas / lin | ER 30 Hz impr. (dB) '
                  'meas / lin | FFT 30 Hz impr. (dB) | stability limit (Ts) | Theorem 1 |',
                  '|---|---|---|---|---|---|---|---|---|---|']
        for r in rows:
            st = ' / '.join(_fmt(s['settling_ms'], 2) for s in r['steps'])
            ov = ' / '.join(_fmt(s['overshoot'], 3) for s in r['steps'])
            lines.append(
                f'| {r["config"]} | {r["compensator"]} | {_g(r["gain_ts"])} | {st} | {ov} | '
                f'{_fmt(r["er_10hz_improvement_db"], 2)} / '
                f'{_fmt(r["er_10hz_improvement_pred_db"], 2)} | '
                f'{_fmt(r["er_30hz_improvement_db"], 2)} / '
                f'{_fmt(r["er_30hz_improvement_pred_db"], 2)} | '
                f'{_fmt(r["fft_30hz_improvement_db"], 2)} | '
                f'{_limit(r)} | {_cert(r)} |')
    lines += ['', '## Gain the paper\'s figures need (error rejection at 10 Hz)', '',
              '| target (dB) | gain, linearised (Ts) | gain, simulated (Ts) | stability limit '
              '(Ts) | measured at the linearised gain (dB) | Table 1 gains (Ts) |',
              '|---|---|---|---|---|---|']
    for g in result['gain_needed']:
        meas = ', '.join(f'{k} {_fmt(v, 2)}' for k, v in g['measured_improvement_db'].items())
        t1 = ', '.join(f'{k} {_g(v)}' for k, v in g['table1_gain_ts'].items())
        lines.append(f'| {g["target_db"]:g} | {_g(g["gain_ts_linearised"])} | '
                     f'{_g(g["gain_ts_simulated"])} | {_g(g["stability_limit_gain_ts"])} | '
                     f'{meas or "-"} | {t1} |')
    lines += [''] + [f'![{f}]({f})' for f in figures] + ['']
    path = out / f'baselines_{loop}.md'
    path.write_text('\n'.join(lines))
    return path


def _limit(r: dict) -> str:
    if r['compensator'] != 'dob':
        return _g(r['stability_limit_gain_ts'])
    fb = r['stability_limit_dob_bandwidth_hz']
    lim = 'Nyquist' if fb is not None and fb >= 0.49 / r['ts_s'] else f'{_g(fb)} Hz'
    g = r['stability_limit_gain_ts']
    return f'{_g(g)} ({lim})' if g is not None else lim


def _cert(r: dict) -> str:
    c = r.get('theorem1_certified')
    if c is None:
        return '-'
    return ('yes' if c else 'no') + f' ({_fmt(r["theorem1_gamma_over_max_certified"], 0)} x)'
