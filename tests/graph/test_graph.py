"""The distributed graph against the in-process loop, and its fault handling.

Every test starts real node processes on a private ROS domain (see ``conftest.py``); no test
asserts on timing.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import domain_processes as _graph_processes
from helpers import (
    gated_command,
    open_gates,
    peer_command,
    script_command,
    start_gated,
    wait_for_file,
    wait_for_log,
)
from helpers.fakes import Listener

from hdd_bringup.graph import NODES, GraphError, NodeGraph, node_command
from hdd_bringup.scenario_run import load_trace, run_scenario, scenario_parameters
from hdd_common import topics as tp
from hdd_common.params_yaml import write_params_file as write_params
from hdd_common.scenario import StepScenario
from hdd_common.stamps import step_to_sec_nanosec
from hdd_common.trace import read_trace_csv
from hdd_studies.section5.loop import simulate

pytestmark = pytest.mark.graph  # every test here starts processes

LOOP_COLUMNS = ('y', 'u_linear', 'u_nn')
STARTUP_S = 15.0  # handshake limit of the tests that expect it to fail (discovery under load)
ALL_COLUMNS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')


def _assert_same_trace(tr, ref, exact: bool = True) -> None:
    for c in LOOP_COLUMNS:
        diff = np.max(np.abs(getattr(tr, c) - getattr(ref, c)))
        assert diff <= 1e-12, (c, diff)
    if exact:  # the graph computes bit for bit what the in-process loop computes
        for c in ALL_COLUMNS:
            np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)


def _start(graph, sc: StepScenario, trace: Path, **kw) -> dict:
    kw.setdefault('run_id', 'test-run')
    params = scenario_parameters(sc, trace_path=trace, **kw)
    pfile = write_params(graph.log_dir / 'params.yaml', params)
    for name in params:
        graph.start_node(name, params_files=[pfile])
    return params


# --------------------------------------------------------------------------------------------
# The graph computes what the in-process loop computes
# --------------------------------------------------------------------------------------------

def test_graph_trace_equals_in_process_trace_with_nn(ros_domain):
    sc = StepScenario(nn='paper-sim', duration_s=0.06)  # 600 samples
    run = run_scenario(sc, domain_id=ros_domain, record_weights=True)
    ref = simulate(sc)
    assert run.trace.y.size == 600
    _assert_same_trace(run.trace, ref)
    np.testing.assert_array_equal(run.trace.weights, ref.weights)
    np.testing.assert_array_equal(run.trace.pivot, ref.pivot)
    np.testing.assert_array_equal(run.trace.pivot_velocity, ref.pivot_velocity)
    assert run.summary['samples'] == 600
    assert run.summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0, '/hdd/nn_state': 0}
    assert set(run.result.processes) == {'plant', 'controller', 'nn'}
    assert all(p.returncode == 0 and not p.stopped for p in run.result.processes.values())


def test_graph_without_nn_node(ros_domain):
    sc = StepScenario(amplitude_um=0.5, disturbance='friction', nn='off', duration_s=0.03)
    run = run_scenario(sc, domain_id=ros_domain)
    assert set(run.result.processes) == {'plant', 'controller'}
    ref = simulate(sc)
    _assert_same_trace(run.trace, ref)
    assert not np.any(run.trace.u_nn) and not np.any(run.trace.f_hat)
    assert run.summary['ignored'] == {'/hdd/u_linear': 0}


def test_graph_with_other_substeps_and_disturbance(ros_domain):
    """Without record_weights: f_hat is -u_NL, its definition, and equals the core's f_hat."""
    sc = StepScenario(amplitude_um=-0.2, disturbance='none', nn='paper-sim', duration_s=0.01,
                      step_time_s=0.0)
    run = run_scenario(sc, substeps=5, domain_id=ros_domain)
    _assert_same_trace(run.trace, simulate(sc, substeps=5))
    assert run.trace.weights.shape == (sc.n_steps, 0)
    assert run.summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0}


