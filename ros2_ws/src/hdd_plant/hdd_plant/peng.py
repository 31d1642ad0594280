"""Peng's pivot law (9)-(11) as printed in the paper, and its carry-over to other actuators.

Units: micrometres (um), seconds (s), volts (V). The pivot G_p is

    ydd_bar = K (u + f_V),  K = 2.35e8 um/s^2/V,
    f_V = -0.02887 atan(0.5886 y_bar) + T_f,

with the stick-slip friction T_f of (10)-(11) (all friction terms below are accelerations in
um/s^2; 4.255e-9 in (10) is 1/K, so T_f in volts is the bracket divided by K). The coefficients
are stated once, in :class:`PivotLaw`, with its stick checks; :func:`peng_law` builds it for an
actuator of any gain (the spin stand's, :mod:`hdd_plant.spinstand`). The integrators that move
a pivot under it live with their plants (:mod:`hdd_plant.model`, :mod:`hdd_plant.spinstand`).
No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from hdd_common.scenario import DISTURBANCES

__all__ = [
    'BIAS_AMPLITUDE_V', 'BIAS_SLOPE_PER_UM', 'FRICTION_COULOMB_UM_S2', 'FRICTION_VISCOUS_PER_S',
    'FRICTION_VV_PER_UM', 'FRICTION_YU_UM_S2_PER_UM_V', 'GAIN_UM_S2_PER_V', 'PIVOT_SCALINGS',
    'STATIC_UM_S2', 'STATIC_YU_UM_S2_PER_UM_V', 'PivotLaw', 'bias_force_v', 'disturbance_force_v',
    'peng_law', 'scaled_law', 'sliding_friction_v', 'static_threshold_um_s2',
]

#: Pivot gain of (9), um/s^2 per V.
GAIN_UM_S2_PER_V = 2.35e8
#: Bias force -A atan(B y_bar): amplitude A in V and slope B in 1/um.
BIAS_AMPLITUDE_V = 0.02887
BIAS_SLOPE_PER_UM = 0.5886
#: Sliding friction of (10), accelerations in um/s^2:
#: [|C_yu y_bar u + C_vv yd_bar^2| + F_c] sign(yd_bar) + C_visc yd_bar.
FRICTION_YU_UM_S2_PER_UM_V = 1.175e6
FRICTION_VV_PER_UM = 0.01
FRICTION_COULOMB_UM_S2 = 15000.0
FRICTION_VISCOUS_PER_S = 282.6
#: Break-away threshold (11): T_s = S_yu |u0 y0_bar| + S_0, um/s^2.
STATIC_YU_UM_S2_PER_UM_V = 1.293e6
STATIC_UM_S2 = 1.65e4

_K = GAIN_UM_S2_PER_V
_CYU = FRICTION_YU_UM_S2_PER_UM_V
_CVV = FRICTION_VV_PER_UM
_FC = FRICTION_COULOMB_UM_S2
_CD = FRICTION_VISCOUS_PER_S


def bias_force_v(pivot_um: float) -> float:
    """Bias (flex-cable) part of f_V, -0.02887 atan(0.5886 y_bar), in volts."""
    return -BIAS_AMPLITUDE_V * math.atan(BIAS_SLOPE_PER_UM * pivot_um)


def sliding_friction_v(pivot_um: float, velocity_um_s: float, u_v: float) -> float:
    """Sliding branch of T_f in (10) (pivot velocity non-zero), in volts.

    Parameters
    ----------
    pivot_um : float
        Pivot position y_bar (um).
    velocity_um_s : float
        Pivot velocity yd_bar (um/s), non-zero.
    u_v : float
        Control input (V).

    Returns
    -------
    float
        T_f = -([|1.175e6 y_bar u + 0.01 yd_bar^2| + 15000] sign(yd_bar) + 282.6 yd_bar) / K.
    """
    v = velocity_um_s
    mag = abs(_CYU * pivot_um * u_v + _CVV * v * v) + _FC
    return -(math.copysign(mag, v) + _CD * v) / _K


def static_threshold_um_s2(u0_v: float, y0_um: float) -> float:
    """Break-away threshold T_s = 1.293e6 |u0 y0_bar| + 1.65e4 of (11), in um/s^2."""
    return _PENG.static_threshold(u0_v, y0_um)


def disturbance_force_v(
    pivot_um: float, velocity_um_s: float, u_v: float, disturbance: str = 'full'
) -> float:
    """f_V of (9)-(10) for a moving pivot (velocity non-zero), in volts.

    Parameters
    ----------
    pivot_um, velocity_um_s, u_v : float
        Pivot position (um), non-zero pivot velocity (um/s), input (V).
    disturbance : str
        One of :data:`hdd_common.scenario.DISTURBANCES`.

    Returns
    -------
    float
        The modelled part of f_V (0 for 'none').
    """
    f = 0.0
    if disturbance in ('bias', 'full'):
        f += bias_force_v(pivot_um)
    if disturbance in ('friction', 'full'):
        f += sliding_friction_v(pivot_um, velocity_um_s, u_v)
    return f


def _finite(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{name} must be a real number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


@dataclass(frozen=True)
class PivotLaw:
    """Coefficients of Peng's pivot law (10)-(11), written as accelerations, and its stick checks.

    The one statement of the law for both plants (:class:`hdd_plant.model.VcmPlant` with its
    event-located RK4, :class:`hdd_plant.spinstand.SpinStandPlant` with its parabolic
    sub-steps), whatever their integrators.

    ``ydd_bar = ku + kb atan(cb y) - (|cyu y + cvv v^2| + fc) sign(v) - cd v`` while sliding,
    with ``ku = K u + w`` and ``cyu = cyu_per_v u``; sticking while ``|T_e| <= T_s``,
    ``T_e = ku + kb atan(cb y)``, ``T_s = syu |u0 y0| + s0``.

    Parameters
    ----------
    bias, friction : bool
        Which terms are modelled.
    kb_um_s2 : float
        Bias amplitude, um/s^2 (negative: restoring).
    cb_per_um : float
        Bias slope, 1/um.
    cyu_um_s2_per_um_v, syu_um_s2_per_um_v : float
        Input-position coupling of sliding friction and of T_s, um/s^2 per um per V.
    cvv_per_um, fc_um_s2, cd_per_s, s0_um_s2 : float
        v^2 term (1/um), Coulomb level (um/s^2), viscous coefficient (1/s), static offset
        (um/s^2).
    """

    bias: bool
    friction: bool
    kb_um_s2: float
    cb_per_um: float
    cyu_um_s2_per_um_v: float
    syu_um_s2_per_um_v: float
    cvv_per_um: float = FRICTION_VV_PER_UM
    fc_um_s2: float = FRICTION_COULOMB_UM_S2
    cd_per_s: float = FRICTION_VISCOUS_PER_S
    s0_um_s2: float = STATIC_UM_S2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ('bias', 'friction'):
                object.__setattr__(self, f.name, bool(v))
            else:
                object.__setattr__(self, f.name, _finite(f.name, v))

    def static_threshold(self, u0: float, y0: float) -> float:
        """T_s = syu |u0 y0| + s0, um/s^2."""
        return self.syu_um_s2_per_um_v * abs(u0 * y0) + self.s0_um_s2

    def t_e(self, y: float, ku: float) -> float:
        """Driving acceleration T_e (input, windage and bias), um/s^2."""
        return ku + self.kb_um_s2 * math.atan(self.cb_per_um * y) if self.bias else ku

    def break_away(self, y: float, u: float, cyu: float, ku: float,
                   t_s: float) -> tuple[bool, float, float]:
        """Stick check of a stuck pivot when the input changes (y_bar frozen).

        The break-away branch of (10) acts at one instant and fixes the direction; the motion
        itself follows the sliding branch from yd_bar = 0+. If sliding friction at 0+ exceeds
        |T_e| (possible when |u| >> |u0|), the pivot re-sticks at once with u0 = u, y0 = y_bar.

        Parameters
        ----------
        y : float
            Pivot position y_bar, um.
        u : float
            The new input, V.
        cyu : float
            ``cyu_um_s2_per_um_v * u`` (the caller's, so the arithmetic is shared), um/s^2/um.
        ku : float
            Input acceleration K u (+ windage), um/s^2.
        t_s : float
            Threshold in force, um/s^2.

        Returns
        -------
        stuck : bool
        s : float
            Direction +-1 of the motion if it breaks away (else 0.0).
        t_s : float
            Threshold in force afterwards, um/s^2.
        """
        te = self.t_e(y, ku)
        if abs(te) <= t_s:
            return True, 0.0, t_s
        if abs(te) - (abs(cyu * y) + self.fc_um_s2) > 0.0:
            return False, (1.0 if te > 0.0 else -1.0), t_s
        return True, 0.0, self.static_threshold(u, y)

    def zero_velocity(self, y: float, u: float, ku: float) -> tuple[bool, float, float]:
        """Stick check at an instant of zero pivot velocity.

        T_s is taken from u0 = u and y0 = y_bar at this instant (kept while stuck). If the
        pivot moves on, T_s > sliding friction at 0+ guarantees it accelerates along T_e.

        Returns
        -------
        stuck : bool
        s : float
            Direction +-1 of T_e if it moves on (else 0.0).
        t_s : float
            The new threshold T_s, um/s^2.
        """
        te = self.t_e(y, ku)
        t_s = self.static_threshold(u, y)
        if abs(te) <= t_s:
            return True, 0.0, t_s
        return False, (1.0 if te > 0.0 else -1.0), t_s

    def acceleration(self, y: float, v: float, ku: float, cyu: float, s: float) -> float:
        """Sliding acceleration in direction s (s = +-1), um/s^2."""
        kb, cb = self.kb_um_s2, self.cb_per_um
        if self.bias and self.friction:
            return (ku + kb * math.atan(cb * y)
                    - (abs(cyu * y + self.cvv_per_um * v * v) + self.fc_um_s2) * s
                    - self.cd_per_s * v)
        if self.friction:
            return ku - (abs(cyu * y + self.cvv_per_um * v * v) + self.fc_um_s2) * s \
                - self.cd_per_s * v
        if self.bias:
            return ku + kb * math.atan(cb * y)
        return ku


def scaled_law(law: PivotLaw, bias_scale: float = 1.0, friction_scale: float = 1.0) -> PivotLaw:
    """``law`` of a drive whose bias and friction are ``bias_scale`` and ``friction_scale``
    times as strong: the bias amplitude, and every friction acceleration (the input-coupled
    terms, Coulomb, v^2, viscous and the break-away threshold) scaled; 1, 1: ``law`` itself.
    """
    b = _finite('bias_scale', bias_scale)
    f = _finite('friction_scale', friction_scale)
    if b < 0.0 or f < 0.0:
        raise ValueError(f'bias_scale and friction_scale must be >= 0, got {b!r}, {f!r}')
    if b == 1.0 and f == 1.0:
        return law
    return dataclasses.replace(
        law, kb_um_s2=law.kb_um_s2 * b, cyu_um_s2_per_um_v=law.cyu_um_s2_per_um_v * f,
        syu_um_s2_per_um_v=law.syu_um_s2_per_um_v * f, cvv_per_um=law.cvv_per_um * f,
        fc_um_s2=law.fc_um_s2 * f, cd_per_s=law.cd_per_s * f, s0_um_s2=law.s0_um_s2 * f)


PIVOT_SCALINGS = ('torque', 'volt')
"""How Peng's bias and friction are carried over to an actuator of another gain K."""


def peng_law(disturbance: str = 'full', gain_um_s2_per_v: float = GAIN_UM_S2_PER_V,
             scaling: str = 'torque') -> PivotLaw:
    """Peng's pivot law (10)-(11) carried over to an actuator of gain K.

    Parameters
    ----------
    disturbance : str
        One of :data:`hdd_common.scenario.DISTURBANCES` ('none', 'bias', 'friction', 'full').
    gain_um_s2_per_v : float
        K of the actuator, um/s^2 per V. At Peng's 2.35e8 both scalings give the coefficients
        above.
    scaling : str
        'torque' (default): every bias and friction acceleration is Peng's (the same torque per
        unit arm inertia); the input-coupled terms act on the Peng-equivalent input
        u_p = u K / 2.35e8 (the same VCM torque), so their coefficients scale with K / 2.35e8.
        'volt': f_V in volts is Peng's (bias and friction the same fraction of the drive
        signal), i.e. every acceleration scales with K / 2.35e8.

    Returns
    -------
    PivotLaw
    """
    if disturbance not in DISTURBANCES:
        raise ValueError(f'disturbance must be one of {", ".join(DISTURBANCES)}, '
                         f'got {disturbance!r}')
    if scaling not in PIVOT_SCALINGS:
        raise ValueError(f'scaling must be one of {", ".join(PIVOT_SCALINGS)}, '
                         f'got {scaling!r}')
    ratio = float(gain_um_s2_per_v) / GAIN_UM_S2_PER_V
    acc = 1.0 if scaling == 'torque' else ratio
    return PivotLaw(
        bias=disturbance in ('bias', 'full'), friction=disturbance in ('friction', 'full'),
        kb_um_s2=-GAIN_UM_S2_PER_V * BIAS_AMPLITUDE_V * acc, cb_per_um=BIAS_SLOPE_PER_UM,
        cyu_um_s2_per_um_v=FRICTION_YU_UM_S2_PER_UM_V * ratio,
        syu_um_s2_per_um_v=STATIC_YU_UM_S2_PER_UM_V * ratio,
        cvv_per_um=FRICTION_VV_PER_UM * acc, fc_um_s2=FRICTION_COULOMB_UM_S2 * acc,
        cd_per_s=FRICTION_VISCOUS_PER_S * acc, s0_um_s2=STATIC_UM_S2 * acc)


_PENG = peng_law()
"""Peng's law (10)-(11) as printed ('full', gain 2.35e8): the one copy the helpers above use."""
