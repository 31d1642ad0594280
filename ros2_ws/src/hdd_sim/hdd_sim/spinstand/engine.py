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
its parabolic sub-steps locate velocity zeros in closed form. :class:`BatchPeng` steps one
:class:`~hdd_plant.model.VcmPlant` per run (its event-located RK4 is not mirrored; see the
class). Units: um, s, V, um/s^2.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from hdd_controller.linear import PidController, SosController
from hdd_nn.rbf import RbfConfig
from hdd_plant.model import PlantParams, VcmPlant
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

class BatchSpinStand:
    """Vectorised :class:`~hdd_plant.spinstand.SpinStandPlant` for runs of one structure.

    Parameters
    ----------
    params : sequence of SpinStandParams, length n_runs
        One per run. All must share ts_s, substeps, disturbance, gain and delay (the plant
        structure); seeds, disturbance switches and amplitudes may differ.
    n_steps : int
        Samples the runs will be advanced (the disturbance sequences are drawn up front).
    """

    def __init__(self, params: Sequence[SpinStandParams], n_steps: int) -> None:
        params = list(params)
        if not params:
            raise ValueError('need at least one run')
        p0 = params[0]
        shared = ('ts_s', 'substeps', 'disturbance', 'pivot_scaling', 'gain_um_s2_per_v',
                  'delay_s')
        for p in params[1:]:
            for name in shared:
                if getattr(p, name) != getattr(p0, name):
                    raise ValueError(f'all runs must share {name}; got {getattr(p, name)!r} '
                                     f'and {getattr(p0, name)!r}')
        self.params = params
        self.n_runs = len(params)
        self.n_steps = int(n_steps)
        self.ts_s = p0.ts_s
        self._kg = p0.gain_um_s2_per_v
        self._law = peng_law(p0.disturbance, p0.gain_um_s2_per_v, p0.pivot_scaling)
        self._n1, self._h1, self._n2, self._h2 = p0.pieces
        pieces = (self._h1,) * self._n1 + (self._h2,) * self._n2
        self._mat_t = np.ascontiguousarray(flex_matrix(SPINSTAND_SECTIONS, pieces).T)
        self._nx = self._mat_t.shape[1] - 1
        self._m = self._n1 + self._n2
        self._delay = p0.delay_s
        self._rro = np.zeros((self.n_runs, self.n_steps + 1))
        self._wind = np.zeros((self.n_runs, self.n_steps))
        self._noise = np.zeros((self.n_runs, self.n_steps + 1))
        for i, p in enumerate(params):
            disk = SpinDisk(p)
            r, _, n = disk.sequences(self.n_steps + 1)
            disk.reset()
            _, w, _ = disk.sequences(self.n_steps)
            self._rro[i], self._wind[i], self._noise[i] = r, w, n
        self.reset()

    def reset(self) -> None:
        """Every run at rest at the origin (stuck with friction), sample index 0."""
        n = self.n_runs
        self.y_pivot = np.zeros(n)
        self.v_pivot = np.zeros(n)
        self.s = np.ones(n)
        self.stuck = np.full(n, self._law.friction)
        self.t_s = np.full(n, self._law.static_threshold(0.0, 0.0))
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
        return self.head + self._rro[:, k] + self._noise[:, k]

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
        if stuck.any():
            te = _t_e_vec(law, y, ku)
            ate = np.abs(te)
            brk = stuck & (ate > t_s)
            unstick = brk & (ate - (np.abs(cyu * y) + fc) > 0.0)
            restick = brk & ~unstick
            s = np.where(unstick, _sign(te), s)
            t_s = np.where(restick, law.syu_um_s2_per_um_v * np.abs(u * y) + law.s0_um_s2, t_s)
            stuck = stuck & ~unstick
            at_rest = ~self.stuck & (v == 0.0)
        else:
            at_rest = v == 0.0
        if at_rest.any():
            te = _t_e_vec(law, y, ku)
            tsn = law.syu_um_s2_per_um_v * np.abs(u * y) + law.s0_um_s2
            stk = at_rest & (np.abs(te) <= tsn)
            t_s = np.where(stk, tsn, t_s)
            s = np.where(at_rest & ~stk, _sign(te), s)
            stuck = stuck | stk
        for i in range(i0 + 1, i0 + n + 1):
            mov = ~stuck
            a0 = _acc_vec(law, y, v, ku, cyu, s)
            a = _acc_vec(law, y + hh * v, v + hh * a0, ku, cyu, s)
            v1 = v + h * a
            fwd = v1 * s > 0.0
            ok = mov & fwd
            ev = mov & ~fwd
            y_new = np.where(ok, y + h * (v + 0.5 * h * a), y)
            v_new = np.where(ok, v1, v)
            if ev.any():
                with np.errstate(divide='ignore', invalid='ignore'):
                    t = np.where(a != 0.0, -v / a, 0.0)
                ye = y + t * (v + 0.5 * t * a)
                te = _t_e_vec(law, ye, ku)
                tsn = law.syu_um_s2_per_um_v * np.abs(u * ye) + law.s0_um_s2
                stk = np.abs(te) <= tsn
                s_e = _sign(te)
                r = h - t
                a2 = te - (np.abs(cyu * ye) + fc) * s_e
                y_new = np.where(ev, np.where(stk, ye, ye + 0.5 * r * r * a2), y_new)
                v_new = np.where(ev, np.where(stk, 0.0, r * a2), v_new)
                s = np.where(ev & ~stk, s_e, s)
                t_s = np.where(ev & stk, tsn, t_s)
                stuck = stuck | (ev & stk)
                self.zeros += int(np.count_nonzero(ev))
            y, v = y_new, v_new
            z[:, nx + i] = y
            z[:, nx + m1 + i] = v
        self.y_pivot, self.v_pivot, self.s, self.stuck, self.t_s = y, v, s, stuck, t_s

    def step(self, u_v: np.ndarray) -> None:
        """Apply u(k) of every run (shape (n_runs,), V) and advance to k + 1."""
        if self.k >= self.n_steps:
            raise IndexError(f'all {self.n_steps} drawn samples are used')
        u = np.asarray(u_v, dtype=float)
        w = self._wind[:, self.k]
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


