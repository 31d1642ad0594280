"""The registries and protocols every node, loop and study builds its parts through."""

from __future__ import annotations

import pytest

from hdd_common.protocols import Compensator, Controller, Plant
from hdd_common.scenario import StepScenario
from hdd_controller.linear import PidController, SosController
from hdd_controller.registry import CONTROLLERS, build_controller
from hdd_nn.rbf import CONFIG_NAMES, RbfCompensator, named_config
from hdd_plant.factory import PLANT_MODELS, build_plant
from hdd_plant.model import VcmPlant
from hdd_plant.spinstand import SpinStandPlant, SpinStandScenario


@pytest.mark.parametrize('name, scenario_type, plant_type', [
    ('peng', StepScenario, VcmPlant), ('spinstand', SpinStandScenario, SpinStandPlant)])
def test_build_plant_maps_values_by_field_name(name, scenario_type, plant_type):
    sc, plant = build_plant(name, {'amplitude_um': 0.25, 'duration_s': 0.01, 'substeps': 4},
                            nn='on')
    assert type(sc) is scenario_type and type(plant) is plant_type
    assert sc.amplitude_um == 0.25 and sc.nn == 'on' and plant.params.substeps == 4
    assert isinstance(plant, Plant)
    assert PLANT_MODELS[name].scenario_type is scenario_type


@pytest.mark.parametrize('name, values, match', [
    ('nope', {}, "plant_model='nope'"),
    ('peng', {'ts_s': -1.0}, 'ts_s'),
    ('peng', {'substeps': 0}, 'substeps'),
])
def test_build_plant_refuses_with_the_value_named(name, values, match):
    with pytest.raises(ValueError, match=match):
        build_plant(name, values)


@pytest.mark.parametrize('kind, cls', [('pid', PidController), ('section6', SosController)])
def test_build_controller(kind, cls):
    ctrl = build_controller(kind, {})
    assert type(ctrl) is cls and isinstance(ctrl, Controller)
    assert kind in CONTROLLERS


def test_build_controller_maps_gains_and_refuses_unknown_kinds():
    ctrl = build_controller('pid', {'kp_v_per_um': 0.5, 'ts_s': 1e-4, 'timeout_s': 3.0})
    assert ctrl.params.kp_v_per_um == 0.5
    with pytest.raises(ValueError, match="kind='lqr'"):
        build_controller('lqr', {})


@pytest.mark.parametrize('name', CONFIG_NAMES)
def test_every_named_nn_is_a_compensator(name):
    assert isinstance(RbfCompensator(named_config(name)), Compensator)
