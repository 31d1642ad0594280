"""The spin-stand plant u(k) -> y(k): delayed input, pivot under Peng's law carried over,
flexibility, and the disk's disturbances.

Each sample is split at t_k + tau, where u(k-1) gives way to u(k). Within a sub-step the pivot
moves on a parabola (:func:`hdd_plant.spinstand.pivot.pivot_interval`); G_r is driven exactly by
the cubic Hermite interpolant of the pivot trajectory (:func:`hdd_plant.flex.flex_matrix`, as in
:class:`hdd_plant.model.VcmPlant`). Units: um, s, V; accelerations in um/s^2. No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_plant.flex import flex_matrix
from hdd_plant.spinstand.disk import SpinDisk
from hdd_plant.spinstand.params import SpinStandParams
from hdd_plant.spinstand.pivot import pivot_interval

__all__ = ['SpinStandPlant']


class SpinStandPlant:
    """The spin-stand plant u(k) -> y(k), interface of :class:`hdd_plant.model.VcmPlant`.

    Parameters
    ----------
    params : SpinStandParams
        Plant, disturbance switches and seed.

    Notes
    -----
    After :meth:`reset` the pivot rests at the origin (stuck when friction is modelled), the
    delayed input u(-1) = 0, and y(0) = r(0) + n(0).
    """

    def __init__(self, params: SpinStandParams | None = None) -> None:
        self.params = params if params is not None else SpinStandParams()
        p = self.params
        self._k_gain = p.gain_um_s2_per_v
        self._law = p.law()
        self._n1, self._h1, self._n2, self._h2 = p.pieces
        pieces = (self._h1,) * self._n1 + (self._h2,) * self._n2
        self._mat = flex_matrix(p.sections(), pieces)
        self._nx = self._mat.shape[0] - 1
        self._m = self._n1 + self._n2
        self._ys = [0.0] * (self._m + 1)
        self._vs = [0.0] * (self._m + 1)
        self._disk = SpinDisk(p)
        self.reset()

    def reset(self) -> None:
        """Rest at the origin, disturbance realisation restarted, sample index 0."""
        self._state = [0.0, 0.0, 1.0, self._law.friction, self._law.static_threshold(0.0, 0.0)]
        self._x = np.zeros(self._nx)
        self._u_prev = 0.0
        self._k = 0
        self._zeros = 0
        self._f_true = 0.0
        self._w = 0.0
        self._disk.reset()
        self._head = 0.0
        self._rro = self._disk.rro_um(0)
        self._noise = self._disk.noise_um()

    # --- read-only state -------------------------------------------------------------------
    @property
    def y_um(self) -> float:
        """Measured position y(k) = head + run-out + noise, um."""
        return self._head + self._rro + self._noise

    @property
    def head_um(self) -> float:
        """Head position (G_r y_bar)(t_k) without run-out and noise, um."""
        return self._head

    @property
    def rro_um(self) -> float:
        """Run-out r(k) in the measurement, um."""
        return self._rro

    @property
    def noise_um(self) -> float:
        """Measurement noise n(k), um."""
        return self._noise

    @property
    def windage_v(self) -> float:
        """Windage of the last interval as an equivalent input, V (w / K)."""
        return self._w / self._k_gain

    @property
    def pivot_um(self) -> float:
        """Pivot position y_bar(t_k), um."""
        return self._state[0]

    @property
    def pivot_velocity_um_s(self) -> float:
        """Pivot velocity yd_bar(t_k), um/s (0.0 while stuck)."""
        return self._state[1]

    @property
    def stuck(self) -> bool:
        """True while the pivot sticks at t_k."""
        return bool(self._state[3])

    @property
    def f_true_v(self) -> float:
        """True f_V (bias + friction, windage excluded) of the last interval, mean, V."""
        return self._f_true

    @property
    def k(self) -> int:
        """Sample index of the current state."""
        return self._k

    @property
    def static_threshold_um_s2(self) -> float:
        """Break-away threshold T_s (um/s^2) in force, from u0, y0_bar at the last sticking."""
        return self._state[4]

    @property
    def velocity_zero_count(self) -> int:
        """Velocity zeros located inside intervals since reset."""
        return self._zeros

    # --- dynamics --------------------------------------------------------------------------
    def step(self, u_v: float) -> None:
        """Apply u(k) from t_k + tau (u(k-1) before), windage w(k); advance to k + 1.

        Parameters
        ----------
        u_v : float
            Control input, V (finite).
        """
        u = float(u_v)
        if not math.isfinite(u):
            raise ValueError(f'u_v must be finite, got {u_v!r}')
        w = self._disk.torque_um_s2(self._k)
        kg = self._k_gain
        st = self._state
        v_start = st[1]
        ys, vs = self._ys, self._vs
        ys[0] = st[0]
        vs[0] = st[1]
        if self._n1:
            self._zeros += pivot_interval(self._law, st, self._u_prev, kg * self._u_prev + w,
                                          self._n1, self._h1, ys, vs, 0)
        self._zeros += pivot_interval(self._law, st, u, kg * u + w, self._n2, self._h2, ys, vs,
                                      self._n1)
        out = self._mat @ np.concatenate([self._x, ys, vs])
        self._x = out[:-1]
        self._head = float(out[-1])
        p = self.params
        if self._law.bias or self._law.friction:
            u_mean = (p.delay_s * self._u_prev + (p.ts_s - p.delay_s) * u) / p.ts_s
            self._f_true = (st[1] - v_start) / (kg * p.ts_s) - u_mean - w / kg
        else:
            self._f_true = 0.0
        self._w = w
        self._u_prev = u
        self._k += 1
        self._rro = self._disk.rro_um(self._k)
        self._noise = self._disk.noise_um()
