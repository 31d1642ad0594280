"""The results tables of the docs, rendered from committed JSONs of named runs (no rclpy).

Every results table (or results paragraph) of ``README.md`` and ``docs/*.md`` sits between two
markers::

    <!-- table: NAME (from docs/results/X.json) -->
    ...rendered text...
    <!-- end table -->

and its text is what :data:`TABLES` ``[NAME]`` renders from the named JSONs (several: separated
by commas). A results JSON holds one named run of one of the project's tools::

    {"source": {"command": "scripts/spinstand.py --sensitivity ...", "commit": "<sha>",
                "date": "YYYY-MM-DD"},
     "data": <what the tool wrote: its --json, or metrics.json, ...>}

(``command`` may be a list: one run of several commands, e.g. the certificate of every
configuration). Every rendering ends with a line naming its run, so a table says where its
numbers come from. :func:`record` writes such a JSON from a tool's output.

:func:`check` compares every marked block with its rendering, and the nodes' parameter files
with their generation from the registry (:mod:`hdd_nn.params_files`); :func:`write`
re-renders both in place. Front end: ``scripts/docs_tables.py [--check] [--write]``;
``tests/test_docs_tables.py`` runs the check.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import subprocess
import textwrap
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ['BEGIN', 'END', 'RESULTS_DIR', 'TABLES', 'Block', 'DocsTablesError', 'Mismatch',
           'Result', 'blocks', 'check', 'doc_files', 'load_result', 'parse_gamma_sweep',
           'record', 'render', 'render_text', 'write']

RESULTS_DIR = 'docs/results'
"""Where the results JSONs live (relative to the repository root)."""

BEGIN = re.compile(r'^<!-- table: (?P<name>[a-z0-9][a-z0-9-]*) \(from (?P<src>[^()]+)\) -->$')
END = '<!-- end table -->'

WIDTH = 97
"""Line width of the rendered paragraphs (tables are never wrapped)."""


class DocsTablesError(ValueError):
    """A malformed marker, an unknown table, a missing or malformed results JSON (one line)."""


# --------------------------------------------------------------------------------------------
# Results JSONs
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Result:
    """One named run: where its JSON is, what made it, and what it wrote."""

    path: str
    command: str | tuple[str, ...]
    commit: str
    date: str
    data: Any

    def line(self) -> str:
        """``docs/results/X.json: `scripts/x.py --flag`, commit abc1234, 2026-12-16``."""
        return (f'`{self.path}`: {display_command(self.command)}, commit {self.commit[:7]}, '
                f'{self.date}')


def load_result(root: str | Path, path: str) -> Result:
    """The results JSON at ``path`` (relative to ``root``)."""
    p = Path(root) / path
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise DocsTablesError(f'{path}: no such results JSON') from None
    except (OSError, ValueError) as exc:
        raise DocsTablesError(f'{path}: not a readable JSON ({exc})') from None
    src = doc.get('source') if isinstance(doc, dict) else None
    if not isinstance(src, dict) or 'data' not in doc or not all(
            k in src for k in ('command', 'commit', 'date')):
        raise DocsTablesError(f'{path}: a results JSON is {{"source": {{"command", "commit", '
                              '"date"}, "data": ...}')
    cmd = src['command']
    return Result(path, tuple(cmd) if isinstance(cmd, list) else str(cmd), str(src['commit']),
                  str(src['date']), doc['data'])


_OUTPUT_FLAGS = ('--json', '--out', '--bags', '--trace', '--plot')


def _short(command: str) -> list[str]:
    """The command's words without the interpreter and the flags that only name outputs."""
    words = shlex.split(command)
    if words and Path(words[0]).name.startswith('python'):
        words = words[1:]
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w in _OUTPUT_FLAGS:
            skip = True
        elif not w.startswith(tuple(f'{f}=' for f in _OUTPUT_FLAGS)):
            out.append(w)
    return out


def display_command(command: str | Sequence[str]) -> str:
    """A command as the docs show it (Markdown code): without the interpreter and the output
    paths; several commands of one script as one, the values that differ as their flags'
    names (```scripts/certify.py --loop LOOP --nn NN` x 7``)."""
    if isinstance(command, str):
        return f"`{' '.join(_short(command))}`"
    runs = [_short(c) for c in command]
    if len(runs) == 1:
        return f"`{' '.join(runs[0])}`"
    if len({len(r) for r in runs}) != 1:
        return f"`{' '.join(runs[0])}` and {len(runs) - 1} more"
    words = []
    for i, ws in enumerate(zip(*runs, strict=True)):
        if len(set(ws)) == 1:
            words.append(ws[0])
        else:
            flag = runs[0][i - 1] if i and runs[0][i - 1].startswith('--') else 'VALUE'
            words.append(flag.lstrip('-').upper().replace('-', '_'))
    return f"`{' '.join(words)}` x {len(runs)}"