def test_a_tool_watching_clock_and_plant_truth_gets_every_sample(graph, tmp_path):
    """The plant writes /clock and plant_truth only while a reader is matched: a tool that
    subscribed before the run starts gets all of them, in order."""
    sc = StepScenario(nn='paper-sim', duration_s=0.01)  # 100 samples: within the reader depth
    tool = Listener(tools=(tp.CLOCK, tp.PLANT_TRUTH))
    try:
        params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', run_id='test-run')
        pfile = write_params(graph.log_dir / 'params.yaml', params)
        graph.start_node('plant', params_files=[pfile])
        graph.start_node('nn', params_files=[pfile])
        # The plant's writers exist before its handshake, which the controller completes.
        end = time.monotonic() + 60
        while any(sub.get_publisher_count() < 1 for sub in tool.subs.values()):
            assert time.monotonic() < end, 'the plant never published /clock or plant_truth'
            time.sleep(0.05)
        time.sleep(0.5)  # and the plant's writers match the tool's readers
        graph.start_node('controller', params_files=[pfile])
        res = graph.wait(timeout_s=120)
        assert all(p.returncode == 0 for p in res.processes.values()), res.processes
        want = [step_to_sec_nanosec(k, sc.ts_s) for k in range(sc.n_steps)]
        end = time.monotonic() + 30
        while any(len(v) < sc.n_steps for v in tool.stamps.values()) and \
                time.monotonic() < end:
            time.sleep(0.05)
        assert tool.stamps[tp.CLOCK.name] == want
        assert tool.stamps[tp.PLANT_TRUTH.name] == want
    finally:
        tool.close()


# --------------------------------------------------------------------------------------------
# Missing and dying peers: the loop never runs on with stale control
# --------------------------------------------------------------------------------------------

def test_missing_controller_is_a_timeout_naming_the_topic(graph, tmp_path):
    sc = StepScenario(nn='paper-sim', duration_s=0.01)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', startup_timeout_s=STARTUP_S)
    pfile = write_params(graph.log_dir / 'params.yaml', params)
    graph.start_node('nn', params_files=[pfile])
    plant = start_gated(graph, ['plant'], pfile)  # its imports alongside the NN's
    wait_for_log(graph, 'nn', 'waiting for the plant')  # only the controller is missing
    open_gates(plant)
    res = graph.wait(timeout_s=120, until=['plant'])
    plant = res.processes['plant']
    assert plant.returncode == 1 and not plant.stopped
    assert ('plant: error: timeout: no message on /hdd/u_linear answering the start '
            f'handshake within {STARTUP_S:g} s (wall)') in plant.stderr
    assert not (tmp_path / 't.npz').exists()


@pytest.mark.parametrize('victim, topic', [('controller', '/hdd/u_linear'),
                                           ('nn', '/hdd/u_nn')])
def test_peer_dying_mid_run_stops_the_plant(graph, tmp_path, victim, topic):
    sc = StepScenario(nn='paper-sim', duration_s=1000.0)  # far longer than the test
    _start(graph, sc, tmp_path / 't.npz', timeout_s=2.0)
    wait_for_log(graph, 'plant', 'step 0')
    time.sleep(0.5)
    os.killpg(graph.pid(victim), signal.SIGKILL)
    res = graph.wait(timeout_s=120, until=['plant'])  # let the plant time out
    plant = res.processes['plant']
    assert plant.returncode == 1 and not plant.stopped, plant.stderr
    line = next(ln for ln in plant.stderr.splitlines() if 'error' in ln)
    assert line.startswith('plant: error: timeout: no message on '), line
    # The dead peer's topic is named; on a loaded machine the live peer's answer to the same
    # step may be late too, and is then named beside it.
    named = line.removeprefix('plant: error: timeout: no message on ').split(' for step ')[0]
    assert topic in named.split(', '), line
    step = int(line.split('for step ')[1].split()[0])
    assert 0 < step < sc.n_steps
    assert res.processes[victim].returncode == -signal.SIGKILL
    # What the plant had is on disk, marked incomplete, and equals the in-process run so far.
    tr, summary = load_trace(tmp_path / 't.npz')
    assert summary['complete'] is False and summary['trace_samples'] == step == tr.y.size
    ref = simulate(dataclasses.replace(sc, duration_s=step * sc.ts_s))
    np.testing.assert_array_equal(tr.y, ref.y[:step])


# --------------------------------------------------------------------------------------------
# Messages of other publishers are ignored and counted, never applied
# --------------------------------------------------------------------------------------------

