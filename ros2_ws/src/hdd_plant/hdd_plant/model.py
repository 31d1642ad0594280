"""Nonlinear VCM actuator of Peng et al. (2005) as printed in eqs. (9)-(12) of the paper.

Units: micrometres (um), seconds (s), volts (V). The pivot G_p follows Peng's law (9)-(11),
``ydd_bar = K (u + f_V)`` with the bias force and the stick-slip friction T_f, stated once in
:mod:`hdd_plant.peng` (:class:`PivotLaw`, :func:`peng_law`; its names are re-exported here,
where they have always been imported from). The measured output is y = G_r y_bar with the
flexibility G_r of (12) (see :mod:`hdd_plant.flex`).

Between samples u is held (zero-order hold). The pivot is integrated with fixed RK4 sub-steps
in plain float arithmetic. The sliding law has two switches, the velocity reaching zero (stick
check, stick or reverse) and the argument of its |.| changing sign (a kink); both are located
inside a sub-step (regula falsi on the RK4 step length) and the sub-step is split there, so
RK4 keeps its fourth order and no switch smears over a step. G_r is driven exactly by the
cubic Hermite interpolant of (y_bar, yd_bar) at the sub-step nodes, one precomputed matrix
product per sample. Model, state machine and accuracy evidence: docs/plant.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hdd_common.scenario import DISTURBANCES
from hdd_common.stamps import check_ts_s
from hdd_plant.flex import GR_SECTIONS, FlexDiscretisation, Section, scaled_sections
from hdd_plant.peng import (
    BIAS_AMPLITUDE_V,
    BIAS_SLOPE_PER_UM,
    FRICTION_COULOMB_UM_S2,
    FRICTION_VISCOUS_PER_S,
    FRICTION_VV_PER_UM,
    FRICTION_YU_UM_S2_PER_UM_V,
    GAIN_UM_S2_PER_V,
    PIVOT_SCALINGS,
    STATIC_UM_S2,
    STATIC_YU_UM_S2_PER_UM_V,
    PivotLaw,
    bias_force_v,
    disturbance_force_v,
    peng_law,
    scaled_law,
    sliding_friction_v,
    static_threshold_um_s2,
)

__all__ = [
    'BIAS_AMPLITUDE_V', 'BIAS_SLOPE_PER_UM', 'DEFAULT_SUBSTEPS', 'FRICTION_COULOMB_UM_S2',
    'FRICTION_VISCOUS_PER_S', 'FRICTION_VV_PER_UM', 'FRICTION_YU_UM_S2_PER_UM_V',
    'GAIN_UM_S2_PER_V', 'PIVOT_SCALINGS', 'STATIC_UM_S2', 'STATIC_YU_UM_S2_PER_UM_V',
    'PivotLaw', 'PlantParams', 'VcmPlant', 'bias_force_v', 'disturbance_force_v', 'peng_law',
    'sliding_friction_v', 'static_threshold_um_s2',
]

#: RK4 sub-steps per sample: the smallest count whose output moves by < 0.5 % of the step
#: height when doubled (measured: <= 0.0052 % for 0.1-1 um steps, docs/plant.md).
DEFAULT_SUBSTEPS = 1

# Events in one sub-step beyond this mean a degenerate state; the cap only prevents a hang.
_MAX_EVENTS_PER_SUBSTEP = 8
_dot = np.dot


def _make_rk4(law: PivotLaw):
    """One classical RK4 step of the pivot under ``law`` (its coefficients and switches).

    The returned ``rk4(y, v, h, ku, cyu, s, q)`` advances (y_bar um, yd_bar um/s) by h seconds
    with ku = K u and cyu = 1.175e6 u held. Both switches of the sliding law are frozen for the
    step: the direction s = sign(yd_bar) and q = sign(1.175e6 y_bar u + 0.01 yd_bar^2), so
    |.| = q (.). The integrand is then a smooth polynomial in (y, v) (plus the smooth atan) and
    RK4 keeps its order; the caller splits the step wherever s or q would change. The
    acceleration is written out in each stage: this is the hot loop, and a nested call per
    stage costs about 40 % more.
    """
    bias, friction = law.bias, law.friction
    kb, cb, cvv, fc, cd, atan = (law.kb_um_s2, law.cb_per_um, law.cvv_per_um, law.fc_um_s2,
                                 law.cd_per_s, math.atan)

    if not (bias or friction):
        def rk4_exact(y, v, h, ku, cyu, s, q):
            # Constant acceleration: the exact solution (RK4 reproduces it anyway).
            return y + h * (v + 0.5 * h * ku), v + h * ku
        return rk4_exact

    if bias and not friction:
        def rk4_bias(y, v, h, ku, cyu, s, q):
            hh = 0.5 * h
            a1 = ku + kb * atan(cb * y)
            y2 = y + hh * v
            v2 = v + hh * a1
            a2 = ku + kb * atan(cb * y2)
            y3 = y + hh * v2
            v3 = v + hh * a2
            a3 = ku + kb * atan(cb * y3)
            y4 = y + h * v3
            v4 = v + h * a3
            a4 = ku + kb * atan(cb * y4)
            h6 = h / 6.0
            return (y + h6 * (v + 2.0 * (v2 + v3) + v4),
                    v + h6 * (a1 + 2.0 * (a2 + a3) + a4))
        return rk4_bias

    kbias = kb if bias else 0.0
    cbias = cb if bias else 0.0

    def rk4(y, v, h, ku, cyu, s, q):
        # sliding acceleration: ku + kb atan(cb y) - (q (cyu y + cvv v^2) + fc) s - cd v
        qs = q * s
        qcyu = qs * cyu
        qcvv = qs * cvv
        fcs = fc * s
        hh = 0.5 * h
        a1 = ku + kbias * atan(cbias * y) - qcyu * y - qcvv * v * v - fcs - cd * v
        y2 = y + hh * v
        v2 = v + hh * a1
        a2 = ku + kbias * atan(cbias * y2) - qcyu * y2 - qcvv * v2 * v2 - fcs - cd * v2
        y3 = y + hh * v2
        v3 = v + hh * a2
        a3 = ku + kbias * atan(cbias * y3) - qcyu * y3 - qcvv * v3 * v3 - fcs - cd * v3
        y4 = y + h * v3
        v4 = v + h * a3
        a4 = ku + kbias * atan(cbias * y4) - qcyu * y4 - qcvv * v4 * v4 - fcs - cd * v4
        h6 = h / 6.0
        return (y + h6 * (v + 2.0 * (v2 + v3) + v4),
                v + h6 * (a1 + 2.0 * (a2 + a3) + a4))

    return rk4


@dataclass(frozen=True)
class PlantParams:
    """Parameters of :class:`VcmPlant`.

    Parameters
    ----------
    ts_s : float
        Sample period in seconds (zero-order hold on u over each period).
    substeps : int
        RK4 sub-steps per sample for the pivot (also the number of Hermite pieces that drive
        G_r); switches inside a sub-step are located regardless. The default passes the
        refinement study of docs/plant.md with a margin of about 100.
    disturbance : str
        'none' (f_V = 0), 'bias' (atan term only), 'friction' (T_f only; T_e then excludes the
        atan term) or 'full'; see :data:`hdd_common.scenario.DISTURBANCES`.
    gain_um_s2_per_v : float
        Pivot gain K of (9), um/s^2 per V (a drive within tolerance of Peng's 2.35e8; the
        input-coupled friction terms follow it as Peng's 'torque' scaling,
        :func:`hdd_plant.peng.peng_law`).
    bias_scale, friction_scale : float
        Bias and friction of this drive as multiples of Peng's (>= 0;
        :func:`hdd_plant.peng.scaled_law`).
    mode_frequency_scales, mode_damping_scales : tuple of float
        Empty (the printed G_r of (12)) or one positive factor per section of (12): the
        frequency and pole damping of each flexible mode as multiples of the printed ones
        (:func:`hdd_plant.flex.scaled_sections`).

    The defaults are the paper's drive, bit for bit.
    """

    ts_s: float = 1e-4
    substeps: int = DEFAULT_SUBSTEPS
    disturbance: str = 'full'
    gain_um_s2_per_v: float = GAIN_UM_S2_PER_V
    bias_scale: float = 1.0
    friction_scale: float = 1.0
    mode_frequency_scales: tuple[float, ...] = ()
    mode_damping_scales: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        check_ts_s(self.ts_s)
        if (isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer))
                or self.substeps < 1):
            raise ValueError(f'substeps must be an integer >= 1, got {self.substeps!r}')
        if self.disturbance not in DISTURBANCES:
            raise ValueError(
                f'disturbance must be one of {", ".join(DISTURBANCES)}, '
                f'got {self.disturbance!r}')
        for name in ('gain_um_s2_per_v', 'bias_scale', 'friction_scale'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v < 0.0 or (v == 0.0 and name[0] == 'g'):
                raise ValueError(f'{name} must be a finite number '
                                 f'{"> 0" if name[0] == "g" else ">= 0"}, got {v!r}')
            object.__setattr__(self, name, float(v))
        for name in ('mode_frequency_scales', 'mode_damping_scales'):
            try:
                v = tuple(float(x) for x in getattr(self, name))
            except (TypeError, ValueError):
                raise ValueError(f'{name} must be a sequence of numbers, '
                                 f'got {getattr(self, name)!r}') from None
            object.__setattr__(self, name, v)
        self.sections()  # validates the mode scales

    def sections(self) -> tuple[Section, ...]:
        """G_r of this drive: the sections of (12) with its mode scales."""
        return scaled_sections(GR_SECTIONS, self.mode_frequency_scales, self.mode_damping_scales)

    def law(self) -> PivotLaw:
        """Peng's law of this drive: its disturbance switch, gain, bias and friction levels."""
        return scaled_law(peng_law(self.disturbance, self.gain_um_s2_per_v),
                          self.bias_scale, self.friction_scale)