def git_commit(root: str | Path) -> str:
    """HEAD of the repository at ``root``."""
    return subprocess.run(['git', '-C', str(root), 'rev-parse', 'HEAD'], check=True,
                          capture_output=True, text=True).stdout.strip()


def record(out: str | Path, data: Any, command: str | Sequence[str], commit: str,
           date: str) -> Path:
    """Write the results JSON of one named run (``data``: what the tool wrote)."""
    cmd = command if isinstance(command, str) else list(command)
    doc = {'source': {'command': cmd, 'commit': commit, 'date': date}, 'data': data}
    path = Path(out)
    path.write_text(json.dumps(doc, indent=1, sort_keys=False) + '\n')
    return path


_CELL = re.compile(r'^(?P<s>-|\d+(?:\.\d+)?)/(?P<o>\d+(?:\.\d+)?)$')


def parse_gamma_sweep(text: str) -> dict:
    """The grid ``scripts/tune_gamma.py`` prints (Markdown) as data: ``central`` (Gamma_c),
    ``ratio``, and ``cells[ratio][central]``: per step [settling ms (None: not settled),
    overshoot]. The script prints no JSON; this is its output, parsed."""
    rows = [line for line in text.splitlines() if line.startswith('|')]
    if len(rows) < 3:
        raise DocsTablesError('tune_gamma output: no table')
    head = [c.strip() for c in rows[0].strip('|').split('|')]
    central = [float(h.removeprefix('Gamma_c = ')) for h in head[1:]]
    ratios, cells = [], {}
    for line in rows[2:]:
        parts = [c.strip() for c in line.strip('|').split('|')]
        r = float(parts[0])
        ratios.append(r)
        per = {}
        for g, cell in zip(central, parts[1:], strict=True):
            steps = []
            for one in cell.split(';'):
                m = _CELL.match(one.strip())
                if m is None:
                    raise DocsTablesError(f'tune_gamma output: bad cell {one!r}')
                steps.append([None if m['s'] == '-' else float(m['s']), float(m['o'])])
            per[repr(g)] = steps
        cells[repr(r)] = per
    return {'central': central, 'ratio': ratios, 'cells': cells}


# --------------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------------

def _f(x: float | None, nd: int = 1, none: str = '-') -> str:
    """``x`` with ``nd`` decimals (never ``-0.0``); ``none`` for None or non-finite."""
    if x is None or not math.isfinite(x):
        return none
    s = f'{x:.{nd}f}'
    return s.lstrip('-') if float(s) == 0.0 else s


def _rng(values: Iterable[float], nd: int = 1) -> str:
    v = [x for x in values if x is not None]
    lo, hi = _f(min(v), nd), _f(max(v), nd)
    return lo if lo == hi else f'{lo}-{hi}'


def _within(x: float, step: float) -> str:
    """The bound ``x`` rounded up to a multiple of ``step`` (``'0.1'`` for 0.07, step 0.1)."""
    nd = max(0, -math.floor(math.log10(step) + 1e-9))
    return _f(math.ceil(x / step - 1e-9) * step, nd)


def _g(x: float, sig: int = 3) -> str:
    return f'{x:.{sig}g}'


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    out += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return out


def _block(lines: Sequence[str], results: Sequence[Result], after: Sequence[str] = ()) -> str:
    """A rendered table: the lines, the paragraphs after it, and the line naming the run."""
    out = ['', *lines, '']
    for para in [*after, 'Run: ' + '; '.join(r.line() for r in results) + '.']:
        out += [*_wrap(para), '']
    return '\n'.join(out) + '\n'


def _wrap(text: str, width: int = WIDTH) -> list[str]:
    return textwrap.wrap(text, width, break_on_hyphens=False, break_long_words=False)


def _bullet(text: str, results: Sequence[Result]) -> str:
    """A rendered README bullet, wrapped, ending with its run."""
    runs = '; '.join(r.line() for r in results)
    body = _wrap(f'{text} (run: {runs}).', WIDTH - 2)
    return '\n'.join(['- ' + body[0], *('  ' + b for b in body[1:])]) + '\n'


