"""The results of the baseline comparison: one JSON row per compensator (measured beside
linearised figures, stability limits and Theorem 1's verdict) and, per paper figure, the gain
it needs.

No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hdd_nn.rbf import DEFAULT_READING, RbfConfig
from hdd_studies.baselines.config import TARGET_HZ, BaselineStudyConfig, Entry
from hdd_studies.baselines.entries import curve_key
from hdd_studies.baselines.linearised import LINEAR_KINDS, LinearisedLoop, entry_sigma
from hdd_studies.design.certificate import certify
from hdd_studies.spinstand.measure import bandwidth_3db, error_rejection_db, peak

__all__ = ['gain_needed_rows', 'result_rows', 'theorem1_test']


def theorem1_test(cfg: BaselineStudyConfig) -> str:
    lmi = cfg.lmi if cfg.lmi is not None else cfg.loop == 'section5'
    return 'lmi' if lmi else 'frequency'


def _theorem1(cfg: BaselineStudyConfig, lin: LinearisedLoop, e: Entry) -> dict:
    """Theorem 1 for an RBF entry (Gamma in the um loop) or an integrator (one node, s = 1)."""
    if e.kind == 'rbf':
        rc = dataclasses.replace(e.config, gamma=tuple(g * e.unit for g in e.config.gamma))
    elif e.kind == 'leaky-integrator' and e.config.sigma > 0.0:
        rc = RbfConfig(centers_y_um=(0.0,), centers_dy_um=(0.0,), widths_y_um=(1.0,),
                       widths_dy_um=(1.0,), gamma=(e.config.gain_v_per_um * e.unit,),
                       sigma=e.config.sigma, name=e.name)
    else:
        return {'theorem1_certified': None, 'theorem1_gamma_over_max_certified': None}
    res = certify(lin.closed, rc, lmi=theorem1_test(cfg) == 'lmi')
    return {'theorem1_certified': bool(res['certified']),
            'theorem1_gamma_over_max_certified': res['gamma_over_max_certified']}


def result_rows(cfg: BaselineStudyConfig, ents: list[Entry], er: dict, step_rows: dict,
          lin: LinearisedLoop, curves: dict, amp: float, fft30: dict) -> list[dict]:
    """The JSON rows (docs/baselines.md lists the keys)."""
    ts = lin.ts_s
    f_pred = np.geomspace(1.0, 0.49 / ts, 6000)
    lin_of = {e.unit: i for i, e in enumerate(ents) if e.kind == 'linear'}
    by_unit = {u: lin if u == lin.unit else LinearisedLoop(lin.loop, lin.pivot_scaling, u)
               for u in lin_of}
    s_pred = {}
    for i, e in enumerate(ents):
        sv = by_unit[e.unit].sensitivity(e, f_pred)
        s_pred[i] = None if sv is None else np.abs(sv)
    rows = []
    meas: dict[int, dict] = {}
    for i, e in enumerate(ents):
        f = np.array(sorted(er[i]))
        db = error_rejection_db(np.array([er[i][x] for x in f]), amp)
        curves['f_er'][curve_key(e)] = f
        curves['er_db'][curve_key(e)] = db
        m = {'er_10hz_db': float(db[np.argmin(np.abs(f - TARGET_HZ))]),
             'er_30hz_db': float(db[np.argmin(np.abs(f - 30.0))])}
        if cfg.loop == 'section6':
            m['er_peak_db'], m['er_peak_hz'] = peak(f, db)
            m['bandwidth_hz'] = bandwidth_3db(f, db)
        meas[i] = m
    for i, e in enumerate(ents):
        ref = lin_of[e.unit]
        m, m0 = meas[i], meas[ref]
        g = lin.low_frequency_gain(e)
        sp, sp0 = s_pred[i], s_pred[ref]
        row = {
            'loop': cfg.loop, 'ts_s': ts, 'compensator': e.kind, 'config': e.name,
            'role': e.role,
            'reading': e.reading, 'unit_um_per_unit': e.unit,
            'matched_to': getattr(e.config, 'matched_to', '') or None,
            'gain_ts': None if g is None else g / ts,
            'sigma': getattr(e.config, 'sigma', None),
            'n_nodes': getattr(e.config, 'n_nodes', None) if e.kind == 'rbf' else None,
            'dob_bandwidth_hz': e.config.bandwidth_hz if e.kind == 'dob' else None,
            'dob_q_order': e.config.q_order if e.kind == 'dob' else None,
            'dob_observed': e.config.observed if e.kind == 'dob' else None,
            'er_10hz_db': m['er_10hz_db'], 'er_30hz_db': m['er_30hz_db'],
            'er_10hz_improvement_db': m0['er_10hz_db'] - m['er_10hz_db'],
            'er_30hz_improvement_db': m0['er_30hz_db'] - m['er_30hz_db'],
            'er_10hz_improvement_pred_db': _improvement(f_pred, sp0, sp, TARGET_HZ),
            'er_30hz_improvement_pred_db': _improvement(f_pred, sp0, sp, 30.0),
            'linearised': sp is not None,
            'fft_30hz_db': fft30[i], 'fft_30hz_improvement_db': fft30[ref] - fft30[i],
        }
        if cfg.loop == 'section6':
            row.update({
                'er_peak_db': m['er_peak_db'], 'er_peak_hz': m['er_peak_hz'],
                'peak_change_db': m['er_peak_db'] - m0['er_peak_db'],
                'bandwidth_hz': m['bandwidth_hz'],
                'peak_change_pred_db': None if sp is None else 20.0 * math.log10(
                    float(np.max(sp)) / float(np.max(sp0))),
                'bandwidth_pred_hz': None if sp is None else bandwidth_3db(
                    f_pred, 20.0 * np.log10(sp)),
            })
        else:
            st = step_rows[i]
            row.update({'settling_ms': max(s['settling_ms'] for s in st),
                        'overshoot': max(s['overshoot'] for s in st), 'steps': st})
        row.update(_limits(lin, e))
        row.update(_theorem1(cfg, lin, e))
        rows.append(row)
    return rows


def _improvement(f: np.ndarray, s0: np.ndarray, s: np.ndarray | None,
                 f0: float) -> float | None:
    if s is None:
        return None
    i = int(np.argmin(np.abs(f - f0)))
    return float(20.0 * math.log10(s0[i] / s[i]))


def _limits(lin: LinearisedLoop, e: Entry) -> dict:
    """Linearised stability limit of the entry's gain (``stability_limit_gain_ts``) and the
    margin (limit over own gain); a DOB's limit is its largest stable bandwidth."""
    ts = lin.ts_s
    if e.kind not in LINEAR_KINDS[1:]:
        return {'stability_limit_gain_ts': None, 'stability_margin': None,
                'stability_limit_dob_bandwidth_hz': None}
    if e.kind == 'dob':
        fb = lin.dob_stability_limit_hz(e.config)
        g_lim = None
        if fb > 0.0:
            g_lim = lin.low_frequency_gain(Entry('limit', 'dob', dataclasses.replace(
                e.config, bandwidth_hz=min(fb, 0.4999 / ts))))
        return {'stability_limit_gain_ts': None if g_lim is None else g_lim / ts,
                'stability_margin': fb / e.config.bandwidth_hz,
                'stability_limit_dob_bandwidth_hz': fb}
    g = lin.low_frequency_gain(e)
    g_lim = lin.integrator_gain_limit(entry_sigma(e))
    return {'stability_limit_gain_ts': g_lim / ts, 'stability_margin': g_lim / g,
            'stability_limit_dob_bandwidth_hz': None}


