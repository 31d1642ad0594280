"""Spin-stand VCM plant for the Section 6 experiment, with the disturbances of a spinning disk.

The paper's 3.5in actuator is identified only as a 12th-order model that is not printed. This
module builds a documented stand-in (see ``docs/spinstand.md``) with the structure of the Peng
model of Section 5 (rigid pivot with bias and stick-slip friction, then a five-section
flexibility, 2 + 10 = 12 states), a computation delay, and three disturbances::

    u(k) --[delay tau]--> pivot:  ydd_bar = K u + w(k) + a_bias(y_bar) + a_fric  --> G_r --+
                                                                                          |
    y(k) = (G_r y_bar)(t_k) + r(k) + n(k)   <--  RRO r, measurement noise n  <------------+

* K, tau and the first mode's residue and damping are calibrated so that the loop with the
  Section 6 controller has the paper's crossover (1460 Hz), margins (33 deg, 4.7 dB) and error
  rejection peak (13.6 dB); every other number comes from the literature (Peng et al. 2005 as
  printed in the paper, the NSS/IEEJ HDD benchmark).
* Bias and friction are Peng's laws (10)-(11) with the accelerations kept (friction and bias
  torque per unit arm inertia) and the input-coupled terms written with the Peng-equivalent
  input u_p = u K / K_Peng, i.e. the same torque (``pivot_scaling='torque'``; 'volt' keeps
  f_V in volts instead, see :func:`peng_law`).
* Disturbances (each switchable and seeded): repeatable run-out at 3300 rpm and its 2nd and 3rd
  harmonics added to the measured position, windage torque noise (white, zero-order held over
  each sample), measurement noise (white); amplitudes from the NSS HDD benchmark, converted to
  this sample rate at constant power spectral density.

Each sample is split at t_k + tau, where u(k-1) gives way to u(k). Within a sub-step the pivot
moves on a parabola (acceleration frozen at its explicit-midpoint value, second order), so a
velocity zero is located in closed form and the stick checks of (10)-(11) are made there; G_r
is driven exactly by the cubic Hermite interpolant of the pivot trajectory (as in
:class:`hdd_plant.model.VcmPlant`). With friction and bias off the scheme is exact.
Units: um, s, V; accelerations in um/s^2. No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.linalg import expm

from hdd_common.scenario import DISTURBANCES
from hdd_common.stamps import check_n_samples, check_ts_s
from hdd_plant.flex import (
    GR_SECTIONS,
    Section,
    cascade_state_space,
    flex_matrix,
)
from hdd_plant.model import (
    GAIN_UM_S2_PER_V,
    PIVOT_SCALINGS,
    PivotLaw,
    peng_law,
)

__all__ = [
    'BENCHMARK_TS_S',
    'DEMAND_KINDS',
    'DRIFT_FREQUENCIES_HZ',
    'DRIFT_RMS_UM_S2',
    'LDV_NOISE_PSD_UM2_PER_HZ',
    'MEASUREMENTS',
    'MODE1_B2',
    'MODE1_ZETA',
    'NOISE_PSD_UM2_PER_HZ',
    'PIVOT_SCALINGS',
    'RRO_AMPLITUDES_UM',
    'SPINDLE_RPM',
    'SPINSTAND_DELAY_S',
    'SPINSTAND_GAIN_UM_S2_PER_V',
    'SPINSTAND_SECTIONS',
    'SPINSTAND_TS_S',
    'STUDY_PIVOT_SCALING',
    'TRACK_BIAS_UM_S2',
    'TRACK_PITCH_UM',
    'WINDAGE_PSD_UM2_S4_PER_HZ',
    'SpinDisk',
    'SpinStandParams',
    'SpinStandPlant',
    'PivotLaw',
    'SpinStandScenario',
    'flex_matrix',
    'peng_law',
    'pivot_interval',
    'pivot_linearisation',
    'zoh_frequency_response',
    'zoh_model',
]

# --------------------------------------------------------------------------------------------
# Numbers: calibrated (4) and from the literature
# --------------------------------------------------------------------------------------------

SPINSTAND_TS_S = 1.0 / 33000.0
"""Sample period of the spin stand's DS1103 loop, s (Section 6)."""

