"""Scenario definitions of the servo study: step demands and their options, defined once."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hdd_common.stamps import check_n_samples, check_ts_s

DISTURBANCES = ('none', 'bias', 'friction', 'full')
NN_MODES = ('off', 'paper-sim')
MAX_AMPLITUDE_UM = 1e4
"""Largest step height, um (1 cm: beyond any drive's stroke; a track-following step is a few
um, and the plant's numbers stay meaningful far beyond that)."""


@dataclass(frozen=True)
class StepScenario:
    """A track-following step of ``amplitude_um`` at ``step_time_s``, sampled at ``ts_s``.

    Parameters
    ----------
    amplitude_um : float
        Step height of the demand d in micrometres (non-zero, finite).
    disturbance : str
        Plant disturbance switch, one of :data:`DISTURBANCES`.
    nn : str
        Adaptive add-on configuration name, one of :data:`NN_MODES`.
    duration_s : float
        Simulated duration in seconds.
    ts_s : float
        Sample period in seconds.
    step_time_s : float
        Time of the demand step in seconds (rounded to the sample grid).
    """

    amplitude_um: float = 1.0
    disturbance: str = 'full'
    nn: str = 'off'
    duration_s: float = 0.06
    ts_s: float = 1e-4
    step_time_s: float = 1e-3

    def __post_init__(self) -> None:
        if not math.isfinite(self.amplitude_um) or self.amplitude_um == 0.0:
            raise ValueError(
                f'amplitude_um must be finite and non-zero, got {self.amplitude_um!r}')
        if abs(self.amplitude_um) > MAX_AMPLITUDE_UM:
            raise ValueError(f'amplitude_um must lie within +-{MAX_AMPLITUDE_UM:g} um, got '
                             f'{self.amplitude_um!r}')
        if self.disturbance not in DISTURBANCES:
            raise ValueError(
                f'disturbance must be one of {", ".join(DISTURBANCES)}, got {self.disturbance!r}')
        if not isinstance(self.nn, str) or not self.nn:
            raise ValueError(f'nn must be a configuration name, got {self.nn!r}')
        check_ts_s(self.ts_s)
        if not math.isfinite(self.duration_s) or self.duration_s < self.ts_s:
            raise ValueError(
                f'duration_s must be finite and at least one sample, got {self.duration_s!r}')
        check_n_samples(self.duration_s, self.ts_s)
        if not math.isfinite(self.step_time_s) or not 0.0 <= self.step_time_s < self.duration_s:
            raise ValueError(
                f'step_time_s must lie in [0, duration_s), got {self.step_time_s!r}')

    @property
    def n_steps(self) -> int:
        """Number of samples k = 0 .. n_steps - 1 of the run."""
        return round(self.duration_s / self.ts_s)

    @property
    def step_index(self) -> int:
        """First sample index at which the demand equals the step height."""
        return round(self.step_time_s / self.ts_s)

    def demand_um(self, k: int) -> float:
        """Demand d(k) in micrometres."""
        return self.amplitude_um if k >= self.step_index else 0.0