def test_stale_duplicated_and_awaited_messages_of_a_stranger_are_ignored(graph, tmp_path):
    # No long run for the injector's discovery: the plant comes first (it repeats its hello
    # until its peers answer), the injector matches it, then the peers start; the plant is
    # held (SIGSTOP, its inputs wait) from step 0 until the injector has found the peers too.
    sc = StepScenario(nn='paper-sim', duration_s=0.5)  # 5000 samples
    pfile = write_params(graph.log_dir / 'params.yaml', scenario_parameters(
        sc, trace_path=tmp_path / 't.npz', run_id='test-run', timeout_s=60.0,
        startup_timeout_s=120.0))
    graph.start_node('plant', params_files=[pfile])
    graph.start('injector', peer_command('inject', '--nn', '--min-k', '100'))
    peers = start_gated(graph, ('controller', 'nn'), pfile)  # their imports meanwhile
    wait_for_log(graph, 'injector', 'inject: matched the plant')
    open_gates(peers)
    wait_for_log(graph, 'plant', 'step 0')
    os.killpg(graph.pid('plant'), signal.SIGSTOP)
    try:
        wait_for_log(graph, 'injector', 'inject: ready')
    finally:
        os.killpg(graph.pid('plant'), signal.SIGCONT)
    res = graph.wait(timeout_s=300)
    assert res.ok, res.describe()
    injected = json.loads(res.processes['injector'].stdout.strip().splitlines()[-1])
    assert injected['/hdd/u_linear'] == 4 and injected['/hdd/u_nn'] == 1
    tr, summary = load_trace(tmp_path / 't.npz')
    # Copies, an awaited stamp, a far stamp and a truncated message: none from the pinned
    # controller, so all are foreign (not even decoded).
    assert summary['foreign']['/hdd/u_linear'] == 4
    assert summary['foreign']['/hdd/u_nn'] == 1
    assert summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0}
    for peer in ('controller', 'nn'):
        assert 'foreign 1 (' in res.processes[peer].stderr, res.processes[peer].stderr
    _assert_same_trace(tr, simulate(sc))


def test_a_rogue_publisher_with_the_awaited_stamps_is_never_applied(graph, tmp_path):
    # The rogue matches the plant before the peers even start (the plant repeats its hello
    # until they answer): it answers from the first sample on, and a short run suffices.
    sc = StepScenario(nn='paper-sim', duration_s=0.3)  # 3000 samples
    pfile = write_params(graph.log_dir / 'params.yaml', scenario_parameters(
        sc, trace_path=tmp_path / 't.npz', run_id='test-run', startup_timeout_s=120.0))
    graph.start_node('plant', params_files=[pfile])
    graph.start('rogue', peer_command('rogue', '--value', '5.0'))
    peers = start_gated(graph, ('controller', 'nn'), pfile)  # their imports meanwhile
    wait_for_log(graph, 'rogue', 'rogue: matched the plant')
    open_gates(peers)
    res = graph.wait(timeout_s=300)
    assert res.ok, res.describe()
    sent = json.loads(res.processes['rogue'].stdout.strip().splitlines()[-1])['sent']
    tr, summary = load_trace(tmp_path / 't.npz')
    # What the rogue sent after the plant's last take is never counted; the rest is.
    assert sent > 0 and sent / 2 <= summary['foreign']['/hdd/u_linear'] <= sent
    _assert_same_trace(tr, simulate(sc))


# --------------------------------------------------------------------------------------------
# Two graphs on one domain
# --------------------------------------------------------------------------------------------

def _second_graph_params(graph, sc: StepScenario, trace: Path) -> Path:
    params = scenario_parameters(sc, trace_path=trace, startup_timeout_s=STARTUP_S,
                                 run_id='second-run')
    return write_params(graph.log_dir / 'params2.yaml', params)


