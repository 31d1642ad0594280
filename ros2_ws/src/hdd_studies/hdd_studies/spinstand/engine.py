"""Batched engine: many independent closed-loop runs advanced as one numpy state.

Each class here is the vectorised twin of a step-by-step core object, written operation by
operation in the same order, so that run i of a batch reproduces the step-by-step loop sample
for sample (to rounding: numpy's ``arctan``/``exp`` may differ from ``math``'s in the last bit;
``tests/test_spinstand_engine.py`` bounds the difference):

==========================  =====================================================
batched                     step-by-step
==========================  =====================================================
:class:`BatchSpinStand`     :class:`hdd_plant.spinstand.SpinStandPlant`
:class:`BatchPeng`          :class:`hdd_plant.model.VcmPlant`
:class:`BatchSos`           :class:`hdd_controller.linear.SosController`
:class:`BatchPid`           :class:`hdd_controller.linear.PidController`
:class:`BatchRbf`           :class:`hdd_nn.rbf.RbfCompensator` (one config per run)
==========================  =====================================================

State arrays have shape (n_runs,) (or (n_runs, m)). The spin stand's stick-slip friction is
vectorised per run: masks select the runs that stick, break away or cross zero velocity, and
its parabolic sub-steps locate velocity zeros in closed form. :class:`BatchPeng` is
:class:`hdd_plant.batch.BatchVcmPlant`, which vectorises the Peng plant and hands the rare
switching sub-steps to the scalar plant's event code. Units: um, s, V, um/s^2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from hdd_controller.linear import PidController, SosController
from hdd_nn.rbf import RbfConfig
from hdd_plant.batch import BatchVcmPlant
from hdd_plant.model import PlantParams
from hdd_plant.spinstand import (
    SPINSTAND_SECTIONS,
    PivotLaw,
    SpinDisk,
    SpinStandParams,
    flex_matrix,
    peng_law,
)

__all__ = ['BatchPeng', 'BatchPid', 'BatchRbf', 'BatchSos', 'BatchSpinStand', 'run_batch']


def _sign(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, 1.0, -1.0)


def _acc_vec(law: PivotLaw, y, v, ku, cyu, s):
    """Vectorised :meth:`PivotLaw.acceleration` (same operation order)."""
    kb, cb = law.kb_um_s2, law.cb_per_um
    if law.bias and law.friction:
        return (ku + kb * np.arctan(cb * y)
                - (np.abs(cyu * y + law.cvv_per_um * v * v) + law.fc_um_s2) * s
                - law.cd_per_s * v)
    if law.friction:
        return ku - (np.abs(cyu * y + law.cvv_per_um * v * v) + law.fc_um_s2) * s \
            - law.cd_per_s * v
    if law.bias:
        return ku + kb * np.arctan(cb * y)
    return ku + 0.0 * y


def _t_e_vec(law: PivotLaw, y, ku):
    return ku + law.kb_um_s2 * np.arctan(law.cb_per_um * y) if law.bias else ku


# --------------------------------------------------------------------------------------------
# Plants
# --------------------------------------------------------------------------------------------

_LAW_COEFFICIENTS = ('kb_um_s2', 'cb_per_um', 'cyu_um_s2_per_um_v', 'syu_um_s2_per_um_v',
                     'cvv_per_um', 'fc_um_s2', 'cd_per_s', 's0_um_s2')


class _LawVec:
    """The coefficients of one :class:`PivotLaw` per run: a float where every run shares it,
    else an array of shape (n_runs,). Same attribute names, so :func:`_acc_vec` takes either.
    """

    def __init__(self, laws: Sequence[PivotLaw]) -> None:
        self.bias, self.friction = laws[0].bias, laws[0].friction
        for name in _LAW_COEFFICIENTS:
            vals = [getattr(law, name) for law in laws]
            setattr(self, name, vals[0] if all(v == vals[0] for v in vals)
                    else np.array(vals))
        self.per_run = any(isinstance(getattr(self, n), np.ndarray) for n in _LAW_COEFFICIENTS)

    def take(self, idx: np.ndarray) -> _LawVec:
        """The coefficients of runs ``idx`` (self if every run shares them)."""
        if not self.per_run:
            return self
        out = object.__new__(_LawVec)
        out.bias, out.friction, out.per_run = self.bias, self.friction, True
        for name in _LAW_COEFFICIENTS:
            setattr(out, name, _at(getattr(self, name), idx))
        return out


def _at(x, idx: np.ndarray):
    """x[idx] of a per-run array, x itself if shared (a float)."""
    return x[idx] if isinstance(x, np.ndarray) else x


def _shared_or_array(values: Sequence[float]):
    """values[0] if all equal, else an array (the arithmetic per element is the same)."""
    return values[0] if all(v == values[0] for v in values) else np.array(values, dtype=float)


_DISK_FIELDS = tuple(f.name for f in dataclasses.fields(SpinStandParams)
                     if f.name not in ('gain_um_s2_per_v', 'disturbance', 'substeps'))


def _disk_key(p: SpinStandParams) -> tuple:
    """What :class:`SpinDisk` draws from: every field but the integration's, and K only
    through the torque scale."""
    return tuple(getattr(p, f) for f in _DISK_FIELDS) + (p.torque_scale,)


class BatchSpinStand:
    """Vectorised :class:`~hdd_plant.spinstand.SpinStandPlant` for runs of one structure.

    Parameters
    ----------
    params : sequence of SpinStandParams, length n_runs
        One per run. All must share ts_s, substeps, disturbance, pivot scaling and delay (the
        structure of the integration); seeds, disturbance switches, amplitudes, the
        measurement and the gain K (with the law coefficients that scale with it) may differ.
    n_steps : int
        Samples the runs will be advanced (the disturbance sequences are drawn up front).
    """

    def __init__(self, params: Sequence[SpinStandParams], n_steps: int) -> None:
        params = list(params)
        if not params:
            raise ValueError('need at least one run')
        p0 = params[0]
        shared = ('ts_s', 'substeps', 'disturbance', 'pivot_scaling', 'delay_s')
        for p in params[1:]:
            for name in shared:
                if getattr(p, name) != getattr(p0, name):
                    raise ValueError(f'all runs must share {name}; got {getattr(p, name)!r} '
                                     f'and {getattr(p0, name)!r}')
        self.params = params
        self.n_runs = len(params)
        self.n_steps = int(n_steps)
        self.ts_s = p0.ts_s
        self._kg = _shared_or_array([p.gain_um_s2_per_v for p in params])
        laws = {}
        for p in params:
            g = p.gain_um_s2_per_v
            if g not in laws:
                laws[g] = peng_law(p0.disturbance, g, p0.pivot_scaling)
        self._law = _LawVec([laws[p.gain_um_s2_per_v] for p in params])
        self._law_at = self._law.take
        self._n1, self._h1, self._n2, self._h2 = p0.pieces
        pieces = (self._h1,) * self._n1 + (self._h2,) * self._n2
        self._mat_t = np.ascontiguousarray(flex_matrix(SPINSTAND_SECTIONS, pieces).T)
        self._nx = self._mat_t.shape[1] - 1
        self._m = self._n1 + self._n2
        self._delay = p0.delay_s
        # Sample-major (n_steps + 1, n_runs): a sample's row is contiguous. One draw of
        # n_steps + 1 samples per run: its first n_steps torque values are those of a draw of
        # n_steps (the streams are sequential), so this equals SpinStandPlant's sequence.
        # Runs that differ only in K (readings of the input unit, 'torque' scaling) or not at
        # all (configurations meeting the same realisation) share one draw.
        n = self.n_steps + 1
        draws: dict[tuple, int] = {}
        idx = np.empty(self.n_runs, dtype=int)
        for i, p in enumerate(params):
            idx[i] = draws.setdefault(_disk_key(p), len(draws))
        seqs = np.empty((3, n, len(draws)))
        done = set()
        for i, p in enumerate(params):
            j = int(idx[i])
            if j not in done:
                done.add(j)
                seqs[0, :, j], seqs[1, :, j], seqs[2, :, j] = SpinDisk(p).sequences(n)
        self._rro, self._wind, self._noise = (np.ascontiguousarray(q[:, idx]) for q in seqs)
        self.reset()

    def reset(self) -> None:
        """Every run at rest at the origin (stuck with friction), sample index 0."""
        n = self.n_runs
        law = self._law
        self.y_pivot = np.zeros(n)
        self.v_pivot = np.zeros(n)
        self.s = np.ones(n)
        self.stuck = np.full(n, law.friction)
        self.t_s = np.zeros(n) + (law.syu_um_s2_per_um_v * abs(0.0 * 0.0) + law.s0_um_s2)
        self._z = np.zeros((n, self._nx + 2 * (self._m + 1)))
        self._u_prev = np.zeros(n)
        self.head = np.zeros(n)
        self.f_true = np.zeros(n)
        self.zeros = 0
        self.k = 0

    @property
    def y_um(self) -> np.ndarray:
        """Measured y(k) of every run, shape (n_runs,), um."""
        k = self.k
        return self.head + self._rro[k] + self._noise[k]

    def _interval(self, u, ku, n, h, i0) -> None:
        law = self._law
        z = self._z
        nx, m1 = self._nx, self._m + 1
        y, v, s, stuck, t_s = self.y_pivot, self.v_pivot, self.s, self.stuck, self.t_s
        hh = 0.5 * h
        if not law.friction:
            for i in range(i0 + 1, i0 + n + 1):
                a0 = _acc_vec(law, y, v, ku, 0.0, 1.0)
                a = _acc_vec(law, y + hh * v, v + hh * a0, ku, 0.0, 1.0)
                y = y + h * (v + 0.5 * h * a)
                v = v + h * a
                z[:, nx + i] = y
                z[:, nx + m1 + i] = v
            self.y_pivot, self.v_pivot = y, v
            return
        cyu = law.cyu_um_s2_per_um_v * u
        fc = law.fc_um_s2
        syu, s0 = law.syu_um_s2_per_um_v, law.s0_um_s2
        if stuck.any():
            te = _t_e_vec(law, y, ku)
            ate = np.abs(te)
            brk = stuck & (ate > t_s)
            unstick = brk & (ate - (np.abs(cyu * y) + fc) > 0.0)
            restick = brk & ~unstick
            s = np.where(unstick, _sign(te), s)
            t_s = np.where(restick, syu * np.abs(u * y) + s0, t_s)
            stuck = stuck & ~unstick
            at_rest = ~self.stuck & (v == 0.0)
        else:
            at_rest = v == 0.0
        if at_rest.any():
            te = _t_e_vec(law, y, ku)
            tsn = syu * np.abs(u * y) + s0
            stk = at_rest & (np.abs(te) <= tsn)
            t_s = np.where(stk, tsn, t_s)
            s = np.where(at_rest & ~stk, _sign(te), s)
            stuck = stuck | stk
        any_stuck = bool(stuck.any())
        for i in range(i0 + 1, i0 + n + 1):
            a0 = _acc_vec(law, y, v, ku, cyu, s)
            a = _acc_vec(law, y + hh * v, v + hh * a0, ku, cyu, s)
            v1 = v + h * a
            fwd = v1 * s > 0.0
            y_new = y + h * (v + 0.5 * h * a)  # sliding on; stuck runs and events below
            v_new = v1
            if any_stuck:
                np.copyto(y_new, y, where=stuck)
                np.copyto(v_new, v, where=stuck)
                ev = np.flatnonzero(~(fwd | stuck))
            else:
                ev = np.flatnonzero(~fwd)
            if ev.size:  # velocity zeros inside the sub-step: the few runs where they occur
                lw = self._law_at(ev)
                ye0, ve, ae = y[ev], v[ev], a[ev]
                ue, kue, cyue = _at(u, ev), _at(ku, ev), _at(cyu, ev)
                with np.errstate(divide='ignore', invalid='ignore'):
                    t = np.where(ae != 0.0, -ve / ae, 0.0)
                ye = ye0 + t * (ve + 0.5 * t * ae)
                te = _t_e_vec(lw, ye, kue)
                tsn = lw.syu_um_s2_per_um_v * np.abs(ue * ye) + lw.s0_um_s2
                stk = np.abs(te) <= tsn
                s_e = _sign(te)
                r = h - t
                a2 = te - (np.abs(cyue * ye) + lw.fc_um_s2) * s_e
                y_new[ev] = np.where(stk, ye, ye + 0.5 * r * r * a2)
                v_new[ev] = np.where(stk, 0.0, r * a2)
                s = s.copy()
                s[ev] = np.where(stk, s[ev], s_e)
                t_s = t_s.copy()
                t_s[ev] = np.where(stk, tsn, t_s[ev])
                stuck = stuck.copy()
                stuck[ev] = stuck[ev] | stk
                any_stuck = any_stuck or bool(stk.any())
                self.zeros += int(ev.size)
            y, v = y_new, v_new
            z[:, nx + i] = y
            z[:, nx + m1 + i] = v
        self.y_pivot, self.v_pivot, self.s, self.stuck, self.t_s = y, v, s, stuck, t_s

    def step(self, u_v: np.ndarray) -> None:
        """Apply u(k) of every run (shape (n_runs,), V) and advance to k + 1."""
        if self.k >= self.n_steps:
            raise IndexError(f'all {self.n_steps} drawn samples are used')
        u = np.asarray(u_v, dtype=float)
        w = self._wind[self.k]
        kg = self._kg
        v_start = self.v_pivot
        nx, m1 = self._nx, self._m + 1
        z = self._z
        z[:, nx] = self.y_pivot
        z[:, nx + m1] = self.v_pivot
        if self._n1:
            self._interval(self._u_prev, kg * self._u_prev + w, self._n1, self._h1, 0)
        self._interval(u, kg * u + w, self._n2, self._h2, self._n1)
        out = z @ self._mat_t
        z[:, :nx] = out[:, :nx]
        self.head = out[:, nx].copy()
        if self._law.bias or self._law.friction:
            ts = self.ts_s
            u_mean = (self._delay * self._u_prev + (ts - self._delay) * u) / ts
            self.f_true = (self.v_pivot - v_start) / (kg * ts) - u_mean - w / kg
        self._u_prev = u
        self.k += 1


class BatchPeng(BatchVcmPlant):
    """Runs of :class:`hdd_plant.model.VcmPlant` behind the batched plant interface.

    This is :class:`hdd_plant.batch.BatchVcmPlant` (one numpy state for all runs; the rare
    sub-steps that cross a switch of the sliding law go to the scalar plant's own event code),
    under the name and signature ``(params, n_runs)`` the study uses.

    Parameters
    ----------
    params : PlantParams
        Shared by all runs.
    n_runs : int
        Number of runs.
    """

    def __init__(self, params: PlantParams, n_runs: int) -> None:
        super().__init__(params, n_runs)


# --------------------------------------------------------------------------------------------
# Controllers and the NN add-on
# --------------------------------------------------------------------------------------------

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
        self._coef = [tuple(_shared_or_array([r[j][i] for r in rows]) for i in range(5))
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


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------

RECORDABLE = ('y', 'd', 'u_linear', 'u_nn', 'f_hat', 'f_true', 'pivot', 'head', 'weights')


def run_batch(plant, controller, nn: BatchRbf | None, demand_um: np.ndarray, *,
              record: Sequence[str] = ('y', 'd'), y_add_um: np.ndarray | None = None,
              u_add_v: np.ndarray | None = None,
              weight_groups: Sequence[int] | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, np.ndarray]:
    """Advance every run of a batch through ``demand_um.shape[1]`` samples, in the loop order.

    Per sample k (docs/design.md): y = plant.y_um (+ y_add), u_L = controller(y, d),
    (u_NL, f_hat) = nn(y, d), plant.step(u_L + u_NL (+ u_add)).

    Parameters
    ----------
    plant : BatchSpinStand or BatchPeng
    controller : BatchSos or BatchPid
    nn : BatchRbf or None
    demand_um : ndarray, shape (n_runs, n_steps)
        d(k) of every run, um.
    record : sequence of str
        Signals to return, from :data:`RECORDABLE` ('y' is the measured y the loop used).
    y_add_um, u_add_v : ndarray, shape (n_runs, n_steps), optional
        Added to the measured y (um) and to the applied input (V) outside the plant (the
        Section 5 loop's run-out, noise and windage; the spin stand has them inside).
    weight_groups : sequence of int, length n_runs, optional
        Group index (0, 1, ...; -1: none) of every run: 'weights_mean' is then returned, the
        mean over each group's runs of w(k) (shape (n_groups, n_steps, n_nodes)), without
        holding every run's weights (averaged step responses of many runs).
    progress : callable, optional
        Called as ``progress(k, n_steps)`` every few hundred samples.

    Returns
    -------
    dict of str -> ndarray, shape (n_runs, n_steps)
        ('weights': shape (n_runs, n_steps, n_nodes), w(k) that produced u_NL(k), padded.)
    """
    bad = [r for r in record if r not in RECORDABLE]
    if bad:
        raise ValueError(f'cannot record {bad}; choose from {RECORDABLE}')
    n_runs, n_steps = demand_um.shape
    if plant.n_runs != n_runs:
        raise ValueError(f'plant has {plant.n_runs} runs, demand {n_runs}')
    if ('weights' in record or weight_groups is not None) and nn is None:
        raise ValueError('cannot record weights without an add-on')
    out = {r: np.empty((n_runs, n_steps)) for r in record if r != 'weights'}
    if 'weights' in record:
        out['weights'] = np.empty((n_runs, n_steps, nn.n_nodes))
    if weight_groups is not None:
        gid = np.asarray(weight_groups, dtype=int)
        if gid.shape != (n_runs,) or gid.min(initial=0) < -1:
            raise ValueError(f'weight_groups must give a group >= -1 for each of {n_runs} runs')
        n_groups = int(gid.max(initial=-1)) + 1
        order = np.argsort(gid, kind='stable')
        gs = gid[order]
        keep = order[gs >= 0]
        starts = np.searchsorted(gs[gs >= 0], np.arange(n_groups))
        counts = np.bincount(gid[gid >= 0], minlength=n_groups).astype(float)
        if np.any(counts == 0.0):
            raise ValueError('weight_groups: every group 0 .. max must have a run')
        w_mean = np.empty((n_groups, n_steps, nn.n_nodes))
        out['weights_mean'] = w_mean
        contiguous = bool(np.array_equal(keep, np.arange(keep.size)))
    zero = np.zeros(n_runs)
    rec = {r: out[r] for r in record}
    every = max(1, n_steps // 200)
    for k in range(n_steps):
        y = plant.y_um
        if y_add_um is not None:
            y = y + y_add_um[:, k]
        d = demand_um[:, k]
        u_l = controller.update(y, d)
        if nn is not None:
            u_nl, f_hat = nn.update(y, d)
            u = u_l + u_nl
        else:
            u_nl = f_hat = zero
            u = u_l + 0.0
        if u_add_v is not None:
            u = u + u_add_v[:, k]
        if 'y' in rec:
            rec['y'][:, k] = y
        if 'd' in rec:
            rec['d'][:, k] = d
        if 'u_linear' in rec:
            rec['u_linear'][:, k] = u_l
        if 'u_nn' in rec:
            rec['u_nn'][:, k] = u_nl
        if 'f_hat' in rec:
            rec['f_hat'][:, k] = f_hat
        if 'pivot' in rec:
            rec['pivot'][:, k] = plant.y_pivot
        if 'weights' in rec:
            rec['weights'][:, k, :] = nn.w_out
        if weight_groups is not None:
            wk = nn.w_out[:keep.size] if contiguous else nn.w_out[keep]
            w_mean[:, k, :] = np.add.reduceat(wk, starts, axis=0) / counts[:, None]
        if 'head' in rec:
            rec['head'][:, k] = getattr(plant, 'head', plant.y_um)
        plant.step(u)
        if 'f_true' in rec:
            rec['f_true'][:, k] = plant.f_true
        if progress is not None and (k % every == 0 or k == n_steps - 1):
            progress(k + 1, n_steps)
    return out
