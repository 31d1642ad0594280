"""The registry open to other packages: the example plug-in end to end, and bad plug-ins.

``examples/hdd_example_addon`` is installed as a user would install it outside this
repository (``pip install --target DIR`` plus ``PYTHONPATH``), never into the project's venv:
its add-on must then run in-process (``simulate.py``), through the graph with a bag
(``run_graph.py --bag``), be labelled by ``analyze.py`` from what its node announced, and
replay (``replay.py --drive nn``), with no edit to the project. ``docs/design.md``'s "where
to add what" and ``docs/extending.md`` describe exactly these steps.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO

from hdd_bag import bag as hbag
from hdd_common import registry
from hdd_common.scenario import StepScenario
from hdd_common.trace import read_trace_csv

ROOT = REPO
EXAMPLE = ROOT / 'examples' / 'hdd_example_addon'
PY = sys.executable


def _script(name: str, *args: str) -> list[str]:
    return [PY, str(ROOT / 'scripts' / name), *args]


def _run(argv: list[str], env: dict, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


def _with_path(env: dict, directory: Path) -> dict:
    env = dict(env)
    env['PYTHONPATH'] = os.pathsep.join(
        p for p in (str(directory), env.get('PYTHONPATH', '')) if p)
    return env


@pytest.fixture(scope='module')
def addon_dir(tmp_path_factory) -> Path:
    """The example package installed into a folder of its own, as a user outside the project
    would install it (the source is copied first so no build output lands in the repo)."""
    base = tmp_path_factory.mktemp('addon')
    src = base / 'src'
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns('build', '*.egg-info'))
    target = base / 'site'
    r = subprocess.run([PY, '-m', 'pip', 'install', '--quiet', '--disable-pip-version-check',
                        '--no-deps', '--no-build-isolation', '--no-index', '--target',
                        str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return target


@pytest.fixture
def addon_in_process(addon_dir, monkeypatch):
    """This process sees the example package (its entry point included) for one test."""
    monkeypatch.syspath_prepend(str(addon_dir))
    registry.reload()
    yield
    registry.reload()


@pytest.fixture
def env(addon_dir, clean_env) -> dict:
    return _with_path(clean_env, addon_dir)


def test_the_project_does_not_know_the_example_without_it():
    assert 'peng-model' not in registry.compensators()
    with pytest.raises(registry.RegistryError, match="unknown add-on 'peng-model'"):
        registry.resolve_config('peng-model')


@pytest.mark.graph
def test_the_example_registers_through_its_entry_point(addon_in_process):
    part = registry.compensator('peng-model')
    assert part.package == 'hdd-example-addon' or part.package == 'hdd_example_addon'
    assert registry.problems() == []
    assert 'peng-model' in registry.compensator_names()
    assert 'peng-model-half' in registry.compensator_names()
    cfg = registry.resolve_config('peng-model-half')
    assert cfg.bias_v == pytest.approx(0.02887 / 2) and cfg.name == 'peng-model-half'
    comp = registry.build_compensator(cfg)
    u, f = comp.update(1.0, 0.0)
    assert u == -f and f == pytest.approx(-cfg.bias_v * np.arctan(cfg.bias_rate_per_um))


@pytest.mark.graph
def test_the_example_runs_in_process_and_through_the_graph_recorded_analysed_replayed(
        addon_dir, addon_in_process, env, tmp_path):
    from hdd_studies.section5.loop import simulate

    sc = StepScenario(amplitude_um=0.5, nn='peng-model-half', duration_s=0.02)
    ref = simulate(sc)
    # in-process, through the script
    csv, js = tmp_path / 'inproc.csv', tmp_path / 'inproc.json'
    r = _run(_script('simulate.py', '--amplitude', '0.5', '--nn', 'peng-model-half',
                     '--duration', '0.02', '--trace', str(csv), '--json', str(js)), env)
    assert r.returncode == 0, r.stderr
    assert 'nn peng-model-half' in r.stdout
    inproc = read_trace_csv(csv)
    for f in ('y', 'u_linear', 'u_nn', 'f_hat'):
        np.testing.assert_array_equal(getattr(inproc, f), getattr(ref, f), err_msg=f)
    # through the graph, recorded
    bag, gcsv = tmp_path / 'run', tmp_path / 'graph.csv'
    r = _run(_script('run_graph.py', '--amplitude', '0.5', '--nn', 'peng-model-half',
                     '--duration', '0.02', '--bag', str(bag), '--trace', str(gcsv)), env)
    assert r.returncode == 0, r.stderr
    wire = read_trace_csv(gcsv)
    rec = hbag.read_bag(bag)
    assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
    assert rec.scenario == sc
    assert rec.nn_config_dict['kind'] == 'peng-model'
    assert rec.nn_config == registry.resolve_config('peng-model-half')
    for f in ('y', 'd', 'u_linear', 'u_nn', 'f_hat'):
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)
        np.testing.assert_array_equal(getattr(wire, f), getattr(ref, f), err_msg=f)
    # the add-on's own parameters are in the bag's description
    custom = json.loads(rec.custom_data[hbag.KEY_NN_CONFIG])
    assert custom['bias_v'] == pytest.approx(0.02887 / 2) and custom['band_um'] == 0.001
    # labelled by analyze.py from what the node announced
    out = tmp_path / 'm.json'
    r = _run(_script('analyze.py', str(bag), '--json', str(out)), env)
    assert r.returncode == 0, r.stderr
    m = json.loads(out.read_text())
    m = m[0] if isinstance(m, list) else m
    assert 'nn peng-model-half (Peng model, bias 0.014435 V' in m['label']
    # replayed: a live node of the plug-in driven open loop reproduces the recorded u_NL
    drive = tmp_path / 'drive'
    r = _run(_script('replay.py', str(bag), '--drive', 'nn', '--out', str(drive)), env)
    assert r.returncode == 0, r.stderr
    back = hbag.read_bag(drive)
    assert back.run['status'] == 'complete' and back.nn_config_dict['kind'] == 'peng-model'
    np.testing.assert_array_equal(back.trace.u_nn, rec.trace.u_nn)


# --------------------------------------------------------------------------------------------
# Bad plug-ins: one line naming the package and the name, never a traceback
# --------------------------------------------------------------------------------------------

BAD_MODULE = '''
from hdd_common.registry import CompensatorPart, ControllerPart
from hdd_nn.rbf import RbfConfig

NOT_A_PART = 42


class Lazy:
    def __init__(self, cfg):
        self.cfg = cfg


def _cfg():
    from dataclasses import dataclass
    from typing import ClassVar

    @dataclass(frozen=True)
    class LazyConfig:
        kind: ClassVar[str] = 'lazy'
        name: str = ''
        ts_s: float | None = None
    return LazyConfig


LAZY = CompensatorPart(name='lazy', description='no update method', factory=Lazy,
                       config_type=_cfg())
CLASH = CompensatorPart(name='rbf', description='a second rbf', factory=Lazy,
                        config_type=RbfConfig)


def _fails(values):
    raise RuntimeError('the gains file is missing')


FAILING = ControllerPart(name='failing', description='a controller whose factory fails',
                         factory=_fails)
'''


def _fake_dist(root: Path, name: str, entry_points: str) -> None:
    """A distribution's metadata (as pip writes it) with the given entry points."""
    info = root / f'{name}-0.1.dist-info'
    info.mkdir(parents=True)
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text(entry_points)


