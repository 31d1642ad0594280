"""Drives of a population: each drawn from its own random stream, derived from the study seed
and the drive's index alone (``numpy.random.SeedSequence(seed, spawn_key=(index,))``, the
stream ``SeedSequence(seed).spawn(n)[index]`` would give), so a drive is the same whichever
chunk, worker or run count draws it. No ROS imports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdd_plant.flex import GR_SECTIONS
from hdd_plant.spinstand import SPINSTAND_SECTIONS
from hdd_studies.montecarlo.tolerance import Tolerance

__all__ = ['Drive', 'draw_drive', 'draw_drives']

#: Largest disturbance seed a drive gets (SpinDisk takes any int >= 0).
_SEED_LIMIT = 2**31 - 1


@dataclass(frozen=True)
class Drive:
    """One drive of the population: its factors on the nominal plant and its disturbance seed.

    Parameters
    ----------
    index : int
        Its index in the population (0, 1, ...).
    gain, friction, bias : float
        Factors on the nominal gain, friction and bias levels.
    mode_frequency, mode_damping : tuple of float
        Factors on each flexible mode's frequency and damping.
    disturbance_seed : int
        Seed of its disk disturbances (run-out, windage, noise).
    """

    index: int
    gain: float
    mode_frequency: tuple[float, ...]
    mode_damping: tuple[float, ...]
    friction: float
    bias: float
    disturbance_seed: int

    def plant_params(self, loop: str, base):
        """The plant parameters of this drive: ``base`` (a :class:`PlantParams` for
        'section5', a :class:`SpinStandParams` for 'section6') with its factors applied."""
        import dataclasses

        return dataclasses.replace(
            base, gain_um_s2_per_v=base.gain_um_s2_per_v * self.gain,
            bias_scale=self.bias, friction_scale=self.friction,
            mode_frequency_scales=self.mode_frequency, mode_damping_scales=self.mode_damping,
            **({'seed': self.disturbance_seed} if loop == 'section6' else {}))


def _modes(loop: str) -> int:
    return len(GR_SECTIONS) if loop == 'section5' else len(SPINSTAND_SECTIONS)


def draw_drive(loop: str, tolerance: Tolerance, seed: int, index: int) -> Drive:
    """Drive ``index`` of the population of ``seed``: factors uniform in 1 +- tol / 100.

    The draws come in a fixed order (gain, mode frequencies, mode dampings, friction, bias,
    disturbance seed), so a spread of 0 leaves the others' values unchanged.
    """
    if loop not in ('section5', 'section6'):
        raise ValueError(f"loop must be 'section5' or 'section6', got {loop!r}")
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))
    m = _modes(loop)

    def factor(pct: float, size: int | None = None):
        return 1.0 + pct / 100.0 * rng.uniform(-1.0, 1.0, size)

    gain = float(factor(tolerance.gain_pct))
    freq = tuple(float(x) for x in factor(tolerance.mode_frequency_pct, m))
    damp = tuple(float(x) for x in factor(tolerance.mode_damping_pct, m))
    friction = float(factor(tolerance.friction_pct))
    bias = float(factor(tolerance.bias_pct))
    return Drive(int(index), gain, freq, damp, friction, bias,
                 int(rng.integers(0, _SEED_LIMIT)))


def draw_drives(loop: str, tolerance: Tolerance, seed: int, indices) -> list[Drive]:
    """:func:`draw_drive` of every index of ``indices``."""
    return [draw_drive(loop, tolerance, seed, i) for i in indices]


