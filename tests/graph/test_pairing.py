"""Pairing (hdd_lockstep.pairing): a run nobody else can steer, and many graphs on one domain.

A stray peer that answers first, graphs started by hand side by side in one namespace,
graphs under namespaces on one ROS_DOMAIN_ID: a run either completes bit-equal to the
in-process loop or stops with one line and exit 1; never exit 0 with another trace.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO, script_command, wait_for_log

from hdd_bag import bag as hbag
from hdd_bag.recorder_node import recorder_command
from hdd_bringup.graph import NODES, node_command
from hdd_bringup.scenario_run import load_trace, scenario_parameters
from hdd_common import registry, wire
from hdd_common.params_yaml import write_params_file
from hdd_common.scenario import StepScenario
from hdd_common.trace import read_trace_csv
from hdd_lockstep import pairing
from hdd_studies.section5.loop import simulate

SRC = REPO / 'ros2_ws' / 'src'
COLUMNS = ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')


def _last_line(text: str, prefix: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.startswith(prefix)]
    assert lines, text
    return lines[-1]


def _same(tr, ref) -> None:
    for c in COLUMNS:
        np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)


def test_hello_frames_carry_the_token_and_tokens_are_checked():
    buf = wire.MEASUREMENT.hello('run-1', 3, token='abc_1.2-x')
    f = wire.MEASUREMENT.decode(buf)
    assert (wire.hello_run_id(f.frame_id), wire.hello_token(f.frame_id)) == ('run-1',
                                                                              'abc_1.2-x')
    f = wire.MEASUREMENT.decode(wire.MEASUREMENT.hello('run-1', 3))
    assert (wire.hello_run_id(f.frame_id), wire.hello_token(f.frame_id)) == ('run-1', '')
    assert wire.hello_token('') == '' and wire.hello_run_id('x') is None
    for bad in ('a b', 'x' * 65, 'a/b', 3):
        with pytest.raises(ValueError, match='run_token must be'):
            pairing.check_token(bad)
    assert len(pairing.new_token()) == 16 and pairing.new_token() != pairing.new_token()


# --------------------------------------------------------------------------------------------
# A stray peer that answers the handshake first
# --------------------------------------------------------------------------------------------

def _stray_controller(graph) -> None:
    """A controller with other gains, free to join any run without a token, started first."""
    graph.start('stray', node_command(*NODES['controller'], params={
        'kp_v_per_um': 0.03, 'startup_timeout_s': 300.0, 'timeout_s': 60.0,
        'run_token': ''}) + ['-r', '__node:=stray'])
    wait_for_log(graph, 'stray', 'waiting for the plant')


@pytest.mark.graph
@pytest.mark.parametrize('recorded', [False, True], ids=['plain', 'recorded'])
def test_a_stray_that_answers_first_stops_a_run_by_hand_with_a_collision(graph, tmp_path,
                                                                         recorded):
    """Nodes by hand (no token): the stray is pinned first; the real controller, started
    once the run is under way, answers the plant's next probe, and the plant stops the run
    naming both nodes and the topic; the recorder's bag says collision. Never exit 0."""
    _stray_controller(graph)
    sc = StepScenario(nn='off', duration_s=2.0)  # 20000 samples: the real one comes in time
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', timeout_s=60.0,
                                 wait_for_recorder=recorded, run_token='')
    for section in params.values():
        section.pop('run_id')  # as by hand: no run id, no token
        section['run_token'] = ''
    pfile = write_params_file(graph.log_dir / 'params.yaml', params)
    bag = tmp_path / 'bag'
    if recorded:
        graph.start('recorder', recorder_command(bag, run_token=''))
    graph.start_node('plant', params_files=[pfile])
    wait_for_log(graph, 'plant', 'step 0')
    graph.start_node('controller', params_files=[pfile])
    res = graph.wait(timeout_s=300, until=['plant', 'recorder'] if recorded else ['plant'])
    plant = res.processes['plant']
    assert plant.returncode == 1, plant.stderr
    line = _last_line(plant.stderr, 'plant: ')
    assert line.startswith('plant: error: collision: two publishers answered run ')
    assert ' on /hdd/u_linear (' in line
    assert 'node /stray' in line and 'node /controller' in line, line
    tr, _ = load_trace(tmp_path / 't.npz')
    assert len(tr.y) < sc.n_steps  # the trace says where the run stopped
    if recorded:
        assert res.processes['recorder'].returncode == 1
        assert hbag.read_bag(bag).run['status'] == 'collision'


