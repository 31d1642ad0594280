"""The spin stand's flexibility and its exact linear model: the sections of G_r (Peng's (12)
with the first mode recalibrated) and the sampled model of K/s^2 G_r(s) e^{-s tau} with a
zero-order hold on u, and its frequency response.

The first mode's residue and damping are two of the four calibrated numbers (the other two, K
and tau, are in :mod:`hdd_plant.spinstand.params`). Units: um, s, V. No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from hdd_plant.flex import GR_SECTIONS, Section, cascade_state_space

__all__ = ['MODE1_B2', 'MODE1_ZETA', 'SPINSTAND_SECTIONS', 'zoh_frequency_response',
           'zoh_model']

# Calibrated with SPINSTAND_GAIN_UM_S2_PER_V and SPINSTAND_DELAY_S (hdd_plant.spinstand.params)
# so that the Section 6 controller gives the 1460 Hz crossover, 33 deg, 4.7 dB and the 13.6 dB
# error-rejection peak (docs/spinstand.md; tests/core/test_spinstand.py re-derives all four
# figures).
MODE1_B2 = 0.408
"""High-frequency gain of the 5.9 kHz section (Peng: 0.8709); residue 1 - b2 (gain margin)."""
MODE1_ZETA = 0.0256
"""Damping of the 5.9 kHz mode (Peng: 0.02; error-rejection peak 13.6 dB)."""

_W1_SQ = GR_SECTIONS[0].a0  # 1.369e9 rad^2/s^2: 5.89 kHz, kept from Peng
SPINSTAND_SECTIONS: tuple[Section, ...] = (
    Section(MODE1_B2, GR_SECTIONS[0].b1, _W1_SQ, 2.0 * MODE1_ZETA * math.sqrt(_W1_SQ), _W1_SQ),
    *GR_SECTIONS[1:],
)
"""Flexibility of the spin-stand actuator: Peng's G_r (12) with the first mode recalibrated."""


def zoh_model(gain_um_s2_per_v: float, sections: tuple[Section, ...], delay_s: float,
              ts_s: float, stiffness_per_s2: float = 0.0,
              damping_per_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """Exact sampled model of u -> y for the linear plant K/s^2 G_r(s) e^{-s tau}, ZOH on u.

    ``x(k+1) = phi x(k) + g0 u(k) + g1 u(k-1)``, ``y(k) = c x(k)`` with x = [y_bar, yd_bar,
    G_r states] (0 <= tau < ts: u(k-1) acts on [t_k, t_k + tau), u(k) on the rest). With
    ``stiffness_per_s2`` k or ``damping_per_s`` c the rigid body is K/(s^2 + c s + k) instead
    (:func:`~hdd_plant.spinstand.pivot.pivot_linearisation`: the plant with its small-signal
    bias spring and viscous friction).

    Returns
    -------
    phi : ndarray, shape (n, n)
    g0, g1 : ndarray, shape (n,)
    c : ndarray, shape (n,)
    """
    if not 0.0 <= delay_s < ts_s:
        raise ValueError(f'delay_s must lie in [0, ts_s), got {delay_s!r}')
    ar, br, cr, dr = cascade_state_space(sections)
    n = ar.shape[0] + 2
    a = np.zeros((n, n))
    a[0, 1] = 1.0
    a[1, 0] = -float(stiffness_per_s2)
    a[1, 1] = -float(damping_per_s)
    a[2:, 2:] = ar
    a[2:, 0] = br
    b = np.zeros(n)
    b[1] = gain_um_s2_per_v
    c = np.zeros(n)
    c[0] = dr
    c[2:] = cr

    def step(t: float) -> tuple[np.ndarray, np.ndarray]:
        m = np.zeros((n + 1, n + 1))
        m[:n, :n] = a * t
        m[:n, n] = b * t
        e = expm(m)
        return e[:n, :n], e[:n, n]

    phi, _ = step(ts_s)
    phi_rest, g0 = step(ts_s - delay_s)
    _, g_head = step(delay_s)
    return phi, g0, phi_rest @ g_head, c


def zoh_frequency_response(model, f_hz, ts_s: float) -> np.ndarray:
    """P(e^{j w Ts}) = c (zI - phi)^-1 (g0 + g1 / z) of a :func:`zoh_model`, um/V.

    Parameters
    ----------
    model : tuple
        ``(phi, g0, g1, c)``.
    f_hz : array_like, shape (k,)
        Frequencies, Hz.
    ts_s : float
        Sample period, s.

    Returns
    -------
    ndarray of complex, shape (k,)
    """
    phi, g0, g1, c = model
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    z = np.exp(2j * math.pi * f * ts_s)
    eye = np.eye(phi.shape[0])
    return np.array([c @ np.linalg.solve(zz * eye - phi, g0 + g1 / zz) for zz in z],
                    dtype=complex)
