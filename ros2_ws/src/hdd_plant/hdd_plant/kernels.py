"""Compiled kernels of the two plants: Peng's VCM plant and the Section 6 spin stand.

The scalar classes stay the reference (:class:`hdd_plant.model.VcmPlant`,
:class:`hdd_plant.spinstand.SpinStandPlant`; the nodes use them). These functions are their
statements for numba (:mod:`hdd_common.jit`): the same operations in the same order, so that
a kernel run reproduces the scalar plant bit for bit (``tests/core/test_kernels.py``); the
closed loops that call them are :mod:`hdd_studies.kernels`.

One run's state is a float array ``st`` of length :data:`N_STATE`:
``[y_bar um, yd_bar um/s, s, stuck (0/1), T_s um/s^2, head um, f_true V, velocity zeros,
u(k-1) V]`` (the spin stand's delayed input in the last slot) and the G_r input vector ``z``
of :class:`hdd_plant.flex.FlexDiscretisation`'s layout, ``[x(k), y_bar nodes, yd_bar nodes]``.
A run's law is a float array of length :data:`N_LAW` (:func:`law_row`): the gain K and the
coefficients of :class:`hdd_plant.peng.PivotLaw`, so every run of a batch may have its own
(a Monte Carlo population of drives); which terms are modelled (bias, friction) and the
integration (sub-steps, pieces) are shared by a batch. G_r is one matrix per run, picked from
a stack by index (runs of one drive share theirs).

The G_r product is BLAS ``dgemv`` of the matrix and ``z`` where bit-equality is wanted, as
``numpy.dot`` in the scalar plants: called directly (:data:`hdd_common.jit.DGEMV`, the routine
numba's ``numpy.dot`` calls, with its arguments), it gives the very sums numpy gets. A loop
over the rows (``blas=False``, :func:`flex_product`) is faster for a batch (no
call, no allocation per sample) and adds in another order: it differs from BLAS in the last
bits of y, and the trajectories stay within 1e-12 relative of the reference over the
Section 5 and 6 scenarios (measured in ``tests/core/test_kernels.py``). Units: um, s, V, um/s^2.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_common import jit
from hdd_common.jit import njit
from hdd_plant.peng import PivotLaw

__all__ = [
    'LAW_FIELDS', 'N_LAW', 'N_STATE', 'flex_product', 'law_row', 'peng_step', 'plant_reset',
    'spin_step',
]

#: The fields of a run's law row, in order (K first, then :class:`PivotLaw`'s coefficients).
LAW_FIELDS = ('gain_um_s2_per_v', 'kb_um_s2', 'cb_per_um', 'cyu_um_s2_per_um_v',
              'syu_um_s2_per_um_v', 'cvv_per_um', 'fc_um_s2', 'cd_per_s', 's0_um_s2')
N_LAW = len(LAW_FIELDS)
_K, _KB, _CB, _CYU, _SYU, _CVV, _FC, _CD, _S0 = range(N_LAW)

N_STATE = 9
_Y, _V, _S, _STUCK, _TS, _HEAD, _FTRUE, _ZEROS, _UPREV = range(N_STATE)

# Events in one sub-step beyond this mean a degenerate state (VcmPlant's cap).
_MAX_EVENTS_PER_SUBSTEP = 8


def law_row(law: PivotLaw, gain_um_s2_per_v: float) -> np.ndarray:
    """The law row of a run: K and the coefficients of ``law``, shape (:data:`N_LAW`,)."""
    return np.array([gain_um_s2_per_v] + [getattr(law, f) for f in LAW_FIELDS[1:]],
                    dtype=float)


@njit
def flex_product(mat, mat_t, z, work, nx, blas):
    """[x(k+1), y(k+1)] = mat z into ``work`` and x(k+1) into ``z[:nx]``.

    ``blas`` True: ``numpy.dot(mat, z)`` (BLAS ``dgemv``, the scalar plants' sums, bit for
    bit); False: ``mat_t`` (the transpose, C-contiguous) column by column, every output summed
    left to right over z (no call, no allocation, and the outputs are independent sums that
    the compiler vectorises; the sums differ from BLAS's in the last bits).
    """
    if blas:
        _product_blas(mat, z, work)
    elif nx == 10:
        _product_11(mat_t, z, work)
    else:
        _product_loop(mat_t, z, work)
    for r in range(nx):
        z[r] = work[r]


# dgemv's read-only arguments, pointed at in these constant tables (compiled into the
# kernels, so no scratch per call): an int n is _BLAS_INTS[n], alpha 1 and beta 0, 'T'.
_BLAS_INTS = np.arange(1024, dtype=np.int32)
_BLAS_ONE_ZERO = np.array([1.0, 0.0])
_BLAS_TRANS = np.array([ord('T')], dtype=np.uint8)
_DGEMV = jit.DGEMV


@njit
def _product_numpy(mat, z, work):
    # A function of its own: with numpy.dot inline, flex_product's loop paths ran 3x slower.
    # Into ``work``: the same dgemv call without an array allocated per sample (345 -> 225 ns).
    np.dot(mat, z, work)


if _DGEMV is None:
    _product_blas = _product_numpy
else:
    @njit
    def _product_blas(mat, z, work):
        # numpy.dot's very call for a C-contiguous (rows, cols) matrix: Fortran dgemv of its
        # (cols, rows) column-major view, transposed; 225 -> 170 ns without numba's checks.
        rows, cols = mat.shape
        if cols >= _BLAS_INTS.size or rows >= _BLAS_INTS.size:
            _product_numpy(mat, z, work)
            return
        ints = _BLAS_INTS.ctypes.data
        lda = ints + 4 * cols
        one = ints + 4
        alpha = _BLAS_ONE_ZERO.ctypes.data
        _DGEMV(_BLAS_TRANS.ctypes.data, lda, ints + 4 * rows, alpha, mat.ctypes.data, lda,
               z.ctypes.data, one, alpha + 8, work.ctypes.data, one)


@njit
def _product_loop(mat_t, z, work):
    nr = work.size
    for r in range(nr):
        work[r] = 0.0
    for c in range(mat_t.shape[0]):
        zc = z[c]
        for r in range(nr):
            work[r] += mat_t[c, r] * zc


@njit
def _product_11(mat_t, z, work):
    """:func:`flex_product`'s loop for the 10 states of both plants' G_r, the eleven sums in
    registers (the same additions in the same order; twice as fast as the general loop)."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = a10 = 0.0
    for c in range(mat_t.shape[0]):
        zc = z[c]
        row = mat_t[c]
        a0 += row[0] * zc
        a1 += row[1] * zc
        a2 += row[2] * zc
        a3 += row[3] * zc
        a4 += row[4] * zc
        a5 += row[5] * zc
        a6 += row[6] * zc
        a7 += row[7] * zc
        a8 += row[8] * zc
        a9 += row[9] * zc
        a10 += row[10] * zc
    work[0] = a0
    work[1] = a1
    work[2] = a2
    work[3] = a3
    work[4] = a4
    work[5] = a5
    work[6] = a6
    work[7] = a7
    work[8] = a8
    work[9] = a9
    work[10] = a10


# --------------------------------------------------------------------------------------------
# Peng's plant (hdd_plant.model.VcmPlant)
# --------------------------------------------------------------------------------------------

@njit
def _rk4(y, v, h, ku, cyu, s, q, bias, friction, lw):
    """``hdd_plant.model._make_rk4``'s step: (y_bar, yd_bar) after h s, switches frozen."""
    kb = lw[_KB]
    cb = lw[_CB]
    if not (bias or friction):
        return y + h * (v + 0.5 * h * ku), v + h * ku
    if bias and not friction:
        hh = 0.5 * h
        a1 = ku + kb * math.atan(cb * y)
        y2 = y + hh * v
        v2 = v + hh * a1
        a2 = ku + kb * math.atan(cb * y2)
        y3 = y + hh * v2
        v3 = v + hh * a2
        a3 = ku + kb * math.atan(cb * y3)
        y4 = y + h * v3
        v4 = v + h * a3
        a4 = ku + kb * math.atan(cb * y4)
        h6 = h / 6.0
        return (y + h6 * (v + 2.0 * (v2 + v3) + v4),
                v + h6 * (a1 + 2.0 * (a2 + a3) + a4))
    kbias = kb if bias else 0.0
    cbias = cb if bias else 0.0
    cvv = lw[_CVV]
    fc = lw[_FC]
    cd = lw[_CD]
    qs = q * s
    qcyu = qs * cyu
    qcvv = qs * cvv
    fcs = fc * s
    hh = 0.5 * h
    a1 = ku + kbias * math.atan(cbias * y) - qcyu * y - qcvv * v * v - fcs - cd * v
    y2 = y + hh * v
    v2 = v + hh * a1
    a2 = ku + kbias * math.atan(cbias * y2) - qcyu * y2 - qcvv * v2 * v2 - fcs - cd * v2
    y3 = y + hh * v2
    v3 = v + hh * a2
    a3 = ku + kbias * math.atan(cbias * y3) - qcyu * y3 - qcvv * v3 * v3 - fcs - cd * v3
    y4 = y + h * v3
    v4 = v + h * a3
    a4 = ku + kbias * math.atan(cbias * y4) - qcyu * y4 - qcvv * v4 * v4 - fcs - cd * v4
    h6 = h / 6.0
    return (y + h6 * (v + 2.0 * (v2 + v3) + v4),
            v + h6 * (a1 + 2.0 * (a2 + a3) + a4))


@njit
def _t_e(y, ku, bias, lw):
    """:meth:`PivotLaw.t_e`."""
    return ku + lw[_KB] * math.atan(lw[_CB] * y) if bias else ku


@njit
def _static_threshold(u0, y0, lw):
    """:meth:`PivotLaw.static_threshold`."""
    return lw[_SYU] * abs(u0 * y0) + lw[_S0]


@njit
def _kink_sign_at_rest(y, ku, cyu, s, bias, lw):
    """``VcmPlant._kink_sign_at_rest``."""
    arg = cyu * y
    if arg != 0.0:
        return 1.0 if arg > 0.0 else -1.0
    a0 = _t_e(y, ku, bias, lw) - lw[_FC] * s
    return -1.0 if a0 * (0.5 * cyu + lw[_CVV] * a0) < 0.0 else 1.0


@njit
def _locate(y, v, rem, ku, cyu, s, q, y1, v1, kink, bias, friction, lw):
    """``VcmPlant._locate``: first root of a switching function along one RK4 step."""
    cvv = lw[_CVV]
    lo = 0.0
    glo = q * (cyu * y + cvv * v * v) if kink else s * v
    hi, yhi, vhi = rem, y1, v1
    ghi = q * (cyu * y1 + cvv * v1 * v1) if kink else s * v1
    if ghi == 0.0:
        return rem, y1, v1
    if glo <= 0.0:
        t = rem
        found = False
        for _ in range(60):
            t *= 0.5
            yt, vt = _rk4(y, v, t, ku, cyu, s, q, bias, friction, lw)
            gt = q * (cyu * yt + cvv * vt * vt) if kink else s * vt
            if gt > 0.0:
                lo, glo = t, gt
                found = True
                break
            hi, ghi, yhi, vhi = t, gt, yt, vt
        if not found:
            return 0.0, y, v
    g_tol = 1e-10 * glo
    t_tol = 1e-13 * rem
    side = 0
    for _ in range(100):
        if hi - lo <= t_tol:
            break
        tau = (lo * ghi - hi * glo) / (ghi - glo)
        if not lo < tau < hi:
            tau = 0.5 * (lo + hi)
        yt, vt = _rk4(y, v, tau, ku, cyu, s, q, bias, friction, lw)
        gt = q * (cyu * yt + cvv * vt * vt) if kink else s * vt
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


@njit
def _resolve(st, y, v, rem, u, ku, cyu, s, q, y1, v1, s_sample, bias, friction, lw):
    """``VcmPlant._resolve``: finish a sub-step whose RK4 step crossed a switch.

    ``s_sample`` is the plant's direction at the start of the sample's motion (its ``_s``,
    what its ``_zero_velocity`` returns for a pivot that sticks); T_s and the zero count are
    updated in ``st``. Returns (y, v, s, q, stuck).
    """
    cvv = lw[_CVV]
    for _ in range(_MAX_EVENTS_PER_SUBSTEP):
        if v1 * s > 0.0 and (cyu * y1 + cvv * v1 * v1) * q > 0.0:
            return y1, v1, s, q, False
        if v1 * s <= 0.0:
            tau, yz, _vz = _locate(y, v, rem, ku, cyu, s, q, y1, v1, False, bias, friction,
                                   lw)
            if cyu * yz * q >= 0.0:
                rem -= tau
                y, v = yz, 0.0
                st[_ZEROS] += 1.0
                te = _t_e(y, ku, bias, lw)
                t_s = _static_threshold(u, y, lw)
                if abs(te) <= t_s:
                    st[_TS] = t_s
                    return y, 0.0, s_sample, q, True
                s = 1.0 if te > 0.0 else -1.0
                q = _kink_sign_at_rest(y, ku, cyu, s, bias, lw)
                if rem <= 0.0:
                    return y, 0.0, s, q, False
                y1, v1 = _rk4(y, 0.0, rem, ku, cyu, s, q, bias, friction, lw)
                continue
            y1, v1 = yz, 0.0
            rem_k = tau
        else:
            rem_k = rem
        tau, y, v = _locate(y, v, rem_k, ku, cyu, s, q, y1, v1, True, bias, friction, lw)
        rem -= tau
        q = -q
        if rem <= 0.0:
            return y, v, s, q, False
        y1, v1 = _rk4(y, v, rem, ku, cyu, s, q, bias, friction, lw)
    st[_TS] = _static_threshold(u, y, lw)
    return y, 0.0, s, q, True


@njit
def plant_reset(st, z, friction, lw):
    """``VcmPlant.reset`` and ``SpinStandPlant.reset`` of the pivot and G_r: at rest at the
    origin (stuck with friction), G_r at rest (the spin stand's disk sequences are the
    caller's)."""
    st[:] = 0.0
    st[_S] = 1.0
    st[_STUCK] = 1.0 if friction else 0.0
    st[_TS] = _static_threshold(0.0, 0.0, lw)
    z[:] = 0.0


@njit
def peng_step(st, z, u, n, h, ts, nx, mat, mat_t, work, blas, bias, friction, lw):
    """``VcmPlant.step``: hold u over one sample and advance (``st`` and ``z`` in place).

    Parameters
    ----------
    st : ndarray, shape (N_STATE,)
        The run's state (module docstring).
    z : ndarray, shape (nx + 2 (n + 1),)
        G_r state and node buffers.
    u : float
        Input, V.
    n : int
        RK4 sub-steps per sample; ``h = ts / n`` their length, s.
    ts : float
        Sample period, s.
    nx : int
        G_r states.
    mat : ndarray, shape (nx + 1, nx + 2 (n + 1))
        :attr:`hdd_plant.flex.FlexDiscretisation.matrix`.
    mat_t : ndarray, shape (nx + 2 (n + 1), nx + 1)
        Its transpose, C-contiguous.
    work : ndarray, shape (nx + 1,)
        Scratch for the G_r product.
    blas : bool
        How the product is summed (:func:`flex_product`).
    bias, friction : bool
        Modelled terms.
    lw : ndarray, shape (N_LAW,)
        The run's law row (:func:`law_row`).

    Returns
    -------
    bool
        False if ``u`` is not finite (nothing changed), else True.
    """
    if not math.isfinite(u):
        return False
    y = st[_Y]
    v = st[_V]
    v_start = v
    ku = lw[_K] * u
    cyu = lw[_CYU] * u
    cvv = lw[_CVV]
    iy = nx
    iv = nx + n + 1
    z[iy] = y
    z[iv] = v
    if friction:
        stuck = st[_STUCK] != 0.0
        if stuck:
            te = _t_e(y, ku, bias, lw)
            t_s = st[_TS]
            if abs(te) <= t_s:
                pass
            elif abs(te) - (abs(cyu * y) + lw[_FC]) > 0.0:
                stuck = False
                st[_S] = 1.0 if te > 0.0 else -1.0
            else:
                st[_TS] = _static_threshold(u, y, lw)
        elif v == 0.0:
            te = _t_e(y, ku, bias, lw)
            t_s = _static_threshold(u, y, lw)
            if abs(te) <= t_s:
                st[_TS] = t_s
                stuck = True
            else:
                st[_S] = 1.0 if te > 0.0 else -1.0
        if stuck:
            for i in range(1, n + 1):
                z[iy + i] = y
                z[iv + i] = 0.0
        else:
            s_sample = st[_S]
            s = s_sample
            arg = cyu * y + cvv * v * v
            if v == 0.0:
                q = _kink_sign_at_rest(y, ku, cyu, s, bias, lw)
            else:
                q = 1.0 if arg >= 0.0 else -1.0
            for i in range(1, n + 1):
                if not stuck:
                    y1, v1 = _rk4(y, v, h, ku, cyu, s, q, bias, friction, lw)
                    if v1 * s > 0.0 and (cyu * y1 + cvv * v1 * v1) * q > 0.0:
                        y, v = y1, v1
                    else:
                        y, v, s, q, stuck = _resolve(st, y, v, h, u, ku, cyu, s, q, y1, v1,
                                                     s_sample, bias, friction, lw)
                z[iy + i] = y
                z[iv + i] = v
            st[_S] = s
        st[_STUCK] = 1.0 if stuck else 0.0
    else:
        for i in range(1, n + 1):
            y, v = _rk4(y, v, h, ku, cyu, 1.0, 1.0, bias, friction, lw)
            z[iy + i] = y
            z[iv + i] = v
    flex_product(mat, mat_t, z, work, nx, blas)
    st[_HEAD] = work[nx]
    st[_FTRUE] = (v - v_start) / (lw[_K] * ts) - u if (bias or friction) else 0.0
    st[_Y] = y
    st[_V] = v
    return True


# --------------------------------------------------------------------------------------------
# The spin stand (hdd_plant.spinstand.SpinStandPlant)
# --------------------------------------------------------------------------------------------

@njit
def _acc(y, v, ku, cyu, s, bias, friction, lw):
    """:meth:`PivotLaw.acceleration`."""
    if bias and friction:
        return (ku + lw[_KB] * math.atan(lw[_CB] * y)
                - (abs(cyu * y + lw[_CVV] * v * v) + lw[_FC]) * s
                - lw[_CD] * v)
    if friction:
        return ku - (abs(cyu * y + lw[_CVV] * v * v) + lw[_FC]) * s \
            - lw[_CD] * v
    if bias:
        return ku + lw[_KB] * math.atan(lw[_CB] * y)
    return ku


@njit
def _spin_interval(st, z, u, ku, n, h, i0, iy, iv, bias, friction, lw):
    """:func:`hdd_plant.spinstand.pivot.pivot_interval` on the state ``st``; nodes
    ``i0 + 1 .. i0 + n`` of ``z``'s y_bar (from ``iy``) and yd_bar (from ``iv``) parts."""
    y = st[_Y]
    v = st[_V]
    hh = 0.5 * h
    if not friction:
        for i in range(i0 + 1, i0 + n + 1):
            a0 = _acc(y, v, ku, 0.0, 1.0, bias, friction, lw)
            a = _acc(y + hh * v, v + hh * a0, ku, 0.0, 1.0, bias, friction, lw)
            y = y + h * (v + 0.5 * h * a)
            v = v + h * a
            z[iy + i] = y
            z[iv + i] = v
        st[_Y] = y
        st[_V] = v
        return
    s = st[_S]
    stuck = st[_STUCK] != 0.0
    t_s = st[_TS]
    cyu = lw[_CYU] * u
    fc = lw[_FC]
    if stuck:
        te = _t_e(y, ku, bias, lw)
        if abs(te) <= t_s:
            pass
        elif abs(te) - (abs(cyu * y) + fc) > 0.0:
            stuck = False
            s = 1.0 if te > 0.0 else -1.0
        else:
            t_s = _static_threshold(u, y, lw)
    elif v == 0.0:
        te = _t_e(y, ku, bias, lw)
        tsn = _static_threshold(u, y, lw)
        if abs(te) <= tsn:
            stuck = True
            t_s = tsn
        else:
            s = 1.0 if te > 0.0 else -1.0
    for i in range(i0 + 1, i0 + n + 1):
        if not stuck:
            a0 = _acc(y, v, ku, cyu, s, bias, friction, lw)
            a = _acc(y + hh * v, v + hh * a0, ku, cyu, s, bias, friction, lw)
            v1 = v + h * a
            if v1 * s > 0.0:
                y = y + h * (v + 0.5 * h * a)
                v = v1
            else:
                t = -v / a if a != 0.0 else 0.0
                y = y + t * (v + 0.5 * t * a)
                st[_ZEROS] += 1.0
                te = _t_e(y, ku, bias, lw)
                tsn = _static_threshold(u, y, lw)
                if abs(te) <= tsn:
                    stuck = True
                    t_s = tsn
                    v = 0.0
                else:
                    s = 1.0 if te > 0.0 else -1.0
                    r = h - t
                    a2 = _t_e(y, ku, bias, lw) - (abs(cyu * y) + fc) * s
                    y = y + 0.5 * r * r * a2
                    v = r * a2
        z[iy + i] = y
        z[iv + i] = v
    st[_Y] = y
    st[_V] = v
    st[_S] = s
    st[_STUCK] = 1.0 if stuck else 0.0
    st[_TS] = t_s


@njit
def spin_step(st, z, u, w, n1, h1, n2, h2, delay, ts, nx, mat, mat_t, work, blas, bias,
              friction, lw):
    """``SpinStandPlant.step``: u(k) from t_k + delay (u(k-1) before), windage w (um/s^2).

    The head position goes to ``st[5]``; the measured y(k + 1) adds the disk's run-out and
    noise of sample k + 1 (the caller's sequences). ``z`` has ``nx + 2 (n1 + n2 + 1)``
    entries, ``mat`` is the plant's G_r matrix of the pieces (n1 of h1 s, then n2 of h2 s),
    ``mat_t``, ``work`` and ``blas`` as for :func:`peng_step`.

    Returns
    -------
    bool
        False if ``u`` is not finite (nothing changed), else True.
    """
    if not math.isfinite(u):
        return False
    kg = lw[_K]
    m1 = n1 + n2 + 1
    iy = nx
    iv = nx + m1
    v_start = st[_V]
    u_prev = st[_UPREV]
    z[iy] = st[_Y]
    z[iv] = st[_V]
    if n1:
        _spin_interval(st, z, u_prev, kg * u_prev + w, n1, h1, 0, iy, iv, bias, friction, lw)
    _spin_interval(st, z, u, kg * u + w, n2, h2, n1, iy, iv, bias, friction, lw)
    flex_product(mat, mat_t, z, work, nx, blas)
    st[_HEAD] = work[nx]
    if bias or friction:
        u_mean = (delay * u_prev + (ts - delay) * u) / ts
        st[_FTRUE] = (st[_V] - v_start) / (kg * ts) - u_mean - w / kg
    else:
        st[_FTRUE] = 0.0
    st[_UPREV] = u
    return True
