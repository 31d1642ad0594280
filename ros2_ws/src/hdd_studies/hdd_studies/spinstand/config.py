"""What the Section 6 study runs and what it compares against: :class:`StudyConfig`, its knobs
(defaults: the full study), and :data:`PAPER`, the paper's Section 6 numbers.

No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from hdd_nn.rbf import DEFAULT_READING, READINGS
from hdd_plant.spinstand import MEASUREMENTS, PIVOT_SCALINGS, STUDY_PIVOT_SCALING
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import DSA_LINES

__all__ = ['PAPER', 'StudyConfig']

PAPER = {
    'margins': {'crossover_hz': 1460.0, 'phase_margin_deg': 33.0, 'gain_margin_db': 4.7},
    'table3': {  # config -> (ER peak dB, bandwidth Hz, FFT 830 Hz dB, FFT 1850 Hz dB)
        'linear': (13.6, 713.6, -39.8, -29.6),
        'table2-node5': (12.8, 702.6, -37.3, -32.5),
        'table2-nodes235': (12.5, 703.2, -36.9, -29.1),
        'table2-nodes145': (14.1, 700.1, -37.3, -28.7),
        'table2-all9': (15.2, 674.0, -36.3, -30.5),
    },
    'table4': {'nodes235': (15.0, 20.0), 'maximal': (20.0, 20.0)},  # (ER 10 Hz, FFT 30 Hz) dB
}
"""The paper's Section 6 numbers (Tables 3, 4 and the margins of the linear loop)."""


