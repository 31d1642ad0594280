"""Measurements of the Section 6 study: error rejection, PES spectra, step averages, margins.

* Error rejection (Section 6.2.2) is a describing-function measurement: the demand is a sine of
  amplitude A, the transient is dropped, and the first harmonic of e = y - d over a whole number
  of periods, ``E = (2/N) sum e(k) exp(-j w0 k Ts)``, is compared with A: 20 log10(|E| / A).
  Frequencies are snapped so that an integer number of cycles fits an integer number of
  samples (:func:`snap_frequency`): the estimate is then exact for a linear loop (no leakage of
  the fundamental or its harmonics) and equals |S(e^{j w0 Ts})| = |1 / (1 + L)|.
* The -3 dB bandwidth (footnote 14) is the lowest frequency at which the error rejection
  reaches -3 dB, interpolated linearly in log f between the sweep points.
* PES spectra (Section 6.2.3, d = 0): RMS-averaged Hann amplitude spectrum (um; a sine on a
  bin reads its amplitude) and Welch PSD (um^2/Hz, ``scipy.signal.welch``), both averaged over
  segments and runs; dB values are 20 log10 um and 10 log10 um^2/Hz.
* Linear loop: crossover, phase and gain margins of L = P C from its frequency response,
  closed-loop poles for stability.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy import signal
from scipy.optimize import brentq

__all__ = [
    'DSA_LINES',
    'DSA_SPANS_HZ',
    'amplitude_spectrum',
    'dsa_spectrum',
    'line_at',
    'settle_time',
    'bandwidth_3db',
    'closed_loop_poles',
    'controller_state_space',
    'error_rejection_db',
    'first_harmonic',
    'log_grid',
    'margins',
    'peak',
    'sigma3',
    'snap_frequency',
    'step_average',
    'value_at',
    'welch_psd',
]


def log_grid(f_lo_hz: float, f_hi_hz: float, n: int) -> np.ndarray:
    """``n`` log-spaced frequencies from ``f_lo_hz`` to ``f_hi_hz`` inclusive, Hz."""
    if not 0.0 < f_lo_hz < f_hi_hz or n < 2:
        raise ValueError(f'need 0 < f_lo < f_hi and n >= 2, got {f_lo_hz}, {f_hi_hz}, {n}')
    return np.geomspace(f_lo_hz, f_hi_hz, int(n))


def snap_frequency(f_hz: float, ts_s: float, n_avail: int) -> tuple[float, int, int]:
    """The frequency nearest ``f_hz`` with a whole number of cycles in a whole number of samples.

    Searches the windows N = ceil(n_avail / 2) .. n_avail (so at least half the available
    samples are used) for the cycle count c = round(f N ts) that brings c / (N ts) closest to
    the target; ties go to the longest window.

    Parameters
    ----------
    f_hz : float
        Target frequency, Hz (below Nyquist).
    ts_s : float
        Sample period, s.
    n_avail : int
        Samples available for the window.

    Returns
    -------
    f_exact_hz : float
        ``cycles / (n_window ts)``.
    n_window : int
        Window length, samples (<= n_avail).
    cycles : int
        Whole periods in the window (>= 1).
    """
    n_avail = int(n_avail)
    if math.floor(n_avail * f_hz * ts_s) < 1:
        raise ValueError(f'{f_hz} Hz needs at least {1 / (f_hz * ts_s):.0f} samples, '
                         f'only {n_avail} available')
    n = np.arange(n_avail, (n_avail + 1) // 2 - 1, -1)
    c = np.maximum(np.round(f_hz * n * ts_s), 1.0)
    err = np.abs(c / (n * ts_s) - f_hz)
    i = int(np.argmin(err))  # first minimum: the longest window among ties
    return float(c[i] / (n[i] * ts_s)), int(n[i]), int(c[i])


def first_harmonic(x: np.ndarray, f_hz, ts_s: float, k0) -> np.ndarray:
    """First-harmonic phasor ``(2/N) sum_k x(k) exp(-j 2 pi f k Ts)`` over a window.

    Parameters
    ----------
    x : ndarray, shape (..., N)
        Window samples; the first is sample index ``k0`` (the phase reference is k = 0).
    f_hz : float or ndarray broadcasting to x.shape[:-1]
        Frequency, Hz.
    ts_s : float
        Sample period, s.
    k0 : int or ndarray broadcasting to x.shape[:-1]
        Sample index of the window's first sample.

    Returns
    -------
    ndarray of complex, shape x.shape[:-1]
        For x = A sin(w k Ts + phi) over whole periods: A exp(j (phi - pi/2)).
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    f = np.asarray(f_hz, dtype=float)[..., None]
    k = np.asarray(k0)[..., None] + np.arange(n)
    return (2.0 / n) * np.sum(x * np.exp(-2j * math.pi * f * (k * ts_s)), axis=-1)