def gain_needed_rows(cfg: BaselineStudyConfig, needed: list[dict], scans: list[dict],
                 scan_pts: dict, rows: list[dict], er: dict, ents: list[Entry],
                 lin: LinearisedLoop, amp: float) -> list[dict]:
    """Per paper figure: the linearised gain, the describing-function check at that gain, the
    gain the simulated loop needs (interpolated over the scan) and Table 1's gains."""
    ts = lin.ts_s
    by_name = {r['config']: r for r in rows}
    lin10 = by_name['linear']['er_10hz_db']
    table1 = {r['config']: r['gain_ts'] for r in rows
              if r['compensator'] == 'rbf' and r['role'] == 'paper configuration'
              and (r['reading'] in (None, DEFAULT_READING))}
    out = []
    for item in needed:
        g = item['gain_v_per_um']
        res = {'loop': cfg.loop, 'target_db': item['target_db'],
               'frequency_hz': item['frequency_hz'], 'sigma': item['sigma'],
               'gain_ts_linearised': g / ts if math.isfinite(g) else None,
               'stability_limit_gain_ts': lin.integrator_gain_limit(item['sigma']) / ts,
               'table1_gain_ts': table1,
               'measured_improvement_db': {n: by_name[n]['er_10hz_improvement_db']
                                           for n in item['entries']},
               'gain_ts_simulated': None, 'scan': []}
        if item in scans:
            pts = sorted(scan_pts.get(scans.index(item), []))
            imp = [(x / ts, lin10 - float(error_rejection_db(mag, amp))) for x, mag in pts]
            res['scan'] = [{'gain_ts': x, 'improvement_db': y} for x, y in imp]
            res['gain_ts_simulated'] = _crossing(imp, item['target_db'])
        out.append(res)
    return out


def _crossing(points: list[tuple[float, float]], target: float) -> float | None:
    """Gain (interpolated linearly in log gain) where the improvement reaches ``target``."""
    for (g0, y0), (g1, y1) in zip(points[:-1], points[1:], strict=True):
        if (y0 - target) * (y1 - target) <= 0.0 and y1 != y0:
            t = (target - y0) / (y1 - y0)
            return float(math.exp(math.log(g0) + t * (math.log(g1) - math.log(g0))))
    return None