# --------------------------------------------------------------------------------------------
# Renderers
# --------------------------------------------------------------------------------------------

Renderer = Callable[[Sequence[Result]], str]
TABLES: dict[str, Renderer] = {}
"""Table name -> its renderer (the results of the marker's JSONs, in order -> text)."""


def table(name: str, n_results: int = 1) -> Callable[[Renderer], Renderer]:
    def register(fn: Renderer) -> Renderer:
        def checked(results: Sequence[Result]) -> str:
            if len(results) != n_results:
                raise DocsTablesError(f'table {name!r} is rendered from {n_results} results '
                                      f'JSON(s), its marker names {len(results)}')
            try:
                return fn(results)
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                if isinstance(exc, DocsTablesError):
                    raise
                raise DocsTablesError(
                    f"table {name!r}: {', '.join(r.path for r in results)} lacks what it "
                    f'needs ({type(exc).__name__}: {exc})') from None
        checked.__doc__ = fn.__doc__
        TABLES[name] = checked
        return checked
    return register


# --- Section 5 (scripts/reproduce.py) ---------------------------------------------------------

def _section5_runs(data: list[dict]):
    from hdd_common.scenario import StepScenario
    from hdd_studies.section5.reproduction import StudyRun, check_claims

    runs = [StudyRun(r['case'], StepScenario(amplitude_um=r['amplitude_um'],
                                             disturbance=r['disturbance'], nn=r['nn']), r, None)
            for r in data]
    return runs, check_claims(runs)


@table('section5-results')
def _section5_results(results: Sequence[Result]) -> str:
    """docs/reproduction.md: the nine runs beside the paper's statements and the bands."""
    from hdd_studies.section5.reproduction import BANDS, PAPER_STATEMENTS

    (res,) = results
    runs, verdict = _section5_runs(res.data)
    rows, seen = [], set()
    for r in runs:
        m, first = r.metrics, r.case not in seen
        seen.add(r.case)
        rows.append([f'{r.scenario.amplitude_um:.1f}', r.case,
                     _f(m['settling_time_s'] * 1e3, 2, 'not settled'), _f(m['overshoot'], 3),
                     PAPER_STATEMENTS[r.case] if first else 'as above',
                     BANDS[r.case] if first else 'as above'])
    misses = [f'{a:g} um {c}' for a, v in verdict.items() for c, ok in v.items() if not ok]
    n = len(runs)
    verdict_line = (f'All {n} runs lie in their bands.' if not misses else
                    f"Outside their bands: {', '.join(misses)}.")
    return _block(_table(['step (um)', 'case', 'settling (ms)', 'overshoot',
                          'paper (Section 5.2)', 'acceptance band'], rows), results,
                  ['Settling time: from the step until y stays within 2 % of the step height '
                   'about it. Overshoot: (peak - step) / step. ' + verdict_line])


@table('readme-section5')
def _readme_section5(results: Sequence[Result]) -> str:
    (res,) = results
    by = {}
    for r in res.data:
        by.setdefault(r['case'], []).append(r)
    nom, unc, nn = by['nominal'], by['uncompensated'], by['nn']
    amps = [r['amplitude_um'] for r in res.data]
    text = (f"Section 5 (`docs/reproduction.md`): nominal overshoot "
            f"{_rng((r['overshoot'] for r in nom), 3)} and settling "
            f"{_rng((r['settling_time_s'] * 1e3 for r in nom), 1)} ms; uncompensated settling "
            f"{_rng((r['settling_time_s'] * 1e3 for r in unc), 1)} ms; NN-compensated "
            f"{_rng((r['settling_time_s'] * 1e3 for r in nn), 1)} ms with overshoot "
            f"{_rng((r['overshoot'] for r in nn), 3)}, for steps of {min(amps):g}-{max(amps):g} "
            'um, identical in-process and through the graph')
    return _bullet(text, results)


@table('gamma-sweep')
def _gamma_sweep(results: Sequence[Result]) -> str:
    """docs/reproduction.md: the Section 5 Gamma sweep of scripts/tune_gamma.py."""
    (res,) = results
    d = res.data
    rows = []
    for r in d['ratio']:
        cells = []
        for g in d['central']:
            cells.append(' ; '.join(('-' if s is None else f'{s:.1f}') + f'/{o:.2f}'
                                    for s, o in d['cells'][repr(r)][repr(g)]))
        rows.append([f'{r:g}', *cells])
    return _block(_table(['ratio', *(f'Gamma_c = {g:g}' for g in d['central'])], rows),
                  results)