# Calibrated so that the Section 6 controller gives the 1460 Hz crossover, 33 deg and 4.7 dB
# (docs/spinstand.md, tests/test_spinstand.py re-derives all four figures).
SPINSTAND_GAIN_UM_S2_PER_V = 1.673e7
"""Rigid-body gain K, um/s^2 per V (crossover 1460 Hz)."""
SPINSTAND_DELAY_S = 4.93e-6
"""Input delay tau (DSP computation, converters, driver), s (phase margin 33 deg)."""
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

SPINDLE_RPM = 3300.0
"""Spindle speed of the spin stand (Section 6), rev/min; RRO fundamental 55 Hz."""
TRACK_PITCH_UM = 0.254
"""Track pitch of a 100 kTPI drive (the benchmark's unit 'track', and the paper's 200 nm), um."""
RRO_AMPLITUDES_UM: tuple[float, ...] = (0.15 * TRACK_PITCH_UM, 0.03 * TRACK_PITCH_UM,
                                        0.006 * TRACK_PITCH_UM)
"""RRO amplitudes at 1x, 2x, 3x the spindle frequency (NSS benchmark: 0.15/0.03/0.006 track)."""

BENCHMARK_TS_S = 60.0 / 7200.0 / 220.0
"""Sample period of the NSS benchmark (7200 rpm, 220 sectors), s; its noise sigmas refer to it."""
# One-sided PSD = 2 sigma^2 Ts at the benchmark's rate; kept constant across sample rates as the
# benchmark does ('disturbance power independent of the sampling period').
WINDAGE_PSD_UM2_S4_PER_HZ = 2.0 * (1.0e-4 * 1.0e3 * 1e6) ** 2 * BENCHMARK_TS_S
"""Windage torque noise as acceleration: 1e-4 A (1 sigma) x Kf/m = 1e3 m/s^2/A, (um/s^2)^2/Hz."""
NOISE_PSD_UM2_PER_HZ = 2.0 * (1.5e-2 * TRACK_PITCH_UM) ** 2 * BENCHMARK_TS_S
"""Position measurement noise: 1.5e-2 track (1 sigma) at the benchmark rate, um^2/Hz."""

DEMAND_KINDS = ('none', 'sine', 'step')

MEASUREMENTS = ('pes', 'ldv')
"""Position measurement models: 'pes' (the NSS benchmark's PES: head + run-out + demodulation
noise) and 'ldv' (the paper's stand, footnote 10: a laser Doppler vibrometer reads the head in
the lab frame, so neither the disk's run-out nor PES demodulation noise enters; only the LDV's
noise floor does)."""
# Polytec does not print a displacement noise floor for the OFV 3001 S we could cite; 1 nm rms
# per 33 kHz sample (white) is an assumption, a quarter of the benchmark PES noise (4.3 nm).
LDV_NOISE_PSD_UM2_PER_HZ = 2.0 * (1.0e-3) ** 2 * SPINSTAND_TS_S
"""LDV noise floor (assumption, docs/spinstand.md): 1 nm rms at 33 kHz, one-sided um^2/Hz."""
# Peng's flex-cable law (9) -0.02887 atan(0.5886 y_bar) V, at 1 um from its neutral point, as
# acceleration at Peng's gain: the test track is not where the cable is neutral.
TRACK_BIAS_UM_S2 = -GAIN_UM_S2_PER_V * 0.02887 * math.atan(0.5886 * 1.0)
"""Quasi-static actuator bias at the test track (flex-cable preload), um/s^2 (-3.6e6;
'torque' scaling; multiplied by K / 2.35e8 under 'volt')."""
DRIFT_FREQUENCIES_HZ = (0.5, 1.1, 2.3, 4.7)
"""Frequencies of the low-frequency torque drift (sum of sines, seeded phases), Hz."""
DRIFT_RMS_UM_S2 = 0.1 * abs(TRACK_BIAS_UM_S2)
"""RMS of the torque drift (assumption: 10 % of the track bias), um/s^2."""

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
low-frequency nonlinearity. :class:`SpinStandParams` and :class:`SpinStandScenario` keep
'torque' as their default for single runs and the graph (the batched and step-by-step loops
share it)."""

def _real(name: str, value, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{name} must be a real number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if positive and value <= 0.0:
        raise ValueError(f'{name} must be positive, got {value!r}')
    if nonneg and value < 0.0:
        raise ValueError(f'{name} must not be negative, got {value!r}')
    return value


# --------------------------------------------------------------------------------------------
# Pivot with Peng's bias and stick-slip friction, scaled to this actuator
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Flexibility over unequal Hermite pieces, and the exact linear (ZOH + delay) model
# --------------------------------------------------------------------------------------------


def pivot_linearisation(law: PivotLaw) -> tuple[float, float]:
    """Small-signal pivot of Peng's law at the track centre: (stiffness 1/s^2, damping 1/s).

    ``ydd_bar = K u - k y_bar - c yd_bar`` for small y_bar while sliding: k = -kb cb, the
    slope of the bias spring -kb atan(cb y_bar) at 0 (its natural frequency sqrt(k) / 2 pi),
    and c the viscous coefficient. The Coulomb and stick terms have no small-signal
    linearisation and are left out.
    """
    return (-law.kb_um_s2 * law.cb_per_um if law.bias else 0.0,
            law.cd_per_s if law.friction else 0.0)


def zoh_model(gain_um_s2_per_v: float, sections: tuple[Section, ...], delay_s: float,
              ts_s: float, stiffness_per_s2: float = 0.0,
              damping_per_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """Exact sampled model of u -> y for the linear plant K/s^2 G_r(s) e^{-s tau}, ZOH on u.

    ``x(k+1) = phi x(k) + g0 u(k) + g1 u(k-1)``, ``y(k) = c x(k)`` with x = [y_bar, yd_bar,
    G_r states] (0 <= tau < ts: u(k-1) acts on [t_k, t_k + tau), u(k) on the rest). With
    ``stiffness_per_s2`` k or ``damping_per_s`` c the rigid body is K/(s^2 + c s + k) instead
    (:func:`pivot_linearisation`: the plant with its small-signal bias spring and viscous
    friction).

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