@pytest.mark.graph
def test_a_stray_beside_a_paired_run_is_never_applied(ros_domain, clean_env, graph, tmp_path):
    """run_graph.py pairs its nodes by a fresh token: a stray tokenless controller started
    before it on the same domain and namespace never joins; the run is the in-process one."""
    graph.start('stray', node_command(*NODES['controller'], params={
        'kp_v_per_um': 0.03, 'startup_timeout_s': 300.0, 'run_token': ''},
        namespace='/pair') + ['-r', '__node:=stray'])
    wait_for_log(graph, 'stray', 'waiting for the plant')
    csv, bag = tmp_path / 't.csv', tmp_path / 'bag'
    r = subprocess.run(script_command('run_graph.py', '--nn', 'paper-sim', '--duration', '0.3',
                                      '--domain-id', str(ros_domain), '--namespace', '/pair',
                                      '--trace', str(csv), '--bag', str(bag)),
                       env=clean_env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert 'run_token ' in r.stdout and 'namespace /pair' in r.stdout
    ref = simulate(StepScenario(nn='paper-sim', duration_s=0.3))
    _same(read_trace_csv(csv), ref)
    rec = hbag.read_bag(bag)
    assert rec.run['status'] == 'complete' and len(rec.run_token) == 16
    _same(rec.trace, ref)
    assert 'joined run' not in (graph.log_dir / 'stray.err').read_text()


@pytest.mark.graph
def test_a_peer_with_a_token_and_a_plant_without_do_not_pair(graph, tmp_path):
    sc = StepScenario(nn='off', duration_s=0.01)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', startup_timeout_s=8.0,
                                 run_token='')
    params['controller']['run_token'] = 'mine'
    pfile = write_params_file(graph.log_dir / 'params.yaml', params)
    graph.start_node('controller', params_files=[pfile])
    graph.start_node('plant', params_files=[pfile])
    res = graph.wait(timeout_s=120, until=['plant'])
    plant = res.processes['plant']
    assert plant.returncode == 1, plant.stderr
    line = _last_line(plant.stderr, 'plant: ')
    assert 'no message on /hdd/u_linear answering the start handshake' in line
    assert 'without a run_token?' in line, line
    ctrl = res.processes['controller'].stderr
    assert "it is paired by no run_token, this node by run_token 'mine'" in ctrl, ctrl


# --------------------------------------------------------------------------------------------
# Graphs side by side
# --------------------------------------------------------------------------------------------

def _hand_graph(graph, tag: str, sc: StepScenario, tmp_path: Path, startup_s: float = 20.0):
    params = scenario_parameters(sc, trace_path=tmp_path / f'{tag}.npz', timeout_s=30.0,
                                 startup_timeout_s=startup_s, run_token='')
    for section in params.values():
        section.pop('run_id')
        section['run_token'] = ''
    pfile = write_params_file(graph.log_dir / f'{tag}.yaml', params)
    for name in ('controller', 'plant'):
        graph.start(f'{name}_{tag}', node_command(*NODES[name], params_files=[pfile]))


def _never_wrong(graph, res, tags, sc, tmp_path) -> None:
    """Every plant either ran the in-process run bit for bit (exit 0) or stopped with one
    line (exit 1)."""
    ref = simulate(sc)
    for tag in tags:
        p = res.processes[f'plant_{tag}']
        if p.returncode == 0:
            _same(load_trace(tmp_path / f'{tag}.npz')[0], ref)
        else:
            assert p.returncode == 1, p.stderr
            line = _last_line(p.stderr, 'plant: ')
            assert line.startswith('plant: error: '), line
            assert 'collision' in line or 'timeout' in line, line


@pytest.mark.graph
@pytest.mark.parametrize('apart_s', [0.0, 2.0], ids=['together', '2s-apart'])
def test_two_hand_graphs_in_one_namespace_never_run_wrong(graph, tmp_path, apart_s):
    """Started by hand on one domain and namespace: the first completes, or both refuse with
    one line; a plant never exits 0 with a trace other than the in-process one."""
    sc = StepScenario(nn='off', duration_s=0.5)
    _hand_graph(graph, 'a', sc, tmp_path)
    if apart_s:
        wait_for_log(graph, 'plant_a', 'waiting for')
        time.sleep(apart_s)
    _hand_graph(graph, 'b', sc, tmp_path)
    res = graph.wait(timeout_s=300, until=['plant_a', 'plant_b'])
    _never_wrong(graph, res, ('a', 'b'), sc, tmp_path)