# --- Section 6 (scripts/spinstand.py) ---------------------------------------------------------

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
                          'per part (s; the Section 5 loop runs in a second process)'], rows),
                  results)


# --- Theorem 1 (scripts/certify.py, scripts/map.py) --------------------------------------------

@table('certificate')
def _certificate(results: Sequence[Result]) -> str:
    """docs/certificate.md: the paper's configurations against Theorem 1."""
    (res,) = results
    rows = []
    for c in res.data:
        sig = c['min_certified_sigma']
        rows.append([c['loop'], c['nn'], c['law'], str(c['n_nodes']),
                     _g(c['gamma_max_v_per_um']), _g(c['sigma']),
                     'yes' if c['certified'] else 'no', _g(c['max_certified_gamma']),
                     _g(c['gamma_over_max_certified']), 'none' if sig is None else _g(sig),
                     _g(c['addon_small_signal_gain']), _g(c['linear_stability_gain_limit'])])
    return _block(_table(['loop', 'nn', 'law', 'l', 'gamma', 'sigma', 'certified',
                          'largest certified gamma', 'x over', 'smallest certified sigma', 'g',
                          'linear limit of g'], rows), results)


@table('certificate-lmi')
def _certificate_lmi(results: Sequence[Result]) -> str:
    """docs/certificate.md: the LMI beside the frequency test, and the bound at half the
    largest certified Gamma."""
    (res,) = results
    rows = []
    for c in res.data:
        half = c.get('at_half_max_certified_gamma') or {}
        bound = half.get('ultimate_bound_y_um')
        rows.append([c['loop'], c['nn'], c['lmi_status'],
                     'yes' if c['lmi_agrees_with_fdi'] else 'no',
                     'feasible' if c['lmi_at_0.9_max_certified_gamma'] else 'infeasible',
                     'feasible' if c['lmi_at_1.1_max_certified_gamma'] else 'infeasible',
                     'none' if bound is None else f'{bound:,.0f}',
                     '-' if bound is None else ('yes' if half['bound_inside_region'] else 'no'),
                     _g(c['fit']['eps_bound_v'], 2), _g(c['fit']['region_e_um'], 2)])
    return _block(_table(['loop', 'nn', 'LMI at the configuration', 'agrees with (FDI)',
                          'at 0.9 x largest certified gamma', 'at 1.1 x',
                          '\\|y\\| bound at half of it (um)', 'inside the fit region',
                          'fit eps (V)', 'fit region max\\|y - d\\| (um)'], rows), results)


@table('certificate-maps', 2)
def _certificate_maps(results: Sequence[Result]) -> str:
    """docs/certificate.md: what the two maps of scripts/map.py found."""
    rows = []
    for r in results:
        d = r.data
        cert, rho = d['certified'], d['spectral_radius']
        n = sum(len(row) for row in cert)
        stable = sum(1 for row in rho for x in row if x is not None and x < 1.0)
        rows.append([d['loop'], d['nn'], f"{len(cert)} x {len(cert[0])}",
                     f'{sum(map(sum, cert)):,} of {n:,}', f'{stable:,}',
                     _f(d['elapsed_s'])])
    return _block(_table(['loop', 'nn', 'grid (Gamma x sigma)', 'certified cells',
                          'linearly stable cells', 'cells computed in (s)'], rows), results)


@table('readme-certificate')
def _readme_certificate(results: Sequence[Result]) -> str:
    (res,) = results
    s5 = next(c for c in res.data if c['loop'] == 'section5' and c['law'] == 'descent')
    cert = [c['nn'] for c in res.data if c['certified']]
    none = 'none of the paper\'s configurations is certified' if not cert else (
        f"certified: {', '.join(cert)}")
    margin = min(c['linear_stability_gain_limit'] / c['addon_small_signal_gain']
                 for c in res.data if c['law'] == 'descent')
    text = (f"Theorem 1 (`docs/certificate.md`): {none} (Section 5's Gamma is "
            f"{s5['gamma_over_max_certified']:.0e} x the largest certified one); their "
            'linearised loops (weight law `descent`) are stable with margin (the add-on gain g '
            f'{margin:.1f} x or more below its limit)')
    return _bullet(text.replace('e+0', 'e'), results)


# --- README: Section 6 and the baselines -------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Blocks in the Markdown, check and write
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Block:
    """One marked table in a Markdown file."""

    file: str
    line: int
    name: str
    sources: tuple[str, ...]
    body: str
    start: int
    end: int


