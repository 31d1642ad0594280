"""``colcon build`` of ros2_ws in a temporary folder, then the built executables as a graph.

colcon and ament_package come from the pinned requirements (the venv); the built console
scripts land in ``install/<pkg>/lib/<pkg>/<exe>``, where ``ros2 run`` looks for them. The
``ament_cmake`` package ``hdd_interfaces`` is configured against the venv, which is the ament
prefix of the ``ros-jazzy-*`` wheels (``AMENT_PREFIX_PATH``/``CMAKE_PREFIX_PATH`` = ``sys.prefix``;
``make venv`` has already pointed the wheels' manylinux include paths at this interpreter).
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

from hdd_bringup.graph import NODES
from hdd_bringup.scenario_run import run_scenario
from hdd_common.scenario import StepScenario
from hdd_studies.section5.loop import simulate

WS_SRC = REPO / 'ros2_ws' / 'src'
pytestmark = pytest.mark.graph  # every test here starts processes

PACKAGES = tuple(sorted(p.name for p in WS_SRC.iterdir() if (p / 'package.xml').is_file()))


@pytest.fixture(scope='module')
def built_ws(tmp_path_factory) -> Path:
    colcon = shutil.which('colcon', path=str(Path(sys.executable).parent))
    if colcon is None:
        pytest.skip('colcon is not installed in this interpreter environment')
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(WS_SRC, ws / 'src', ignore=shutil.ignore_patterns(
        '*.egg-info', '__pycache__', 'build', 'install', 'log'))
    env = dict(os.environ, PATH=f'{Path(sys.executable).parent}{os.pathsep}'
               f'{os.environ.get("PATH", "")}', AMENT_PREFIX_PATH=sys.prefix,
               CMAKE_PREFIX_PATH=sys.prefix)
    r = subprocess.run([colcon, 'build', '--base-paths', 'src', '--event-handlers',
                        'console_direct-', '--cmake-args',
                        f'-DPython3_EXECUTABLE={sys.executable}',
                        f'-DPYTHON_EXECUTABLE={sys.executable}'],
                       cwd=ws, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return ws


def _installed_env(ws: Path) -> dict[str, str]:
    """PYTHONPATH, LD_LIBRARY_PATH and AMENT_PREFIX_PATH of the install space (what
    ``setup.bash`` sets).

    Without the install tree's ``lib`` dirs on LD_LIBRARY_PATH, ``hdd_interfaces`` imports but
    its first publish raises UnsupportedTypeSupport (the type support libraries are looked up
    by name). They go before the inherited value, which holds the venv's own ``lib``.
    """
    site = [str(p) for p in sorted((ws / 'install').glob('*/lib/python3*/site-packages'))]
    libs = [str(p) for p in sorted((ws / 'install').glob('*/lib')) if p.is_dir()]
    prefixes = [str(ws / 'install' / p) for p in PACKAGES]
    return {'PYTHONPATH': os.pathsep.join(site + [os.environ.get('PYTHONPATH', '')]),
            'LD_LIBRARY_PATH': os.pathsep.join(libs + [os.environ.get('LD_LIBRARY_PATH', '')]),
            'AMENT_PREFIX_PATH': os.pathsep.join(prefixes)}


def test_build_installs_console_scripts_and_configs(built_ws):
    for name, (pkg, exe) in NODES.items():
        path = built_ws / 'install' / pkg / 'lib' / pkg / exe
        assert path.is_file() and os.access(path, os.X_OK), path
        assert (built_ws / 'install' / pkg / 'share' / pkg / 'config' / 'section5.yaml').is_file()
        assert (built_ws / 'install' / pkg / 'share' / pkg / 'package.xml').is_file()
        index = built_ws / 'install' / pkg / 'share' / 'ament_index' / 'resource_index'
        assert (index / 'packages' / pkg).is_file(), name


def test_built_executables_import_the_installed_code(built_ws):
    env = dict(os.environ, **_installed_env(built_ws))
    code = ('import importlib, sys\n'
            'for name in sys.argv[1:]:\n'
            '    print(name, importlib.import_module(name).__file__)\n')
    r = subprocess.run([sys.executable, '-c', code, *PACKAGES], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    where = dict(line.split(' ', 1) for line in r.stdout.splitlines())
    assert set(where) == set(PACKAGES) and len(PACKAGES) >= 10, where
    outside = {n: f for n, f in where.items() if not f.startswith(str(built_ws / 'install'))}
    assert outside == {}, outside


def test_built_executables_run_the_graph(built_ws, ros_domain, monkeypatch):
    for k, v in _installed_env(built_ws).items():
        monkeypatch.setenv(k, v)
    exes = {name: built_ws / 'install' / pkg / 'lib' / pkg / exe
            for name, (pkg, exe) in NODES.items()}
    sc = StepScenario(nn='paper-sim', duration_s=0.02)
    run = run_scenario(sc, domain_id=ros_domain, executables=exes)
    assert all(p.argv[0] == str(exes[n]) for n, p in run.result.processes.items())
    ref = simulate(sc)
    for c in ('y', 'u_linear', 'u_nn', 'f_hat'):
        np.testing.assert_array_equal(getattr(run.trace, c), getattr(ref, c), err_msg=c)


def test_built_plant_refuses_a_bad_parameter(built_ws, ros_domain):
    exe = built_ws / 'install' / 'hdd_plant' / 'lib' / 'hdd_plant' / 'plant_node'
    env = dict(os.environ, **_installed_env(built_ws))
    r = subprocess.run([str(exe), '--ros-args', '--params-file',
                        str(built_ws / 'install' / 'hdd_plant' / 'share' / 'hdd_plant' /
                            'config' / 'section5.yaml'), '-p', 'substeps:=0'],
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ('plant: invalid parameter substeps=0: substeps must be an '
                                'integer >= 1, got 0')


# Imports the colcon-built messages, round-trips one and publishes it (publishing is what fails
# without LD_LIBRARY_PATH), then names every hdd_interfaces library the process mapped.
_INTERFACES_CHECK = """
import json
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
import hdd_interfaces
from hdd_interfaces.msg import Measurement

m = Measurement(y_um=1.5, d_um=-2.0)
m.header.frame_id = 'colcon'
r = deserialize_message(serialize_message(m), Measurement)
assert (r.y_um, r.d_um, r.header.frame_id) == (1.5, -2.0, 'colcon'), r
rclpy.init()
node = rclpy.create_node('colcon_interfaces_check')
node.create_publisher(Measurement, 'colcon_interfaces_check', 1).publish(m)
node.destroy_node()
rclpy.shutdown()
print(hdd_interfaces.__file__)
with open('/proc/self/maps') as f:
    print(json.dumps(sorted({line.split()[-1] for line in f if 'libhdd_interfaces__' in line})))
"""


def test_built_interfaces_import_from_the_install_tree(built_ws, ros_domain):
    share = built_ws / 'install' / 'hdd_interfaces' / 'share' / 'hdd_interfaces'
    assert (share / 'msg' / 'Measurement.msg').is_file()
    assert (share / 'package.xml').is_file()
    env = dict(os.environ, **_installed_env(built_ws))
    r = subprocess.run([sys.executable, '-c', _INTERFACES_CHECK], env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    module, libs = r.stdout.strip().splitlines()[-2:]
    install = str(built_ws / 'install' / 'hdd_interfaces')
    assert module.startswith(install), module
    libs = json.loads(libs)
    assert libs and all(p.startswith(install) for p in libs), libs