@pytest.fixture
def bad_plugins(tmp_path) -> Path:
    root = tmp_path / 'bad'
    root.mkdir()
    (root / 'bad_addon.py').write_text(BAD_MODULE)
    _fake_dist(root, 'broken_addon', '[hdd_servo.compensators]\n'
                                     'broken = no_such_module.parts:PART\n')
    _fake_dist(root, 'odd_addon', '[hdd_servo.compensators]\n'
                                  'odd = bad_addon:NOT_A_PART\n'
                                  'lazy = bad_addon:LAZY\n'
                                  'rbf = bad_addon:CLASH\n'
                                  '[hdd_servo.controllers]\n'
                                  'failing = bad_addon:FAILING\n')
    return root


@pytest.mark.parametrize('name, needle', [
    ('broken', "compensator 'broken' (package broken_addon): entry point "
               "'no_such_module.parts:PART' does not load: ModuleNotFoundError"),
    ('odd', "compensator 'odd' (package odd_addon): entry point 'bad_addon:NOT_A_PART' is a "
            'int, not a hdd_common.registry.CompensatorPart'),
    ('lazy', "compensator 'lazy' (package odd_addon): its factory returned a Lazy, which is "
             'not a Compensator (missing weights_v, reset, update'),
    ('rbf', "compensator 'rbf': registered twice in hdd_servo.compensators, by hdd-nn and "
            'odd_addon'),
])
@pytest.mark.graph
def test_a_bad_plugin_gets_one_line_naming_package_and_name(bad_plugins, clean_env, name,
                                                            needle):
    r = _run(_script('simulate.py', '--nn', name, '--duration', '0.002'),
             _with_path(clean_env, bad_plugins), timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in r.stderr, r.stderr
    assert needle in lines[0], lines[0]


@pytest.mark.graph
def test_the_parts_listing_names_every_problem(bad_plugins, clean_env):
    r = _run(_script('parts.py', 'compensator', '--json', '-'),
             _with_path(clean_env, bad_plugins), timeout=120)
    assert r.returncode == 2 and 'Traceback' not in r.stderr
    data = json.loads(r.stdout)
    names = [row['name'] for row in data['compensator']]
    assert 'lazy' in names  # loads; fails when built
    assert not {'broken', 'odd', 'rbf'} & set(names)  # left out, each with its line
    problems = ' | '.join(data['problems'])
    for name in ('broken', 'odd', 'rbf'):
        assert f"compensator '{name}'" in problems
    assert len(r.stderr.strip().splitlines()) == len(data['problems'])


@pytest.mark.graph
def test_a_bad_plugin_in_a_node_is_one_line_and_exit_2(bad_plugins, clean_env):
    r = _run([PY, '-m', 'hdd_nn.nn_node', '--ros-args', '-p', 'kind:=lazy',
              '-p', 'startup_timeout_s:=1.0'], _with_path(clean_env, bad_plugins), timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.startswith('nn:')]
    assert len(lines) == 1 and 'Traceback' not in r.stderr, r.stderr
    assert "compensator 'lazy' (package odd_addon): its factory returned a Lazy" in lines[0]


@pytest.mark.graph
def test_run_graph_fails_in_one_line_when_a_node_fails(bad_plugins, clean_env, tmp_path):
    """A controller plug-in whose factory fails in its node: the node exits 2 with one line,
    run_graph.py stops the graph and exits 1 naming it; no output is written."""
    r = _run(_script('run_graph.py', '--nn', 'off', '--controller', 'failing', '--duration',
                     '0.01', '--json', str(tmp_path / 'g.json')),
             _with_path(clean_env, bad_plugins), timeout=300)
    assert r.returncode == 1, r.stderr
    assert 'controller: exit code 2' in r.stderr
    assert ("controller: error: controller 'failing' (package odd_addon): its factory failed: "
            'RuntimeError: the gains file is missing') in r.stderr
    assert 'Traceback' not in r.stderr and not (tmp_path / 'g.json').exists()