def error_rejection_db(e_phasor: np.ndarray, amplitude_um: float) -> np.ndarray:
    """20 log10(|E| / A), dB."""
    return 20.0 * np.log10(np.abs(e_phasor) / abs(amplitude_um))


def bandwidth_3db(f_hz: np.ndarray, er_db: np.ndarray, level_db: float = -3.0) -> float:
    """Lowest frequency where the error rejection reaches ``level_db`` (footnote 14), Hz.

    Linear interpolation in log f between the bracketing sweep points; NaN if the sweep never
    reaches the level, ``f_hz[0]`` if it starts above it.
    """
    f = np.asarray(f_hz, dtype=float)
    g = np.asarray(er_db, dtype=float)
    order = np.argsort(f)
    f, g = f[order], g[order]
    above = np.nonzero(g >= level_db)[0]
    if above.size == 0:
        return float('nan')
    i = int(above[0])
    if i == 0:
        return float(f[0])
    t = (level_db - g[i - 1]) / (g[i] - g[i - 1])
    return float(math.exp(math.log(f[i - 1]) + t * (math.log(f[i]) - math.log(f[i - 1]))))


def peak(f_hz: np.ndarray, er_db: np.ndarray) -> tuple[float, float]:
    """(peak value dB, its frequency Hz) of a sweep."""
    i = int(np.nanargmax(er_db))
    return float(er_db[i]), float(f_hz[i])


