"""What the baseline comparison runs: :class:`BaselineStudyConfig` (its knobs), :class:`Entry`
(one compensator of the comparison) and the paper's targets.

No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hdd_nn.rbf import READINGS
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS

__all__ = ['PAPER_TARGETS_DB', 'TARGET_HZ', 'BaselineStudyConfig', 'Entry']

PAPER_TARGETS_DB = (15.0, 20.0)
"""Section 6's printed improvements of the error rejection at 10 Hz (Table 4: nodes 2,3,5
and the maximum), dB."""
TARGET_HZ = 10.0
"""Frequency of those figures, Hz."""


@dataclass(frozen=True)
class BaselineStudyConfig:
    """Knobs of the comparison (defaults: the full study of one loop).

    Parameters
    ----------
    loop : str
        'section5' or 'section6'.
    stand : StudyConfig
        The project's Section 6 study settings whose sweep plan (``f_min_hz``, ``f_max_hz``,
        ``n_freqs``, ``refine``), sine (``amplitude_um``, ``settle_s``, ``min_periods``),
        seed and disturbance options (pivot scaling, measurement, track bias, drift) are used.
    readings : tuple of str
        Section 6 readings of the RBF sets (the default reading first).
    targets_db : tuple of float
        Improvements at :data:`TARGET_HZ` whose needed gain is solved for, dB.
    gain_scan : tuple of float
        Factors on each solved gain run by describing function to confirm it (the simulated
        gain is interpolated between them).
    steps_um : tuple of float
        Section 5 step heights, um.
    step_duration_s, step_time_s : float
        Section 5 run length and step time, s (:class:`hdd_common.scenario.StepScenario`).
    dob_bandwidths_hz : tuple of float
        Section 5 DOB bandwidths (the PID integrates, so no DOB has a finite low-frequency
        gain to match there), Hz.
    lmi : bool or None
        Theorem 1 by its LMI (True) or its frequency test only (False); None: the LMI for
        Section 5 (as ``scripts/certify.py`` does by default) and the frequency test for
        Section 6, whose 24-state LMIs take minutes (docs/certificate.md shows they agree).
    spectrum_seeds : int
        Realisations of the d = 0 runs behind ``fft_30hz_db`` (the analyser's line nearest
        30 Hz at the study's first setting, ``stand.dsa[0]``).
    extra : tuple of str
        Further add-ons by registered name (:func:`hdd_common.registry.resolve_config`: a
        kind or a named configuration, ``scripts/parts.py`` lists them) measured beside the
        others; a kind the linearised loop does not know gets no prediction, limit or
        certificate.
    """

    loop: str = 'section6'
    stand: StudyConfig = field(default_factory=StudyConfig)
    readings: tuple[str, ...] = tuple(READINGS)
    targets_db: tuple[float, ...] = PAPER_TARGETS_DB
    gain_scan: tuple[float, ...] = (0.8, 0.9, 1.0, 1.12, 1.25)
    steps_um: tuple[float, ...] = (0.1, 0.5, 1.0)
    step_duration_s: float = 0.06
    step_time_s: float = 1e-3
    dob_bandwidths_hz: tuple[float, ...] = (100.0, 300.0)
    lmi: bool | None = None
    spectrum_seeds: int = 8
    extra: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.loop not in LOOPS:
            raise ValueError(f'loop must be one of {", ".join(LOOPS)}, got {self.loop!r}')
        if not isinstance(self.stand, StudyConfig):
            raise ValueError(f'stand must be a StudyConfig, got {self.stand!r}')
        r = tuple(self.readings)
        if not r or any(x not in READINGS for x in r) or len(set(r)) != len(r):
            raise ValueError(f'readings must be distinct names of {tuple(READINGS)}, got {r!r}')
        object.__setattr__(self, 'readings', r)
        for name in ('targets_db', 'gain_scan', 'steps_um', 'dob_bandwidths_hz'):
            v = tuple(getattr(self, name))
            if not v or any(isinstance(x, bool) or not isinstance(x, (int, float))
                            or not (math.isfinite(x) and x > 0.0) for x in v):
                raise ValueError(f'{name} must be positive numbers, got {v!r}')
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for name in ('step_duration_s', 'step_time_s'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0.0):
                raise ValueError(f'{name} must be positive and finite, got {v!r}')
        if not self.step_time_s < self.step_duration_s:
            raise ValueError(f'step_time_s must lie before step_duration_s, got '
                             f'{self.step_time_s!r}')
        if self.lmi is not None and not isinstance(self.lmi, bool):
            raise ValueError(f'lmi must be a bool or None, got {self.lmi!r}')
        n = self.spectrum_seeds
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f'spectrum_seeds must be an integer >= 1, got {n!r}')
        ex = tuple(self.extra)
        if any(not isinstance(x, str) or not x for x in ex):
            raise ValueError(f'extra must be add-on names, got {ex!r}')
        object.__setattr__(self, 'extra', ex)


@dataclass(frozen=True)
class Entry:
    """One compensator of the comparison.

    Parameters
    ----------
    name : str
        Configuration label.
    kind : str
        'linear', 'rbf', 'leaky-integrator' or 'dob'.
    config : RbfConfig, LeakyIntegratorConfig, DobConfig or None
    unit : float
        um per unit of the controller input (2: the 'ldv' readings).
    reading : str or None
        The Section 6 reading of an RBF set (and of its matched integrator).
    role : str
        Why it is here ('paper configuration', 'matched to ...', '15 dB at 10 Hz', ...).
    """

    name: str
    kind: str
    config: Any
    unit: float = 1.0
    reading: str | None = None
    role: str = ''