# --------------------------------------------------------------------------------------------
# Parameters, disturbances, plant
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpinStandParams:
    """Parameters of :class:`SpinStandPlant` (defaults: the documented spin stand).

    Parameters
    ----------
    ts_s : float
        Sample period, s.
    substeps : int
        RK4 sub-steps per sample (>= 2 with a delay: one at least before and after t_k + tau).
    disturbance : str
        Bias/friction switch, one of :data:`hdd_common.scenario.DISTURBANCES`.
    pivot_scaling : str
        How Peng's bias and friction carry over to this actuator, see :func:`peng_law`.
    rro, windage, noise : bool
        Switches of the disk disturbances: repeatable run-out, windage torque noise, position
        measurement noise.
    seed : int
        Seed of the disturbance realisation (>= 0).
    gain_um_s2_per_v : float
        Rigid-body gain K, um/s^2 per V.
    delay_s : float
        Input delay tau, 0 <= tau < ts_s, s.
    spindle_rpm : float
        Spindle speed, rev/min.
    rro_amplitudes_um : tuple of float
        RRO amplitudes at 1x, 2x, ... the spindle frequency, um.
    windage_psd_um2_s4_per_hz : float
        One-sided PSD of the windage acceleration, (um/s^2)^2/Hz.
    noise_psd_um2_per_hz : float
        One-sided PSD of the PES measurement noise, um^2/Hz.
    measurement : str
        :data:`MEASUREMENTS`: 'pes' (default, the benchmark: run-out and PES noise in y) or
        'ldv' (the paper's stand: y = head + LDV noise floor; ``rro`` then does not reach y).
    ldv_noise_psd_um2_per_hz : float
        One-sided PSD of the LDV noise floor, um^2/Hz ('ldv'; switched by ``noise``).
    track_bias : bool
        Quasi-static actuator bias at the test track (a constant torque), default off.
    track_bias_um_s2 : float
        Its level as an acceleration, um/s^2 (scaled like Peng's bias by ``pivot_scaling``).
    drift : bool
        Low-frequency torque drift (sum of sines at :data:`DRIFT_FREQUENCIES_HZ`, seeded
        phases), default off.
    drift_rms_um_s2 : float
        Its RMS, um/s^2 (scaled like the track bias).
    """

    ts_s: float = SPINSTAND_TS_S
    substeps: int = 4
    disturbance: str = 'full'
    pivot_scaling: str = 'torque'
    rro: bool = True
    windage: bool = True
    noise: bool = True
    seed: int = 0
    gain_um_s2_per_v: float = SPINSTAND_GAIN_UM_S2_PER_V
    delay_s: float = SPINSTAND_DELAY_S
    spindle_rpm: float = SPINDLE_RPM
    rro_amplitudes_um: tuple[float, ...] = RRO_AMPLITUDES_UM
    windage_psd_um2_s4_per_hz: float = WINDAGE_PSD_UM2_S4_PER_HZ
    noise_psd_um2_per_hz: float = NOISE_PSD_UM2_PER_HZ
    measurement: str = 'pes'
    ldv_noise_psd_um2_per_hz: float = LDV_NOISE_PSD_UM2_PER_HZ
    track_bias: bool = False
    track_bias_um_s2: float = TRACK_BIAS_UM_S2
    drift: bool = False
    drift_rms_um_s2: float = DRIFT_RMS_UM_S2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ('rro', 'windage', 'noise', 'track_bias', 'drift'):
                if not isinstance(v, (bool, np.bool_)):
                    raise ValueError(f'{f.name} must be a bool, got {v!r}')
                object.__setattr__(self, f.name, bool(v))
            elif f.name in ('substeps', 'seed'):
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                    raise ValueError(f'{f.name} must be a non-negative integer, got {v!r}')
                object.__setattr__(self, f.name, int(v))
            elif f.name == 'disturbance':
                if v not in DISTURBANCES:
                    raise ValueError(
                        f'disturbance must be one of {", ".join(DISTURBANCES)}, got {v!r}')
            elif f.name == 'measurement':
                if v not in MEASUREMENTS:
                    raise ValueError(
                        f'measurement must be one of {", ".join(MEASUREMENTS)}, got {v!r}')
            elif f.name == 'track_bias_um_s2':
                object.__setattr__(self, f.name, _real(f.name, v))
            elif f.name == 'pivot_scaling':
                if v not in PIVOT_SCALINGS:
                    raise ValueError(
                        f'pivot_scaling must be one of {", ".join(PIVOT_SCALINGS)}, got {v!r}')
            elif f.name == 'rro_amplitudes_um':
                if isinstance(v, (str, bytes)) or not hasattr(v, '__iter__'):
                    raise ValueError(f'rro_amplitudes_um must be a sequence, got {v!r}')
                object.__setattr__(self, f.name, tuple(
                    _real(f'rro_amplitudes_um[{i}]', a, nonneg=True) for i, a in enumerate(v)))
            else:
                object.__setattr__(self, f.name, _real(
                    f.name, v, positive=f.name in ('ts_s', 'gain_um_s2_per_v', 'spindle_rpm'),
                    nonneg=True))
        if not self.delay_s < self.ts_s:
            raise ValueError(f'delay_s must be below ts_s, got {self.delay_s!r}')
        if self.substeps < (2 if self.delay_s > 0.0 else 1):
            raise ValueError(f'substeps must be >= 2 with a delay (>= 1 without), '
                             f'got {self.substeps!r}')

    @property
    def pieces(self) -> tuple[int, float, int, float]:
        """(n1, h1, n2, h2): sub-steps and lengths before and after t_k + tau."""
        if self.delay_s == 0.0:
            return 0, 0.0, self.substeps, self.ts_s / self.substeps
        n1 = min(max(1, round(self.substeps * self.delay_s / self.ts_s)), self.substeps - 1)
        n2 = self.substeps - n1
        return n1, self.delay_s / n1, n2, (self.ts_s - self.delay_s) / n2

    @property
    def windage_sigma_um_s2(self) -> float:
        """Per-sample standard deviation of the windage acceleration, um/s^2."""
        return math.sqrt(self.windage_psd_um2_s4_per_hz / (2.0 * self.ts_s))

    @property
    def noise_sigma_um(self) -> float:
        """Per-sample standard deviation of the measurement noise (PES or LDV), um."""
        psd = self.noise_psd_um2_per_hz if self.measurement == 'pes' \
            else self.ldv_noise_psd_um2_per_hz
        return math.sqrt(psd / (2.0 * self.ts_s))

    @property
    def rro_in_measurement(self) -> bool:
        """True if run-out enters y (switched on, and a PES measurement)."""
        return self.rro and self.measurement == 'pes'

    @property
    def torque_scale(self) -> float:
        """Factor of the track bias and drift levels: 1 ('torque'), K / 2.35e8 ('volt')."""
        return 1.0 if self.pivot_scaling == 'torque' else \
            self.gain_um_s2_per_v / GAIN_UM_S2_PER_V

    @property
    def rro_frequencies_hz(self) -> tuple[float, ...]:
        """Frequencies of the RRO components, Hz."""
        return tuple((i + 1) * self.spindle_rpm / 60.0 for i in range(len(
            self.rro_amplitudes_um)))


