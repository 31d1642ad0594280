"""Many runs of the Peng plant :class:`hdd_plant.model.VcmPlant` advanced as one numpy state.

:class:`BatchVcmPlant` is the vectorised twin of :class:`~hdd_plant.model.VcmPlant`: run i of a
batch reproduces a ``VcmPlant`` stepped with the same inputs, sample for sample (to rounding:
numpy's ``arctan`` may differ from ``math.atan`` in the last bit and the G_r product sums in
another order; ``tests/core/test_batch_peng.py`` bounds the difference at 1e-9 um).

How it stays equal to the scalar plant without a second copy of Peng's law:

* the coefficients are the module constants of :mod:`hdd_plant.model` (imported, not
  repeated), and the RK4 stages below are the scalar ``_make_rk4`` stages written with arrays
  in the same operation order;
* the common case, a sub-step in which no switch of the sliding law occurs (the velocity keeps
  its sign and the argument of the |.| keeps its sign), is taken for all moving runs at once;
* the stick check of a stuck run at a sample boundary (``VcmPlant._break_away``) is
  vectorised over the stuck runs;
* the rare cases, a sub-step that crosses a switch or a velocity exactly zero at a sample
  boundary, are handed run by run to the scalar plant's own event code
  (``VcmPlant._resolve``, ``_zero_velocity``, ``_kink_sign_at_rest``) on a scratch
  :class:`VcmPlant` loaded with that run's state. That code locates the switch by regula
  falsi and is the reference; it is called, never mirrored.

A 1 um step of the Section 5 loop hands over a few tens of sub-steps per run out of 600
samples; everything else is numpy on arrays of shape (n_runs,). Units: um, s, V, um/s^2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from hdd_common.batching import shared_or_array
from hdd_plant.flex import FlexDiscretisation
from hdd_plant.model import PlantParams, VcmPlant
from hdd_plant.peng import PivotLaw
from hdd_plant.spinstand import SPINSTAND_SECTIONS, SpinDisk, SpinStandParams, flex_matrix

# Drive-to-drive coefficients (gain, law, flexible modes) come from each run's PlantParams; the
# switches of bias and friction are this class's own (``params.disturbance``).
__all__ = ['BatchVcmPlant', 'rowwise_product']


def _sign(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, 1.0, -1.0)


def rowwise_product(z: np.ndarray, mats_t: np.ndarray) -> np.ndarray:
    """Row i of the result is ``z[i] @ mats_t[i]``, summed over the columns in their order.

    Element-wise arithmetic only (no BLAS), so every row's bits depend on that row alone, not
    on how many rows there are (a BLAS product's may).

    Parameters
    ----------
    z : ndarray, shape (n_runs, n_cols)
    mats_t : ndarray, shape (n_runs, n_cols, n_out)

    Returns
    -------
    ndarray, shape (n_runs, n_out)
    """
    out = z[:, 0, None] * mats_t[:, 0, :]
    for j in range(1, z.shape[1]):
        out += z[:, j, None] * mats_t[:, j, :]
    return out


class BatchVcmPlant:
    """``n_runs`` independent :class:`~hdd_plant.model.VcmPlant`, of one ``PlantParams`` or of
    one per run.

    Parameters
    ----------
    params : PlantParams or sequence of PlantParams
        One shared by all runs (then ``n_runs``), or one per run (a population of drives).
        Runs must share the sample period, sub-steps and disturbance switch; gain, bias and
        friction levels and the flexible modes may differ.
    n_runs : int
        Number of runs (>= 1) with one shared ``params``; with a sequence, omitted or its
        length.

    Attributes
    ----------
    y_pivot, v_pivot : ndarray, shape (n_runs,)
        Pivot position y_bar (um) and velocity yd_bar (um/s) at t_k.
    stuck : ndarray of bool, shape (n_runs,)
        Stick phase of (10) at t_k.
    t_s : ndarray, shape (n_runs,)
        Break-away threshold T_s (um/s^2) from the last sticking.
    f_true : ndarray, shape (n_runs,)
        Mean f_V of the last interval, V (:attr:`VcmPlant.f_true_v`).
    handed_over : int
        Sub-steps resolved by the scalar event code since reset (all runs).

    Notes
    -----
    With one shared ``params`` G_r of every run is one matrix product (BLAS: the last bits of
    a row may depend on how many rows the batch has). With one ``params`` per run, each run's
    G_r is advanced row by row in a fixed order, so a run's result does not depend on the
    other runs of its batch, nor on how many there are: a population split into chunks of any
    size gives the same bits.
    """

    def __init__(self, params: PlantParams | Sequence[PlantParams] | None = None,
                 n_runs: int | None = None) -> None:
        per_run = params is not None and not isinstance(params, PlantParams)
        if per_run:
            runs = list(params)
            if not runs or (n_runs is not None and n_runs != len(runs)):
                raise ValueError(f'need one PlantParams per run, got {len(runs)} for '
                                 f'n_runs {n_runs!r}')
            n_runs = len(runs)
        else:
            n_runs = 1 if n_runs is None else n_runs
        if isinstance(n_runs, bool) or int(n_runs) != n_runs or n_runs < 1:
            raise ValueError(f'n_runs must be an integer >= 1, got {n_runs!r}')
        self.n_runs = int(n_runs)
        if not per_run:
            runs = [params if params is not None else PlantParams()] * self.n_runs
        p0 = runs[0]
        for p in runs[1:]:
            for name in ('ts_s', 'substeps', 'disturbance'):
                if getattr(p, name) != getattr(p0, name):
                    raise ValueError(f'all runs must share {name}; got {getattr(p, name)!r} '
                                     f'and {getattr(p0, name)!r}')
        self.params = p0
        self.run_params = runs
        dist = p0.disturbance
        self._bias = dist in ('bias', 'full')
        self._friction = dist in ('friction', 'full')
        self._n = int(p0.substeps)
        self.ts_s = float(p0.ts_s)
        self._h = self.ts_s / self._n
        self._kg = shared_or_array([p.gain_um_s2_per_v for p in runs])
        laws: dict[PlantParams, object] = {}  # law() validates: once per distinct drive
        for p in runs:
            if p not in laws:
                laws[p] = p.law()
        self._law = _LawVec([laws[p] for p in runs])
        # Scratch scalar plants (one per distinct drive) whose event methods resolve the rare
        # sub-steps; run i's is self._scalars[self._drive[i]].
        drives: dict[PlantParams, int] = {}
        self._drive = [drives.setdefault(p, len(drives)) for p in runs]
        self._scalars = [VcmPlant(p) for p in drives]
        flex = [FlexDiscretisation(self.ts_s, self._n, p.sections()) for p in drives]
        self._nx = flex[0].n_states
        self._mat_t = np.ascontiguousarray(flex[0].matrix.T)
        # Per run: (n_runs, columns, outputs), the matrix of each run's drive.
        self._mats_t = np.ascontiguousarray(
            np.stack([flex[j].matrix.T for j in self._drive])) if per_run else None
        self.reset()

    @property
    def _scalar(self) -> VcmPlant:
        return self._scalars[0]

    def reset(self) -> None:
        """Every run at rest at the origin (stuck with friction), sample index 0."""
        n = self.n_runs
        self.y_pivot = np.zeros(n)
        self.v_pivot = np.zeros(n)
        self.s = np.ones(n)
        self.stuck = np.full(n, self._friction)
        self.t_s = np.zeros(n) + self._law.s0_um_s2
        self._z = np.zeros((n, self._mat_t.shape[0]))
        self.head = np.zeros(n)
        self.f_true = np.zeros(n)
        self.zeros = 0
        self.handed_over = 0
        self.k = 0

    # --- read-only views matching VcmPlant ------------------------------------------------
    @property
    def y_um(self) -> np.ndarray:
        """Measured y(k) of every run, shape (n_runs,), um."""
        return self.head

    @property
    def velocity_zero_count(self) -> int:
        """Pivot velocity zeros located since reset, all runs."""
        return self.zeros

    # --- dynamics --------------------------------------------------------------------------
    def _rk4(self, y, v, h, ku, cyu, s, q):
        """Arrays through the stages of ``hdd_plant.model._make_rk4`` (same operation order)."""
        hh = 0.5 * h
        h6 = h / 6.0
        if not (self._bias or self._friction):
            return y + h * (v + 0.5 * h * ku), v + h * ku
        law = self._law
        if not self._friction:
            kb, cb = law.kb_um_s2, law.cb_per_um

            def acc(yy, vv):
                return ku + kb * np.arctan(cb * yy)
        else:
            qs = q * s
            qcyu = qs * cyu
            qcvv = qs * law.cvv_per_um
            fcs = law.fc_um_s2 * s
            kbias = law.kb_um_s2 if self._bias else 0.0
            cbias = law.cb_per_um if self._bias else 0.0
            cd = law.cd_per_s

            def acc(yy, vv):
                return (ku + kbias * np.arctan(cbias * yy) - qcyu * yy - qcvv * vv * vv - fcs
                        - cd * vv)
        a1 = acc(y, v)
        y2 = y + hh * v
        v2 = v + hh * a1
        a2 = acc(y2, v2)
        y3 = y + hh * v2
        v3 = v + hh * a2
        a3 = acc(y3, v3)
        y4 = y + h * v3
        v4 = v + h * a3
        a4 = acc(y4, v4)
        return (y + h6 * (v + 2.0 * (v2 + v3) + v4),
                v + h6 * (a1 + 2.0 * (a2 + a3) + a4))

    def _load_scalar(self, i: int, s_sample: np.ndarray) -> VcmPlant:
        # The scalar plant's _s is the direction at the start of the sample's motion: its
        # _zero_velocity returns it for a run that sticks.
        sc = self._scalars[self._drive[i]]
        sc._s = float(s_sample[i])
        sc._t_s = float(self.t_s[i])
        sc._zeros = 0
        return sc

    def step(self, u_v: np.ndarray) -> None:
        """Hold u(k) of every run (shape (n_runs,), V) over [t_k, t_k+1) and advance.

        Raises
        ------
        ValueError
            If ``u_v`` has the wrong shape or a non-finite entry.
        """
        u = np.asarray(u_v, dtype=float)
        if u.shape != (self.n_runs,):
            raise ValueError(f'u_v must have shape ({self.n_runs},), got {u.shape}')
        if not np.all(np.isfinite(u)):
            bad = int(np.nonzero(~np.isfinite(u))[0][0])
            raise ValueError(f'u_v must be finite, got u_v[{bad}] = {u[bad]!r}')
        n, h, nx = self._n, self._h, self._nx
        z = self._z
        y = self.y_pivot.copy()
        v = self.v_pivot.copy()
        v_start = self.v_pivot
        ku = self._kg * u
        cyu = self._law.cyu_um_s2_per_um_v * u
        z[:, nx] = y
        z[:, nx + n + 1] = v
        if not self._friction:
            for i in range(1, n + 1):
                y, v = self._rk4(y, v, h, ku, cyu, 1.0, 1.0)
                z[:, nx + i] = y
                z[:, nx + n + 1 + i] = v
        else:
            y, v = self._friction_interval(u, ku, cyu, y, v)
        out = z @ self._mat_t if self._mats_t is None else rowwise_product(z, self._mats_t)
        z[:, :nx] = out[:, :nx]
        self.head = out[:, nx].copy()
        if self._bias or self._friction:
            self.f_true = (v - v_start) / (self._kg * self.ts_s) - u
        self.y_pivot = y
        self.v_pivot = v
        self.k += 1

    def _friction_interval(self, u, ku, cyu, y, v):
        n, h, nx = self._n, self._h, self._nx
        z = self._z
        s, stuck, t_s = self.s.copy(), self.stuck.copy(), self.t_s.copy()
        was_stuck = stuck.copy()
        law = self._law
        cvv = law.cvv_per_um
        if was_stuck.any():
            # VcmPlant._break_away, vectorised over the stuck runs.
            te = ku + law.kb_um_s2 * np.arctan(law.cb_per_um * y) if self._bias else ku
            ate = np.abs(te)
            brk = stuck & (ate > t_s)
            unstick = brk & (ate - (np.abs(cyu * y) + law.fc_um_s2) > 0.0)
            restick = brk & ~unstick
            s = np.where(unstick, _sign(te), s)
            t_s = np.where(restick, law.syu_um_s2_per_um_v * np.abs(u * y) + law.s0_um_s2,
                           t_s)
            stuck &= ~unstick
        # A velocity zero exactly on t_k (not stuck): the scalar stick decision.
        for i in np.nonzero(~was_stuck & (v == 0.0))[0].tolist():
            sc = self._load_scalar(i, self.s)
            stuck[i], s[i] = sc._zero_velocity(float(y[i]), float(u[i]), float(ku[i]))
            t_s[i] = sc._t_s
        mov = ~stuck
        s_sample = s.copy()
        # Sign q of the |.| argument, re-taken at t_k (u has changed).
        q = np.where(cyu * y + cvv * v * v >= 0.0, 1.0, -1.0)
        for i in np.nonzero(mov & (v == 0.0))[0].tolist():
            q[i] = self._scalars[self._drive[i]]._kink_sign_at_rest(
                float(y[i]), float(ku[i]), float(cyu[i]), float(s[i]))
        for j in range(1, n + 1):
            if mov.any():
                y1, v1 = self._rk4(y, v, h, ku, cyu, s, q)
                ok = (v1 * s > 0.0) & ((cyu * y1 + cvv * v1 * v1) * q > 0.0)
                y = np.where(mov & ok, y1, y)
                v = np.where(mov & ok, v1, v)
                for i in np.nonzero(mov & ~ok)[0].tolist():
                    sc = self._load_scalar(i, s_sample)
                    yi, vi, si, qi, sti = sc._resolve(
                        float(y[i]), float(v[i]), h, float(u[i]), float(ku[i]),
                        float(cyu[i]), float(s[i]), float(q[i]), float(y1[i]), float(v1[i]))
                    y[i], v[i], s[i], q[i] = yi, vi, si, qi
                    t_s[i] = sc._t_s
                    self.zeros += sc._zeros
                    self.handed_over += 1
                    if sti:
                        stuck[i] = True
                        mov[i] = False
            z[:, nx + j] = y
            z[:, nx + n + 1 + j] = np.where(stuck, 0.0, v)
        v = np.where(stuck, 0.0, v)
        self.s, self.stuck, self.t_s = s, stuck, t_s
        return y, v


# --------------------------------------------------------------------------------------------
# The spin stand
# --------------------------------------------------------------------------------------------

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


_DISK_FIELDS = tuple(f.name for f in dataclasses.fields(SpinStandParams)
                     if f.name not in ('gain_um_s2_per_v', 'disturbance', 'substeps',
                                       'bias_scale', 'friction_scale', 'mode_frequency_scales',
                                       'mode_damping_scales'))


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
    rowwise : bool
        Advance each run's flexible modes row by row with its own matrix (its own mode scales,
        bias and friction may then differ too), so that a run's bits do not depend on the
        other runs of the batch (:func:`rowwise_product`); default False: one BLAS product of
        the stand's modes for every run (the runs must then share the modes).
    """

    def __init__(self, params: Sequence[SpinStandParams], n_steps: int,
                 rowwise: bool = False) -> None:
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
        self._kg = shared_or_array([p.gain_um_s2_per_v for p in params])
        def drive(p):  # what the law and the modes depend on beyond the shared structure
            return (p.gain_um_s2_per_v, p.bias_scale, p.friction_scale,
                    p.mode_frequency_scales, p.mode_damping_scales)

        if not rowwise:
            for p in params:
                if drive(p)[1:] != drive(p0)[1:]:
                    raise ValueError('runs of other bias, friction or modes need rowwise=True')
        laws = {}
        for p in params:
            if drive(p) not in laws:
                laws[drive(p)] = p.law()
        self._law = _LawVec([laws[drive(p)] for p in params])
        self._law_at = self._law.take
        self._n1, self._h1, self._n2, self._h2 = p0.pieces
        pieces = (self._h1,) * self._n1 + (self._h2,) * self._n2
        self._mat_t = np.ascontiguousarray(flex_matrix(SPINSTAND_SECTIONS, pieces).T)
        self._mats_t = None
        if rowwise:
            mats: dict[tuple, np.ndarray] = {}
            for p in params:
                if drive(p)[3:] not in mats:
                    mats[drive(p)[3:]] = flex_matrix(p.sections(), pieces).T
            self._mats_t = np.ascontiguousarray(np.stack([mats[drive(p)[3:]] for p in params]))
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
        out = z @ self._mat_t if self._mats_t is None else rowwise_product(z, self._mats_t)
        z[:, :nx] = out[:, :nx]
        self.head = out[:, nx].copy()
        if self._law.bias or self._law.friction:
            ts = self.ts_s
            u_mean = (self._delay * self._u_prev + (ts - self._delay) * u) / ts
            self.f_true = (self.v_pivot - v_start) / (kg * ts) - u_mean - w / kg
        self._u_prev = u
        self.k += 1
