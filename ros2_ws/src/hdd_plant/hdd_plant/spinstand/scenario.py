"""One run on the spin stand: the demand d(k), the plant's switches, the seed and the add-on.

A scenario that builds its own plant's parameters (:meth:`SpinStandScenario.plant_params`)
lives with its plant; the step scenario every plant may take is
:class:`hdd_common.scenario.StepScenario` (docs/design.md, "Where to add what"). Units: um, s.
No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hdd_common.stamps import check_n_samples, check_ts_s
from hdd_plant.spinstand.params import SPINSTAND_TS_S, SpinStandParams, real_value

__all__ = ['DEMAND_KINDS', 'SpinStandScenario']

DEMAND_KINDS = ('none', 'sine', 'step')
"""Demands of a spin-stand run: d = 0, a sine, a step."""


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
        'torque' or 'volt', see :func:`hdd_plant.peng.peng_law`.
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
        real_value('amplitude_um', self.amplitude_um)
        check_ts_s(self.ts_s)
        if not 0.0 < real_value('frequency_hz', self.frequency_hz) < 0.5 / self.ts_s:
            raise ValueError(f'frequency_hz must lie in (0, Nyquist), got {self.frequency_hz!r}')
        if real_value('duration_s', self.duration_s) < self.ts_s:
            raise ValueError(f'duration_s must be at least one sample, got {self.duration_s!r}')
        check_n_samples(self.duration_s, self.ts_s)
        if not 0.0 <= real_value('step_time_s', self.step_time_s) < self.duration_s:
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
