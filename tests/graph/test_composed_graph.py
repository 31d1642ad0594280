"""The composed graph (hdd_bringup.compose): plant, controller and NN as nodes of one process.

It must compute bit for bit what the distributed graph and the in-process loop compute, pair
and refuse strangers exactly as separate processes do, leave the recorder's bag the same,
end with the same exit codes and lines when a node fails, and leave no process behind.
No test asserts on timing.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import (
    domain_processes,
    open_gates,
    peer_command,
    script_command,
    start_gated,
    wait_for_log,
)

from hdd_bag import bag as hbag
from hdd_bringup import compose
from hdd_bringup.graph import NODES, GraphError, ProcessResult, node_command
from hdd_bringup.scenario_run import COMPOSED, load_trace, run_scenario, scenario_parameters
from hdd_common.params_yaml import write_params_file
from hdd_common.scenario import StepScenario
from hdd_common.trace import read_trace_csv
from hdd_studies.section5.graph_study import run_recorded
from hdd_studies.section5.loop import simulate

pytestmark = pytest.mark.graph

COLUMNS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot',
           'pivot_velocity', 'weights')


def _same(tr, ref, columns=COLUMNS) -> None:
    for c in columns:
        np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)


def _wait_for_log(path: Path, text: str, proc: subprocess.Popen, timeout: float = 180.0):
    end = time.monotonic() + timeout
    while not (path.exists() and text in path.read_text(errors='replace')):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f'no {text!r} in {path} within {timeout} s'
        time.sleep(0.05)



# --------------------------------------------------------------------------------------------
# The same numbers as the distributed graph and the in-process loop
# --------------------------------------------------------------------------------------------

def test_composed_trace_equals_the_in_process_loop(composed_graph):
    """Weights included (the distributed graph's trace: the recorded-run test below)."""
    sc = StepScenario(nn='paper-sim', duration_s=0.06)  # 600 samples
    run = composed_graph(sc, record_weights=True)
    ref = simulate(sc)
    assert run.trace.y.size == 600
    _same(run.trace, ref)
    # One process, every node reported under its own name as a process would be.
    assert set(run.result.processes) == {'plant', 'controller', 'nn'}
    assert all(p.returncode == 0 and not p.stopped for p in run.result.processes.values())
    for name, p in run.result.processes.items():  # each node's own log lines
        assert p.stderr and all(f'[{name}]' in ln for ln in p.stderr.splitlines()), p.stderr
    assert 'joined run' in run.result.processes['nn'].stderr
    assert run.summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0, '/hdd/nn_state': 0}
    assert run.summary['foreign'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0, '/hdd/nn_state': 0}
    assert run.summary['samples'] == 600 and len(run.summary['run_token']) == 16


def test_the_threaded_composition_computes_the_same_trace(composed_graph, monkeypatch,
                                                         tmp_path):
    """With ``HDD_COMPOSE_THREADS=1`` (or without greenlet) each node runs in a thread of its
    own instead of a greenlet of the hub, says so in one line, and computes the same."""
    monkeypatch.setenv(compose.THREADS_ENV, '1')
    sc = StepScenario(nn='paper-sim', duration_s=0.02)
    run = composed_graph(sc)
    _same(run.trace, simulate(sc), COLUMNS[:-1])
    err = (tmp_path / 'composed' / 'composed.err').read_text()
    assert f'nodes in threads ({compose.THREADS_ENV} is set)' in err


@pytest.mark.parametrize('members', [('plant', 'controller'), ('controller', 'nn')])
def test_a_partly_composed_graph_computes_the_same_trace(composed_graph, members):
    """Two nodes composed, the third a process of its own: the composed ones exchange through
    the bus and write through DDS for the other process (a reader of another participant),
    whose messages they take from DDS; the trace is the in-process loop's."""
    sc = StepScenario(nn='paper-sim', duration_s=0.03)
    run = composed_graph(sc, compose=members, record_weights=True)
    _same(run.trace, simulate(sc))
    assert set(run.result.processes) == {'plant', 'controller', 'nn'}
    assert all(p.returncode == 0 for p in run.result.processes.values())
    for kind in ('ignored', 'foreign', 'malformed'):
        assert set(run.summary[kind].values()) == {0}, (kind, run.summary[kind])