class BatchPeng:
    """Runs of :class:`hdd_plant.model.VcmPlant` behind the batched plant interface.

    The Peng plant's pivot locates two kinds of switch inside each RK4 sub-step (velocity
    zeros and kinks of the |.| term) by regula falsi; its state machine is the plant module's
    and is still being refined, so a vectorised mirror would drift from it. This class steps
    one :class:`VcmPlant` per run instead: identical samples by construction, at about
    10 us per run and sample (the 10 kHz loop is short; the 33 kHz spin stand, which dominates
    the study's time, is fully vectorised in :class:`BatchSpinStand`).

    Parameters
    ----------
    params : PlantParams
        Shared by all runs.
    n_runs : int
        Number of runs.
    """

    def __init__(self, params: PlantParams, n_runs: int) -> None:
        self.params = params
        self.n_runs = int(n_runs)
        self.ts_s = float(params.ts_s)
        self._plants = [VcmPlant(params) for _ in range(self.n_runs)]
        self.reset()

    def reset(self) -> None:
        """Every run at rest at the origin, sample index 0."""
        for p in self._plants:
            p.reset()
        self.f_true = np.zeros(self.n_runs)
        self.y_pivot = np.zeros(self.n_runs)
        self.k = 0

    @property
    def y_um(self) -> np.ndarray:
        """Measured y(k) of every run, shape (n_runs,), um."""
        return np.array([p.y_um for p in self._plants])

    @property
    def zeros(self) -> int:
        """Velocity zeros located since reset, all runs."""
        return sum(p.velocity_zero_count for p in self._plants)

    def step(self, u_v: np.ndarray) -> None:
        """Hold u of every run (shape (n_runs,), V) over one sample."""
        for p, u in zip(self._plants, np.asarray(u_v, dtype=float).tolist(), strict=True):
            p.step(u)
        self.f_true = np.array([p.f_true_v for p in self._plants])
        self.y_pivot = np.array([p.pivot_um for p in self._plants])
        self.k += 1


