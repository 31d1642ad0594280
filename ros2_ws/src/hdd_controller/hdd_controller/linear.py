"""Discrete linear track-following controllers: the PID of eq. (13) and general SOS controllers.

Both controllers share one interface, built for a lockstep loop that calls :meth:`update` once per
sample::

    ctrl.reset()
    u_l_v = ctrl.update(y_um, d_um)        # u_L(k) = -C(z) (y(k) - d(k))
    ctrl.frequency_response(f_hz)          # C(exp(j 2 pi f Ts)), complex, without the minus sign

``update`` works on pure-Python floats (about 0.2 us for the PID, 1 to 2 us for the 10th-order
controller of Section 6); the frequency-domain helpers use numpy. Units: y and d in
micrometres, u in volts, time in seconds. No ROS imports here (the node lives in
``controller_node``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from hdd_common.stamps import check_ts_s
from hdd_common.statespace import StateSpace, series

__all__ = [
    'SECTION6_DEN_FACTORS',
    'SECTION6_GAIN',
    'SECTION6_NUM_FACTORS',
    'SECTION6_TS_S',
    'SECTION6_ZPK',
    'PidController',
    'PidParams',
    'SosController',
    'section6_controller',
]


def _check_ts(ts_s: float) -> float:
    return check_ts_s(float(ts_s) if isinstance(ts_s, np.floating) else ts_s)


def _unit_circle(f_hz, ts_s: float) -> np.ndarray:
    f = np.asarray(f_hz, dtype=float)
    if not np.all(np.isfinite(f)):
        raise ValueError('f_hz must be finite')
    return np.exp(2j * np.pi * f * ts_s)


def _non_finite_output(kind: str, k: int, u: float, y_um: float,
                       d_um: float) -> FloatingPointError:
    return FloatingPointError(
        f'{kind} output u_L({k}) = {u!r} is not finite (y_um={y_um!r}, d_um={d_um!r}); '
        'the controller state is unchanged, call reset() to restart')


# --------------------------------------------------------------------------------------------
# PID, eq. (13)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PidParams:
    """Gains of the PID controller (13) of Section 5 (Peng et al., 2005).

    Parameters
    ----------
    kp_v_per_um : float
        Proportional gain k_p in V/um.
    kd_v_s_per_um : float
        Derivative gain k_d in V s/um.
    ki_v_per_um_s : float
        Integral gain k_i in V/(um s).
    n_filter : float
        Derivative filter parameter N (dimensionless, > 0); the derivative pole is z = 1/(N+1).
    ts_s : float
        Sample period T_s in seconds (> 0).
    """

    kp_v_per_um: float = 0.0605
    kd_v_s_per_um: float = 2.8876e-5
    ki_v_per_um_s: float = 50.0
    n_filter: float = 10.0
    ts_s: float = 1e-4

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                                 np.floating)):
                raise ValueError(f'{f.name} must be a real number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'{f.name} must be finite, got {value!r}')
            object.__setattr__(self, f.name, float(value))
        _check_ts(self.ts_s)
        if self.n_filter <= 0.0:
            raise ValueError(f'n_filter must be positive, got {self.n_filter!r}')


class PidController:
    """The discrete PID controller of eq. (13), realised as its three parallel branches.

    ``u_L = -(k_p + k_d (z-1) / (T_s (z/N + z - 1/N)) + k_i T_s z / (z-1)) (y - d)``

    With e(k) = y(k) - d(k) the branches are, as difference equations,

    * P: ``k_p e(k)``
    * D: ``x_D(k) = (x_D(k-1) + (k_d N / T_s) (e(k) - e(k-1))) / (N + 1)`` (pole at 1/(N+1))
    * I: ``x_I(k) = x_I(k-1) + k_i T_s e(k)`` (the z in the numerator: no extra delay)

    and ``u_L(k) = -(k_p e(k) + x_D(k) + x_I(k))``. :meth:`reset` sets the zero initial state
    e(-1) = x_D(-1) = x_I(-1) = 0, which is the initial state of ``scipy.signal.lfilter`` on
    :meth:`transfer_function`.

    Parameters
    ----------
    params : PidParams
        Gains and sample period.
    """

    __slots__ = ('params', 'ts_s', '_kp', '_kdn', '_inv_n1', '_kits', '_e1', '_xd', '_xi', '_k')

    def __init__(self, params: PidParams | None = None) -> None:
        self.params = PidParams() if params is None else params
        p = self.params
        self.ts_s = p.ts_s
        self._kp = p.kp_v_per_um
        self._kdn = p.kd_v_s_per_um * p.n_filter / p.ts_s
        self._inv_n1 = 1.0 / (p.n_filter + 1.0)
        self._kits = p.ki_v_per_um_s * p.ts_s
        self.reset()

    def reset(self) -> None:
        """Zero the state: e(-1) = 0, derivative and integrator states 0."""
        self._e1 = 0.0
        self._xd = 0.0
        self._xi = 0.0
        self._k = 0

    def update(self, y_um: float, d_um: float) -> float:
        """Advance one sample.

        Parameters
        ----------
        y_um : float
            Measured position y(k) in um.
        d_um : float
            Demand d(k) in um.

        Returns
        -------
        float
            Control u_L(k) in V.

        Raises
        ------
        FloatingPointError
            If u_L(k) is not finite (non-finite input); the state is then left unchanged.
        """
        e = y_um - d_um
        xd = (self._xd + self._kdn * (e - self._e1)) * self._inv_n1
        xi = self._xi + self._kits * e
        u = -(self._kp * e + xd + xi)
        if not math.isfinite(u):
            raise _non_finite_output('PID', self._k, u, y_um, d_um)
        self._e1 = e
        self._xd = xd
        self._xi = xi
        self._k += 1
        return u

    def transfer_function(self) -> tuple[np.ndarray, np.ndarray]:
        """C(z) of (13) as one rational function, without the minus sign.

        Returns
        -------
        num, den : ndarray, shape (3,)
            Coefficients in descending powers of z, normalised so that ``den[0] == 1``.
            ``scipy.signal.lfilter(num, den, e)`` reproduces ``-update`` for equal-degree
            polynomials like these.
        """
        p = self.params
        n = p.n_filter
        kdn = p.kd_v_s_per_um * n / p.ts_s
        kits = p.ki_v_per_um_s * p.ts_s
        # Common denominator (z - 1)((N + 1) z - 1); the derivative term is kdn (z-1)/((N+1)z-1).
        zm1 = np.array([1.0, -1.0])
        dpole = np.array([n + 1.0, -1.0])
        den = np.polymul(zm1, dpole)
        num = (p.kp_v_per_um * den
               + kdn * np.polymul(zm1, zm1)
               + kits * np.polymul([1.0, 0.0], dpole))
        return num / den[0], den / den[0]

    def state_space(self) -> StateSpace:
        """(A, B, C, D) of C(z): e -> C(z) e (u_L is its negative), from
        :meth:`transfer_function`.

        Returns
        -------
        a : ndarray, shape (2, 2)
        b, c : ndarray, shape (2,)
        d : float
        """
        from scipy import signal  # lazily: a node that never needs it starts 2 s sooner

        num, den = self.transfer_function()
        a, b, c, d = signal.tf2ss(num, den)
        return a, b[:, 0], c[0], float(d[0, 0])

    def frequency_response(self, f_hz) -> np.ndarray:
        """C(e^{j 2 pi f T_s}) evaluated branch by branch from (13).

        Parameters
        ----------
        f_hz : array_like
            Frequencies in Hz, any shape.

        Returns
        -------
        ndarray of complex, same shape as ``f_hz``
            Controller gain in V/um (without the minus sign of (13)).
        """
        p = self.params
        z = _unit_circle(f_hz, p.ts_s)
        n = p.n_filter
        with np.errstate(divide='ignore', invalid='ignore'):
            return (p.kp_v_per_um
                    + p.kd_v_s_per_um * (z - 1.0) / (p.ts_s * (z / n + z - 1.0 / n))
                    + p.ki_v_per_um_s * p.ts_s * z / (z - 1.0))


# --------------------------------------------------------------------------------------------
# General SISO controller as second-order sections
# --------------------------------------------------------------------------------------------

def _as_roots(values, what: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=complex)).ravel()
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{what} must be finite, got {arr!r}')
    return arr


def _conjugate_clean(roots: np.ndarray, what: str) -> np.ndarray:
    """Return roots with exact real values and exact conjugate pairs; error if a partner lacks."""
    out = []
    pending = []
    for r in roots:
        tol = 1e-9 * max(1.0, abs(r))
        if abs(r.imag) <= tol:
            out.append(complex(r.real, 0.0))
        else:
            pending.append(r)
    used = [False] * len(pending)
    for i, r in enumerate(pending):
        if used[i] or r.imag < 0.0:
            continue
        tol = 1e-9 * max(1.0, abs(r))
        match = None
        for j, q in enumerate(pending):
            if not used[j] and j != i and q.imag < 0.0 and abs(q - r.conjugate()) <= tol:
                match = j
                break
        if match is None:
            raise ValueError(f'{what}: complex value {r!r} has no conjugate partner; '
                             'a real controller needs conjugate pairs')
        used[i] = used[match] = True
        m = 0.5 * (r + pending[match].conjugate())
        out.extend((m, m.conjugate()))
    leftover = [pending[j] for j in range(len(pending)) if not used[j]]
    if leftover:
        raise ValueError(f'{what}: complex value {leftover[0]!r} has no conjugate partner; '
                         'a real controller needs conjugate pairs')
    return np.array(out, dtype=complex)


def _section_zpk(sos: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles, gain of a cascade of sections (numerator b0 + b1/z + b2/z^2 each).

    ``scipy.signal.sos2zpk`` pads with zeros at the origin, which turns a delay section
    [0, 1, 0 | 1, 0, 0] into 1 instead of 1/z; np.roots on the z-polynomial does not.
    """
    zeros, poles, gain = [], [], 1.0
    for b0, b1, b2, a0, a1, a2 in sos:
        b = np.trim_zeros(np.array([b0, b1, b2]), 'f')
        gain *= (b[0] / a0) if b.size else 0.0
        if b.size > 1:
            zeros.extend(np.roots(b))
        poles.extend(np.roots([a0, a1, a2]))  # trailing zeros come back as roots at 0
    # Cancel common roots exactly at the origin (delay sections and odd-order padding).
    n_common = min(sum(1 for r in zeros if r == 0.0), sum(1 for r in poles if r == 0.0))
    for roots in (zeros, poles):
        for _ in range(n_common):
            roots.remove(0.0)
    return np.array(zeros, dtype=complex), np.array(poles, dtype=complex), float(gain)


