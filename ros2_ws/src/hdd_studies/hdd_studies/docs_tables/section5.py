"""Renderers of Section 5 (``scripts/reproduce.py``, ``scripts/tune_gamma.py``)."""

from __future__ import annotations

from collections.abc import Sequence

from hdd_studies.docs_tables.render import _block, _bullet, _f, _rng, _table, table
from hdd_studies.docs_tables.results import Result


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