def test_a_second_graph_joining_mid_run_leaves_the_first_intact(graph, tmp_path):
    # No long first run to outlast the second graph's start: the second plant imports its
    # modules in advance; the first loop is held (its controller stopped, the plant waits for
    # u_linear) from the moment the second plant starts until it has gone.
    sc = StepScenario(nn='paper-sim', duration_s=0.5)  # 5000 samples: checks at 1000, 2000..
    _start(graph, sc, tmp_path / 't.npz', run_id='first-run', timeout_s=60.0)
    pfile = _second_graph_params(graph, StepScenario(nn='paper-sim', duration_s=0.2),
                                 tmp_path / 't2.npz')
    gate = graph.log_dir / 'plant2.go'
    plant2 = graph.start('plant2', gated_command(
        node_command(*NODES['plant'], params_files=[pfile]), gate))
    wait_for_file(gate.with_suffix('.imported'), plant2)
    wait_for_log(graph, 'plant', 'step 0')
    os.killpg(graph.pid('controller'), signal.SIGSTOP)
    try:
        gate.touch()
        for name in ('controller', 'nn'):
            graph.start(f'{name}2', node_command(*NODES[name], params_files=[pfile]))
        plant2.wait(timeout=120)
    finally:
        os.killpg(graph.pid('controller'), signal.SIGCONT)
    res = graph.wait(timeout_s=300, until=['plant', 'plant2'])
    assert res.processes['plant'].returncode == 0, res.describe()
    tr, summary = load_trace(tmp_path / 't.npz')
    _assert_same_trace(tr, simulate(sc))
    assert summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0}
    assert summary['other_runs'] == ['second-run']
    second = res.processes['plant2']
    assert second.returncode == 1, second.stderr
    assert 'plant: error: collision: another plant runs first-run' in second.stderr


def test_two_graphs_started_together_never_run_wrong(graph, tmp_path):
    """Two orchestrated graphs (run ids, no namespaces) started together in one namespace:
    each plant either refuses naming the other run, or, if both got through their handshakes
    before seeing each other, runs on its own pinned peers: never a wrong run (pairing rules:
    tests/graph/test_pairing.py)."""
    sc = StepScenario(nn='off', duration_s=0.2)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', run_id='run-a',
                                 startup_timeout_s=STARTUP_S)
    pa = write_params(graph.log_dir / 'a.yaml', params)
    pb = _second_graph_params(graph, sc, tmp_path / 't2.npz')
    for name in ('controller', 'plant'):
        graph.start(f'{name}_a', node_command(*NODES[name], params_files=[pa]))
        graph.start(f'{name}_b', node_command(*NODES[name], params_files=[pb]))
    res = graph.wait(timeout_s=120, until=['plant_a', 'plant_b'])
    a, b = res.processes['plant_a'], res.processes['plant_b']
    for p, other, trace in ((a, 'second-run', 't.npz'), (b, 'run-a', 't2.npz')):
        if p.returncode == 1:
            assert f'plant: error: collision: another plant runs {other}' in p.stderr
        else:
            assert p.returncode == 0, p.stderr
            _assert_same_trace(load_trace(tmp_path / trace)[0], simulate(sc))


# --------------------------------------------------------------------------------------------
# The recorder acknowledgement (with a stand-in recorder)
# --------------------------------------------------------------------------------------------

def test_plant_waits_for_recorder_acks(graph, tmp_path):
    sc = StepScenario(nn='paper-sim', duration_s=0.05)
    graph.start('acker', peer_command('ack'))
    _start(graph, sc, tmp_path / 't.npz', wait_for_recorder=True)
    res = graph.wait(timeout_s=240)
    assert res.ok, res.describe()
    assert json.loads(res.processes['acker'].stdout.strip().splitlines()[-1]) == {
        'acked': sc.n_steps}
    tr, summary = load_trace(tmp_path / 't.npz')
    assert summary['ignored']['/hdd/recorder_ack'] == 0
    _assert_same_trace(tr, simulate(sc))


def test_stalled_recorder_stops_the_loop(graph, tmp_path):
    sc = StepScenario(nn='off', duration_s=0.05)
    graph.start('acker', peer_command('ack', '--stop-after', '123'))
    _start(graph, sc, tmp_path / 't.npz', wait_for_recorder=True, timeout_s=2.0)
    res = graph.wait(timeout_s=240, until=['plant'])
    plant = res.processes['plant']
    assert plant.returncode == 1 and not plant.stopped
    # Step 124 had ack(123); step 125 waits for ack(124), which never comes.
    assert ('plant: error: timeout: no message on /hdd/recorder_ack for step 125 within 2 s'
            in plant.stderr)


