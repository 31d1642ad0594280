"""Batched twin of the RBF add-on: many runs (one configuration each) as one numpy state, in the
order of :class:`hdd_nn.rbf.RbfCompensator`, so run i equals it to rounding
(``tests/test_spinstand_engine.py``). Used by :func:`hdd_studies.spinstand.engine.run_batch`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdd_nn.rbf import RbfConfig

__all__ = ['BatchRbf']


class _RbfGroup:
    """The runs of a :class:`BatchRbf` whose add-on has ``m`` nodes (no padding)."""

    def __init__(self, rows: list[int], configs: list[RbfConfig], m: int) -> None:
        self.rows = np.array(rows, dtype=int)
        self.m = m
        self.cy = np.array([c.centers_y_um for c in configs])
        self.cdy = np.array([c.centers_dy_um for c in configs])
        self.sy2 = np.array([[w * w for w in c.widths_y_um] for c in configs])
        self.sdy2 = np.array([[w * w for w in c.widths_dy_um] for c in configs])
        self.gamma = np.array([c.gamma for c in configs])
        self.decay_col = np.array([1.0 - c.sigma for c in configs])[:, None]
        self.sign = np.array([1.0 if c.law == 'descent' else -1.0 for c in configs])
        self.w = np.zeros((len(rows), m))
        self.w_out = self.w


class BatchRbf:
    """Vectorised :class:`~hdd_nn.rbf.RbfCompensator`, one configuration (or none) per run.

    Runs are grouped by node count and each group is evaluated on its own nodes (a run
    without add-on is in no group: u_NL = f_hat = 0). ``w`` and ``w_out`` are padded to the
    largest node set with zeros.

    Parameters
    ----------
    configs : sequence of RbfConfig or None, length n_runs
    """

    def __init__(self, configs: Sequence[RbfConfig | None]) -> None:
        configs = list(configs)
        self.n_runs = len(configs)
        self.n_nodes = max([c.n_nodes for c in configs if c is not None], default=1)
        self.n_active = np.array([0 if c is None else c.n_nodes for c in configs], dtype=int)
        by_m: dict[int, list[int]] = {}
        for i, c in enumerate(configs):
            if c is not None:
                by_m.setdefault(c.n_nodes, []).append(i)
        self._groups = [_RbfGroup(rows, [configs[i] for i in rows], m)
                        for m, rows in sorted(by_m.items())]
        self.reset()

    def reset(self) -> None:
        """w(0) = 0 for every run; y(-1) := y(0) at the next update."""
        for g in self._groups:
            g.w = np.zeros((g.rows.size, g.m))
            g.w_out = g.w
        self._y_prev = np.zeros(self.n_runs)
        self._primed = False

    def _padded(self, attr: str) -> np.ndarray:
        out = np.zeros((self.n_runs, self.n_nodes))
        for g in self._groups:
            out[g.rows, :g.m] = getattr(g, attr)
        return out

    @property
    def w(self) -> np.ndarray:
        """w(k + 1) of every run after the last update, padded, shape (n_runs, n_nodes)."""
        return self._padded('w')

    @property
    def w_out(self) -> np.ndarray:
        """w(k) that produced the last u_NL(k), padded, shape (n_runs, n_nodes)."""
        return self._padded('w_out')

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_NL(k), f_hat(k)) of every run, V."""
        e_all = y_um - d_um
        dy_all = y_um - self._y_prev if self._primed else np.zeros_like(y_um)
        f_hat = np.zeros(self.n_runs)
        for g in self._groups:
            e, dy = e_all[g.rows], dy_all[g.rows]
            ge = g.sign * e
            a = e[:, None] - g.cy
            b = dy[:, None] - g.cdy
            s = np.exp(-(a * a) / g.sy2) * np.exp(-(b * b) / g.sdy2)
            ws = g.w * s
            fh = np.zeros(g.rows.size)
            for j in range(g.m):  # node order of the scalar sum
                fh = fh + ws[:, j]
            f_hat[g.rows] = fh
            w_new = g.decay_col * g.w + (g.gamma * s) * ge[:, None]
            g.w_out = g.w
            g.w = w_new
        self._y_prev = y_um
        self._primed = True
        return -f_hat, f_hat
