"""The trace files: streamed by TraceWriter, read back exactly, incomplete runs marked."""

from __future__ import annotations

import numpy as np
import pytest

from hdd_common.trace import (
    TRACE_COLUMNS,
    Trace,
    TraceWriter,
    load_trace_npz,
    read_trace_csv,
    write_trace_csv,
)


def _rows(n: int, n_w: int):
    rng = np.random.default_rng(5)
    for k in range(n):
        yield (k, k * 1e-4, *rng.standard_normal(6), *rng.standard_normal(2),
               rng.standard_normal(n_w))


@pytest.mark.parametrize('n_weights', [0, 3, None])
@pytest.mark.parametrize('complete', [True, False])
def test_streamed_npz_reads_back_bit_for_bit(tmp_path, n_weights, complete):
    n_w = 3 if n_weights is None else n_weights
    rows = list(_rows(257, n_w))
    w = TraceWriter(tmp_path / 't.npz', n_weights)
    for r in rows:
        w.append(*r[:10], weights=r[10])
    w.close({'run_id': 'x'}, complete=complete)
    tr, summary = load_trace_npz(tmp_path / 't.npz')
    assert summary == {'run_id': 'x', 'complete': complete, 'trace_samples': 257}
    for i, c in enumerate((*TRACE_COLUMNS, 'pivot', 'pivot_velocity')):
        np.testing.assert_array_equal(getattr(tr, c), [r[i] for r in rows], err_msg=c)
    assert tr.step.dtype == np.int64
    np.testing.assert_array_equal(tr.weights, np.array([r[10] for r in rows]).reshape(257, n_w))
    assert not list(tmp_path.glob('.trace_*')) and not list(tmp_path.glob('*.part'))


def test_streamed_csv_equals_write_trace_csv_and_marks_incomplete(tmp_path):
    rows = list(_rows(40, 0))
    w = TraceWriter(tmp_path / 'a.csv')
    for r in rows:
        w.append(*r[:10])
    w.close({}, complete=False)
    tr = read_trace_csv(tmp_path / 'a.csv')
    full = Trace(*(np.array([r[i] for r in rows]) for i in range(8)))
    write_trace_csv(full, tmp_path / 'b.csv')
    text = (tmp_path / 'a.csv').read_text()
    assert text.endswith('# incomplete after 40 samples\n')
    assert text.rsplit('#', 1)[0] == (tmp_path / 'b.csv').read_text()
    for c in TRACE_COLUMNS:
        np.testing.assert_array_equal(getattr(tr, c), getattr(full, c))


def test_empty_run_and_bad_suffix(tmp_path):
    w = TraceWriter(tmp_path / 'e.npz')
    w.close({}, complete=False)
    tr, summary = load_trace_npz(tmp_path / 'e.npz')
    assert tr.y.shape == (0,) and summary['trace_samples'] == 0
    with pytest.raises(ValueError, match="must end in '.npz' or '.csv'"):
        TraceWriter(tmp_path / 't.txt')
