"""Batched twins of the add-ons: many runs (one configuration each) as one numpy state, in the
order of the scalar objects, so run i equals them to rounding
(``tests/core/test_spinstand_engine.py``, ``tests/core/test_baselines.py``). Used by
:func:`hdd_studies.spinstand.engine.run_batch`.

=======================================  ===================================================
batched                                  scalar
=======================================  ===================================================
:class:`BatchRbf`                        :class:`hdd_nn.rbf.RbfCompensator`
:class:`BatchLeakyIntegrator`            :class:`hdd_nn.baselines.LeakyIntegrator`
:class:`BatchDob`                        :class:`hdd_nn.baselines.DobCompensator`
=======================================  ===================================================

Runs of several kinds in one batch: :func:`hdd_common.registry.batch_compensators`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hdd_common import registry
from hdd_common.batching import shared_or_array
from hdd_nn.baselines import DobConfig, LeakyIntegratorConfig, delay_taps
from hdd_nn.rbf import RbfConfig

__all__ = ['BatchDob', 'BatchLeakyIntegrator', 'BatchRbf']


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


class BatchLeakyIntegrator:
    """Vectorised :class:`~hdd_nn.baselines.LeakyIntegrator`, one configuration (or none) per
    run: ``f_hat(k+1) = (1 - sigma) f_hat(k) + g e(k)``, ``u_NL(k) = -f_hat(k)``.

    Parameters
    ----------
    configs : sequence of LeakyIntegratorConfig or None, length n_runs
        None: no add-on in that run (g = 0, f_hat stays 0).
    """

    n_nodes = 1

    def __init__(self, configs: Sequence[LeakyIntegratorConfig | None]) -> None:
        configs = list(configs)
        self.n_runs = len(configs)
        self._g = shared_or_array([0.0 if c is None else c.gain_v_per_um for c in configs])
        self._decay = shared_or_array([1.0 if c is None else 1.0 - c.sigma for c in configs])
        self.reset()

    def reset(self) -> None:
        """f_hat(0) = 0 for every run."""
        self._f = np.zeros(self.n_runs)
        self._f_out = self._f

    @property
    def w_out(self) -> np.ndarray:
        """f_hat(k) that produced the last u_NL(k), shape (n_runs, 1), V."""
        return self._f_out[:, None]

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_NL(k), f_hat(k)) of every run, V."""
        f = self._f
        f_new = self._decay * f + self._g * (y_um - d_um)
        self._f_out = f
        self._f = f_new
        return -f, f


class _DobGroup:
    """The runs of a :class:`BatchDob` that share controller kind, ts, Q order, tap count and
    observed signal (per-run coefficients stay floats when shared)."""

    def __init__(self, rows: list[int], configs: list[DobConfig]) -> None:
        c0 = configs[0]
        self.rows = np.array(rows, dtype=int)
        self.n = c0.q_order
        self.use_e = c0.observed == 'e'
        part = registry.controller(c0.controller_kind)
        if part.batch is None:
            raise registry.RegistryError(f'{part.who}: has no batched twin (batch); a batched '
                                         'observer needs one')
        self.ctrl = part.batch(part.build({'ts_s': c0.ts_s}), len(rows))
        self.kappa = shared_or_array([1.0 / (c.gain_um_s2_per_v * c.ts_s ** 2)
                                      for c in configs])
        poles = [c.pole for c in configs]
        self.a = shared_or_array(poles)
        self.b = shared_or_array([1.0 - a for a in poles])
        taps = [delay_taps(c.delay_samples) for c in configs]
        self.taps = [shared_or_array([float(t[j]) for t in taps]) for j in range(taps[0].size)]
        self.reset()

    def reset(self) -> None:
        m = self.rows.size
        self.ctrl.reset()
        self.x = [np.zeros(m) for _ in range(self.n)]
        self.u = [np.zeros(m) for _ in self.taps]
        self.v1 = np.zeros(m)
        self.v2 = np.zeros(m)


class BatchDob:
    """Vectorised :class:`~hdd_nn.baselines.DobCompensator`, one configuration (or none) per
    run, each with its batched controller copy (the controller part's ``batch``).

    Runs are grouped by (controller kind, ts, Q order, number of delay taps, observed signal);
    a run without add-on is in no group (u_NL = f_hat = 0). ``w_out`` holds the Q stages of
    the last update, padded with zeros to the largest order.

    Parameters
    ----------
    configs : sequence of DobConfig or None, length n_runs
    """

    def __init__(self, configs: Sequence[DobConfig | None]) -> None:
        configs = list(configs)
        self.n_runs = len(configs)
        self.n_nodes = max([c.q_order for c in configs if c is not None], default=1)
        by_key: dict[tuple, list[int]] = {}
        for i, c in enumerate(configs):
            if c is not None:
                key = (c.controller_kind, c.ts_s, c.q_order,
                       delay_taps(c.delay_samples).size, c.observed)
                by_key.setdefault(key, []).append(i)
        self._groups = [_DobGroup(rows, [configs[i] for i in rows])
                        for rows in by_key.values()]
        self.reset()

    def reset(self) -> None:
        """Zero state and controller copies; v(-1) = v(-2) := v(0) at the next update."""
        for g in self._groups:
            g.reset()
        self._primed = False

    @property
    def w_out(self) -> np.ndarray:
        """Q stages [x_1(k) .. x_n(k)] of the last update, padded, shape (n_runs, n_nodes)."""
        out = np.zeros((self.n_runs, self.n_nodes))
        for g in self._groups:
            out[g.rows, :g.n] = np.stack(g.x, axis=1)
        return out

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_NL(k), f_hat(k)) of every run, V."""
        f_hat = np.zeros(self.n_runs)
        for g in self._groups:
            y, d = y_um[g.rows], d_um[g.rows]
            v = y - d if g.use_e else y
            v1, v2 = (g.v1, g.v2) if self._primed else (v, v)
            r = ((v - v1) - (v1 - v2)) * g.kappa
            for tap, u in zip(g.taps, g.u, strict=True):
                r = r - tap * u
            x = []
            prev = r
            for xi in g.x:
                prev = g.a * xi + g.b * prev
                x.append(prev)
            u_l = g.ctrl.update(y, d)
            g.x = x
            g.u = [u_l - prev, *g.u[:-1]]
            g.v2, g.v1 = v1, v
            f_hat[g.rows] = prev
        self._primed = True
        return -f_hat, f_hat

