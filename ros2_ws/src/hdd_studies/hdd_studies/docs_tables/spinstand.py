"""Renderers of Section 6 on the spin stand (``scripts/spinstand.py``)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from hdd_studies.docs_tables.render import _block, _f, _rng, _table, table
from hdd_studies.docs_tables.results import DocsTablesError, Result, display_command

S6_CONFIGS = ('linear', 'table2-node5', 'table2-nodes235', 'table2-nodes145', 'table2-all9')
ADDONS = S6_CONFIGS[1:]
_LABEL = {'linear': 'linear', 'table2-node5': 'node 5', 'table2-nodes235': 'nodes 2,3,5',
          'table2-nodes145': 'nodes 1,4,5', 'table2-all9': 'nine nodes'}


def _paper():
    from hdd_studies.spinstand.study import PAPER

    return PAPER


def _active(config: str) -> tuple[str, str]:
    """(node count, active nodes) of a Section 6 configuration, as Table 2 writes them."""
    from hdd_nn.rbf import TABLE2_NODE_SETS

    if config == 'linear':
        return '0', 'NA'
    nodes = TABLE2_NODE_SETS[config]
    return str(len(nodes)), ('1,...,9' if len(nodes) == 9 else ','.join(map(str, nodes)))


def _s6(data: dict, reading: str | None = None) -> dict:
    """The Section 6 loop's summary (under ``reading``; default: the study's default)."""
    return data['loops']['section6'] if reading is None else data['readings'][reading]


def _dsa_improvement(cfgs: dict, config: str, setting: str) -> float:
    return cfgs['linear']['dsa_30hz'][setting]['db'] - cfgs[config]['dsa_30hz'][setting]['db']


def _dsa_setting(data: dict, resolution_hz: float) -> str:
    for span, lines in data['config']['dsa']:
        if abs(span / lines - resolution_hz) < 1e-9:
            return f'{span:g}Hz/{lines}'
    raise KeyError(f'no analyser setting of {resolution_hz:g} Hz lines')


@table('spinstand-scaling', 2)
def _spinstand_scaling(results: Sequence[Result]) -> str:
    """docs/spinstand.md: Tables 3 and 4 under 'torque' and 'volt' (default reading)."""
    torque, volt = results
    if (torque.data['config']['pivot_scaling'], volt.data['config']['pivot_scaling']) != (
            'torque', 'volt'):
        raise DocsTablesError('spinstand-scaling needs a torque run and a volt run, in order')
    t, v = _s6(torque.data)['configs'], _s6(volt.data)['configs']
    paper = _paper()

    def peak_bw(c: dict) -> str:
        return f"{_f(c['er_peak_db'])} / {_f(c['er_bandwidth_hz'])}"

    rows = []
    for c in S6_CONFIGS:
        p = paper['table3'][c]
        name = 'linear: ER peak (dB) / bandwidth (Hz)' if c == 'linear' else _LABEL[c]
        rows.append([name, peak_bw(t[c]), peak_bw(v[c]), f'{p[0]:g} / {p[1]:g}'])

    def t4(cs: dict, config: str | None) -> str:
        if config is not None:
            return (f"{_f(cs[config]['er_improvement_10hz_db'])} / "
                    f"{_f(cs[config]['fft_improvement_30hz_db'])}")
        return (f"{_f(max(cs[c]['er_improvement_10hz_db'] for c in ADDONS))} / "
                f"{_f(max(cs[c]['fft_improvement_30hz_db'] for c in ADDONS))}")

    p4 = paper['table4']
    rows += [
        ['Table 4, nodes 2,3,5: ER 10 Hz / FFT 30 Hz improvement (dB)',
         t4(t, 'table2-nodes235'), t4(v, 'table2-nodes235'),
         f"{p4['nodes235'][0]:g} / {p4['nodes235'][1]:g}"],
        ['Table 4, maximal', t4(t, None), t4(v, None),
         f"{p4['maximal'][0]:g} / {p4['maximal'][1]:g}"],
        ['linear ER at 10 Hz (dB)', _f(t['linear']['er_10hz_db']),
         _f(v['linear']['er_10hz_db']), '-'],
        ['linear 1 um step: steady-state error (nm)',
         _f(t['linear']['step_steady_state_error_um'] * 1e3),
         _f(v['linear']['step_steady_state_error_um'] * 1e3), '-'],
        ['PES 3 sigma, linear / nine nodes (nm)',
         f"{_f(t['linear']['pes_3sigma_um'] * 1e3, 2)} / "
         f"{_f(t['table2-all9']['pes_3sigma_um'] * 1e3, 2)}",
         f"{_f(v['linear']['pes_3sigma_um'] * 1e3, 2)} / "
         f"{_f(v['table2-all9']['pes_3sigma_um'] * 1e3, 2)}", '-'],
    ]

    def bw_change(cs: dict) -> list[float]:
        return [100.0 * (cs[c]['er_bandwidth_hz'] / cs['linear']['er_bandwidth_hz'] - 1.0)
                for c in ADDONS]

    pb = [100.0 * (paper['table3'][c][1] / paper['table3']['linear'][1] - 1.0) for c in ADDONS]
    peak = max(abs(v[c]['er_peak_db'] - v['linear']['er_peak_db']) for c in ADDONS)
    d10 = [v[c]['er_improvement_10hz_db'] - t[c]['er_improvement_10hz_db'] for c in ADDONS]
    d30 = [v[c]['fft_improvement_30hz_db'] - t[c]['fft_improvement_30hz_db'] for c in ADDONS]
    after = [f"With 'volt' the add-on changes the -3 dB bandwidth by {_f(max(bw_change(v)))} % "
             f"to {_f(min(bw_change(v)))} % (paper {_f(max(pb))} % to {_f(min(pb))} %; "
             f"'torque': {_f(max(bw_change(t)))} % to {_f(min(bw_change(t)))} %) and the peak "
             f"by at most {_f(peak, 2)} dB; against 'torque' its 10 Hz improvements change by "
             f"{_signed_range(d10)} dB and its 30 Hz line improvements by "
             f'{_signed_range(d30)} dB.']
    return _block(_table(['', "'torque'", "'volt' (the studies' default)", 'paper'], rows),
                  results, after)


def _signed_range(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    a, b = (('0.0' if float(x) == 0.0 else x) for x in (f'{lo:+.1f}', f'{hi:+.1f}'))
    return a if a == b else f'{a} to {b}'


@table('spinstand-pes')
def _spinstand_pes(results: Sequence[Result]) -> str:
    """docs/spinstand.md: Tables 3 and 4 in the benchmark's PES setting (one reading)."""
    (res,) = results
    s = _s6(res.data)
    cs, paper = s['configs'], _paper()
    rows = []
    for c in S6_CONFIGS:
        p = paper['table3'][c]
        x = cs[c]
        rows.append([*_active(c), f"{_f(x['er_peak_db'])} / {p[0]:g}",
                     f"{_f(x['er_bandwidth_hz'])} / {p[1]:g}",
                     f"{_f(x['fft_830hz_db'])} / {p[2]:g}", f"{_f(x['fft_1850hz_db'])} / {p[3]:g}",
                     _f(x['er_10hz_db']), _f(x['pes_3sigma_um'] * 1e3, 2)])
    p4, m = paper['table4'], paper['margins']
    best10 = max(cs[c]['er_improvement_10hz_db'] for c in ADDONS)
    best30 = max(cs[c]['fft_improvement_30hz_db'] for c in ADDONS)
    bw = max(abs(cs[c]['er_bandwidth_hz'] / cs['linear']['er_bandwidth_hz'] - 1.0) * 100.0
             for c in ADDONS)
    peak = max(abs(cs[c]['er_peak_db'] - cs['linear']['er_peak_db']) for c in ADDONS)
    hump = max(cs[c]['er_peak_below_4khz_db'] - cs['linear']['er_peak_below_4khz_db']
               for c in ADDONS)
    lines = max(abs(cs[c][k] - cs['linear'][k]) for c in ADDONS
                for k in ('fft_830hz_db', 'fft_1850hz_db'))
    after = [
        'Table 4 analogue (improvement over the linear loop, ours / paper): error rejection at '
        f"10 Hz {_f(cs['table2-nodes235']['er_improvement_10hz_db'])} / {p4['nodes235'][0]:g} "
        f"dB with nodes 2,3,5 and {_f(best10)} / {p4['maximal'][0]:g} dB at best; FFT at 30 Hz "
        f"{_f(cs['table2-nodes235']['fft_improvement_30hz_db'])} / {p4['nodes235'][1]:g} dB "
        f"with nodes 2,3,5 and {_f(best30)} / {p4['maximal'][1]:g} dB at best. Linear loop: "
        f"crossover {_f(s['crossover_hz'])} Hz, phase margin {_f(s['phase_margin_deg'], 2)} "
        f"deg, gain margin {_f(s['gain_margin_db'], 2)} dB (paper {m['crossover_hz']:g} Hz, "
        f"{m['phase_margin_deg']:g} deg, {m['gain_margin_db']:g} dB).",
        'The steady-state error of the averaged 1 um step after 40 ms: '
        f"{_f(cs['linear']['step_steady_state_error_um'] * 1e3)} nm linear, "
        f"{_rng(cs[c]['step_steady_state_error_um'] * 1e3 for c in ADDONS)} nm with the "
        f'add-on. The add-on moves the -3 dB bandwidth by at most {_f(bw, 2)} %, the '
        f'error-rejection peak by at most {_f(peak, 2)} dB, the largest error rejection below '
        f"4 kHz (the hump at {_f(cs['linear']['er_peak_below_4khz_hz'] / 1e3)} kHz) by at most "
        f'{hump:+.2f} dB and the 830 and 1850 Hz lines by at most {_f(lines, 2)} dB.',
    ]
    return _block(_table(['nodes', 'active', 'ER peak (dB)', 'bandwidth -3 dB (Hz)',
                          'FFT 830 Hz (dB)', 'FFT 1850 Hz (dB)', 'ER 10 Hz (dB)',
                          'PES 3 sigma (nm)'], rows), results, after)