def amplitude_spectrum(x: np.ndarray, ts_s: float, nperseg: int) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """RMS-averaged Hann amplitude spectrum of the rows of ``x`` (50 % overlap), um.

    Parameters
    ----------
    x : ndarray, shape (n_runs, N) or (N,)
        Position error records, um.
    ts_s : float
        Sample period, s.
    nperseg : int
        Segment length, samples (frequency resolution 1 / (nperseg ts)).

    Returns
    -------
    f_hz : ndarray, shape (nperseg // 2 + 1,)
    amplitude_um : ndarray, same shape
        sqrt(mean |X|^2) * 2 / sum(w) over segments and runs (a sine on a bin reads its
        amplitude; the DC bin is halved accordingly).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    w = signal.get_window('hann', nperseg)
    step = nperseg // 2
    starts = range(0, x.shape[1] - nperseg + 1, step)
    segs = np.stack([x[:, s:s + nperseg] for s in starts], axis=1)
    segs = segs - segs.mean(axis=-1, keepdims=True)
    spec = np.fft.rfft(segs * w, axis=-1)
    power = np.mean(np.abs(spec) ** 2, axis=(0, 1))
    amp = np.sqrt(power) * 2.0 / w.sum()
    amp[0] *= 0.5
    return np.fft.rfftfreq(nperseg, ts_s), amp


DSA_SPANS_HZ = tuple(102400.0 / 2 ** i for i in range(16))
"""Base-band spans of the HP 35670A (one channel: 102.4 kHz / 2^n), Hz."""
DSA_LINES = (100, 200, 400, 800, 1600)
"""Line counts the HP 35670A offers (400 is its preset)."""


def dsa_spectrum(x: np.ndarray, ts_s: float, span_hz: float, lines: int,
                 overlap: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum as a dynamic signal analyser shows it (HP 35670A emulation), um.

    The analyser's record is ``lines / span_hz`` long and its lines are ``n span / lines``,
    n = 0 .. lines. Here each record of the 33 kHz signal is that long rounded to whole samples
    (N), so the lines are n / (N ts) (32.0 Hz for 12.8 kHz / 400 lines becomes 31.99 Hz); it is
    Hann-windowed, DC coupled (no mean removed, as an analyser on DC coupling: a quasi-static
    offset leaks into the first lines), transformed, and |X| RMS-averaged over records
    (overlap ``overlap``) and rows. A sine on a line reads its amplitude.

    Parameters
    ----------
    x : ndarray, shape (n_runs, N) or (N,)
        Position error records, um.
    ts_s : float
        Sample period, s.
    span_hz : float
        Span, Hz (below the Nyquist frequency of ``ts_s``).
    lines : int
        Number of lines.
    overlap : float
        Record overlap, 0 <= overlap < 1.

    Returns
    -------
    f_hz : ndarray, shape (lines + 1,)
    amplitude_um : ndarray, same shape
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if not 0.0 < span_hz < 0.5 / ts_s:
        raise ValueError(f'span_hz must lie in (0, Nyquist), got {span_hz!r}')
    n = round(lines / span_hz / ts_s)
    if n > x.shape[1]:
        raise ValueError(f'records of {n} samples do not fit into {x.shape[1]}')
    w = signal.get_window('hann', n)
    step = max(1, round(n * (1.0 - overlap)))
    starts = range(0, x.shape[1] - n + 1, step)
    segs = np.stack([x[:, s:s + n] for s in starts], axis=1)
    spec = np.fft.rfft(segs * w, axis=-1)[..., :lines + 1]
    f = np.fft.rfftfreq(n, ts_s)[:lines + 1]
    amp = np.sqrt(np.mean(np.abs(spec) ** 2, axis=(0, 1))) * 2.0 / w.sum()
    amp[0] *= 0.5
    return f, amp


def line_at(f_hz: np.ndarray, values: np.ndarray, f0_hz: float) -> tuple[float, float]:
    """(frequency, value) of the line nearest ``f0_hz`` (as read off an analyser display)."""
    i = int(np.argmin(np.abs(f_hz - f0_hz)))
    return float(f_hz[i]), float(values[i])


def settle_time(t_s: np.ndarray, x: np.ndarray, band: float) -> float:
    """Time of the last sample at which |x| exceeds ``band`` (``t_s[0]`` if none), s.

    Parameters
    ----------
    t_s : ndarray, shape (N,)
        Times, s.
    x : ndarray, shape (N,) or (N, m)
        Deviation from the final value (rows: samples; a vector's Euclidean norm is used).
    band : float
        Threshold, same unit as x.
    """
    x = np.asarray(x, dtype=float)
    mag = np.abs(x) if x.ndim == 1 else np.linalg.norm(x, axis=1)
    out = np.nonzero(mag > band)[0]
    if out.size == 0:
        return float(t_s[0])
    i = int(out[-1]) + 1
    return float(t_s[min(i, len(t_s) - 1)])


def welch_psd(x: np.ndarray, ts_s: float, nperseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD (Hann, 50 % overlap, one-sided) averaged over the rows of ``x``, um^2/Hz."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    f, p = signal.welch(x, fs=1.0 / ts_s, window='hann', nperseg=nperseg, axis=-1)
    return f, p.mean(axis=0)


def value_at(f_hz: np.ndarray, values: np.ndarray, f0_hz: float) -> float:
    """Value at the bin nearest ``f0_hz``."""
    return float(values[int(np.argmin(np.abs(np.asarray(f_hz) - f0_hz)))])


def sigma3(x: np.ndarray) -> float:
    """3 sigma of the rows of ``x`` pooled (each row about its own mean), same unit as x."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return 3.0 * float(np.sqrt(np.mean(np.var(x, axis=-1))))


def step_average(y: np.ndarray) -> dict[str, np.ndarray]:
    """Mean response and envelope of many step responses (rows), Figs. 8-10.

    Returns
    -------
    dict
        ``mean``, ``lo``, ``hi`` (min/max envelope), ``std``; each shape (N,).
    """
    y = np.atleast_2d(np.asarray(y, dtype=float))
    return {'mean': y.mean(axis=0), 'lo': y.min(axis=0), 'hi': y.max(axis=0),
            'std': y.std(axis=0)}


# --------------------------------------------------------------------------------------------
# Linear loop
# --------------------------------------------------------------------------------------------

def margins(loop_fn: Callable[[np.ndarray], np.ndarray], f_lo_hz: float, f_hi_hz: float,
            n: int = 4000) -> dict:
    """Crossover, phase margin and gain margin of an open loop L(f) = P C.

    Parameters
    ----------
    loop_fn : callable
        ``loop_fn(f_hz array) -> complex array`` (L, without the loop's minus sign).
    f_lo_hz, f_hi_hz : float
        Search range, Hz (f_hi below Nyquist).
    n : int
        Log grid points for bracketing; every crossing is refined by Brent's method.

    Returns
    -------
    dict
        ``crossover_hz`` (first |L| = 1 going up in frequency), ``phase_margin_deg``
        (180 + arg L there, in (-180, 180]), ``gain_margin_db`` and ``phase_crossover_hz``
        (-20 log10 |L| at the first phase crossing above the crossover with |L| < 1: the
        classical reading next to the crossover), ``min_gain_margin_db`` (smallest such margin
        over all phase crossings above the crossover, e.g. at a phase-stabilised mode), and the
        lists ``gain_crossings`` [(f, 180 + arg L)] and ``phase_crossings``
        [(f, -20 log10 |L|)].
    """
    f = np.geomspace(f_lo_hz, f_hi_hz, n)
    lg = loop_fn(f)

    def mag(ff):
        return float(np.log(np.abs(loop_fn(np.array([ff]))[0])))

    def imag(ff):
        return float(loop_fn(np.array([ff]))[0].imag)

    m = np.log(np.abs(lg))
    gains = []
    for i in np.nonzero(np.sign(m[:-1]) != np.sign(m[1:]))[0]:
        fc = brentq(mag, f[i], f[i + 1], xtol=1e-10, rtol=1e-13)
        gains.append((fc, 180.0 + math.degrees(float(np.angle(loop_fn(np.array([fc]))[0])))))
    phases = []
    im = lg.imag
    for i in np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (lg.real[:-1] < 0.0))[0]:
        fp = brentq(imag, f[i], f[i + 1], xtol=1e-10, rtol=1e-13)
        lv = loop_fn(np.array([fp]))[0]
        if lv.real < 0.0:
            phases.append((fp, -20.0 * math.log10(abs(lv))))
    if not gains:
        raise ValueError('|L| never crosses 1 in the search range')
    fc, pm = gains[0]
    pm = (pm + 180.0) % 360.0 - 180.0
    cand = [(fp, g) for fp, g in phases if fp > fc and g > 0.0]
    fpc, gm = cand[0] if cand else (float('nan'), float('inf'))
    gmin = min((g for _, g in cand), default=float('inf'))
    return {'crossover_hz': fc, 'phase_margin_deg': pm, 'gain_margin_db': gm,
            'phase_crossover_hz': fpc, 'min_gain_margin_db': gmin, 'gain_crossings': gains,
            'phase_crossings': phases}


def controller_state_space(controller) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State space (A, B, C, D) of the controller C(z): e -> C(z) e (u_L is its negative).

    The controller's own realisation (:meth:`hdd_controller.linear.SosController.state_space`,
    :meth:`~hdd_controller.linear.PidController.state_space`).
    """
    return controller.state_space()


def closed_loop_poles(model, controller) -> np.ndarray:
    """Eigenvalues of the sampled closed loop of a :func:`~hdd_plant.spinstand.zoh_model`.

    States [x, u(k-1), xc]; e = y = c x (d = 0), u = -C(z) e.
    """
    phi, g0, g1, cp = model
    ac, bc, cc, dc = controller_state_space(controller)
    m = ac.shape[0]
    # u = -(cc xc + dc cp x)
    ux = -dc * cp
    uc = -cc
    top = np.hstack([phi + np.outer(g0, ux), g1[:, None], np.outer(g0, uc)])
    mid = np.hstack([ux[None, :], np.zeros((1, 1)), uc[None, :]])
    bot = np.hstack([np.outer(bc, cp), np.zeros((m, 1)), ac])
    return np.linalg.eigvals(np.vstack([top, mid, bot]))