class VcmPlant:
    """The sampled VCM plant u(k) -> y(k): pivot G_p with f_V, then flexibility G_r.

    Parameters
    ----------
    params : PlantParams
        Sample period, sub-steps and disturbance switch.

    Notes
    -----
    State after :meth:`reset`: pivot at rest at the origin, G_r at rest, and (when friction is
    modelled) stuck with T_s = 1.65e4 um/s^2 from u0 = y0 = 0. Without friction ('none',
    'bias') the pivot never sticks and :attr:`stuck` is always False.
    """

    __slots__ = (
        'params', '_law', '_rk4', '_bias', '_friction', '_n', '_h', '_ts', '_flex', '_nx', '_mat',
        '_z', '_z_next', '_out', '_out_next', '_ys', '_vs', '_y', '_v', '_s', '_stuck', '_t_s',
        '_y_meas', '_f_true', '_k', '_zeros', '_gain',
    )

    def __init__(self, params: PlantParams | None = None) -> None:
        self.params = params if params is not None else PlantParams()
        self._law = self.params.law()
        self._gain = self.params.gain_um_s2_per_v
        self._bias = self._law.bias
        self._friction = self._law.friction
        self._rk4 = _make_rk4(self._law)
        self._n = int(self.params.substeps)
        self._ts = float(self.params.ts_s)
        self._h = self._ts / self._n
        self._flex = FlexDiscretisation(self._ts, self._n, self.params.sections())
        self._nx = self._flex.n_states
        self._mat = self._flex.matrix
        self._z = np.zeros(self._mat.shape[1])
        self._z_next = np.zeros(self._mat.shape[1])
        # Contiguous views receiving [x, y] of the product for each buffer.
        self._out = self._z[:self._nx + 1]
        self._out_next = self._z_next[:self._nx + 1]
        self._ys = [0.0] * (self._n + 1)
        self._vs = [0.0] * (self._n + 1)
        self.reset()

    def reset(self) -> None:
        """Return to rest at the origin (stuck if friction is modelled), sample index 0."""
        self._y = 0.0
        self._v = 0.0
        self._s = 1.0
        self._stuck = self._friction
        self._t_s = self._law.static_threshold(0.0, 0.0)
        self._z[:] = 0.0
        self._z_next[:] = 0.0
        self._y_meas = 0.0
        self._f_true = 0.0
        self._k = 0
        self._zeros = 0

    # --- read-only state -------------------------------------------------------------------
    @property
    def y_um(self) -> float:
        """Measured head position y(k) = (G_r y_bar)(t_k) in um."""
        return self._y_meas

    @property
    def pivot_um(self) -> float:
        """Pivot position y_bar(t_k) in um."""
        return self._y

    @property
    def pivot_velocity_um_s(self) -> float:
        """Pivot velocity yd_bar(t_k) in um/s (exactly 0.0 while stuck)."""
        return self._v

    @property
    def f_true_v(self) -> float:
        """True f_V of the last interval [t_{k-1}, t_k) as its mean, in volts.

        Equal to (yd_bar(t_k) - yd_bar(t_{k-1})) / (K ts) - u(k-1), i.e. the RK4 quadrature of
        f_V along the integrated trajectory; -u while stuck; 0 for 'none' and after reset.
        """
        return self._f_true

    @property
    def stuck(self) -> bool:
        """True while the pivot is in the stick phase of (10) at t_k."""
        return self._stuck

    @property
    def k(self) -> int:
        """Sample index of the current state (0 after reset)."""
        return self._k

    @property
    def static_threshold_um_s2(self) -> float:
        """Break-away threshold T_s (um/s^2) in force, from u0, y0_bar at the last sticking."""
        return self._t_s

    @property
    def velocity_zero_count(self) -> int:
        """Number of pivot velocity zeros located inside intervals since reset."""
        return self._zeros

    # --- dynamics --------------------------------------------------------------------------
    def step(self, u_v: float) -> None:
        """Hold ``u_v`` over [t_k, t_{k+1}) and advance to sample k + 1.

        Parameters
        ----------
        u_v : float
            Control input in volts (finite).

        Raises
        ------
        ValueError
            If ``u_v`` is not finite.
        """
        u = float(u_v)
        if not math.isfinite(u):
            raise ValueError(f'u_v must be finite, got {u_v!r}')
        y = self._y
        v = v_start = self._v
        ys, vs, n, h, rk4 = self._ys, self._vs, self._n, self._h, self._rk4
        ku = self._gain * u
        law = self._law
        cyu = law.cyu_um_s2_per_um_v * u
        cvv = law.cvv_per_um
        ys[0] = y
        vs[0] = v
        if self._friction:
            if self._stuck:
                self._break_away(y, u, ku, cyu)
            elif v == 0.0:
                # A velocity zero landed exactly on t_k: decide it with the new input.
                self._stuck, self._s = self._zero_velocity(y, u, ku)
            if self._stuck:
                for i in range(1, n + 1):
                    ys[i] = y
                    vs[i] = 0.0
            else:
                s = self._s
                # u has changed, so the sign q of the |.| argument is re-taken at t_k.
                arg = cyu * y + cvv * v * v
                q = self._kink_sign_at_rest(y, ku, cyu, s) if v == 0.0 else (
                    1.0 if arg >= 0.0 else -1.0)
                stuck = False
                for i in range(1, n + 1):
                    if not stuck:
                        y1, v1 = rk4(y, v, h, ku, cyu, s, q)
                        if v1 * s > 0.0 and (cyu * y1 + cvv * v1 * v1) * q > 0.0:
                            y, v = y1, v1
                        else:
                            y, v, s, q, stuck = self._resolve(
                                y, v, h, u, ku, cyu, s, q, y1, v1)
                    ys[i] = y
                    vs[i] = v
                self._s = s
                self._stuck = stuck
        else:
            for i in range(1, n + 1):
                y, v = rk4(y, v, h, ku, cyu, 1.0, 1.0)
                ys[i] = y
                vs[i] = v
        # G_r: one product [x(k+1), y(k+1)] = M [x(k), nodes]; double-buffered so the product
        # writes the next input vector's state slots in place (no allocation, no copy).
        z_in, z_out, out = self._z, self._z_next, self._out_next
        z_in[self._nx:] = ys + vs
        _dot(self._mat, z_in, out=out)
        self._y_meas = z_out.item(self._nx)
        self._z, self._z_next, self._out_next = z_out, z_in, self._out
        self._out = out
        self._f_true = (v - v_start) / (self._gain * self._ts) - u \
            if (self._bias or self._friction) \
            else 0.0
        self._y = y
        self._v = v
        self._k += 1

    def _t_e(self, y: float, ku: float) -> float:
        """Driving acceleration T_e of (10) in um/s^2 (atan term only when bias is modelled)."""
        return self._law.t_e(y, ku)

    def _break_away(self, y: float, u: float, ku: float, cyu: float) -> None:
        """Stick check at a sample boundary (u has just changed; y_bar is frozen)."""
        stuck, s, self._t_s = self._law.break_away(y, u, cyu, ku, self._t_s)
        if not stuck:
            self._stuck = False
            self._s = s

    def _zero_velocity(self, y: float, u: float, ku: float) -> tuple[bool, float]:
        """Stick check at an instant of zero velocity: (stuck, direction)."""
        stuck, s, t_s = self._law.zero_velocity(y, u, ku)
        if stuck:
            self._t_s = t_s
            return True, self._s
        return False, s

    def _kink_sign_at_rest(self, y: float, ku: float, cyu: float, s: float) -> float:
        """Sign q of 1.175e6 y_bar u + 0.01 yd_bar^2 just after motion starts from rest.

        At yd_bar = 0 the argument is cyu y_bar; if that is exactly 0 (y_bar = 0, e.g. leaving
        the origin, or u = 0) its sign for t -> 0+ follows from y_bar ~ a0 t^2/2 and
        yd_bar ~ a0 t with the sliding acceleration a0 at 0+: arg ~ a0 (cyu/2 + 0.01 a0) t^2.
        """
        arg = cyu * y
        if arg != 0.0:
            return 1.0 if arg > 0.0 else -1.0
        law = self._law
        a0 = law.t_e(y, ku) - law.fc_um_s2 * s
        return -1.0 if a0 * (0.5 * cyu + law.cvv_per_um * a0) < 0.0 else 1.0

    def _resolve(self, y, v, rem, u, ku, cyu, s, q, y1, v1):
        """Finish a sub-step of length ``rem`` from (y, v) whose RK4 step crossed a switch.

        Two switches exist: the velocity reaching zero (then the stick check, and either the
        rest of the sample stuck or motion on in the direction of T_e) and the argument of the
        |.| in (10) changing sign (a kink of the acceleration: q flips, nothing else). Each is
        located, the sub-step is split there, and the remainder integrated afresh; whichever
        comes first is handled first.

        Returns
        -------
        tuple
            (y_bar um, yd_bar um/s, s, q, stuck) at the end of the sub-step.
        """
        rk4 = self._rk4
        cvv = self._law.cvv_per_um
        for _ in range(_MAX_EVENTS_PER_SUBSTEP):
            if v1 * s > 0.0 and (cyu * y1 + cvv * v1 * v1) * q > 0.0:
                return y1, v1, s, q, False
            if v1 * s <= 0.0:
                tau, yz, _ = self._locate(y, v, rem, ku, cyu, s, q, y1, v1, False)
                if cyu * yz * q >= 0.0:
                    # No kink before the zero (at yd_bar = 0 the argument is cyu y_bar).
                    rem -= tau
                    y, v = yz, 0.0
                    self._zeros += 1
                    stuck, s = self._zero_velocity(y, u, ku)
                    if stuck:
                        return y, 0.0, s, q, True
                    q = self._kink_sign_at_rest(y, ku, cyu, s)
                    if rem <= 0.0:
                        return y, 0.0, s, q, False
                    y1, v1 = rk4(y, 0.0, rem, ku, cyu, s, q)
                    continue
                # The kink comes first: bracket it on (0, tau].
                y1, v1 = yz, 0.0
                rem_k = tau
            else:
                rem_k = rem
            tau, y, v = self._locate(y, v, rem_k, ku, cyu, s, q, y1, v1, True)
            rem -= tau
            q = -q
            if rem <= 0.0:
                return y, v, s, q, False
            y1, v1 = rk4(y, v, rem, ku, cyu, s, q)
        # Not reached for this friction law (T_s exceeds sliding friction at 0+, kinks are
        # isolated); a state that keeps switching in place is treated as stuck.
        self._t_s = self._law.static_threshold(u, y)
        return y, 0.0, s, q, True

    def _locate(self, y, v, rem, ku, cyu, s, q, y1, v1, kink):
        """First root on (0, rem] of a switching function along one RK4 step of length tau.

        g(tau) is s * yd_bar (``kink`` False) or q * (cyu y_bar + 0.01 yd_bar^2) (``kink``
        True) after one RK4 step of length tau from (y, v): a smooth function of tau (a
        polynomial without the atan term), so Illinois regula falsi converges in a few steps.
        (y1, v1) is the state at tau = rem, where g <= 0.

        Returns
        -------
        tuple
            (tau s, y_bar um, yd_bar um/s) at the root, on its far side (g <= 0) unless g is
            already below 1e-10 of its starting value.
        """
        rk4 = self._rk4
        cvv = self._law.cvv_per_um
        if kink:
            def g(yy, vv):
                return q * (cyu * yy + cvv * vv * vv)
        else:
            def g(yy, vv):
                return s * vv
        lo, glo = 0.0, g(y, v)
        hi, ghi, yhi, vhi = rem, g(y1, v1), y1, v1
        if ghi == 0.0:
            return rem, y1, v1
        if glo <= 0.0:
            # Starting on the switch (e.g. leaving rest): find a point on the near side.
            t = rem
            for _ in range(60):
                t *= 0.5
                yt, vt = rk4(y, v, t, ku, cyu, s, q)
                gt = g(yt, vt)
                if gt > 0.0:
                    lo, glo = t, gt
                    break
                hi, ghi, yhi, vhi = t, gt, yt, vt
            else:
                return 0.0, y, v
        # For the velocity, zeroing a residual eps shifts y_bar by at most eps * ts, and 1e-10
        # of the starting speed is far below any sampled effect; the bracket bound stops ties.
        g_tol = 1e-10 * glo
        t_tol = 1e-13 * rem
        side = 0
        for _ in range(100):
            if hi - lo <= t_tol:
                break
            tau = (lo * ghi - hi * glo) / (ghi - glo)
            if not lo < tau < hi:
                tau = 0.5 * (lo + hi)
            yt, vt = rk4(y, v, tau, ku, cyu, s, q)
            gt = g(yt, vt)
            if gt > 0.0:
                if gt <= g_tol:
                    return tau, yt, vt
                lo, glo = tau, gt
                if side == -1:
                    ghi *= 0.5
                side = -1
            else:
                hi, ghi, yhi, vhi = tau, gt, yt, vt
                if gt >= -g_tol:
                    break
                if side == 1:
                    glo *= 0.5
                side = 1
        return hi, yhi, vhi