def test_a_recorded_composed_run_leaves_the_same_bag(ros_domain, tmp_path):
    """The recorder stays a process of its own; its bag of a composed run holds the same
    messages, field for field, as of a distributed run (run id and token apart)."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.03)
    bags = {}
    for compose_ in (True, False):
        bag = tmp_path / f'bag_{compose_}'
        run = run_recorded(sc, bag, domain_id=ros_domain, compose=compose_,
                           run_id=f'run-{compose_}', run_token=f'token{int(compose_)}')
        assert set(run.result.processes) == {'recorder', 'plant', 'controller', 'nn'}
        bags[compose_] = hbag.read_bag(bag)
    a, b = bags[True], bags[False]
    assert a.run['status'] == b.run['status'] == 'complete'
    _same(a.trace, b.trace, COLUMNS[:-1])
    _same(a.trace, simulate(sc), COLUMNS[:-1])
    assert set(a.messages) == set(b.messages)
    for topic in a.messages:
        assert _content(a.messages[topic]) == _content(b.messages[topic]), topic
    counts = {k: a.run[k] for k in ('ignored', 'foreign', 'malformed')}
    assert counts == {k: b.run[k] for k in counts}


def _content(messages) -> list:
    """The messages of one topic as plain values, without what names the run (its id and
    token) and without log times."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)
                    if f.name not in ('run_id', 'frame_id')}
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return v
    return [plain(m) for _, m in messages]


# --------------------------------------------------------------------------------------------
# Pairing: strangers refused, collisions detected, as with separate processes
# --------------------------------------------------------------------------------------------

def _stray_controller(graph, namespace: str = '') -> None:
    """A tokenless controller with other gains, free to join any tokenless run."""
    graph.start('stray', node_command(*NODES['controller'], params={
        'kp_v_per_um': 0.03, 'startup_timeout_s': 300.0, 'timeout_s': 60.0,
        'run_token': ''}, namespace=namespace) + ['-r', '__node:=stray'])
    err = graph.log_dir / 'stray.err'
    end = time.monotonic() + 180
    while not (err.exists() and 'waiting for the plant' in err.read_text()):
        assert 'stray' in graph.running() and time.monotonic() < end
        time.sleep(0.05)


def test_a_composed_run_never_takes_a_stray(graph, composed_graph):
    """Paired by its token, the composed run completes as the in-process loop; a stray
    tokenless controller on the same domain never joins it."""
    _stray_controller(graph)
    sc = StepScenario(nn='paper-sim', duration_s=0.1)
    run = composed_graph(sc)
    _same(run.trace, simulate(sc), COLUMNS[:-3])
    assert 'joined run' not in (graph.log_dir / 'stray.err').read_text()
    assert 'stray' in graph.running()


def test_a_rogue_publisher_beside_the_bus_is_counted_and_never_applied(graph, tmp_path):
    """A process that answers every measurement on /hdd/u_linear with the awaited stamp (and
    reads the measurements, so the bus writes them through DDS too): the composed plant takes
    its messages from DDS beside the bus, counts them as foreign and applies only its
    controller's. Plant and controller composed, the NN a process held at its gate, so the
    handshake lasts until the rogue has matched the plant (discovery can take seconds)."""
    sc = StepScenario(nn='paper-sim', duration_s=0.3)  # 3000 samples
    pfile = write_params_file(graph.log_dir / 'params.yaml', scenario_parameters(
        sc, trace_path=tmp_path / 't.npz', run_id='test-run', startup_timeout_s=120.0))
    nn = start_gated(graph, ['nn'], pfile)
    graph.start_composed(COMPOSED, {n: {'params_files': [pfile]} for n in ('plant', 'controller')})
    graph.start('rogue', peer_command('rogue', '--value', '5.0'))
    wait_for_log(graph, 'rogue', 'rogue: matched the plant')
    open_gates(nn)
    res = graph.wait(timeout_s=300)
    assert res.ok, res.describe()
    sent = json.loads(res.processes['rogue'].stdout.strip().splitlines()[-1])['sent']
    tr, summary = load_trace(tmp_path / 't.npz')
    # What the rogue sent after the plant's last take is never counted; the rest is.
    assert sent > 0 and sent / 2 <= summary['foreign']['/hdd/u_linear'] <= sent
    assert summary['ignored']['/hdd/u_linear'] == 0
    _same(tr, simulate(sc), COLUMNS[:-3])