class SpinDisk:
    """The disk disturbances of one seeded realisation: RRO r(k), windage w(k), noise n(k).

    Three independent streams spawned from ``SeedSequence(seed)`` (run-out phases, windage,
    noise), each ``Generator(PCG64(child))``. Per-sample draws (:meth:`windage_um_s2`,
    :meth:`noise_um`) and the bulk :meth:`sequences` give identical values.

    Parameters
    ----------
    params : SpinStandParams
        Switches, seed and amplitudes.
    """

    def __init__(self, params: SpinStandParams) -> None:
        self.params = params
        self._omega = tuple(2.0 * math.pi * f for f in params.rro_frequencies_hz)
        self.reset()

    def reset(self) -> None:
        """Restart the realisation: draw the RRO phases, rewind the noise streams."""
        p = self.params
        # A fourth child for the drift: spawn keys 0-2 (and so every earlier realisation) stay.
        rro_ss, wind_ss, noise_ss, drift_ss = np.random.SeedSequence(p.seed).spawn(4)
        rng_rro = np.random.Generator(np.random.PCG64(rro_ss))
        self.phases = tuple(2.0 * math.pi * float(x) for x in
                            rng_rro.random(len(p.rro_amplitudes_um)))
        self._wind = np.random.Generator(np.random.PCG64(wind_ss))
        self._noise = np.random.Generator(np.random.PCG64(noise_ss))
        self._sw = p.windage_sigma_um_s2
        self._sn = p.noise_sigma_um
        rng_drift = np.random.Generator(np.random.PCG64(drift_ss))
        self.drift_phases = tuple(2.0 * math.pi * float(x) for x in
                                  rng_drift.random(len(DRIFT_FREQUENCIES_HZ)))
        scale = p.torque_scale
        self._bias = p.track_bias_um_s2 * scale if p.track_bias else 0.0
        # Equal amplitudes; the RMS of a sum of unit sines is sqrt(n / 2).
        self._drift_a = (p.drift_rms_um_s2 * scale / math.sqrt(0.5 * len(DRIFT_FREQUENCIES_HZ))
                         if p.drift else 0.0)
        self._drift_w = tuple(2.0 * math.pi * f for f in DRIFT_FREQUENCIES_HZ)

    def rro_um(self, k: int) -> float:
        """Run-out r(k) = sum_h A_h sin(omega_h t_k + phi_h), um (0 when switched off)."""
        if not self.params.rro_in_measurement:
            return 0.0
        t = k * self.params.ts_s
        r = 0.0
        for a, w, ph in zip(self.params.rro_amplitudes_um, self._omega, self.phases,
                            strict=True):
            r += a * math.sin(w * t + ph)
        return r

    def windage_um_s2(self) -> float:
        """Next windage acceleration w(k), um/s^2 (held over one sample)."""
        return self._sw * float(self._wind.standard_normal()) if self.params.windage else 0.0

    def torque_um_s2(self, k: int) -> float:
        """Torque disturbance of sample k as acceleration: windage w(k) (next draw) + track
        bias + drift(t_k), um/s^2."""
        w = self.windage_um_s2()
        if self._bias != 0.0:
            w = w + self._bias
        if self._drift_a != 0.0:
            t = k * self.params.ts_s
            dr = 0.0
            for om, ph in zip(self._drift_w, self.drift_phases, strict=True):
                dr += math.sin(om * t + ph)
            w = w + self._drift_a * dr
        return w

    def noise_um(self) -> float:
        """Next measurement noise n(k), um."""
        return self._sn * float(self._noise.standard_normal()) if self.params.noise else 0.0

    def sequences(self, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """r, w, n for k = 0 .. n_steps - 1 at once (after a :meth:`reset`).

        Returns
        -------
        rro_um, windage_um_s2, noise_um : ndarray, shape (n_steps,)
            Run-out in y, torque disturbance (windage + track bias + drift, as
            :meth:`torque_um_s2`), measurement noise.
        """
        p = self.params
        k = np.arange(n_steps)
        r = np.zeros(n_steps)
        if p.rro_in_measurement:
            t = k * p.ts_s
            for a, w, ph in zip(p.rro_amplitudes_um, self._omega, self.phases, strict=True):
                r += a * np.sin(w * t + ph)
        w = self._sw * self._wind.standard_normal(n_steps) if p.windage else np.zeros(n_steps)
        n = self._sn * self._noise.standard_normal(n_steps) if p.noise else np.zeros(n_steps)
        if self._bias != 0.0:
            w = w + self._bias
        if self._drift_a != 0.0:
            t = k * p.ts_s
            dr = np.zeros(n_steps)
            for om, ph in zip(self._drift_w, self.drift_phases, strict=True):
                dr += np.sin(om * t + ph)
            w = w + self._drift_a * dr
        return r, w, n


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
        self._law = peng_law(p.disturbance, p.gain_um_s2_per_v, p.pivot_scaling)
        self._n1, self._h1, self._n2, self._h2 = p.pieces
        pieces = (self._h1,) * self._n1 + (self._h2,) * self._n2
        self._mat = flex_matrix(SPINSTAND_SECTIONS, pieces)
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


# --------------------------------------------------------------------------------------------
# One spin-stand scenario: demand, plant switches, seed
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpinStandScenario:
    """A run on the spin stand: demand d(k), plant switches, seed, NN configuration name.

    Parameters
    ----------
    demand : str
        'sine' (``amplitude_um sin(2 pi frequency_hz t_k)``), 'step' (``amplitude_um`` from
        ``step_time_s``) or 'none' (d = 0), see :data:`DEMAND_KINDS`.
    amplitude_um : float
        Sine amplitude or step height, um (Section 6.2.2: 0.2).
    frequency_hz : float
        Sine frequency, Hz (below Nyquist).
    duration_s : float
        Simulated duration, s.
    step_time_s : float
        Time of the step, s.
    nn : str
        'off' or an NN configuration name (``hdd_nn.rbf.named_config``).
    disturbance : str
        Bias/friction switch (:data:`hdd_common.scenario.DISTURBANCES`).
    pivot_scaling : str
        'torque' or 'volt', see :func:`peng_law`.
    rro, windage, noise : bool
        Disk disturbance switches.
    seed : int
        Disturbance seed.
    ts_s : float
        Sample period, s.
    """

    demand: str = 'sine'
    amplitude_um: float = 0.2
    frequency_hz: float = 100.0
    duration_s: float = 0.05
    step_time_s: float = 0.0
    nn: str = 'off'
    disturbance: str = 'full'
    pivot_scaling: str = 'torque'
    rro: bool = True
    windage: bool = True
    noise: bool = True
    seed: int = 0
    ts_s: float = SPINSTAND_TS_S

    def __post_init__(self) -> None:
        if self.demand not in DEMAND_KINDS:
            raise ValueError(f'demand must be one of {", ".join(DEMAND_KINDS)}, '
                             f'got {self.demand!r}')
        _real('amplitude_um', self.amplitude_um)
        check_ts_s(self.ts_s)
        if not 0.0 < _real('frequency_hz', self.frequency_hz) < 0.5 / self.ts_s:
            raise ValueError(f'frequency_hz must lie in (0, Nyquist), got {self.frequency_hz!r}')
        if _real('duration_s', self.duration_s) < self.ts_s:
            raise ValueError(f'duration_s must be at least one sample, got {self.duration_s!r}')
        check_n_samples(self.duration_s, self.ts_s)
        if not 0.0 <= _real('step_time_s', self.step_time_s) < self.duration_s:
            raise ValueError(f'step_time_s must lie in [0, duration_s), got {self.step_time_s!r}')
        if not isinstance(self.nn, str) or not self.nn:
            raise ValueError(f'nn must be a configuration name, got {self.nn!r}')
        # The plant parameters validate the rest.
        self.plant_params()

    @property
    def n_steps(self) -> int:
        """Number of samples."""
        return round(self.duration_s / self.ts_s)

    def demand_um(self, k: int) -> float:
        """d(k), um."""
        if self.demand == 'sine':
            return self.amplitude_um * math.sin(
                2.0 * math.pi * self.frequency_hz * (k * self.ts_s))
        if self.demand == 'step':
            return self.amplitude_um if k >= round(self.step_time_s / self.ts_s) else 0.0
        return 0.0

    def plant_params(self, **overrides) -> SpinStandParams:
        """The :class:`SpinStandParams` of this scenario (defaults for everything else)."""
        kw = dict(ts_s=self.ts_s, disturbance=self.disturbance,
                  pivot_scaling=self.pivot_scaling, rro=self.rro,
                  windage=self.windage, noise=self.noise, seed=self.seed)
        kw.update(overrides)
        return SpinStandParams(**kw)
