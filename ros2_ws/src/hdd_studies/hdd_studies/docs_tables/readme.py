"""Renderers of README's Section 6 and baselines items."""

from __future__ import annotations

from collections.abc import Sequence

from hdd_studies.docs_tables.render import _bullet, _f, _rng, _within, table
from hdd_studies.docs_tables.results import DocsTablesError, Result
from hdd_studies.docs_tables.spinstand import ADDONS, _dsa_improvement, _dsa_setting, _paper, _s6

_SCALING = {'volt': "at equal volts ('volt'), which keeps the stand's calibration",
            'torque': "at equal torque ('torque')"}


@table('readme-section6')
def _readme_section6(results: Sequence[Result]) -> str:
    (res,) = results
    data = res.data
    s = _s6(data)
    cs, cfg = s['configs'], data['config']
    s8, s32 = _dsa_setting(data, 8.0), _dsa_setting(data, 32.0)
    lin = cs['linear']
    peak = max(abs(cs[c]['er_peak_db'] - lin['er_peak_db']) for c in ADDONS)
    p4 = _paper()['table4']
    text = (
        'Section 6 on a simulated spin stand measured with an LDV (`docs/spinstand.md`; default '
        f"width reading `{s['reading']}`, the others side by side; bias and friction scaled "
        f"{_SCALING[cfg['pivot_scaling']]}: linear loop {_f(lin['er_peak_db'])} dB peak, "
        f"{_f(lin['er_bandwidth_hz'], 0)} Hz bandwidth, paper "
        f"{_paper()['table3']['linear'][1]:g} Hz): the NN leaves the error-rejection "
        f'peak unchanged (within {_within(peak, 0.1)} dB) and improves it at 10 Hz by '
        f"{_f(cs['table2-node5']['er_improvement_10hz_db'])} (node 5) to "
        f"{_f(cs['table2-all9']['er_improvement_10hz_db'])} dB (all nine nodes), against the "
        f"paper's {p4['nodes235'][0]:g}-{p4['maximal'][0]:g} dB; at 30 Hz by "
        f'{_rng(_dsa_improvement(cs, c, s8) for c in ADDONS)} dB with 8 Hz analyser lines, '
        f'{_rng((_dsa_improvement(cs, c, s32) for c in ADDONS), 0)} dB with 32 Hz lines (where '
        'a quasi-static offset lands); adaptation after a step '
        f"{_rng((cs[c]['adaptation_time_ms'] for c in ADDONS), 0)} ms (paper 1-3 ms)")
    return _bullet(text, results)


def _pairs(rows: list[dict]) -> list[tuple[dict, dict]]:
    """(RBF row, its matched leaky-integrator row) of a baselines run."""
    rbf = {(r['config'], r['reading']): r for r in rows if r['compensator'] == 'rbf'}
    out = []
    for r in rows:
        if r['compensator'] == 'leaky-integrator' and r['matched_to']:
            out.append((rbf[(r['matched_to'], r['reading'])], r))
    return out


_FIGURES = ('er_10hz_improvement_db', 'er_30hz_improvement_db', 'fft_30hz_improvement_db',
            'peak_change_db')
"""The figures on which a baselines run compares an RBF set with its matched integrator."""


@table('readme-baselines', 2)
def _readme_baselines(results: Sequence[Result]) -> str:
    s6, s5 = results
    if (s6.data['rows'][0]['loop'], s5.data['rows'][0]['loop']) != ('section6', 'section5'):
        raise DocsTablesError('readme-baselines needs the section6 and the section5 run, in '
                              'order')
    pairs = _pairs(s6.data['rows'])
    low = max(abs(a[k] - b[k]) for a, b in pairs for k in _FIGURES if k != 'peak_change_db')
    peak = max(abs(a['peak_change_db'] - b['peak_change_db']) for a, b in pairs)
    need = {g['target_db']: g['gain_ts_linearised'] for g in s6.data['gain_needed']}
    t1 = next(iter(s6.data['gain_needed']))['table1_gain_ts'].values()
    rows5 = s5.data['rows']
    fast = [(a, b) for a, b in _pairs(rows5) if a['config'].startswith('s5-')]
    fast += [(a, b) for a in rows5 for b in rows5 if a['compensator'] == 'rbf'
             and b['compensator'] == 'leaky-integrator' and a['role'].startswith('15 dB')
             and b['role'].startswith('15 dB')]
    gains = [a['gain_ts'] for a, _ in fast]
    text = (
        'Baselines (`docs/baselines.md`): in Section 6 each Table 2 set, under every reading, '
        'equals the leaky integrator of its small-signal gain at 10 and 30 Hz (error rejection '
        f'and spectrum line) to {_within(low, 0.01)} dB and in its error-rejection peak to '
        f"{_f(peak)} dB; the paper's 15 and 20 dB at 10 Hz need {need[15.0]:.0f} and "
        f'{need[20.0]:.0f} Ts of add-on gain (Table 1: {min(t1):.0f}-{max(t1):.0f} Ts). In '
        'Section 5 the RBF settles steps faster than that integrator '
        f"({_rng((s['settling_ms'] for a, _ in fast for s in a['steps']))} against "
        f"{_rng((s['settling_ms'] for _, b in fast for s in b['steps']))} ms at "
        f'{min(gains):.0f}-{max(gains):.0f} Ts)')
    return _bullet(text, results)


