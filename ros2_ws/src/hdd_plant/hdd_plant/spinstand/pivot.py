"""Peng's pivot law carried over to the spin stand: one hold interval of the pivot
(:func:`pivot_interval`, parabolic sub-steps with located velocity zeros), its small-signal
linearisation, and the bias/friction scaling the studies use.

The law's coefficients and stick checks are :class:`hdd_plant.peng.PivotLaw`
(:func:`hdd_plant.peng.peng_law` with ``scaling`` 'torque' or 'volt'). Units: um, s, V;
accelerations in um/s^2. No ROS imports.
"""

from __future__ import annotations

from hdd_plant.peng import PivotLaw

__all__ = ['STUDY_PIVOT_SCALING', 'pivot_interval', 'pivot_linearisation']

# Peng's bias spring -0.02887 atan(0.5886 y_bar) V has the small-signal stiffness
# 2.35e8 * 0.02887 * 0.5886 = 3.99e6 1/s^2 under 'torque' (a 318 Hz spring on this actuator),
# 2.84e5 1/s^2 under 'volt' (85 Hz). The four calibrated numbers were fitted without it;
# at 318 Hz it moves the stand's crossover to 1525 Hz and its -3 dB error-rejection bandwidth
# from 772 Hz to 878 Hz (measured 880 Hz, paper 713.6 Hz) and lowers the measured peak to
# 13.4 dB, and it puts nonlinear variation of the actuator's response up to several hundred Hz
# where the paper's Fig. 6 shows it below 100 Hz. At 85 Hz the calibration holds (1464.8 Hz,
# 33.1 deg, 4.70 dB; measured peak 13.6 dB, bandwidth 781 Hz). docs/spinstand.md.
STUDY_PIVOT_SCALING = 'volt'
"""Bias/friction scaling of the studies (:class:`hdd_studies.spinstand.study.StudyConfig`):
'volt', the one under which the calibrated stand keeps its calibration and Fig. 6's
low-frequency nonlinearity. :class:`~hdd_plant.spinstand.SpinStandParams` and
:class:`~hdd_plant.spinstand.SpinStandScenario` keep 'torque' as their default for single runs
and the graph (the batched and step-by-step loops share it)."""


def pivot_interval(law: PivotLaw, state: list, u: float, ku: float, n: int, h: float,
                   ys: list, vs: list, i0: int) -> int:
    """Advance the pivot over one hold interval of ``n`` sub-steps of length ``h``.

    Within a sub-step the acceleration is frozen at its explicit-midpoint value (second order
    in h; the pivot's own dynamics, bias spring ~320 Hz and viscous pole ~45 Hz, are slow
    against h of a few us), so the motion is a parabola and a velocity zero inside the sub-step
    is located exactly: t* = -v/a. There the stick check of
    (10)-(11) is made with u0 = u and y0 = y_bar(t*); on break-away the pivot slides on for the
    rest of the sub-step with the sliding law at v = 0+ in the direction of T_e. With friction
    and bias off the scheme is exact (constant acceleration). The stick checks at the interval
    start are those of :class:`hdd_plant.model.VcmPlant`.

    Parameters
    ----------
    law : PivotLaw
        Coefficients.
    state : list
        ``[y, v, s, stuck, t_s]`` (um, um/s, direction +-1, bool, um/s^2), updated in place.
    u : float
        Control input held over the interval, V (enters cyu and T_s).
    ku : float
        Input acceleration K u + w, um/s^2.
    n : int
        Number of sub-steps.
    h : float
        Sub-step length, s.
    ys, vs : list
        Node buffers; nodes ``i0 + 1 .. i0 + n`` are written.
    i0 : int
        Index of the interval's first node.

    Returns
    -------
    int
        Velocity zeros inside the interval.
    """
    y, v, s, stuck, t_s = state
    zeros = 0
    if not law.friction:
        hh = 0.5 * h
        for i in range(i0 + 1, i0 + n + 1):
            a0 = law.acceleration(y, v, ku, 0.0, 1.0)
            a = law.acceleration(y + hh * v, v + hh * a0, ku, 0.0, 1.0)
            y = y + h * (v + 0.5 * h * a)
            v = v + h * a
            ys[i] = y
            vs[i] = v
        state[0], state[1] = y, v
        return 0
    cyu = law.cyu_um_s2_per_um_v * u
    fc = law.fc_um_s2
    if stuck:
        stuck, s_new, t_s = law.break_away(y, u, cyu, ku, t_s)
        if not stuck:
            s = s_new
    elif v == 0.0:
        stuck, s_new, ts_new = law.zero_velocity(y, u, ku)
        if stuck:
            t_s = ts_new
        else:
            s = s_new
    hh = 0.5 * h
    for i in range(i0 + 1, i0 + n + 1):
        if not stuck:
            a0 = law.acceleration(y, v, ku, cyu, s)
            a = law.acceleration(y + hh * v, v + hh * a0, ku, cyu, s)
            v1 = v + h * a
            if v1 * s > 0.0:
                y = y + h * (v + 0.5 * h * a)
                v = v1
            else:
                t = -v / a if a != 0.0 else 0.0
                y = y + t * (v + 0.5 * t * a)
                zeros += 1
                stk, s_new, ts_new = law.zero_velocity(y, u, ku)
                if stk:
                    stuck, t_s, v = True, ts_new, 0.0
                else:
                    s = s_new
                    r = h - t
                    a2 = law.t_e(y, ku) - (abs(cyu * y) + fc) * s
                    y = y + 0.5 * r * r * a2
                    v = r * a2
        ys[i] = y
        vs[i] = v
    state[:] = [y, v, s, stuck, t_s]
    return zeros


def pivot_linearisation(law: PivotLaw) -> tuple[float, float]:
    """Small-signal pivot of Peng's law at the track centre: (stiffness 1/s^2, damping 1/s).

    ``ydd_bar = K u - k y_bar - c yd_bar`` for small y_bar while sliding: k = -kb cb, the
    slope of the bias spring -kb atan(cb y_bar) at 0 (its natural frequency sqrt(k) / 2 pi),
    and c the viscous coefficient. The Coulomb and stick terms have no small-signal
    linearisation and are left out.
    """
    return (-law.kb_um_s2 * law.cb_per_um if law.bias else 0.0,
            law.cd_per_s if law.friction else 0.0)
