"""Many runs of the Peng plant :class:`hdd_plant.model.VcmPlant` advanced as one numpy state.

:class:`BatchVcmPlant` is the vectorised twin of :class:`~hdd_plant.model.VcmPlant`: run i of a
batch reproduces a ``VcmPlant`` stepped with the same inputs, sample for sample (to rounding:
numpy's ``arctan`` may differ from ``math.atan`` in the last bit and the G_r product sums in
another order; ``tests/test_batch_peng.py`` bounds the difference at 1e-9 um).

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

import numpy as np

from hdd_plant.flex import FlexDiscretisation
from hdd_plant.model import GAIN_UM_S2_PER_V, PlantParams, VcmPlant, peng_law

# The coefficients of the one statement of Peng's law (hdd_plant.model.PivotLaw); the switches
# of bias and friction are this class's own (``params.disturbance``).
_LAW = peng_law('full')
_K = GAIN_UM_S2_PER_V
_KB, _CB = _LAW.kb_um_s2, _LAW.cb_per_um
_CYU, _SYU = _LAW.cyu_um_s2_per_um_v, _LAW.syu_um_s2_per_um_v
_CVV, _FC, _CD, _S0 = _LAW.cvv_per_um, _LAW.fc_um_s2, _LAW.cd_per_s, _LAW.s0_um_s2

__all__ = ['BatchVcmPlant']


def _sign(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0.0, 1.0, -1.0)


class BatchVcmPlant:
    """``n_runs`` independent :class:`~hdd_plant.model.VcmPlant` of one ``PlantParams``.

    Parameters
    ----------
    params : PlantParams
        Sample period, sub-steps and disturbance switch, shared by all runs.
    n_runs : int
        Number of runs (>= 1).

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
    """

    def __init__(self, params: PlantParams | None = None, n_runs: int = 1) -> None:
        self.params = params if params is not None else PlantParams()
        if isinstance(n_runs, bool) or int(n_runs) != n_runs or n_runs < 1:
            raise ValueError(f'n_runs must be an integer >= 1, got {n_runs!r}')
        self.n_runs = int(n_runs)
        dist = self.params.disturbance
        self._bias = dist in ('bias', 'full')
        self._friction = dist in ('friction', 'full')
        self._n = int(self.params.substeps)
        self.ts_s = float(self.params.ts_s)
        self._h = self.ts_s / self._n
        flex = FlexDiscretisation(self.ts_s, self._n)
        self._nx = flex.n_states
        self._mat_t = np.ascontiguousarray(flex.matrix.T)
        # Scratch scalar plant whose event methods resolve the rare sub-steps.
        self._scalar = VcmPlant(self.params)
        self.reset()

    def reset(self) -> None:
        """Every run at rest at the origin (stuck with friction), sample index 0."""
        n = self.n_runs
        self.y_pivot = np.zeros(n)
        self.v_pivot = np.zeros(n)
        self.s = np.ones(n)
        self.stuck = np.full(n, self._friction)
        self.t_s = np.full(n, _S0)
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
        if not self._friction:
            def acc(yy, vv):
                return ku + _KB * np.arctan(_CB * yy)
        else:
            qs = q * s
            qcyu = qs * cyu
            qcvv = qs * _CVV
            fcs = _FC * s
            kbias = _KB if self._bias else 0.0
            cbias = _CB if self._bias else 0.0

            def acc(yy, vv):
                return (ku + kbias * np.arctan(cbias * yy) - qcyu * yy - qcvv * vv * vv - fcs
                        - _CD * vv)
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
        sc = self._scalar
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
        ku = _K * u
        cyu = _CYU * u
        z[:, nx] = y
        z[:, nx + n + 1] = v
        if not self._friction:
            for i in range(1, n + 1):
                y, v = self._rk4(y, v, h, ku, cyu, 1.0, 1.0)
                z[:, nx + i] = y
                z[:, nx + n + 1 + i] = v
        else:
            y, v = self._friction_interval(u, ku, cyu, y, v)
        out = z @ self._mat_t
        z[:, :nx] = out[:, :nx]
        self.head = out[:, nx].copy()
        if self._bias or self._friction:
            self.f_true = (v - v_start) / (_K * self.ts_s) - u
        self.y_pivot = y
        self.v_pivot = v
        self.k += 1

    def _friction_interval(self, u, ku, cyu, y, v):
        n, h, nx = self._n, self._h, self._nx
        z = self._z
        s, stuck, t_s = self.s.copy(), self.stuck.copy(), self.t_s.copy()
        was_stuck = stuck.copy()
        if was_stuck.any():
            # VcmPlant._break_away, vectorised over the stuck runs.
            te = ku + _KB * np.arctan(_CB * y) if self._bias else ku
            ate = np.abs(te)
            brk = stuck & (ate > t_s)
            unstick = brk & (ate - (np.abs(cyu * y) + _FC) > 0.0)
            restick = brk & ~unstick
            s = np.where(unstick, _sign(te), s)
            t_s = np.where(restick, _SYU * np.abs(u * y) + _S0, t_s)
            stuck &= ~unstick
        # A velocity zero exactly on t_k (not stuck): the scalar stick decision.
        for i in np.nonzero(~was_stuck & (v == 0.0))[0].tolist():
            sc = self._load_scalar(i, self.s)
            stuck[i], s[i] = sc._zero_velocity(float(y[i]), float(u[i]), float(ku[i]))
            t_s[i] = sc._t_s
        mov = ~stuck
        s_sample = s.copy()
        # Sign q of the |.| argument, re-taken at t_k (u has changed).
        q = np.where(cyu * y + _CVV * v * v >= 0.0, 1.0, -1.0)
        for i in np.nonzero(mov & (v == 0.0))[0].tolist():
            q[i] = self._scalar._kink_sign_at_rest(float(y[i]), float(ku[i]), float(cyu[i]),
                                                   float(s[i]))
        for j in range(1, n + 1):
            if mov.any():
                y1, v1 = self._rk4(y, v, h, ku, cyu, s, q)
                ok = (v1 * s > 0.0) & ((cyu * y1 + _CVV * v1 * v1) * q > 0.0)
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