class SosController:
    """A discrete SISO controller u = -C(z) (y - d) as a cascade of second-order sections.

    Each section is ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)`` in direct form II
    transposed (the structure of ``scipy.signal.sosfilt``); the overall gain sits in the first
    section. Build it with :meth:`from_zpk` (preferred: no polynomial root finding),
    :meth:`from_tf` or :meth:`from_sos`.

    Attributes
    ----------
    sos : ndarray, shape (n_sections, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]`` (a fresh copy on every access);
        ``scipy.signal.sosfilt(sos, e)`` equals ``-update`` from the reset state.
    zpk : tuple of (ndarray, ndarray, float)
        Zeros and poles (complex, in z) and gain k of C(z) = k prod(z - z_i) / prod(z - p_i).
    ts_s : float
        Sample period in seconds.
    """

    __slots__ = ('zpk', 'ts_s', '_sos', '_coef', '_state', '_k')

    def __init__(self, sos, ts_s: float, zpk=None) -> None:
        self.ts_s = _check_ts(ts_s)
        sos = np.array(sos, dtype=float)
        if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] < 1:
            raise ValueError(f'sos must have shape (n_sections >= 1, 6), got {sos.shape}')
        if not np.all(np.isfinite(sos)):
            raise ValueError(f'sos coefficients must be finite, got {sos!r}')
        if np.any(sos[:, 3] == 0.0):
            raise ValueError('sos: a0 of every section must be non-zero')
        sos = np.hstack([sos[:, :3] / sos[:, 3:4], np.ones((sos.shape[0], 1)),
                         sos[:, 4:] / sos[:, 3:4]])
        sos.setflags(write=False)
        self._sos = sos
        self.zpk = _section_zpk(sos) if zpk is None else zpk
        self._coef = [tuple(float(c) for c in (r[0], r[1], r[2], r[4], r[5])) for r in sos]
        self.reset()

    # -- constructors -------------------------------------------------------------------------

    @classmethod
    def from_zpk(cls, zeros, poles, gain: float, ts_s: float,
                 pairing: str = 'nearest') -> SosController:
        """Build C(z) = gain * prod(z - zeros) / prod(z - poles).

        Parameters
        ----------
        zeros, poles : array_like of complex, shape (n_z,), (n_p,)
            Roots in the z-plane; complex ones must come in conjugate pairs. ``n_z <= n_p``
            (a causal controller); the ``n_p - n_z`` surplus poles become pure delays.
        gain : float
            Real gain k (V/um when e is in um and u in V).
        ts_s : float
            Sample period in seconds.
        pairing : str
            Pole-zero pairing of ``scipy.signal.zpk2sos``.

        Returns
        -------
        SosController
        """
        ts_s = _check_ts(ts_s)
        z = _conjugate_clean(_as_roots(zeros, 'zeros'), 'zeros')
        p = _conjugate_clean(_as_roots(poles, 'poles'), 'poles')
        k = complex(gain)
        if not (math.isfinite(k.real) and math.isfinite(k.imag)) or k.imag != 0.0:
            raise ValueError(f'gain must be real and finite, got {gain!r}')
        if z.size > p.size:
            raise ValueError(
                f'improper controller: {z.size} zeros but only {p.size} poles; '
                'C(z) must have at least as many poles as zeros to be causal')
        n_delay = p.size - z.size
        if p.size == 0:
            sos = np.array([[k.real, 0.0, 0.0, 1.0, 0.0, 0.0]])
        else:
            # zpk2sos pads missing zeros at the origin, i.e. realises z^n_delay C(z); the
            # factor z^-n_delay is restored below by pure delay sections.
            z_pad = np.concatenate([z, np.zeros(n_delay)])
            from scipy import signal  # lazily, as above

            sos = signal.zpk2sos(z_pad, p, k.real, pairing=pairing)
            delays = []
            while n_delay > 0:
                step = min(2, n_delay)
                delays.append([0.0, 1.0, 0.0, 1.0, 0.0, 0.0] if step == 1
                              else [0.0, 0.0, 1.0, 1.0, 0.0, 0.0])
                n_delay -= step
            if delays:
                sos = np.vstack([sos, delays])
        z.setflags(write=False)
        p.setflags(write=False)
        return cls(sos, ts_s, zpk=(z, p, k.real))

    @classmethod
    def from_tf(cls, num, den, ts_s: float) -> SosController:
        """Build C(z) = num(z) / den(z), coefficients in descending powers of z.

        Parameters
        ----------
        num, den : array_like of float
            Polynomial coefficients, highest power first (as for ``numpy.polyval``). Leading
            zeros are dropped; ``deg num <= deg den`` is required.
        ts_s : float
            Sample period in seconds.

        Returns
        -------
        SosController
        """
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.atleast_1d(np.asarray(den, dtype=float))
        for name, arr in (('num', num), ('den', den)):
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise ValueError(f'{name} must be a finite 1-D coefficient array, got {arr!r}')
        num = np.trim_zeros(num, 'f')
        den = np.trim_zeros(den, 'f')
        if den.size == 0:
            raise ValueError('den must not be identically zero')
        if num.size == 0:
            return cls.from_zpk([], np.roots(den), 0.0, ts_s)
        if num.size > den.size:
            raise ValueError(
                f'improper controller: numerator degree {num.size - 1} exceeds denominator '
                f'degree {den.size - 1}; C(z) must be proper to be causal')
        return cls.from_zpk(np.roots(num), np.roots(den), num[0] / den[0], ts_s)

    @classmethod
    def from_sos(cls, sos, ts_s: float) -> SosController:
        """Build the controller from sections ``[b0, b1, b2, a0, a1, a2]`` in powers of 1/z.

        Parameters
        ----------
        sos : array_like, shape (n_sections, 6)
            Section coefficients as used by ``scipy.signal.sosfilt``; each row is normalised
            by its a0 (which must be non-zero).
        ts_s : float
            Sample period in seconds.

        Returns
        -------
        SosController
        """
        return cls(sos, ts_s)

    # -- runtime ------------------------------------------------------------------------------

    @property
    def sos(self) -> np.ndarray:
        """Section coefficients, shape (n_sections, 6), rows ``[b0, b1, b2, 1, a1, a2]`` (copy)."""
        return self._sos.copy()

    @property
    def n_sections(self) -> int:
        """Number of second-order sections."""
        return len(self._coef)

    def state_space(self) -> StateSpace:
        """(A, B, C, D) of C(z): e -> C(z) e (u_L is its negative), the sections in direct form
        II transposed, in series in the order :meth:`update` runs them.

        Returns
        -------
        a : ndarray, shape (2 n_sections, 2 n_sections)
        b, c : ndarray, shape (2 n_sections,)
        d : float
        """
        # DF2T section: out = b0 x + s0; s0' = b1 x - a1 out + s1; s1' = b2 x - a2 out.
        return series((np.array([[-a1, 1.0], [-a2, 0.0]]), np.array([b1 - a1 * b0, b2 - a2 * b0]),
                       np.array([1.0, 0.0]), b0)
                      for b0, b1, b2, a1, a2 in self._coef)

    def reset(self) -> None:
        """Zero all section states."""
        self._state = [0.0] * (2 * len(self._coef))
        self._k = 0

    def update(self, y_um: float, d_um: float) -> float:
        """Advance one sample.

        Parameters
        ----------
        y_um : float
            Measured position y(k) in um.
        d_um : float
            Demand d(k) in um.

        Returns
        -------
        float
            Control u_L(k) = -C(z) (y - d) at sample k, in V.

        Raises
        ------
        FloatingPointError
            If u_L(k) is not finite; the state is then left unchanged.
        """
        x = y_um - d_um
        s = self._state[:]  # committed only when the output is finite
        j = 0
        for b0, b1, b2, a1, a2 in self._coef:
            out = b0 * x + s[j]
            s[j] = b1 * x - a1 * out + s[j + 1]
            s[j + 1] = b2 * x - a2 * out
            x = out
            j += 2
        u = -x
        if not math.isfinite(u):
            raise _non_finite_output('SOS', self._k, u, y_um, d_um)
        self._state = s
        self._k += 1
        return u

    def frequency_response(self, f_hz) -> np.ndarray:
        """C(e^{j 2 pi f T_s}) of the realised sections (without the minus sign).

        Parameters
        ----------
        f_hz : array_like
            Frequencies in Hz, any shape.

        Returns
        -------
        ndarray of complex, same shape as ``f_hz``
        """
        zi = 1.0 / _unit_circle(f_hz, self.ts_s)  # z^-1
        h = np.ones_like(zi)
        with np.errstate(divide='ignore', invalid='ignore'):
            for b0, b1, b2, a1, a2 in self._coef:
                h = h * ((b0 + zi * (b1 + zi * b2)) / (1.0 + zi * (a1 + zi * a2)))
        return h


