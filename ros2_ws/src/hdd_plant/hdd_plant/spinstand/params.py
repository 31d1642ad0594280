"""Parameters of the spin-stand plant: the calibrated and the literature numbers, and
:class:`SpinStandParams`, the frozen, validated parameter set of one plant.

Two of the four calibrated numbers are here (the gain K and the delay tau); the other two, the
first flexible mode's residue and damping, are part of the flexibility
(:mod:`hdd_plant.spinstand.model`). Units: um, s, V; accelerations in um/s^2. No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from hdd_common.scenario import DISTURBANCES
from hdd_plant.peng import GAIN_UM_S2_PER_V, PIVOT_SCALINGS

__all__ = [
    'BENCHMARK_TS_S', 'DRIFT_FREQUENCIES_HZ', 'DRIFT_RMS_UM_S2', 'LDV_NOISE_PSD_UM2_PER_HZ',
    'MEASUREMENTS', 'NOISE_PSD_UM2_PER_HZ', 'RRO_AMPLITUDES_UM', 'SPINDLE_RPM',
    'SPINSTAND_DELAY_S', 'SPINSTAND_GAIN_UM_S2_PER_V', 'SPINSTAND_TS_S', 'TRACK_BIAS_UM_S2',
    'TRACK_PITCH_UM', 'WINDAGE_PSD_UM2_S4_PER_HZ', 'SpinStandParams', 'real_value',
]

SPINSTAND_TS_S = 1.0 / 33000.0
"""Sample period of the spin stand's DS1103 loop, s (Section 6)."""

# Calibrated so that the Section 6 controller gives the 1460 Hz crossover, 33 deg and 4.7 dB
# (docs/spinstand.md, tests/core/test_spinstand.py re-derives all four figures; the other two are
# hdd_plant.spinstand.model.MODE1_B2 and MODE1_ZETA).
SPINSTAND_GAIN_UM_S2_PER_V = 1.673e7
"""Rigid-body gain K, um/s^2 per V (crossover 1460 Hz)."""
SPINSTAND_DELAY_S = 4.93e-6
"""Input delay tau (DSP computation, converters, driver), s (phase margin 33 deg)."""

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


def real_value(name: str, value, *, positive: bool = False, nonneg: bool = False) -> float:
    """``value`` as a float, or a ValueError naming ``name`` (not a real number, not finite,
    not positive with ``positive``, negative with ``nonneg``)."""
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


@dataclass(frozen=True)
class SpinStandParams:
    """Parameters of :class:`~hdd_plant.spinstand.SpinStandPlant` (defaults: the documented
    spin stand).

    Parameters
    ----------
    ts_s : float
        Sample period, s.
    substeps : int
        RK4 sub-steps per sample (>= 2 with a delay: one at least before and after t_k + tau).
    disturbance : str
        Bias/friction switch, one of :data:`hdd_common.scenario.DISTURBANCES`.
    pivot_scaling : str
        How Peng's bias and friction carry over to this actuator, see
        :func:`hdd_plant.peng.peng_law`.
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
    bias_scale, friction_scale : float
        Bias and friction of this drive as multiples of the law's (>= 0;
        :func:`hdd_plant.peng.scaled_law`).
    mode_frequency_scales, mode_damping_scales : tuple of float
        Empty (the stand's flexible modes) or one positive factor per section of
        :data:`~hdd_plant.spinstand.SPINSTAND_SECTIONS`: each mode's frequency and pole damping
        as multiples of the stand's (:func:`hdd_plant.flex.scaled_sections`).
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
    bias_scale: float = 1.0
    friction_scale: float = 1.0
    mode_frequency_scales: tuple[float, ...] = ()
    mode_damping_scales: tuple[float, ...] = ()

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
                object.__setattr__(self, f.name, real_value(f.name, v))
            elif f.name == 'pivot_scaling':
                if v not in PIVOT_SCALINGS:
                    raise ValueError(
                        f'pivot_scaling must be one of {", ".join(PIVOT_SCALINGS)}, got {v!r}')
            elif f.name in ('mode_frequency_scales', 'mode_damping_scales'):
                if isinstance(v, (str, bytes)) or not hasattr(v, '__iter__'):
                    raise ValueError(f'{f.name} must be a sequence, got {v!r}')
                object.__setattr__(self, f.name, tuple(
                    real_value(f'{f.name}[{i}]', a, positive=True) for i, a in enumerate(v)))
            elif f.name == 'rro_amplitudes_um':
                if isinstance(v, (str, bytes)) or not hasattr(v, '__iter__'):
                    raise ValueError(f'rro_amplitudes_um must be a sequence, got {v!r}')
                object.__setattr__(self, f.name, tuple(
                    real_value(f'rro_amplitudes_um[{i}]', a, nonneg=True)
                    for i, a in enumerate(v)))
            else:
                object.__setattr__(self, f.name, real_value(
                    f.name, v, positive=f.name in ('ts_s', 'gain_um_s2_per_v', 'spindle_rpm'),
                    nonneg=True))
        if not self.delay_s < self.ts_s:
            raise ValueError(f'delay_s must be below ts_s, got {self.delay_s!r}')
        if self.substeps < (2 if self.delay_s > 0.0 else 1):
            raise ValueError(f'substeps must be >= 2 with a delay (>= 1 without), '
                             f'got {self.substeps!r}')
        self.sections()  # validates the mode scales

    def sections(self) -> tuple:
        """The flexible modes of this drive: the stand's sections with its mode scales."""
        from hdd_plant.flex import scaled_sections
        from hdd_plant.spinstand.model import SPINSTAND_SECTIONS

        return scaled_sections(SPINSTAND_SECTIONS, self.mode_frequency_scales,
                               self.mode_damping_scales)

    def law(self):
        """Peng's law carried over to this drive (gain, pivot scaling, bias and friction)."""
        from hdd_plant.peng import peng_law, scaled_law

        return scaled_law(peng_law(self.disturbance, self.gain_um_s2_per_v, self.pivot_scaling),
                          self.bias_scale, self.friction_scale)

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