def test_a_composed_run_by_hand_stops_on_a_collision(graph, tmp_path):
    """Without a token the composed plant pins the first answer per input; the stray's and
    the composed controller's are two answers for /hdd/u_linear: the plant stops the run
    naming both nodes, with exit 1 and one line, as separate processes do."""
    _stray_controller(graph)
    # Long enough for any discovery delay (the stray answers the first probe it hears, up to
    # seconds after the start); the collision ends the run long before its end.
    sc = StepScenario(nn='off', duration_s=30.0)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', timeout_s=60.0,
                                 run_token='')
    for section in params.values():
        section.pop('run_id')
        section['run_token'] = ''
    pfile = write_params_file(graph.log_dir / 'params.yaml', params)
    graph.start_composed(COMPOSED, {n: {'params_files': [pfile]} for n in params})
    res = graph.wait(timeout_s=300, until=[COMPOSED])
    plant = res.processes['plant']
    assert plant.returncode == 1, plant.stderr
    line = [ln for ln in plant.stderr.splitlines() if ln.startswith('plant: ')][-1]
    assert line.startswith('plant: error: collision: two publishers answered run ')
    assert ' on /hdd/u_linear (' in line
    # Both publishers, each with its participant; a node name only once discovery has
    # reported it (the composed nodes are up so soon that the plant may see the collision
    # before the stray's name: rmw's _NODE_NAME_UNKNOWN_).
    named = re.findall(r'node (\S+), participant [0-9a-f]{24}', line)
    unknown = '_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_'
    assert len(named) == 2 and set(named) <= {'/stray', '/controller', unknown}, line
    assert set(named) & {'/stray', '/controller'}, line
    assert res.processes['controller'].returncode != 0
    # The composed nodes come up together: the plant may see both answers in its handshake
    # already, before it opens the trace; if it got into the loop, the trace stops short.
    if (tmp_path / 't.npz').exists():
        assert len(load_trace(tmp_path / 't.npz')[0].y) < sc.n_steps


# --------------------------------------------------------------------------------------------
# Failures and signals: the same codes and lines, nothing left behind
# --------------------------------------------------------------------------------------------

def test_a_failing_node_ends_the_composed_run_with_its_code_and_line(composed_graph,
                                                                     ros_domain):
    """An NN tuned for another sample period refuses its parameters (exit 2, one line): the
    composed process ends with 2 and stops the other nodes, as the orchestrator does."""
    sc = StepScenario(nn='table2-node5', duration_s=0.01)
    with pytest.raises(GraphError) as info:
        composed_graph(sc)
    res = info.value.result
    assert res.processes['nn'].returncode == 2
    nn_lines = [ln for ln in res.processes['nn'].stderr.splitlines() if ln.startswith('nn: ')]
    assert len(nn_lines) == 1 and nn_lines[0].startswith('nn: invalid parameter ts_s=')
    with pytest.raises(GraphError) as dist:
        run_scenario(sc, domain_id=ros_domain)
    assert nn_lines == [ln for ln in dist.value.result.processes['nn'].stderr.splitlines()
                        if ln.startswith('nn: ')]
    assert res.failures()[0].name == 'nn'
    assert {p.returncode for n, p in res.processes.items() if n != 'nn'} <= {0, 1, 130}
    assert domain_processes(ros_domain) == []


def test_compose_refuses_what_it_cannot_place(ros_domain):
    with pytest.raises(GraphError, match='no per-node executables or placement'):
        run_scenario(StepScenario(duration_s=0.01), compose=True,
                     executables={'plant': '/bin/true'}, domain_id=ros_domain)