# --------------------------------------------------------------------------------------------
# Controllers and the NN add-on
# --------------------------------------------------------------------------------------------

class BatchSos:
    """Vectorised :class:`~hdd_controller.linear.SosController` (direct form II transposed).

    Parameters
    ----------
    controller : SosController
        The controller whose sections every run uses.
    n_runs : int
        Number of runs.
    """

    def __init__(self, controller: SosController, n_runs: int) -> None:
        sos = controller.sos
        self._coef = [tuple(float(c) for c in (r[0], r[1], r[2], r[4], r[5])) for r in sos]
        self.n_runs = int(n_runs)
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


class BatchRbf:
    """Vectorised :class:`~hdd_nn.rbf.RbfCompensator`, one configuration (or none) per run.

    Node sets are padded to the largest one with inert nodes (Gamma = 0, w = 0), which add
    exactly 0.0 to f_hat; a run without add-on is all inert nodes.

    Parameters
    ----------
    configs : sequence of RbfConfig or None, length n_runs
    """

    def __init__(self, configs: Sequence[RbfConfig | None]) -> None:
        configs = list(configs)
        self.n_runs = len(configs)
        nl = max([c.n_nodes for c in configs if c is not None], default=1)
        self.n_nodes = nl
        shape = (self.n_runs, nl)
        self._cy, self._cdy = np.zeros(shape), np.zeros(shape)
        self._sy2, self._sdy2 = np.ones(shape), np.ones(shape)
        self._gamma = np.zeros(shape)
        self._decay = np.ones(self.n_runs)
        self._sign = np.ones(self.n_runs)
        self.n_active = np.zeros(self.n_runs, dtype=int)
        for i, c in enumerate(configs):
            if c is None:
                continue
            m = c.n_nodes
            self.n_active[i] = m
            self._cy[i, :m] = c.centers_y_um
            self._cdy[i, :m] = c.centers_dy_um
            self._sy2[i, :m] = [w * w for w in c.widths_y_um]
            self._sdy2[i, :m] = [w * w for w in c.widths_dy_um]
            self._gamma[i, :m] = c.gamma
            self._decay[i] = 1.0 - c.sigma
            self._sign[i] = 1.0 if c.law == 'descent' else -1.0
        self._decay_col = self._decay[:, None]
        self.reset()

    def reset(self) -> None:
        """w(0) = 0 for every run; y(-1) := y(0) at the next update."""
        self.w = np.zeros((self.n_runs, self.n_nodes))
        self.w_out = self.w
        self._y_prev = np.zeros(self.n_runs)
        self._primed = False

    def update(self, y_um: np.ndarray, d_um: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_NL(k), f_hat(k)) of every run, V."""
        e = y_um - d_um
        dy = y_um - self._y_prev if self._primed else np.zeros_like(y_um)
        ge = self._sign * e
        a = e[:, None] - self._cy
        b = dy[:, None] - self._cdy
        s = np.exp(-(a * a) / self._sy2) * np.exp(-(b * b) / self._sdy2)
        ws = self.w * s
        f_hat = np.zeros(self.n_runs)
        for j in range(self.n_nodes):  # node order of the scalar sum
            f_hat = f_hat + ws[:, j]
        w_new = self._decay_col * self.w + (self._gamma * s) * ge[:, None]
        self.w_out = self.w
        self.w = w_new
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
    if 'weights' in record and nn is None:
        raise ValueError('cannot record weights without an add-on')
    out = {r: np.empty((n_runs, n_steps)) for r in record if r != 'weights'}
    if 'weights' in record:
        out['weights'] = np.empty((n_runs, n_steps, nn.n_nodes))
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
        if 'head' in rec:
            rec['head'][:, k] = getattr(plant, 'head', plant.y_um)
        plant.step(u)
        if 'f_true' in rec:
            rec['f_true'][:, k] = plant.f_true
        if progress is not None and (k % every == 0 or k == n_steps - 1):
            progress(k + 1, n_steps)
    return out
