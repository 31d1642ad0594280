"""Figures of merit of one reading of the Section 6 study: error rejection (peak, bandwidth,
10 Hz), spectra and analyser lines, step averages and adaptation times, beside the linear
loop's analytic curves, from the runs gathered for it.

No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_common.metrics import step_metrics
from hdd_nn.rbf import DEFAULT_READING
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import (
    amplitude_spectrum,
    bandwidth_3db,
    dsa_spectrum,
    line_at,
    peak,
    settle_time,
    sigma3,
    step_average,
    value_at,
    welch_psd,
)
from hdd_studies.spinstand.readings import Reading

__all__ = ['SPECTRUM_POINTS_HZ', 'adaptation_time_ms', 'figures_of_merit']

#: Spectrum frequencies reported (Table 3: 830 and 1850 Hz; Table 4: 30 Hz).
SPECTRUM_POINTS_HZ = (30.0, 830.0, 1850.0)


def adaptation_time_ms(t_s: np.ndarray, w_mean: np.ndarray, band: float) -> float:
    """Adaptation time of mean weights ``w_mean`` (shape (N, m)) after ``t_s[0]``, ms.

    The time after which the mean weight vector stays within ``band`` of its total excursion
    from its final value (mean of the last 2 ms): the last time ||w(k) - w_end|| exceeds
    band * max_k ||w(k) - w_end||. NaN if the weights do not move.
    """
    n_end = max(1, round(0.002 / float(t_s[1] - t_s[0])))
    w_end = w_mean[-n_end:].mean(axis=0)
    dev = w_mean - w_end
    mx = float(np.max(np.linalg.norm(dev, axis=1)))
    if not mx > 0.0:
        return float('nan')
    return 1e3 * (settle_time(t_s, dev, band * mx) - float(t_s[0]))


def figures_of_merit(ctx: Reading, geo: dict, mg: dict, poles, df_freqs,
                      analytic: tuple) -> dict:
    """Summary and curves of one reading from the runs gathered in ``ctx``; ``analytic``:
    (f, |S| dB, zoomed f, zoomed |S| dB, L) of the linear loop."""
    loop, cfg, reading, names, resolve = ctx.loop, ctx.cfg, ctx.reading, ctx.names, ctx.resolve
    spec = LOOPS[loop]
    ts = spec.ts_s
    nyq, nperseg, dsa = geo['nyq'], geo['nperseg'], geo['dsa']
    n_settle, n_window = geo['n_settle'], geo['n_window']
    n_pre, n_post = geo['n_pre'], geo['n_post']
    n_c = n_pre + n_post
    curves, pes, df = ctx.curves, ctx.pes, ctx.df
    opts = {**ctx.opts, 'sensor_um_per_unit': ctx.unit} if loop == 'section6' else ctx.opts
    st_cfg = [c for c in names for _ in range(cfg.step_runs)]

    # --- figures of merit ---------------------------------------------------------------------
    f_an, s_an, f_zoom, s_zoom, l_an = analytic
    curves.update({'f_analytic': f_an, 's_analytic_db': s_an, 'f_spec': None, 'amp': {},
                   'psd': {}, 'steps': {}, 't_step_s': (np.arange(n_c) - n_pre) * ts,
                   'loop_f': f_an, 'loop_l': l_an})
    summary_cfg = {}
    for c, label in zip(names, spec.labels, strict=True):
        f_er, db = curves['f_er'][c], curves['er_db'][c]
        pk, fpk = peak(f_er, db)
        below = f_er < 4000.0
        hump = peak(f_er[below], db[below]) if below.any() else (pk, fpk)
        x = np.array(pes[c])
        fs, a = amplitude_spectrum(x, ts, nperseg)
        _, p = welch_psd(x, ts, nperseg)
        curves['f_spec'] = fs
        curves['amp'][c] = a
        curves['psd'][c] = p
        dsa_rows = {}
        for span, lines in dsa:
            f_d, a_d = dsa_spectrum(x, ts, span, lines)
            key = f'{span:g}Hz/{lines}'
            curves.setdefault('dsa', {}).setdefault(key, {})[c] = (f_d, a_d)
            lf, lv = line_at(f_d, a_d, 30.0)
            dsa_rows[key] = {'resolution_hz': span / lines, 'line_hz': lf,
                             'db': 20.0 * math.log10(lv)}
        ys = ctx.y_steps[c]
        av = step_average(ys)
        curves['steps'][c] = av
        t = np.arange(n_c) * ts
        sm = step_metrics(t, av['mean'], cfg.step_amplitude_um, n_pre * ts)
        active = resolve(c)
        if active is not None:
            wm = ctx.w_steps[c]
            curves.setdefault('weights', {})[c] = wm
            t_ad = adaptation_time_ms(t[n_pre:], wm[n_pre:], cfg.adapt_band)
            t_ad0 = adaptation_time_ms(t[:n_pre], wm[:n_pre], cfg.adapt_band)
        else:
            t_ad = t_ad0 = float('nan')
        row = {
            'label': label,
            'er_peak_db': pk, 'er_peak_hz': fpk,
            'er_peak_below_4khz_db': hump[0], 'er_peak_below_4khz_hz': hump[1],
            'er_bandwidth_hz': bandwidth_3db(f_er, db),
            'er_10hz_db': float(np.interp(math.log(10.0), np.log(f_er), db))
            if cfg.f_min_hz <= 10.0 else float('nan'),
            'er_fmin_db': float(db[0]),
            'pes_3sigma_um': sigma3(x),
            'step_steady_state_error_um': sm['steady_state_error_um'],
            'step_overshoot': sm['overshoot'],
            'step_settling_time_s': sm['settling_time_s'],
            'step_envelope_width_um': float(np.mean(av['hi'][n_pre:] - av['lo'][n_pre:])),
            'adaptation_time_ms': t_ad,
            'adaptation_time_from_rest_ms': t_ad0,
            'dsa_30hz': dsa_rows,
            'df_er_db': {f'{f:.1f}Hz': {f'{amp:g}um': df[(c, f, amp)]
                                         for amp in cfg.df_amplitudes_um} for f in df_freqs},
        }
        for fp in SPECTRUM_POINTS_HZ:
            if fp < nyq:
                if dsa:  # the analyser's line nearest fp, first setting
                    f_d, a_d = curves['dsa'][f'{dsa[0][0]:g}Hz/{dsa[0][1]}'][c]
                    row[f'fft_{fp:g}hz_db'] = 20.0 * math.log10(line_at(f_d, a_d, fp)[1])
                else:
                    row[f'fft_{fp:g}hz_db'] = 20.0 * math.log10(value_at(fs, a, fp))
                row[f'psd_{fp:g}hz_db'] = 10.0 * math.log10(value_at(fs, p, fp))
        summary_cfg[c] = row
    # error-based adaptation: the mean error within band x the linear loop's steady error
    e_end = {c: curves['steps'][c]['mean'][-max(1, round(0.002 / ts)):].mean()
             - cfg.step_amplitude_um for c in names}
    lin_ss = abs(e_end[names[0]])
    t_post = (np.arange(n_c) - n_pre)[n_pre:] * ts
    for c in names:
        dev = curves['steps'][c]['mean'][n_pre:] - cfg.step_amplitude_um - e_end[c]
        summary_cfg[c]['adaptation_time_error_ms'] = (
            1e3 * settle_time(t_post, dev, cfg.adapt_band * lin_ss)
            if c != names[0] and lin_ss > 0.0 else float('nan'))
    lin = summary_cfg[names[0]]
    for c in names:
        row = summary_cfg[c]
        row['er_improvement_10hz_db'] = lin['er_10hz_db'] - row['er_10hz_db']
        row['fft_improvement_30hz_db'] = lin['fft_30hz_db'] - row['fft_30hz_db']
        row['psd_improvement_30hz_db'] = lin['psd_30hz_db'] - row['psd_30hz_db']
        row['er_peak_change_db'] = row['er_peak_db'] - lin['er_peak_db']
    summary = {
        'ts_s': ts,
        'crossover_hz': mg['crossover_hz'],
        'phase_margin_deg': mg['phase_margin_deg'],
        'gain_margin_db': mg['gain_margin_db'],
        'phase_crossover_hz': mg['phase_crossover_hz'],
        'min_gain_margin_db': mg['min_gain_margin_db'],
        'gain_crossings_hz': [g[0] for g in mg['gain_crossings']],
        'closed_loop_max_pole': float(np.max(np.abs(poles))),
        'analytic_er_peak_db': float(np.max(s_zoom)),
        'analytic_er_peak_hz': float(f_zoom[int(np.argmax(s_zoom))]),
        'analytic_er_10hz_db': float(np.interp(math.log(10.0), np.log(f_an), s_an)),
        'configs': summary_cfg,
        'sweep_points': {c: len(curves['f_er'][c]) for c in names},
        'samples_per_long_run': n_settle + n_window,
        'step_runs': len(st_cfg), 'samples_per_step_run': n_c,
        'reading': (reading if reading is not None else DEFAULT_READING)
        if loop == 'section6' else None,
        'options': {k: v for k, v in opts.items()},
        'df_frequencies_hz': list(df_freqs),
        'dsa_settings': [list(x) for x in dsa],
    }
    return {'summary': summary, 'curves': curves}
