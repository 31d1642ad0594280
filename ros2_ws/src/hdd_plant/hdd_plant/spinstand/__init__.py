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
Modules, one concept each: :mod:`~hdd_plant.spinstand.params` (the numbers and
:class:`SpinStandParams`), :mod:`~hdd_plant.spinstand.model` (the flexibility's sections and the
exact ZOH model), :mod:`~hdd_plant.spinstand.pivot` (Peng's law carried over: one hold interval,
the linearisation), :mod:`~hdd_plant.spinstand.disk` (:class:`SpinDisk`),
:mod:`~hdd_plant.spinstand.plant` (:class:`SpinStandPlant`) and
:mod:`~hdd_plant.spinstand.scenario` (:class:`SpinStandScenario`); every public name is
re-exported here (``from hdd_plant.spinstand import X``).
Units: um, s, V; accelerations in um/s^2. No ROS imports.
"""

from hdd_plant.flex import flex_matrix
from hdd_plant.peng import PIVOT_SCALINGS, PivotLaw, peng_law
from hdd_plant.spinstand.disk import SpinDisk
from hdd_plant.spinstand.model import (
    MODE1_B2,
    MODE1_ZETA,
    SPINSTAND_SECTIONS,
    zoh_frequency_response,
    zoh_model,
)
from hdd_plant.spinstand.params import (
    BENCHMARK_TS_S,
    DRIFT_FREQUENCIES_HZ,
    DRIFT_RMS_UM_S2,
    LDV_NOISE_PSD_UM2_PER_HZ,
    MEASUREMENTS,
    NOISE_PSD_UM2_PER_HZ,
    RRO_AMPLITUDES_UM,
    SPINDLE_RPM,
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_TS_S,
    TRACK_BIAS_UM_S2,
    TRACK_PITCH_UM,
    WINDAGE_PSD_UM2_S4_PER_HZ,
    SpinStandParams,
)
from hdd_plant.spinstand.pivot import STUDY_PIVOT_SCALING, pivot_interval, pivot_linearisation
from hdd_plant.spinstand.plant import SpinStandPlant
from hdd_plant.spinstand.scenario import DEMAND_KINDS, SpinStandScenario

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
