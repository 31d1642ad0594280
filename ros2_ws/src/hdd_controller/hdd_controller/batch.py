"""Batched twins of the linear controllers: many runs as one numpy state, operation by
operation in the order of :mod:`hdd_controller.linear`, so run i equals the scalar controller to
rounding (``tests/core/test_spinstand_engine.py``). Used by the batched studies
(:func:`hdd_studies.spinstand.engine.run_batch`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdd_common.batching import shared_or_array
from hdd_controller.linear import PidController, SosController

__all__ = ['BatchPid', 'BatchSos']


class BatchSos:
    """Vectorised :class:`~hdd_controller.linear.SosController` (direct form II transposed).

    Parameters
    ----------
    controller : SosController or sequence of SosController
        The controller whose sections every run uses, or one per run (length n_runs, all with
        the same number of sections; a coefficient the runs share stays a float).
    n_runs : int
        Number of runs.
    """

    def __init__(self, controller: SosController | Sequence[SosController],
                 n_runs: int) -> None:
        self.n_runs = int(n_runs)
        ctrls = [controller] if isinstance(controller, SosController) else list(controller)
        if len(ctrls) not in (1, self.n_runs):
            raise ValueError(f'need one controller or {self.n_runs}, got {len(ctrls)}')
        rows = [[tuple(float(c) for c in (r[0], r[1], r[2], r[4], r[5])) for r in c.sos]
                for c in ctrls]
        if len({len(r) for r in rows}) != 1:
            raise ValueError('all controllers must have the same number of sections')
        self._coef = [tuple(shared_or_array([r[j][i] for r in rows]) for i in range(5))
                      for j in range(len(rows[0]))]
        self.reset()

    def reset(self) -> None:
        """Zero all section states."""
        self._s = [np.zeros(self.n_runs) for _ in range(2 * len(self._coef))]

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> np.ndarray:
        """u_L(k) = -C(z)(y - d) of every run, V."""
        x = y_um - d_um
        s = self._s
        j = 0
        for b0, b1, b2, a1, a2 in self._coef:
            out = b0 * x + s[j]
            s[j] = b1 * x - a1 * out + s[j + 1]
            s[j + 1] = b2 * x - a2 * out
            x = out
            j += 2
        return -x


class BatchPid:
    """Vectorised :class:`~hdd_controller.linear.PidController` (three parallel branches).

    Parameters
    ----------
    controller : PidController
        The controller whose gains every run uses.
    n_runs : int
        Number of runs.
    """

    def __init__(self, controller: PidController, n_runs: int) -> None:
        p = controller.params
        self._kp = p.kp_v_per_um
        self._kdn = p.kd_v_s_per_um * p.n_filter / p.ts_s
        self._inv_n1 = 1.0 / (p.n_filter + 1.0)
        self._kits = p.ki_v_per_um_s * p.ts_s
        self.n_runs = int(n_runs)
        self.reset()

    def reset(self) -> None:
        """Zero state."""
        n = self.n_runs
        self._e1, self._xd, self._xi = np.zeros(n), np.zeros(n), np.zeros(n)

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> np.ndarray:
        """u_L(k) of every run, V."""
        e = y_um - d_um
        xd = (self._xd + self._kdn * (e - self._e1)) * self._inv_n1
        xi = self._xi + self._kits * e
        u = -(self._kp * e + xd + xi)
        self._e1, self._xd, self._xi = e, xd, xi
        return u
