"""Renderers of the Monte Carlo robustness study (``scripts/montecarlo.py``,
docs/robustness.md)."""

from __future__ import annotations

from collections.abc import Sequence

from hdd_studies.docs_tables.render import _block, _f, _table, table
from hdd_studies.docs_tables.results import DocsTablesError, Result

_SHOWN = {
    'settling_time_s': ('settling (ms)', 1e3, 1),
    'overshoot': ('overshoot (%)', 100.0, 2),
    'steady_state_error_um': ('steady error (nm)', 1e3, 2),
    'er_10hz_db': ('ER 10 Hz (dB)', 1.0, 1),
    'er_30hz_db': ('ER 30 Hz (dB)', 1.0, 1),
    'er_peak_db': ('ER peak (dB)', 1.0, 1),
}
"""metric -> (column head, scale from the stored unit, decimals)."""


def _q(q: dict, scale: float, nd: int) -> str:
    """``p50 (p5 to p95)`` of a percentiles dict."""
    if q['p50'] is None:
        return '-'
    return (f"{_f(q['p50'] * scale, nd)} ({_f(q['p5'] * scale, nd)} to "
            f"{_f(q['p95'] * scale, nd)})")


@table('montecarlo')
def _montecarlo(results: Sequence[Result]) -> str:
    """docs/robustness.md: one study, per compensator the median (5th to 95th percentile) of
    every metric, of its paired difference to the linear loop, and the failed fractions."""
    (res,) = results
    d = res.data
    cfg, summary = d['config'], d['summary']
    metrics = [m for m in _SHOWN if m in next(iter(summary.values()))['metrics']]
    if not metrics:
        raise DocsTablesError(f'{res.path}: no metric of the Monte Carlo study')
    s5 = cfg['loop'] == 'section5'
    rows, diffs = [], []
    for name, row in summary.items():
        failed = _f(100.0 * row['unstable_fraction'], 1)
        if s5:
            failed += f" / {_f(100.0 * row['unsettled_fraction'], 1)}"
        rows.append([f'`{name}`', failed,
                     *(_q(row['metrics'][m], *_SHOWN[m][1:]) for m in metrics)])
        if 'paired_difference' in row:
            # one more decimal: the differences are small beside the drive-to-drive spread
            diffs.append([f'`{name}`', *(_q(row['paired_difference'][m], _SHOWN[m][1],
                                            _SHOWN[m][2] + 1) for m in metrics)])
    heads = [_SHOWN[m][0] for m in metrics]
    lines = _table(['compensator', 'unstable / unsettled (%)' if s5 else 'unstable (%)',
                    *heads], rows)
    lines += ['', 'Paired difference to the linear loop (same drive, same disturbances):', '']
    lines += _table(['compensator', *heads], diffs)
    n = cfg['runs']
    return _block(lines, results, [
        f"{n} drives (seed {cfg['seed']}, tolerance `{cfg['tolerance_spec']}`), each with "
        f"every one of the {len(summary)} compensators; a cell is the median and, in "
        'parentheses, the 5th to 95th percentile over the stable runs.'])