@dataclass(frozen=True)
class Mismatch:
    """A table (or a parameter file) that differs from its rendering."""

    where: str
    what: str

    def __str__(self) -> str:
        return f'{self.where}: {self.what}'


def blocks(text: str, file: str = '') -> list[Block]:
    """The marked tables of one Markdown text, in order."""
    out = []
    lines = text.splitlines(keepends=True)
    pos, i = 0, 0
    offsets = []
    for ln in lines:
        offsets.append(pos)
        pos += len(ln)
    offsets.append(pos)
    while i < len(lines):
        m = BEGIN.match(lines[i].rstrip('\n'))
        if m is None:
            if lines[i].startswith('<!-- table:') or lines[i].rstrip('\n') == END:
                raise DocsTablesError(f'{file}:{i + 1}: malformed table marker '
                                      f'{lines[i].strip()!r}')
            i += 1
            continue
        j = i + 1
        while j < len(lines) and lines[j].rstrip('\n') != END:
            if lines[j].startswith('<!-- table:'):
                raise DocsTablesError(f'{file}:{j + 1}: table marker inside table '
                                      f"{m['name']!r} (opened at line {i + 1})")
            j += 1
        if j == len(lines):
            raise DocsTablesError(f"{file}:{i + 1}: table {m['name']!r} has no {END!r}")
        sources = tuple(s.strip() for s in m['src'].split(','))
        out.append(Block(file, i + 1, m['name'], sources,
                         ''.join(lines[i + 1:j]), offsets[i + 1], offsets[j]))
        i = j + 1
    return out


def render(name: str, sources: Sequence[str], root: str | Path = '.') -> str:
    """The text of table ``name`` rendered from the results JSONs ``sources``."""
    if name not in TABLES:
        raise DocsTablesError(f'unknown table {name!r}; known: {", ".join(sorted(TABLES))}')
    for s in sources:
        if not s.startswith(RESULTS_DIR + '/') or not s.endswith('.json'):
            raise DocsTablesError(f'table {name!r}: {s!r} is not a JSON under {RESULTS_DIR}/')
    return TABLES[name]([load_result(root, s) for s in sources])


def render_text(text: str, root: str | Path = '.', file: str = '') -> str:
    """``text`` with every marked table re-rendered."""
    out, pos = [], 0
    for b in blocks(text, file):
        out += [text[pos:b.start], render(b.name, b.sources, root)]
        pos = b.end
    out.append(text[pos:])
    return ''.join(out)


EXCLUDED_DOCS = ()
"""Docs never scanned (none: a file without markers has nothing to check)."""


def doc_files(root: str | Path = '.') -> list[Path]:
    """README.md and docs/*.md under ``root``."""
    r = Path(root)
    return [p for p in [r / 'README.md', *sorted((r / 'docs').glob('*.md'))]
            if p.is_file() and p.name not in EXCLUDED_DOCS]


def _param_mismatches(root: Path) -> list[Mismatch]:
    from hdd_nn.params_files import stale_files

    src = root / 'ros2_ws' / 'src'
    return [Mismatch(f'ros2_ws/src/{p}', 'differs from its generation from the registry '
                     '(hdd_nn.params_files)') for p in stale_files(src)]


def check(root: str | Path = '.', params: bool = True) -> list[Mismatch]:
    """Every table that differs from its rendering (and, with ``params``, every generated
    parameter file that differs from its generation), in file order."""
    root = Path(root)
    out = []
    for path in doc_files(root):
        rel = path.relative_to(root).as_posix()
        text = path.read_text()
        for b in blocks(text, rel):
            if b.body != render(b.name, b.sources, root):
                out.append(Mismatch(f'{rel}:{b.line}', f'table {b.name!r} differs from its '
                                    f"rendering from {', '.join(b.sources)}"))
    if params:
        out += _param_mismatches(root)
    return out


def write(root: str | Path = '.', params: bool = True) -> list[str]:
    """Re-render every table in place (and write the parameter files); returns the files
    changed."""
    root = Path(root)
    changed = []
    for path in doc_files(root):
        text = path.read_text()
        new = render_text(text, root, path.relative_to(root).as_posix())
        if new != text:
            path.write_text(new)
            changed.append(path.relative_to(root).as_posix())
    if params:
        from hdd_nn.params_files import write_files

        src = root / 'ros2_ws' / 'src'
        changed += [p.relative_to(root).as_posix() for p in write_files(src)]
    return changed
