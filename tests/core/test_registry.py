"""hdd_common.registry: loading parts from entry points, their checks, and name resolution."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np
import pytest

from hdd_common import registry, topics
from hdd_common.params import ParameterError, ParamSpec
from hdd_common.registry import CompensatorPart, ControllerPart, PlantPart, RegistryError
from hdd_nn.rbf import CONFIG_NAMES, RbfCompensator, RbfConfig, named_config


@dataclasses.dataclass(frozen=True)
class _Cfg:
    kind: ClassVar[str] = 'toy'
    gain_v_per_um: float = 1.0
    name: str = ''
    ts_s: float | None = None


class _Toy:
    def __init__(self, cfg: _Cfg) -> None:
        self.cfg = cfg
        self.weights_v = [0.0]

    def reset(self) -> None:
        pass

    def update(self, y_um: float, d_um: float) -> tuple[float, float]:
        return -self.cfg.gain_v_per_um * (y_um - d_um), self.cfg.gain_v_per_um * (y_um - d_um)


def _toy(**kw) -> CompensatorPart:
    base = dict(name='toy', description='a toy add-on',
                params=(ParamSpec('gain_v_per_um', 1.0, 'gain, V/um', unit='V/um'),),
                factory=_Toy, config_type=_Cfg)
    return CompensatorPart(**{**base, **kw})


def test_the_projects_parts_are_loaded_from_their_entry_points():
    assert registry.problems() == []
    assert set(registry.plants()) >= {'peng', 'spinstand'}
    assert set(registry.controllers()) >= {'pid', 'section6'}
    assert 'rbf' in registry.compensators()
    for kind, name in registry.DEFAULTS.items():
        assert name in registry.parts(kind)
    for part in registry.iter_parts():
        assert part.package.replace('-', '_').startswith('hdd_'), part.who
        assert part.problems() == [], part.who


@pytest.mark.parametrize('name', CONFIG_NAMES)
def test_every_rbf_name_resolves_to_its_named_config(name):
    cfg = registry.resolve_config(name)
    assert cfg == named_config(name)
    assert type(registry.build_compensator(cfg)) is RbfCompensator


def test_a_kind_stands_for_its_default_configuration_and_off_for_none():
    assert registry.resolve_config('rbf') == named_config('paper-sim')
    for name in registry.NO_ADDON:
        assert registry.resolve_config(name) is None
    with pytest.raises(RegistryError, match="unknown add-on 'nine': must be one of off, "):
        registry.resolve_config('nine')
    assert registry.config_owner('table2-all9') == 'rbf'
    assert registry.config_owner('nine') is None


def test_config_dicts_round_trip_with_and_without_kind():
    cfg = named_config('table2-nodes235')
    d = registry.config_dict(cfg)
    assert d['kind'] == 'rbf' and registry.config_from_dict(d) == cfg
    d.pop('kind')
    assert registry.config_from_dict(d) == cfg  # a legacy dict is an RBF configuration
    assert registry.config_label(d) == ('table2-nodes235 (l=3, Gamma [0.00181818, 0.00181818, '
                                        '0.00606061], law descent)')
    assert 'not loadable here' in registry.config_label({'kind': 'nope', 'name': 'x'})


@pytest.mark.parametrize('change, problem', [
    ({'description': 'two\nlines'}, 'description must be one non-empty line'),
    ({'name': 'Toy'}, "name 'Toy' is not a lower-case name"),
    ({'factory': 3}, 'factory 3 is not callable'),
    ({'params': (ParamSpec('gain', 1.0, 'x'),)}, "parameter 'gain' is not a settable field"),
    ({'params': (ParamSpec('name', '', 'x'),)}, "parameter 'name' is not a settable field"),
    ({'params': (ParamSpec('gain_v_per_um', 1.0, 'x'),) * 2}, 'declared twice'),
    ({'config_type': RbfConfig}, "RbfConfig.kind is 'rbf', not 'toy'"),
    ({'config_type': dict}, 'is not a dataclass'),
    ({'configs': ('a',)}, 'configs are listed but named is not callable'),
    ({'default_config': 'b'}, "default_config 'b' is not one of its configs"),
])
def test_a_malformed_part_is_named(change, problem):
    assert _toy().problems() == []
    assert any(problem in p for p in _toy(**change).problems()), _toy(**change).problems()


def test_a_part_builds_its_product_and_checks_the_contract():
    part = dataclasses.replace(_toy(), package='toys')
    cfg = part.from_values({'gain_v_per_um': 2.0}, name='two', ts_s=1e-4)
    assert cfg == _Cfg(2.0, 'two', 1e-4)
    assert part.build(cfg).update(1.0, 0.5) == (-1.0, 1.0)
    assert part.label(cfg) == 'two (kind toy)'
    bad = dataclasses.replace(part, factory=lambda c: object())
    with pytest.raises(RegistryError, match=r"compensator 'toy' \(package toys\): its factory "
                                            r'returned a object, which is not a Compensator '
                                            r'\(missing weights_v, reset, update'):
        bad.build(cfg)
    boom = dataclasses.replace(part, factory=lambda c: 1 / 0)
    with pytest.raises(RegistryError, match='its factory failed: ZeroDivisionError'):
        boom.build(cfg)
    with pytest.raises(RegistryError, match='a dict, not its config_type _Cfg'):
        part.build({'gain_v_per_um': 1.0})


def test_controller_and_plant_parts_check_their_products():
    c = ControllerPart(name='zero', description='u = 0', factory=lambda v: 0.0, package='p')
    with pytest.raises(RegistryError, match='not a Controller'):
        c.build({'ts_s': 1e-4})
    plant = registry.plant('peng')
    sc, obj = plant.build({'amplitude_um': 0.5, 'substeps': 3}, nn='on')
    assert sc.amplitude_um == 0.5 and sc.nn == 'on' and obj.params.substeps == 3
    broken = dataclasses.replace(plant, factory=lambda sc, n: None)
    with pytest.raises(RegistryError, match='not a Plant'):
        broken.build({})
    odd = PlantPart(name='odd', description='x', factory=lambda s, n: None, scenario_type=_Cfg,
                    params_type=_Cfg, analysis='fft')
    problems = ' '.join(odd.problems())
    assert 'lacks nn, n_steps, demand_um' in problems and 'has no substeps' in problems
    assert "analysis 'fft'" in problems


def test_node_parameters_come_from_the_parts():
    spec = registry.kind_parameter('kind', 'controller')
    assert spec.default == 'pid'
    for name, part in registry.controllers().items():
        assert f"'{name}': {part.description}" in spec.description
    names = [p.name for p in registry.union_params('controller', spec)]
    assert names[0] == 'kind' and {'kp_v_per_um', 'n_filter'} <= set(names)
    assert len(names) == len(set(names))


@pytest.mark.parametrize('value, ok', [(0.5, True), (-1.0, False), ('x', False)])
def test_a_param_spec_validates_its_values(value, ok):
    spec = ParamSpec('band_um', 1.0, 'band, um', unit='um', check=lambda v: v > 0,
                     condition='positive')
    if ok:
        assert spec.validate(value) == value
    else:
        with pytest.raises(ParameterError, match=r'parameter band_um='):
            spec.validate(value)
    assert ParamSpec('law', 'a', '', choices=('a', 'b')).validate('b') == 'b'
    with pytest.raises(ParameterError, match="must be one of 'a', 'b'"):
        ParamSpec('law', 'a', '', choices=('a', 'b')).validate('c')
    assert math.isnan(ParamSpec('s', math.nan, '').validate(math.nan))


def test_mixed_batches_split_by_kind_and_match_each_kind_alone(monkeypatch):
    part = dataclasses.replace(_toy(), batch=lambda cfgs: _ToyBatch(cfgs), package='toys')
    real = registry.compensator
    monkeypatch.setattr(registry, 'compensator',
                        lambda name: part if name == 'toy' else real(name))
    rbf = named_config('paper-sim')
    cfgs = [rbf, _Cfg(2.0), None, _Cfg(3.0), rbf]
    mixed = registry.batch_compensators(cfgs)
    alone_rbf = registry.batch_compensators([rbf, rbf])
    y = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    d = np.zeros(5)
    u, f = mixed.update(y, d)
    ur, fr = alone_rbf.update(y[[0, 4]], d[[0, 4]])
    np.testing.assert_array_equal(u[[0, 4]], ur)
    np.testing.assert_array_equal(f[[0, 4]], fr)
    np.testing.assert_array_equal(u[[1, 3]], [-2.0 * 0.2, -3.0 * 0.4])
    assert u[2] == 0.0 and f[2] == 0.0
    assert mixed.w_out.shape == (5, 3)
    assert registry.batch_compensators([None, None]) is None


class _ToyBatch:
    def __init__(self, cfgs):
        self.g = np.array([c.gain_v_per_um for c in cfgs])
        self.n_runs, self.n_nodes = len(cfgs), 1
        self.w_out = np.zeros((len(cfgs), 1))

    def reset(self):
        pass

    def update(self, y, d):
        return -self.g * (y - d), self.g * (y - d)



def test_every_per_sample_topic_has_a_place_in_a_sample_and_a_publisher():
    per = set(topics.PER_SAMPLE_TOPICS) | {topics.RECORDER_ACK}
    assert set(topics.SAMPLE_ORDER) == per and len(topics.SAMPLE_ORDER) == len(per)
    ranks = [topics.ROLES.index(t.publisher) for t in topics.SAMPLE_ORDER]
    assert ranks == sorted(ranks)  # the plant's first, then the peers', then the recorder's
    with pytest.raises(ValueError, match="publisher must be one of"):
        topics.Topic('/x', 'a/msg/B', False, 'x', 'camera')