@table('spinstand-default')
def _spinstand_default(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the default reading's Tables 3 and 4, adaptation, analyser lines."""
    (res,) = results
    data = res.data
    s = _s6(data)
    cs, paper = s['configs'], _paper()
    p4 = paper['table4']
    s8 = _dsa_setting(data, 8.0)
    rows = []
    for c in S6_CONFIGS:
        x, p = cs[c], paper['table3'][c]
        lin = c == 'linear'
        imp10 = '-' if lin else _f(x['er_improvement_10hz_db'])
        imp30 = '-' if lin else _f(_dsa_improvement(cs, c, s8))
        if c == 'table2-nodes235':
            imp10 += f" (paper {p4['nodes235'][0]:g})"
            imp30 += f" (paper {p4['nodes235'][1]:g})"
        elif c == 'table2-all9':
            imp10 += f" (paper max {p4['maximal'][0]:g})"
            imp30 += f" (paper {p4['maximal'][1]:g})"
        peak = _f(x['er_peak_db']) + (f' (paper {p[0]:g})' if lin else f' ({p[0]:g})')
        bw = _f(x['er_bandwidth_hz'], 0) + f' ({p[1]:.1f})'
        rows.append([_LABEL[c], peak, bw, _f(x['er_10hz_db']), imp10, imp30,
                     '-' if lin else _f(x['adaptation_time_ms'])])
    cfg = data['config']
    head = (f"reading `{s['reading']}`, pivot scaling '{cfg['pivot_scaling']}', measurement "
            f"'{cfg['measurement']}', track bias {'on' if cfg['track_bias'] else 'off'}, drift "
            f"{'on' if cfg['drift'] else 'off'}, seed {cfg['seed']}")
    s32, s16 = _dsa_setting(data, 32.0), _dsa_setting(data, 16.0)
    i8 = [_dsa_improvement(cs, c, s8) for c in ADDONS]
    i16 = [_dsa_improvement(cs, c, s16) for c in ADDONS]
    i32 = [_dsa_improvement(cs, c, s32) for c in ADDONS]
    after = [
        f'Setting: {head}. The "FFT at 30 Hz" improvement depends on the analyser: with 32 Hz '
        f'lines ({s32.replace("Hz/", " Hz / ")} lines) the line read is the first after DC and '
        f"the track bias's offset dominates the linear loop: {_rng(i32)} dB, against "
        f'{_rng(i8)} dB with 8 Hz lines ({_rng(i16)} dB with 16 Hz lines). Adaptation after '
        f"the step: {_rng(cs[c]['adaptation_time_ms'] for c in ADDONS)} ms (paper 1-3 ms)."]
    return _block(_table(['configuration', 'ER peak (dB)', 'bandwidth (Hz)', 'ER 10 Hz (dB)',
                          'improvement 10 Hz (dB)', 'FFT 30 Hz improvement, 8 Hz lines (dB)',
                          'adaptation after step (ms)'], rows), results, after)


@table('spinstand-df')
def _spinstand_df(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the describing-function test of the default reading."""
    (res,) = results
    s = _s6(res.data)
    cs = s['configs']
    freqs = list(cs['linear']['df_er_db'])
    amps = list(cs['linear']['df_er_db'][freqs[0]])
    head = ['configuration', *(f"{f.removesuffix('Hz')} Hz, {a.removesuffix('um')} um"
                               for f in freqs for a in amps)]
    rows = [[_LABEL[c], *(_f(cs[c]['df_er_db'][f][a]) for f in freqs for a in amps)]
            for c in S6_CONFIGS]
    return _block(_table(head, rows), results)


@table('spinstand-readings')
def _spinstand_readings(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the Section 6 figures under every reading of the study."""
    (res,) = results
    data = res.data
    s8 = _dsa_setting(data, 8.0)
    rows = []
    for reading, s in data['readings'].items():
        cs = s['configs']
        rows.append([f'`{reading}`',
                     ' / '.join(_f(cs[c]['er_improvement_10hz_db']) for c in ADDONS),
                     ' / '.join(_f(_dsa_improvement(cs, c, s8)) for c in ADDONS),
                     _rng(cs[c]['adaptation_time_ms'] for c in ADDONS),
                     _f(max(abs(cs[c]['er_peak_db'] - cs['linear']['er_peak_db'])
                            for c in ADDONS), 2)])
    best10 = max(s['configs'][c]['er_improvement_10hz_db'] for s in data['readings'].values()
                 for c in ADDONS)
    best30 = max(_dsa_improvement(s['configs'], c, s8) for s in data['readings'].values()
                 for c in ADDONS)
    p4 = _paper()['table4']
    reach = ('No reading reaches' if best10 < p4['nodes235'][0] and best30 < p4['maximal'][1]
             else 'Not every reading stays below')
    after = [f"{reach} Table 4's {p4['nodes235'][0]:g}-{p4['maximal'][0]:g} dB at 10 Hz or "
             f"{p4['maximal'][1]:g} dB at 30 Hz with the 8 Hz lines: at best {_f(best10)} and "
             f'{_f(best30)} dB.']
    return _block(_table(['reading', 'improvement 10 Hz (dB): ' + ' / '.join(
        _LABEL[c] for c in ADDONS), 'FFT 30 Hz improvement, 8 Hz lines (dB)',
        'adaptation after step (ms)', 'largest peak change (dB)'], rows), results, after)


@table('spinstand-counts')
def _spinstand_counts(results: Sequence[Result]) -> str:
    """docs/spinstand.md: what the reduced run counts of the non-default readings give."""
    (res,) = results
    rows = []
    for reading, s in res.data['readings'].items():
        cs = s['configs']
        n = s['step_runs'] // len(cs)
        width = [cs[c]['step_envelope_width_um'] * 1e3 for c in ADDONS]
        rows.append([f'`{reading}`', str(n), _rng(width),
                     _f(max(width) / (4.0 * math.sqrt(n)), 2),
                     _rng(abs(cs[c]['step_steady_state_error_um']) * 1e3 for c in ADDONS),
                     _f(cs['linear']['fft_830hz_db'], 2)])
    return _block(_table(['reading', 'step runs per configuration',
                          'step envelope width with the add-on (nm)',
                          "the mean's standard error, about (nm)",
                          '\\|steady-state error\\| with the add-on (nm)',
                          "linear loop's 830 Hz line (dB)"], rows), results)


_VARIANT_NAMES = {'documented': "as documented ('torque', PES)",
                  'volt': "'volt' scaling",
                  'ldv': 'controller input in LDV volts (the add-on in um)',
                  'widths': 'Table 1 widths as printed',
                  'ldv+widths': 'controller input in LDV volts, widths as printed'}


@table('spinstand-sensitivity')
def _spinstand_sensitivity(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the sensitivity runs (--sensitivity) of the study."""
    (res,) = results
    sens = res.data['sensitivity']
    if not sens:
        raise DocsTablesError(f'{res.path}: the run has no sensitivity runs (--sensitivity)')
    configs = [c for c in next(iter(sens.values()))['configs'] if c != 'linear']
    rows = []
    for key, v in sens.items():
        cs = v['configs']
        rows.append([f'`{key}`', _VARIANT_NAMES.get(key, v['label']),
                     ' / '.join(_f(cs[c]['er_improvement_10hz_db']) for c in configs),
                     ' / '.join(_f(cs[c]['fft_improvement_30hz_db']) for c in configs),
                     _f(cs['linear']['er_10hz_db'])])
    labels = ' / '.join(_LABEL[c] for c in configs)
    return _block(_table(['variant (`SENSITIVITY_VARIANTS`)', 'what changes',
                          f'improvement 10 Hz (dB): {labels}',
                          'FFT 30 Hz improvement, 10 Hz lines (dB)', 'linear ER 10 Hz (dB)'],
                         rows), results)


@table('spinstand-ldv')
def _spinstand_ldv(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the two things tied to the LDV, side by side, from one run."""
    (res,) = results
    data = res.data
    sens = data['sensitivity']
    configs = ('table2-node5', 'table2-nodes235', 'table2-all9')
    cfg = data['config']
    study = (f"'{cfg['pivot_scaling']}', {cfg['measurement'].upper()} measurement, track bias "
             'and drift')
    lit, ldv = data['readings']['literal']['configs'], data['readings']['ldv']['configs']
    doc, volts = sens['documented']['configs'], sens['ldv']['configs']

    def row(name: str, what: str, ratio: str, setting: str, cs: dict) -> list[str]:
        return [name, what, ratio, setting,
                ' / '.join(_f(cs[c]['er_improvement_10hz_db']) for c in configs),
                _f(cs['linear']['er_10hz_db'])]

    rows = [
        row('reading `literal` (the default)', 'nothing', '1 x', study, lit),
        row('reading `ldv` (`INPUT_UNITS`: `ldv-volt`)',
            "the controller's input, Table 1's widths (9.70, 17.6 um) and Gamma (per V)",
            '1 x', study, ldv),
        row('sensitivity baseline `documented`', 'nothing', '1 x',
            "'torque', PES, no track bias", doc),
        row('sensitivity variant `ldv`: controller in volts', "the controller's input only",
            '2 x', "'torque', PES, no track bias", volts),
    ]
    gain = [volts[c]['er_improvement_10hz_db'] - doc[c]['er_improvement_10hz_db']
            for c in configs]
    same = [ldv[c]['er_improvement_10hz_db'] - lit[c]['er_improvement_10hz_db']
            for c in configs]
    after = ['The controller-in-volts variant improves on its baseline by '
             f'{_rng(gain)} dB at 10 Hz; the reading `ldv` differs from `literal` by '
             f'{_signed_range(same)} dB.']
    return _block(_table(['name', 'in LDV volts (2 um/V)', 'add-on gain / controller gain',
                          'setting', 'improvement 10 Hz (dB): ' + ' / '.join(
                              _LABEL[c] for c in configs), 'linear ER 10 Hz (dB)'], rows),
                  results, after)


@table('spinstand-section5-loop')
def _spinstand_section5_loop(results: Sequence[Result]) -> str:
    """docs/spinstand.md: the Section 5 loop (PID, 10 kHz) of the study."""
    (res,) = results
    s = res.data['loops']['section5']
    cs = s['configs']
    rows = [[f'`{c}`', _f(x['er_improvement_10hz_db']), _f(x['fft_improvement_30hz_db']),
             f"{_f(x['er_peak_db'], 2)} at {_f(x['er_peak_hz'], 0)} Hz",
             _f(x.get('er_peak_change_db', 0.0), 2)]
            for c, x in cs.items() if c != 'linear']
    lin = cs['linear']
    after = [f"Linear loop: error-rejection peak {_f(lin['er_peak_db'], 2)} dB at "
             f"{_f(lin['er_peak_hz'], 0)} Hz, crossover {_f(s['crossover_hz'])} Hz, phase "
             f"margin {_f(s['phase_margin_deg'])} deg, gain margin {_f(s['gain_margin_db'])} dB."]
    return _block(_table(['configuration', 'improvement 10 Hz (dB)',
                          'FFT 30 Hz improvement (dB)', 'ER peak (dB)',
                          'peak change (dB)'], rows), results, after)


@table('spinstand-runtime', 3)
def _spinstand_runtime(results: Sequence[Result]) -> str:
    """docs/spinstand.md: how long the study's runs took (figures excluded)."""
    rows = []
    for r in results:
        d = r.data
        cfg = d['config']
        parts = ', '.join(f'{k} {_f(v)} s' for k, v in d['runtime_per_loop_s'].items())
        rows.append([display_command(r.command), ', '.join(cfg['loops']),
                     str(len(cfg['readings'])), 'yes' if cfg['sensitivity'] else 'no',
                     _f(d['runtime_s']), parts])
    return _block(_table(['command', 'loops', 'readings', 'sensitivity runs', 'wall time (s)',
                          'per part (s; the Section 5 loop runs beside Section 6)'], rows),
                  results)


