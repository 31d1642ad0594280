"""The per-sample trace of a run: its columns, the in-memory :class:`Trace` and its files.

One format for the in-process loop, the plant node and the scripts (``simulate.py --trace``):
CSV with the columns of :data:`TRACE_COLUMNS` (floats written with ``repr``, so every bit
survives), or ``.npz`` with those columns plus ``weights``, ``pivot``, ``pivot_velocity`` and a
JSON ``summary``. :class:`TraceWriter` streams a trace to its file sample by sample, so a long
run holds no per-sample state in memory; a run that fails still leaves what it has, marked
incomplete in the summary (``.npz``) or by a last ``# incomplete`` line (``.csv``).
"""

from __future__ import annotations

import csv
import io
import json
import os
import struct
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TRACE_COLUMNS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')
EXTRA_COLUMNS = ('pivot', 'pivot_velocity')
INCOMPLETE_MARK = '# incomplete'


@dataclass
class Trace:
    """Per-sample record of one run; every array has shape (n,) except ``weights`` (n, l).

    Units: ``t`` s, ``y``/``d`` um, ``u_linear``/``u_nn``/``f_true``/``f_hat`` V. ``f_hat`` and
    ``u_nn`` are 0 when the add-on is off. ``f_true`` is the plant's true f_V averaged over
    [t_k, t_k+1); ``weights[k]`` is w(k), the weight vector that produced u_NL(k).
    """

    step: np.ndarray
    t: np.ndarray
    y: np.ndarray
    d: np.ndarray
    u_linear: np.ndarray
    u_nn: np.ndarray
    f_true: np.ndarray
    f_hat: np.ndarray
    weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    pivot: np.ndarray | None = None
    pivot_velocity: np.ndarray | None = None

    @classmethod
    def empty(cls, n: int, n_nodes: int = 0) -> Trace:
        """Zero-filled trace of ``n`` samples with ``n_nodes`` weights per sample."""
        z = [np.zeros(n) for _ in TRACE_COLUMNS]
        z[0] = np.arange(n, dtype=np.int64)
        return cls(*z, weights=np.zeros((n, n_nodes)), pivot=np.zeros(n),
                   pivot_velocity=np.zeros(n))

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV columns of :data:`TRACE_COLUMNS` by name."""
        return {c: getattr(self, c) for c in TRACE_COLUMNS}

    def head(self, n: int) -> Trace:
        """The first ``n`` samples (views of the arrays; all of them if ``n`` is not less)."""
        if n >= self.step.size:
            return self
        cut = {c: getattr(self, c)[:n] for c in TRACE_COLUMNS}
        return Trace(**cut, weights=self.weights[:n] if self.weights.size else self.weights,
                     pivot=None if self.pivot is None else self.pivot[:n],
                     pivot_velocity=(None if self.pivot_velocity is None
                                     else self.pivot_velocity[:n]))


def _csv_row(values) -> list:
    return [int(values[0])] + [repr(float(v)) for v in values[1:]]


def write_trace_csv(trace: Trace, path: str | Path) -> None:
    """Write the trace as CSV, one row per sample, columns :data:`TRACE_COLUMNS`."""
    cols = [getattr(trace, c) for c in TRACE_COLUMNS]
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(TRACE_COLUMNS)
        for i in range(trace.step.size):
            w.writerow(_csv_row([c[i] for c in cols]))


def read_trace_csv(path: str | Path) -> Trace:
    """Read a CSV trace (weights and pivot state are not stored there)."""
    data = np.genfromtxt(path, delimiter=',', names=True, dtype=None, encoding='utf-8',
                         comments='#')
    data = np.atleast_1d(data)
    return Trace(*(np.asarray(data[c], dtype=np.int64 if c == 'step' else float)
                   for c in TRACE_COLUMNS))


def load_trace_npz(path: str | Path) -> tuple[Trace, dict]:
    """The :class:`Trace` and the summary of an ``.npz`` trace."""
    with np.load(path) as z:
        tr = Trace(*(z[c] for c in TRACE_COLUMNS), weights=z['weights'], pivot=z['pivot'],
                   pivot_velocity=z['pivot_velocity'])
        summary = json.loads(str(z['summary']))
    return tr, summary


class TraceWriter:
    """Streams a trace to ``path`` (``.csv`` or ``.npz``), one sample at a time.

    For ``.npz`` every column goes to a raw file beside the target while the run lasts; on
    :meth:`close` each becomes an ``.npy`` member of the archive (stored, copied in blocks),
    so memory stays flat however long the run.

    Parameters
    ----------
    path : path-like
        The trace file; overwritten.
    n_weights : int or None
        Weights per sample (0: none; None: as many as the first sample that has them).
    """

    def __init__(self, path: str | Path, n_weights: int | None = 0) -> None:
        self.path = Path(path)
        self.n_weights = n_weights
        self.samples = 0
        self.closed = False
        if self.path.suffix == '.csv':
            self._fh = open(self.path, 'w', newline='')  # noqa: SIM115 - closed in close()
            self._csv = csv.writer(self._fh)
            self._csv.writerow(TRACE_COLUMNS)
            self._tmp = None
        elif self.path.suffix == '.npz':
            self._tmp = tempfile.TemporaryDirectory(prefix='.trace_', dir=self.path.parent)
            names = (*TRACE_COLUMNS, *EXTRA_COLUMNS, 'weights')
            self._cols = {c: open(os.path.join(self._tmp.name, c), 'wb')  # noqa: SIM115
                          for c in names}
            self._row = struct.Struct('<q' + 'd' * (len(TRACE_COLUMNS) + 1))
        else:
            raise ValueError(f"trace path {str(path)!r}: must end in '.npz' or '.csv'")

    def append(self, step: int, t: float, y: float, d: float, u_linear: float, u_nn: float,
               f_true: float, f_hat: float, pivot: float = 0.0, pivot_velocity: float = 0.0,
               weights=()) -> None:
        """One sample (units of :class:`Trace`)."""
        if self._tmp is None:
            self._csv.writerow(_csv_row((step, t, y, d, u_linear, u_nn, f_true, f_hat)))
        else:
            c = self._cols
            c['step'].write(struct.pack('<q', step))
            for name, v in (('t', t), ('y', y), ('d', d), ('u_linear', u_linear),
                            ('u_nn', u_nn), ('f_true', f_true), ('f_hat', f_hat),
                            ('pivot', pivot), ('pivot_velocity', pivot_velocity)):
                c[name].write(struct.pack('<d', v))
            if self.n_weights is None:
                self.n_weights = len(weights)
            if self.n_weights:
                if len(weights) != self.n_weights:
                    raise ValueError(f'{len(weights)} weights, expected {self.n_weights}')
                c['weights'].write(struct.pack(f'<{self.n_weights}d', *weights))
        self.samples += 1

    def close(self, summary: dict, complete: bool = True) -> None:
        """Finish the file; ``complete=False`` marks a run that ended early."""
        if self.closed:
            return
        self.closed = True
        summary = {**summary, 'complete': bool(complete), 'trace_samples': self.samples}
        self.n_weights = self.n_weights or 0
        if self._tmp is None:
            if not complete:
                self._fh.write(f'{INCOMPLETE_MARK} after {self.samples} samples\n')
            self._fh.close()
            return
        try:
            for f in self._cols.values():
                f.close()
            part = self.path.with_name(self.path.name + '.part')
            with zipfile.ZipFile(part, 'w', zipfile.ZIP_STORED, allowZip64=True) as z:
                for name in self._cols:
                    shape = ((self.samples, self.n_weights) if name == 'weights'
                             else (self.samples,))
                    dtype = np.dtype(np.int64 if name == 'step' else np.float64)
                    header = io.BytesIO()
                    np.lib.format.write_array_header_1_0(
                        header, {'descr': np.lib.format.dtype_to_descr(dtype),
                                 'fortran_order': False, 'shape': shape})
                    with z.open(f'{name}.npy', 'w', force_zip64=True) as out, \
                            open(os.path.join(self._tmp.name, name), 'rb') as src:
                        out.write(header.getvalue())
                        while block := src.read(1 << 20):
                            out.write(block)
                z.writestr('summary.npy', _npy_bytes(np.array(json.dumps(summary))))
            os.replace(part, self.path)
        finally:
            self._tmp.cleanup()


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()