# --------------------------------------------------------------------------------------------
# Section 6: the 10th-order mu-design controller, from its printed factors
# --------------------------------------------------------------------------------------------

SECTION6_TS_S = 1.0 / 33000.0
"""Sample period of the Section 6 experiment (33 kHz), s."""

SECTION6_GAIN = 5.52
"""Printed gain of the Section 6 controller (monic factors)."""

SECTION6_NUM_FACTORS: tuple[tuple[float, ...], ...] = (
    (1.0, -0.88), (1.0, 1.0), (1.0, 1.99, 0.9978), (1.0, 1.91, 0.94), (1.0, -0.049, 0.94),
    (1.0, -0.45, 1.03))
"""Numerator factors as printed, each in descending powers of z."""

SECTION6_DEN_FACTORS: tuple[tuple[float, ...], ...] = (
    (1.0, 1.83, 0.84), (1.0, 1.97, 0.98), (1.0, 1.55, 0.7932), (1.0, -0.75, 0.37),
    (1.0, -0.8, 0.84))
"""Denominator factors as printed, each in descending powers of z."""


def _factor_roots(coeffs: Sequence[float]) -> list[complex]:
    """Roots of a monic-or-not linear or quadratic factor, conjugates exact, no cancellation."""
    if len(coeffs) == 2:
        a, b = coeffs
        return [complex(-b / a)]
    a, b, c = coeffs
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        re, im = -b / (2.0 * a), math.sqrt(-disc) / (2.0 * a)
        return [complex(re, im), complex(re, -im)]
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    return [complex(q / a), complex(c / q)]