def test_recorder_is_a_required_peer_of_the_handshake(graph, tmp_path):
    sc = StepScenario(nn='off', duration_s=0.01)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', wait_for_recorder=True,
                                 startup_timeout_s=STARTUP_S)
    pfile = write_params(graph.log_dir / 'params.yaml', params)
    graph.start_node('controller', params_files=[pfile])
    plant = start_gated(graph, ['plant'], pfile)  # its imports alongside the controller's
    wait_for_log(graph, 'controller', 'waiting for the plant')
    open_gates(plant)
    res = graph.wait(timeout_s=120, until=['plant'])
    assert res.processes['plant'].returncode == 1
    assert ('plant: error: timeout: no message on /hdd/recorder_ack answering the start '
            'handshake' in res.processes['plant'].stderr)


# --------------------------------------------------------------------------------------------
# scripts/run_graph.py
# --------------------------------------------------------------------------------------------

def test_run_graph_writes_the_same_outputs_as_simulate(clean_env, tmp_path):
    flags = ['--nn', 'paper-sim', '--amplitude', '0.5', '--duration', '0.03']
    g = subprocess.run(script_command('run_graph.py', *flags, '--json', str(tmp_path / 'g.json'),
                                      '--trace', str(tmp_path / 'g.csv'), '--plot',
                                      str(tmp_path / 'g.png')),
                       env=clean_env, capture_output=True, text=True, timeout=300)
    assert g.returncode == 0, g.stderr
    s = subprocess.run(script_command('simulate.py', *flags, '--json', str(tmp_path / 's.json'),
                                      '--trace', str(tmp_path / 's.csv')),
                       env=clean_env, capture_output=True, text=True, timeout=300)
    assert s.returncode == 0, s.stderr
    assert (tmp_path / 'g.csv').read_text() == (tmp_path / 's.csv').read_text()
    _assert_same_trace(read_trace_csv(tmp_path / 'g.csv'), read_trace_csv(tmp_path / 's.csv'))
    gj = json.loads((tmp_path / 'g.json').read_text())
    sj = json.loads((tmp_path / 's.json').read_text())
    graph_info = gj.pop('graph')
    assert gj == sj
    assert graph_info['samples'] == 300 and sum(graph_info['ignored'].values()) == 0
    assert (tmp_path / 'g.png').stat().st_size > 0
    assert s.stdout.strip() in g.stdout