@pytest.mark.graph
def test_hand_graphs_under_two_namespaces_both_complete(graph, tmp_path):
    """By hand under -r __ns:=/h1 and /h2 on one domain (no token, parameter files whose
    sections reach any namespace): two runs, each the in-process one."""
    sc = StepScenario(nn='paper-sim', duration_s=0.05)
    for ns in ('h1', 'h2'):
        params = scenario_parameters(sc, trace_path=tmp_path / f'{ns}.npz', run_token='')
        for section in params.values():
            section.pop('run_id')
            section['run_token'] = ''
        pfile = write_params_file(graph.log_dir / f'{ns}.yaml', params, any_namespace=True)
        for name in ('plant', 'controller', 'nn'):
            graph.start(f'{name}_{ns}', node_command(*NODES[name], params_files=[pfile],
                                                     namespace=f'/{ns}'))
    res = graph.wait(timeout_s=300)
    assert res.ok, res.describe()
    ref = simulate(sc)
    for ns in ('h1', 'h2'):
        _same(load_trace(tmp_path / f'{ns}.npz')[0], ref)


@pytest.mark.graph
def test_a_root_parameter_file_in_a_namespace_is_refused_in_one_line(ros_domain):
    r = subprocess.run(node_command(*NODES['plant'], params_files=[
        SRC / 'hdd_plant' / 'config' / 'section5.yaml'], namespace='/h1'),
        capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "section 'plant' is for /plant, not for this node /h1/plant; name it '/**/plant'" \
        in lines[0]


@pytest.mark.graph
def test_eight_graphs_under_eight_namespaces_on_one_domain(ros_domain, clean_env, tmp_path):
    """Eight run_graph.py at once on one ROS_DOMAIN_ID, each under a namespace of its own and
    recorded: every run the in-process one, every bag complete."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.02)
    procs = []
    for i in range(8):
        procs.append(subprocess.Popen(
            script_command('run_graph.py', '--amplitude', '0.5', '--nn', 'paper-sim',
                           '--duration', '0.02', '--domain-id', str(ros_domain),
                           '--namespace', f'/drive{i}', '--trace', str(tmp_path / f'{i}.csv'),
                           '--bag', str(tmp_path / f'bag{i}'), '--startup-timeout', '300'),
            env=clean_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True))
    try:
        outs = [p.communicate(timeout=900) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    ref = simulate(sc)
    tokens = set()
    for i, (p, (out, err)) in enumerate(zip(procs, outs, strict=True)):
        assert p.returncode == 0, (i, err)
        _same(read_trace_csv(tmp_path / f'{i}.csv'), ref)
        rec = hbag.read_bag(tmp_path / f'bag{i}')
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        _same(rec.trace, ref)
        tokens.add(rec.run_token)
        assert 'foreign 0' in out, out
    assert len(tokens) == 8


@pytest.mark.graph
def test_run_graph_without_a_token_or_namespace_keeps_working(clean_env, tmp_path):
    csv = tmp_path / 't.csv'
    r = subprocess.run(script_command('run_graph.py', '--duration', '0.01', '--run-token', '',
                                      '--trace', str(csv)),
                       env=clean_env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert 'run_token' not in r.stdout
    _same(read_trace_csv(csv), simulate(StepScenario(duration_s=0.01)))


@pytest.mark.graph
def test_the_token_is_in_every_description_and_in_the_bag(ros_domain, tmp_path):
    from hdd_studies.section5.graph_study import run_recorded

    sc = StepScenario(nn='paper-sim', duration_s=0.01)
    run_recorded(sc, tmp_path / 'b', run_token='tok-1', domain_id=ros_domain)
    rec = hbag.read_bag(tmp_path / 'b')
    assert rec.run_token == 'tok-1' and rec.run['status'] == 'complete'
    for topic in ('/hdd/description/plant', '/hdd/description/controller',
                  '/hdd/description/nn'):
        (_, f), = rec.messages[topic]
        assert f.header.frame_id == 'tok-1', topic
    assert 'run_token' not in rec.scenario_dict and 'run_token' not in rec.nn_config_dict
    assert rec.nn_config == registry.resolve_config('paper-sim')