def _run_graph(logs: Path, env, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(script_command('run_graph.py', '--nn', 'paper-sim', '--duration',
                                           '1000', '--compose', '--log-dir', str(logs),
                                           *extra),
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def test_a_signal_stops_every_node_of_the_composed_process(clean_env, tmp_path):
    """SIGTERM to run_graph.py (SIGINT takes the same path: rclpy's handler for both)."""
    logs = tmp_path / 'logs'
    p = _run_graph(logs, clean_env)
    try:
        _wait_for_log(logs / f'{COMPOSED}.err', 'step 0', p)
        domain = int((logs / 'domain_id').read_text().split()[0])
        assert len(domain_processes(domain)) == 1  # one process for the three nodes
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 130, err
        assert err.strip().splitlines()[-1] == ('run_graph.py: interrupted; every node '
                                                'process was stopped')
        text = (logs / f'{COMPOSED}.err').read_text()
        assert 'plant: interrupted at step ' in text
        assert 'controller: interrupted after ' in text and 'nn: interrupted after ' in text
        status = json.loads((logs / f'{COMPOSED}.out').read_text().splitlines()[-1])
        assert {n: s['code'] for n, s in status[compose.STATUS_KEY].items()} == {
            'plant': 130, 'controller': 130, 'nn': 130}
        assert domain_processes(domain) == []
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


@pytest.mark.parametrize('victim', ['orchestrator', 'composed'])
def test_a_killed_composed_run_leaves_nothing_behind(clean_env, tmp_path, victim):
    """SIGKILL to run_graph.py: the composed process dies with it (SIGTERM, its nodes say
    so). SIGKILL to the composed process: run_graph.py reports it in one line, exit 1."""
    logs = tmp_path / 'logs'
    p = _run_graph(logs, clean_env)
    domain = None
    try:
        _wait_for_log(logs / f'{COMPOSED}.err', 'step 0', p)
        domain = int((logs / 'domain_id').read_text().split()[0])
        (pid,) = domain_processes(domain)
        os.kill(p.pid if victim == 'orchestrator' else pid, signal.SIGKILL)
        out, err = p.communicate(timeout=120)
        end = time.monotonic() + 60
        while domain_processes(domain) and time.monotonic() < end:
            time.sleep(0.1)
        assert domain_processes(domain) == []
        if victim == 'orchestrator':
            assert 'plant: interrupted at step ' in (logs / f'{COMPOSED}.err').read_text()
        else:
            assert p.returncode == 1
            assert err.startswith('run_graph.py: error: graph run failed:\n'
                                  f'{COMPOSED}: exit code -9'), err
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for pid in domain_processes(domain) if domain is not None else []:
            os.kill(pid, signal.SIGKILL)


def test_run_graph_compose_writes_the_outputs_of_simulate(clean_env, tmp_path):
    csv = tmp_path / 'g.csv'
    r = subprocess.run(script_command('run_graph.py', '--nn', 'paper-sim', '--duration',
                                      '0.05', '--compose', '--trace', str(csv)),
                       env=clean_env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1].endswith(', composed (one process)')
    _same(read_trace_csv(csv), simulate(StepScenario(nn='paper-sim', duration_s=0.05)),
          COLUMNS[:-3])


# --------------------------------------------------------------------------------------------
# Bad input: one line, exit 2
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('argv, message', [
    ([], "usage: --node NAME [ARGS ...] [--node NAME [ARGS ...] ...], got nothing"),
    (['plant'], "usage: --node NAME [ARGS ...] [--node NAME [ARGS ...] ...], got 'plant'"),
    (['--node'], '--node needs a node name'),
    (['--node', 'recorder'], "--node 'recorder': must be one of plant, controller, nn"),
    (['--node', 'nn', '--node', 'nn'], "--node 'nn': given twice (one node of each role)"),
])
def test_compose_bad_command_lines(argv, message):
    """(The process's one line and exit 2: tests/graph/test_bad_inputs.py.)"""
    with pytest.raises(compose.ComposeError) as info:
        compose.parse_members(argv)
    assert str(info.value) == message


def test_compose_hands_each_node_its_own_arguments():
    argv = compose.compose_command({'plant': ['--ros-args', '-p', 'a:=1'], 'nn': []}, 'py')
    assert argv == ['py', '-m', 'hdd_bringup.compose', '--node', 'plant', '--ros-args', '-p',
                    'a:=1', '--node', 'nn']
    assert compose.parse_members(argv[3:]) == [('plant', ['plant', '--ros-args', '-p', 'a:=1']),
                                               ('nn', ['nn'])]


def test_a_bad_node_parameter_in_a_composed_process_is_its_one_line(clean_env, tmp_path):
    """A parameter the controller refuses ends the composed process with 2; the controller
    says why in its one line and the plant, stopped, says it was interrupted (wherever it was)."""
    pfile = write_params_file(tmp_path / 'p.yaml', {
        'controller': {'ts_s': -1.0}, 'plant': {'startup_timeout_s': 60.0}})
    argv = compose.compose_command({'plant': ['--ros-args', '--params-file', str(pfile)],
                                    'controller': ['--ros-args', '--params-file', str(pfile)]})
    r = subprocess.run(argv, env=clean_env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.splitlines()
    assert [ln for ln in lines if ln.startswith('controller: ')] == [
        next(ln for ln in lines if ln.startswith('controller: invalid parameter ts_s=-1.0'))]
    assert any(ln.startswith('plant: interrupted') for ln in lines)  # configuring or waiting
    status = json.loads(r.stdout.splitlines()[-1])[compose.STATUS_KEY]
    assert status['controller']['code'] == 2 and status['plant']['code'] == 130
    res = compose.member_results(ProcessResult(COMPOSED, argv, 2, r.stdout, r.stderr, False),
                                 ['plant', 'controller'])
    assert [(m.name, m.returncode) for m in res] == [('plant', 130), ('controller', 2)]