def test_run_graph_refuses_an_nn_tuned_for_another_sample_period(clean_env, tmp_path):
    # table2-node5 is tuned for Ts = 1/33000 s: refused before any node starts, as
    # simulate.py refuses it (a bad value: exit 2); a node that fails is test_extending's.
    r = subprocess.run(script_command('run_graph.py', '--nn', 'table2-node5', '--duration',
                                      '0.01', '--json', str(tmp_path / 'g.json')),
                       env=clean_env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip() == ('run_graph.py: error: --nn table2-node5 is tuned for --ts '
                                '3.0303030303030302e-05, not 0.0001')
    assert not (tmp_path / 'g.json').exists()


def test_run_graph_usage_errors_exit_2(clean_env):
    r = subprocess.run(script_command('run_graph.py', '--ts', '-1'), env=clean_env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_run_graph_domain_id_is_reserved_like_the_default(clean_env, ros_domain):
    # ros_domain holds the coordinator port of its id: a second run must not share it.
    r = subprocess.run(script_command('run_graph.py', '--duration', '0.01', '--domain-id',
                                      str(ros_domain)), env=clean_env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 1
    assert r.stderr.strip() == (f'run_graph.py: error: --domain-id {ros_domain} is reserved '
                                'by another run on this machine')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_run_graph_stops_every_process_on_a_signal(clean_env, tmp_path, sig):
    logs = tmp_path / 'logs'
    p = subprocess.Popen(script_command('run_graph.py', '--nn', 'paper-sim', '--duration',
                                        '1000', '--log-dir', str(logs)),
                         env=clean_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        end = time.monotonic() + 180
        while True:  # until the loop runs: the signal must land mid-run, not in the handshake
            err = logs / 'plant.err'
            if err.exists() and 'step 0' in err.read_text(errors='replace'):
                break
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < end, 'the plant did not reach step 0 within 180 s'
            time.sleep(0.05)
        params = (logs / 'params.yaml').read_text()
        assert 'use_nn: true' in params
        domain = int(next(ln for ln in (logs / 'domain_id').read_text().splitlines()))
        assert len(_graph_processes(domain)) == 3
        p.send_signal(sig)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 130, err
        assert 'interrupted' in err
        assert 'plant: interrupted at step ' in (logs / 'plant.err').read_text()  # mid-run
        assert _graph_processes(domain) == []
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_nodes_of_a_killed_orchestrator_stop(clean_env, tmp_path):
    logs = tmp_path / 'logs'
    p = subprocess.Popen(script_command('run_graph.py', '--nn', 'paper-sim', '--duration',
                                        '1000', '--log-dir', str(logs)),
                         env=clean_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        end = time.monotonic() + 180
        while True:
            err = logs / 'plant.err'
            if err.exists() and 'step 0' in err.read_text(errors='replace'):
                break
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < end, 'the plant did not reach step 0 within 180 s'
            time.sleep(0.05)
        domain = int((logs / 'domain_id').read_text().split()[0])
        assert len(_graph_processes(domain)) == 3
        p.kill()  # SIGKILL: no handler of the orchestrator runs
        p.communicate(timeout=60)
        end = time.monotonic() + 60
        while _graph_processes(domain) and time.monotonic() < end:
            time.sleep(0.1)
        assert _graph_processes(domain) == []
        plant = (logs / 'plant.err').read_text()
        assert 'plant: interrupted at step ' in plant, plant
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        for pid in _graph_processes(domain) if 'domain' in locals() else []:
            os.kill(pid, signal.SIGKILL)


def test_run_scenario_raises_with_every_exit_code(ros_domain):
    sc = StepScenario(nn='table2-node5', duration_s=0.01)
    with pytest.raises(GraphError) as info:
        run_scenario(sc, domain_id=ros_domain)
    res = info.value.result
    assert res.processes['nn'].returncode == 2
    assert not res.ok


# --------------------------------------------------------------------------------------------
# NodeGraph itself
# --------------------------------------------------------------------------------------------

def _py(code: str) -> list[str]:
    return [sys.executable, '-c', code]


def test_node_graph_first_failure_stops_the_rest_and_escalates(ros_domain, tmp_path):
    # The failing process waits until the others are up (the stubborn one ignoring SIGINT):
    # on a loaded machine a stop could otherwise reach them while Python still starts.
    ready = tmp_path / 'ready'
    stubborn = ('import pathlib, signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                f'pathlib.Path({str(ready / "stubborn")!r}).touch(); time.sleep(300)')
    sleeper = (f'import pathlib, time; pathlib.Path({str(ready / "sleeper")!r}).touch(); '
               'time.sleep(300)')
    failing = ('import os, pathlib, sys, time\n'
               f'while len(list(pathlib.Path({str(ready)!r}).iterdir())) < 2: time.sleep(0.01)\n'
               'print(os.environ["ROS_DOMAIN_ID"], os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"], '
               '"ROS_LOCALHOST_ONLY" in os.environ); sys.exit(3)')
    ready.mkdir()
    with NodeGraph(domain_id=ros_domain, log_dir=tmp_path, stop_timeout_s=0.5) as g:
        g.start('stubborn', _py(stubborn))
        g.start('sleeper', _py(sleeper))
        g.start('failing', _py(failing))
        res = g.wait(timeout_s=120)
    assert not res.ok and not res.timed_out
    assert res.processes['failing'].returncode == 3 and not res.processes['failing'].stopped
    assert res.processes['failing'].stdout.split() == [str(ros_domain), 'LOCALHOST', 'False']
    assert res.processes['sleeper'].stopped and res.processes['sleeper'].returncode != 0
    assert res.processes['stubborn'].returncode == -signal.SIGTERM  # SIGINT was ignored
    # The first to fail first, then those stopped, in the order they ended.
    assert [p.name for p in res.failures()] == ['failing', 'sleeper', 'stubborn']


def test_node_graph_helpers_are_stopped_without_failing(ros_domain, tmp_path):
    with NodeGraph(domain_id=ros_domain, log_dir=tmp_path) as g:
        g.start('helper', _py('import time; time.sleep(300)'), helper=True)
        g.start('node', _py('pass'))
        res = g.wait(timeout_s=120)
    assert res.ok
    assert res.processes['helper'].stopped and res.processes['node'].returncode == 0


def test_node_graph_wall_timeout_stops_everything(ros_domain, tmp_path):
    with NodeGraph(domain_id=ros_domain, log_dir=tmp_path) as g:
        g.start('sleeper', _py('import time; time.sleep(300)'))
        res = g.wait(timeout_s=0.5)
    assert res.timed_out and not res.ok and res.processes['sleeper'].stopped