@dataclass(frozen=True)
class StudyConfig:
    """Knobs of the study (defaults: the full study).

    Parameters
    ----------
    loops : tuple of str
        Loops to run ('section6', 'section5').
    f_min_hz : float
        Lowest sweep frequency, Hz.
    f_max_hz : float
        Highest sweep frequency of the 33 kHz loop, Hz (the 10 kHz loop uses at most
        0.8 x its Nyquist frequency).
    n_freqs : int
        Log-spaced sweep points.
    refine : int
        Extra points around each configuration's maximum (0: none).
    amplitude_um : float
        Sine amplitude of the demand, um (Section 6.2.2: 200 nm).
    settle_s : float
        Transient dropped before any window, s.
    min_periods : int
        Whole periods at the lowest frequency (sets the window, hence the batch length).
    sweep_seeds : int
        Disturbance realisations per sweep point (|E| RMS-averaged over them).
    spectrum_seeds : int
        Realisations of the d = 0 runs (spectra averaged over them).
    spectrum_resolution_hz : float
        Frequency resolution of the spectra (segment length 1 / (res ts)), Hz.
    step_runs : int
        Step responses averaged per configuration.
    step_amplitude_um : float
        Step height, um.
    step_pre_s, step_post_s : float
        Track following before the step and record after it, s.
    seed : int
        Base seed (every run's seed is derived from it).
    pivot_scaling : str
        Bias/friction scaling of the spin stand, 'torque' or 'volt'
        (:func:`hdd_plant.spinstand.peng_law`); default
        :data:`hdd_plant.spinstand.STUDY_PIVOT_SCALING` ('volt': with 'torque' Peng's bias
        spring sits at 318 Hz and undoes the stand's calibration, docs/spinstand.md).
    sensitivity : bool
        Also run :func:`run_sensitivity` (the earlier, shorter look at the readings; off by
        default, the readings below replace it).
    readings : tuple of str
        Readings of Table 1 and of the controller input (:data:`hdd_nn.rbf.READINGS`) the
        Section 6 loop is run under, the default :data:`hdd_nn.rbf.DEFAULT_READING` first.
    measurement : str
        Section 6 position measurement, 'ldv' (default: the paper's stand) or 'pes'.
    track_bias, drift : bool
        Section 6 quasi-static track bias and low-frequency torque drift (default on).
    dsa : tuple of (float, int)
        Analyser settings (span Hz, lines) of the spectra; the first gives the ``fft_*`` keys,
        every one gives a ``dsa_30hz`` entry.
    df_amplitudes_um : tuple of float
        Excitation amplitudes of the describing-function test (10 Hz and the peak), um.
    adapt_band : float
        Fraction of the total change of the mean weights (and of the linear loop's steady
        error) that ends adaptation.
    processes : int
        On a cluster (:mod:`hdd_studies.cluster`): 1, the loops' engine calls one loop after
        the other; 2 (default), the Section 5 loop's submitted while the Section 6 loop's run
        (the results are the same).
    """

    loops: tuple[str, ...] = ('section6', 'section5')
    f_min_hz: float = 10.0
    f_max_hz: float = 8000.0
    n_freqs: int = 48
    refine: int = 6
    amplitude_um: float = 0.2
    settle_s: float = 0.06
    min_periods: int = 2
    sweep_seeds: int = 1
    spectrum_seeds: int = 16
    spectrum_resolution_hz: float = 10.0
    step_runs: int = 100
    step_amplitude_um: float = 1.0
    step_pre_s: float = 0.03
    step_post_s: float = 0.04
    seed: int = 0
    pivot_scaling: str = STUDY_PIVOT_SCALING
    sensitivity: bool = False
    readings: tuple[str, ...] = (DEFAULT_READING, 'reciprocal', 'product', 'ldv')
    measurement: str = 'ldv'
    track_bias: bool = True
    drift: bool = True
    dsa: tuple[tuple[float, int], ...] = ((3200.0, 400), (12800.0, 400), (6400.0, 400))
    df_amplitudes_um: tuple[float, ...] = (0.1, 0.2, 0.5)
    adapt_band: float = 0.1
    processes: int = 2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == 'loops':
                v = tuple(v)
                if not v or any(x not in LOOPS for x in v):
                    raise ValueError(f'loops must be a non-empty subset of {tuple(LOOPS)}, '
                                     f'got {v!r}')
                object.__setattr__(self, 'loops', v)
            elif f.name in ('sensitivity', 'track_bias', 'drift'):
                if not isinstance(v, bool):
                    raise ValueError(f'{f.name} must be a bool, got {v!r}')
            elif f.name == 'readings':
                v = tuple(v)
                if not v or any(x not in READINGS for x in v) or len(set(v)) != len(v):
                    raise ValueError(f'readings must be distinct names of {tuple(READINGS)}, '
                                     f'got {v!r}')
                object.__setattr__(self, 'readings', v)
            elif f.name == 'measurement':
                if v not in MEASUREMENTS:
                    raise ValueError(f'measurement must be one of {MEASUREMENTS}, got {v!r}')
            elif f.name == 'dsa':
                try:
                    v = tuple((float(a), int(b)) for a, b in v)
                except (TypeError, ValueError):
                    raise ValueError(f'dsa must be (span Hz, lines) pairs, got {v!r}') from None
                if not v or any(not 0.0 < a < 16500.0 or b not in DSA_LINES for a, b in v):
                    raise ValueError(f'dsa must be (span < 16.5 kHz, lines in {DSA_LINES}) '
                                     f'pairs, got {v!r}')
                object.__setattr__(self, 'dsa', v)
            elif f.name == 'df_amplitudes_um':
                v = tuple(v)
                if not v or any(isinstance(a, bool) or not isinstance(a, (int, float))
                                or not (math.isfinite(a) and a > 0.0) for a in v):
                    raise ValueError(f'df_amplitudes_um must be positive numbers, got {v!r}')
                object.__setattr__(self, 'df_amplitudes_um', tuple(float(a) for a in v))
            elif f.name == 'adapt_band':
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v < 1.0:
                    raise ValueError(f'adapt_band must lie in (0, 1), got {v!r}')
            elif f.name == 'pivot_scaling':
                if v not in PIVOT_SCALINGS:
                    raise ValueError(f'pivot_scaling must be one of {PIVOT_SCALINGS}, '
                                     f'got {v!r}')
            elif f.type == 'int':
                low = 0 if f.name in ('refine', 'seed') else 1
                if f.name == 'n_freqs':
                    low = 2
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                    raise ValueError(f'{f.name} must be an integer >= {low}, got {v!r}')
            else:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                        math.isfinite(v) and v > 0.0):
                    raise ValueError(f'{f.name} must be positive and finite, got {v!r}')
        if not self.f_min_hz < self.f_max_hz:
            raise ValueError(f'f_min_hz must be below f_max_hz, got {self.f_min_hz!r}, '
                             f'{self.f_max_hz!r}')
