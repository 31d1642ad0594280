"""The three nodes as processes: parameters, parameter files, exit codes, lone peers."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import REPO

from hdd_bringup.graph import NODES, node_command, ros_environment
from hdd_common.scenario import StepScenario
from hdd_controller import controller_node
from hdd_nn import nn_node
from hdd_plant import plant_node
from hdd_studies.section5.loop import simulate

SRC = REPO / 'ros2_ws' / 'src'
CONFIGS = {'plant': SRC / 'hdd_plant' / 'config' / 'section5.yaml',
           'controller': SRC / 'hdd_controller' / 'config' / 'section5.yaml',
           'nn': SRC / 'hdd_nn' / 'config' / 'section5.yaml'}
DECLARED = {'plant': {p.name for p in plant_node.PARAMS},
            'controller': {p.name for p in controller_node.PARAMS},
            'nn': set(nn_node.all_param_names())}


def _run(name: str, params: dict, domain: int, timeout: float = 60.0):
    pkg, exe = NODES[name]
    return subprocess.run(node_command(pkg, exe, params=params), env=ros_environment(domain),
                          capture_output=True, text=True, timeout=timeout)


# --------------------------------------------------------------------------------------------
# Invalid parameters: exit 2, one line naming parameter and value, before any topic
# --------------------------------------------------------------------------------------------

BAD = [
    ('plant', {'ts_s': -1e-4}, 'ts_s=-0.0001'),
    ('plant', {'ts_s': 0.0}, 'ts_s=0.0'),
    ('plant', {'substeps': 0}, 'substeps=0'),
    ('plant', {'disturbance': 'wind'}, "disturbance='wind'"),
    ('plant', {'amplitude_um': 0.0}, 'amplitude_um=0.0'),
    ('plant', {'timeout_s': float('nan')}, 'timeout_s=nan'),
    ('plant', {'trace_path': '/tmp/trace.txt'}, "trace_path='/tmp/trace.txt'"),
    ('plant', {'use_nn': 'yes please'}, "use_nn='yes please'"),
    ('plant', {'ts_s': 1e-10}, 'ts_s=1e-10: ts_s must lie in [1e-06, inf) s'),
    ('plant', {'duration_s': 1e12}, 'duration_s=1000000000000.0: duration_s=1000000000000.0 '
                                    'gives 1e+16 samples; a run is limited to 100,000,000'),
    ('plant', {'plant_model': 'spinstand', 'ts_s': 1e-10}, 'ts_s=1e-10'),
    ('controller', {'ts_s': 0.0}, 'ts_s=0.0'),
    ('controller', {'ts_s': 1e-10}, 'ts_s=1e-10'),
    ('controller', {'kp_v_per_um': float('inf')}, 'kp_v_per_um=inf'),
    ('controller', {'ki_v_per_um_s': float('nan')}, 'ki_v_per_um_s=nan'),
    ('controller', {'kind': 'lqr'}, "kind='lqr'"),
    ('controller', {'kp': 0.1}, 'kp=0.1: not a parameter of controller'),
    ('nn', {'centers_y_um': [0.0, 0.1]}, 'equal lengths'),
    ('nn', {'widths_dy_um': [0.1, -0.1, 0.1]}, 'widths_dy_um=(0.1, -0.1, 0.1)'),
    ('nn', {'gamma': [0.1, float('nan'), 0.1]}, 'gamma=(0.1, nan, 0.1)'),
    ('nn', {'sigma': 1.5}, 'sigma=1.5'),
    ('nn', {'sigma': 0.0}, 'sigma=0.0'),
    ('nn', {'config': 'nine-nodes'}, "config='nine-nodes'"),
    ('nn', {'ts_s': 1 / 33000}, 'ts_s=3.0303030303030302e-05'),
    ('nn', {'law': 'backwards'}, "law='backwards'"),
    ('nn', {'config': 'custom'}, 'equal lengths >= 1'),
    ('nn', {'gamma': [1.0]}, 'parameter gamma=(1.0,): per-node fields must have equal '
                             'lengths >= 1, got gamma=1, centers_y_um=3'),
    ('nn', {'run_token': 'a b'}, "parameter run_token='a b'"),
    ('plant', {'run_token': 'x' * 65}, 'parameter run_token='),
]

CUSTOM_NN = {'config': 'custom', 'centers_y_um': [0.0, 0.1], 'centers_dy_um': [0.0, 0.0],
             'widths_y_um': [0.2, 0.2], 'widths_dy_um': [0.1, 0.1], 'gamma': [0.01, 0.02],
             'sigma': 1e-5, 'law': 'printed', 'ts_s': 5e-5}


@pytest.mark.graph
@pytest.mark.parametrize('name, params, needle', BAD,
                         ids=[f'{n}-{next(iter(p))}-{i}' for i, (n, p, _) in enumerate(BAD)])
def test_invalid_parameter_exits_2_with_one_line(ros_domain, name, params, needle):
    r = _run(name, params, ros_domain)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f'{name}: invalid parameter ')
    assert needle in lines[0]


BAD_FILES = [
    # (file text or None for a missing file, the end of the one line)
    ('plnt:\n  ros__parameters:\n    duration_s: 0.01\n',
     "section 'plnt' reaches no node (nodes: plant, controller, nn, recorder, /**)"),
    ('controller:\n  ros__parameters:\n    kind: pid\n', "no section for node 'plant'"),
    ('plant:\n  duration_s: 0.01\n', "section 'plant' has no ros__parameters"),
    ('plant: [1, 2\n', 'not valid YAML'),
    ('', 'must map node names to {ros__parameters: ...}'),
    (None, 'No such file or directory'),
]


@pytest.mark.graph
@pytest.mark.parametrize('text, needle', BAD_FILES)
def test_bad_parameter_file_exits_2_with_one_line(ros_domain, tmp_path, text, needle):
    path = tmp_path / 'p.yaml'
    if text is not None:
        path.write_text(text)
    r = subprocess.run(node_command('hdd_plant', 'plant_node', params_files=[path]),
                       env=ros_environment(ros_domain), capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip() == f'plant: invalid parameter file {str(path)!r}: {needle}'


@pytest.mark.graph
def test_invalid_parameter_creates_no_topic(ros_domain, rclpy_context):
    """A node refused at configuration never offers its topics (checked from outside; a valid
    plant that gives up after 6 s is the positive control of the observation)."""
    from rclpy.node import Node
    obs = Node('observer', context=rclpy_context)
    pkg, exe = NODES['plant']

    def topics_seen_during(params: dict) -> tuple[int, set]:
        p = subprocess.Popen(node_command(pkg, exe, params=params),
                             env=ros_environment(ros_domain), stderr=subprocess.DEVNULL)
        seen = set()
        try:
            while p.poll() is None:
                seen |= {n for n, _ in obs.get_topic_names_and_types() if n.startswith('/hdd')}
                time.sleep(0.005)
        finally:
            if p.poll() is None:
                p.kill()
        return p.wait(), seen

    try:
        assert topics_seen_during({'ts_s': -1.0}) == (2, set())
        rc, seen = topics_seen_during({'startup_timeout_s': 6.0})
        assert rc == 1 and '/hdd/measurement' in seen
    finally:
        obs.destroy_node()


# --------------------------------------------------------------------------------------------
# Parameter files
# --------------------------------------------------------------------------------------------

ALL_CONFIGS = [(name, path) for name, (pkg, _) in NODES.items()
               for path in sorted((SRC / pkg / 'config').glob('*.yaml'))]


@pytest.mark.parametrize('name, path', ALL_CONFIGS, ids=[p.name for _, p in ALL_CONFIGS])
def test_parameter_files_are_ros_yaml_of_declared_parameters(name, path):
    doc = yaml.safe_load(path.read_text())
    assert list(doc) == [name]
    params = doc[name]['ros__parameters']
    assert params and set(params) <= DECLARED[name], set(params) - DECLARED[name]


def test_parameter_files_are_the_section5_setup():
    plant = yaml.safe_load(CONFIGS['plant'].read_text())['plant']['ros__parameters']
    sc = StepScenario(amplitude_um=plant['amplitude_um'], disturbance=plant['disturbance'],
                      nn='paper-sim', duration_s=plant['duration_s'], ts_s=plant['ts_s'],
                      step_time_s=plant['step_time_s'])
    assert sc == StepScenario(nn='paper-sim') and plant['use_nn'] is True
    ctrl = yaml.safe_load(CONFIGS['controller'].read_text())['controller']['ros__parameters']
    assert (ctrl['kp_v_per_um'], ctrl['kd_v_s_per_um'], ctrl['ki_v_per_um_s'],
            ctrl['n_filter'], ctrl['ts_s']) == (0.0605, 2.8876e-5, 50.0, 10.0, 1e-4)
    nn = yaml.safe_load(CONFIGS['nn'].read_text())['nn']['ros__parameters']
    assert nn['config'] == 'paper-sim' and nn['ts_s'] == 1e-4


@pytest.mark.graph
def test_graph_from_the_parameter_files_equals_the_in_process_run(graph, tmp_path):
    trace = tmp_path / 'trace.npz'
    for name, path in CONFIGS.items():
        extra = ({'trace_path': str(trace), 'duration_s': 0.02, 'record_weights': True}
                 if name == 'plant' else None)
        graph.start_node(name, params_files=[path], params=extra)
    res = graph.wait(timeout_s=240)
    assert res.ok, res.describe()
    from hdd_bringup.scenario_run import load_trace
    tr, summary = load_trace(trace)
    ref = simulate(StepScenario(nn='paper-sim', duration_s=0.02))
    for c in ('y', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'weights'):
        np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)
    assert summary['samples'] == 200


# --------------------------------------------------------------------------------------------
# Peers on their own; signals
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
@pytest.mark.parametrize('name, params', [('controller', {}), ('nn', {}),
                                          ('nn', CUSTOM_NN),
                                          ('controller', {'kind': 'section6',
                                                          'ts_s': 1 / 33000})])
def test_peer_without_plant_gives_up_with_exit_1(ros_domain, name, params):
    """Valid parameters (also a custom RBF set and the Section 6 controller): the peer waits
    for the plant, then gives up."""
    r = _run(name, {**params, 'startup_timeout_s': 1.5}, ros_domain)
    assert r.returncode == 1, r.stderr
    assert (f'{name}: error: no message on /hdd/measurement for 1.5 s (wall) before the run: '
            'the plant is gone') in r.stderr


@pytest.mark.graph
def test_plant_without_peers_names_the_missing_topics(ros_domain):
    r = _run('plant', {'use_nn': True, 'startup_timeout_s': 1.5}, ros_domain)
    assert r.returncode == 1, r.stderr
    assert ('plant: error: timeout: no message on /hdd/u_linear, /hdd/u_nn answering the '
            'start handshake') in r.stderr


@pytest.mark.graph
def test_peer_with_another_sample_period_refuses_the_plant(graph):
    graph.start_node('controller', params={'ts_s': 2e-4})
    graph.start_node('plant', params={'startup_timeout_s': 60.0})
    res = graph.wait(timeout_s=120)
    c = res.processes['controller']
    assert c.returncode == 2 and not c.stopped
    assert 'controller: invalid parameter ts_s=0.0002: the plant of run ' in c.stderr
    assert 'samples at ts_s=0.0001' in c.stderr
    assert res.processes['plant'].stopped  # the graph stops the rest after a failure


@pytest.mark.graph
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_waiting_node_exits_on_signal(ros_domain, sig):
    pkg, exe = NODES['controller']
    p = subprocess.Popen(node_command(pkg, exe), env=ros_environment(ros_domain),
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        line = ''
        while 'waiting for the plant' not in line:
            assert time.monotonic() < deadline and p.poll() is None, 'no waiting line'
            line = p.stderr.readline()
        p.send_signal(sig)
        assert p.wait(timeout=30) == 130
        assert 'controller: interrupted' in p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_nodes_run_as_modules_and_console_scripts():
    for pkg, exe in NODES.values():
        script = Path(sys.executable).parents[1] / 'lib' / pkg / exe
        assert script.is_file(), script