def _section6_zpk() -> tuple[np.ndarray, np.ndarray, float]:
    z = np.array([r for f in SECTION6_NUM_FACTORS for r in _factor_roots(f)])
    p = np.array([r for f in SECTION6_DEN_FACTORS for r in _factor_roots(f)])
    z.setflags(write=False)
    p.setflags(write=False)
    return z, p, SECTION6_GAIN


SECTION6_ZPK = _section6_zpk()
"""(zeros, poles, gain) of the Section 6 controller, from the roots of each printed factor."""


def section6_controller(ts_s: float = SECTION6_TS_S) -> SosController:
    """The 10th-order track-following controller of Section 6 as second-order sections.

    Parameters
    ----------
    ts_s : float
        Sample period in seconds; the design is for 1/33000 s; another value keeps the
        z-domain coefficients and only rescales the frequency axis.

    Returns
    -------
    SosController
        C(z) = 5.52 (z-0.88)(z+1)(z^2+1.99z+0.9978)(z^2+1.91z+0.94)(z^2-0.049z+0.94)
        (z^2-0.45z+1.03) / ((z^2+1.83z+0.84)(z^2+1.97z+0.98)(z^2+1.55z+0.7932)
        (z^2-0.75z+0.37)(z^2-0.8z+0.84)).
    """
    z, p, k = SECTION6_ZPK
    return SosController.from_zpk(z, p, k, ts_s)
