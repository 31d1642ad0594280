"""The plant models of this package as registry parts (``hdd_servo.plants`` entry points of
``setup.py``; :mod:`hdd_common.registry`).

* ``peng``: :class:`~hdd_plant.model.VcmPlant`, Peng et al.'s VCM model of Section 5 (bias
  force, pivot stick-slip friction, flexible modes) with a step demand
  (:class:`~hdd_common.scenario.StepScenario`);
* ``spinstand``: :class:`~hdd_plant.spinstand.SpinStandPlant`, the Section 6 spin stand with
  the disk disturbances and a sine, step or zero demand
  (:class:`~hdd_plant.spinstand.SpinStandScenario`).

Each part's parameters map one to one onto its scenario's fields and ``substeps``, with that
model's defaults; the plant node declares them (``docs/plant.md``).
"""

from __future__ import annotations

from hdd_common.params import ParamSpec
from hdd_common.registry import PlantPart
from hdd_common.scenario import DISTURBANCES, StepScenario
from hdd_plant.model import GAIN_UM_S2_PER_V, PlantParams, VcmPlant
from hdd_plant.spinstand import (
    DEMAND_KINDS,
    PIVOT_SCALINGS,
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_TS_S,
    SpinStandParams,
    SpinStandPlant,
    SpinStandScenario,
)

__all__ = ['PENG', 'SPINSTAND']


def _common(sc, pp, spin: bool) -> tuple[ParamSpec, ...]:
    """The parameters both models have, with one model's defaults."""
    return (
        ParamSpec('ts_s', sc.ts_s, 'sample period T_s, s; sample k is stamped t_k = k ts_s',
                  unit='s'),
        ParamSpec('substeps', pp.substeps,
                  'integration sub-steps of the plant per sample (>= 1; spinstand: >= 2, one '
                  'at least before and after the input delay)'),
        ParamSpec('disturbance', sc.disturbance,
                  f"plant disturbance f_V: {', '.join(DISTURBANCES)} ('none' is the paper's "
                  'nominal f_V = 0; spinstand: its bias and friction)'),
        ParamSpec('amplitude_um', sc.amplitude_um,
                  'sine amplitude or step height of the demand d, um' if spin
                  else 'step height of the demand d, um', unit='um'),
        ParamSpec('step_time_s', sc.step_time_s,
                  'time of the demand step, s (on the sample grid)', unit='s'),
        ParamSpec('duration_s', sc.duration_s, 'simulated duration, s (round(duration_s / '
                                               'ts_s) samples)', unit='s'),
    )


def _peng(sc: StepScenario, substeps: int) -> VcmPlant:
    return VcmPlant(PlantParams(ts_s=sc.ts_s, substeps=substeps, disturbance=sc.disturbance))


def _spinstand(sc: SpinStandScenario, substeps: int) -> SpinStandPlant:
    return SpinStandPlant(sc.plant_params(substeps=substeps))


PENG = PlantPart(
    name='peng',
    description="Peng et al.'s VCM of Section 5 (bias force, pivot stick-slip friction, "
                'flexible modes), step demand',
    params=_common(StepScenario(), PlantParams(), spin=False),
    factory=_peng, scenario_type=StepScenario, params_type=PlantParams, label='Peng VCM',
    controller='pid', analysis='step',
    nominal={'gain_um_s2_per_v': GAIN_UM_S2_PER_V, 'delay_s': 0.0, 'ts_s': 1e-4})

_SPIN = SpinStandScenario()
SPINSTAND = PlantPart(
    name='spinstand',
    description='the Section 6 spin stand with the disk disturbances (run-out, windage, '
                'noise); sine, step or zero demand',
    params=(
        *_common(_SPIN, SpinStandParams(), spin=True),
        ParamSpec('demand', _SPIN.demand,
                  f"demand d(k): {', '.join(DEMAND_KINDS)} ('sine': amplitude_um "
                  "sin(2 pi frequency_hz t_k); 'step': amplitude_um from step_time_s)"),
        ParamSpec('frequency_hz', _SPIN.frequency_hz, 'sine frequency of the demand, Hz '
                                                      '(below Nyquist)', unit='Hz'),
        ParamSpec('pivot_scaling', _SPIN.pivot_scaling,
                  "how Peng's bias and friction carry over to the spin-stand actuator: "
                  f"{' or '.join(PIVOT_SCALINGS)} (docs/spinstand.md)"),
        ParamSpec('rro', _SPIN.rro, 'repeatable run-out of the disk in the measured position'),
        ParamSpec('windage', _SPIN.windage, 'windage torque noise on the pivot'),
        ParamSpec('noise', _SPIN.noise, 'position measurement noise'),
        ParamSpec('seed', _SPIN.seed, 'seed of the disturbance realisation (>= 0)'),
    ),
    factory=_spinstand, scenario_type=SpinStandScenario, params_type=SpinStandParams,
    label='spin stand', controller='section6', analysis='spinstand',
    nominal={'gain_um_s2_per_v': SPINSTAND_GAIN_UM_S2_PER_V, 'delay_s': SPINSTAND_DELAY_S,
             'ts_s': SPINSTAND_TS_S})
