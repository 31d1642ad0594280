"""The spin stand through the ROS graph: sample for sample what ``stepwise_run`` computes.

A Section 6 sine-excitation run (spin-stand plant with bias, friction and the seeded disk
disturbances, the Section 6 controller, a Table 2 NN set loaded from its parameter file) on
three real node processes equals :func:`hdd_studies.spinstand.loops.stepwise_run`; invalid
spin-stand parameters end the plant with one line and exit code 2. Every test runs on a private
ROS domain (``conftest.py``); no test asserts on timing.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml
from helpers import REPO, peer_command, script_command

from hdd_bringup.graph import NODES, node_command, ros_environment
from hdd_bringup.scenario_run import run_scenario, scenario_parameters
from hdd_common.params_yaml import write_params_file as write_params
from hdd_common.trace import read_trace_csv
from hdd_plant.spinstand import SPINSTAND_TS_S, SpinStandScenario
from hdd_studies.spinstand.loops import stepwise_run

LOOP_COLUMNS = ('y', 'u_linear', 'u_nn')
# Everything but t: the wire's t_k is k Ts rounded to the nanosecond (header stamps), the
# reference's is k * Ts.
EXACT_COLUMNS = ('step', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')
CONFIG = REPO / 'ros2_ws' / 'src'

# 990 samples at 33 kHz: nine periods of 300 Hz, every disturbance on, a fixed seed.
SINE = SpinStandScenario(demand='sine', amplitude_um=0.2, frequency_hz=300.0, duration_s=0.03,
                         nn='table2-nodes235', seed=7)


def _assert_same(tr, ref, columns=EXACT_COLUMNS) -> None:
    for c in LOOP_COLUMNS:
        diff = float(np.max(np.abs(getattr(tr, c) - getattr(ref, c))))
        assert diff <= 1e-12, (c, diff)
    for c in columns:  # the same core objects in the same order: bit for bit
        np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)


@pytest.mark.graph
def test_sine_run_through_the_graph_equals_the_stepwise_run(ros_domain):
    run = run_scenario(SINE, domain_id=ros_domain, record_weights=True)
    ref = stepwise_run('section6', SINE)
    assert run.trace.y.size == SINE.n_steps == 990
    _assert_same(run.trace, ref)
    for c in ('weights', 'pivot', 'pivot_velocity'):
        np.testing.assert_array_equal(getattr(run.trace, c), getattr(ref, c), err_msg=c)
    np.testing.assert_allclose(run.trace.t, ref.t, rtol=0, atol=1e-9)
    # Not a trivial run: the add-on acts, friction and the disturbances are in it.
    assert np.any(run.trace.u_nn != 0.0) and np.any(run.trace.f_true != 0.0)
    assert run.trace.weights.shape == (990, 3)
    assert run.summary['plant_model'] == 'spinstand' and run.summary['samples'] == 990
    assert run.summary['ignored'] == {'/hdd/u_linear': 0, '/hdd/u_nn': 0, '/hdd/nn_state': 0}
    procs = run.result.processes
    assert set(procs) == {'plant', 'controller', 'nn'}
    assert all(p.returncode == 0 and not p.stopped for p in procs.values())
    assert str(CONFIG / 'hdd_nn' / 'config' / 'spinstand_nodes235.yaml') in procs['nn'].argv
    assert "RBF add-on 'table2-nodes235', 3 nodes" in procs['nn'].stderr
    assert 'section6 controller' in procs['controller'].stderr


def test_spinstand_parameters_of_the_graph():
    params = scenario_parameters(SINE)
    assert params['controller']['kind'] == 'section6'
    assert params['controller']['ts_s'] == params['nn']['ts_s'] == SPINSTAND_TS_S
    plant = params['plant']
    assert plant['plant_model'] == 'spinstand' and plant['use_nn'] is True
    back = SpinStandScenario(nn=SINE.nn, **{k: plant[k] for k in (
        'demand', 'amplitude_um', 'frequency_hz', 'duration_s', 'step_time_s', 'disturbance',
        'pivot_scaling', 'rro', 'windage', 'noise', 'seed', 'ts_s')})
    assert back == SINE


def test_spinstand_parameter_files_are_the_section6_setup():
    plant = yaml.safe_load((CONFIG / 'hdd_plant' / 'config' / 'spinstand.yaml').read_text())
    plant = plant['plant']['ros__parameters']
    ctrl = yaml.safe_load((CONFIG / 'hdd_controller' / 'config' / 'section6.yaml').read_text())
    ctrl = ctrl['controller']['ros__parameters']
    assert plant['plant_model'] == 'spinstand' and plant['ts_s'] == SPINSTAND_TS_S
    assert ctrl == {'kind': 'section6', 'ts_s': SPINSTAND_TS_S, 'timeout_s': 10.0,
                    'startup_timeout_s': 60.0}
    fields = {k: v for k, v in plant.items() if k in SpinStandScenario.__dataclass_fields__}
    assert SpinStandScenario(**fields) == SpinStandScenario()  # the documented default run


# --------------------------------------------------------------------------------------------
# Invalid spin-stand parameters: exit 2, one line naming parameter and value
# --------------------------------------------------------------------------------------------

SS = {'plant_model': 'spinstand'}
BAD = [
    ({**SS, 'frequency_hz': 20000.0}, 'frequency_hz=20000.0: frequency_hz must lie in (0, '
                                      'Nyquist)'),
    ({**SS, 'demand': 'square'}, "demand='square'"),
    ({**SS, 'seed': -1}, 'seed=-1'),
    ({**SS, 'substeps': 1}, 'substeps=1'),
    ({**SS, 'pivot_scaling': 'newton'}, "pivot_scaling='newton'"),
    ({'plant_model': 'vcm'}, "plant_model='vcm': must be one of peng, spinstand"),
    ({'seed': 3}, 'seed=3: not a parameter of plant'),  # spin-stand only
]


@pytest.mark.graph
@pytest.mark.parametrize('params, needle', BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_spinstand_parameter_exits_2_with_one_line(ros_domain, params, needle):
    pkg, exe = NODES['plant']
    r = subprocess.run(node_command(pkg, exe, params=params), env=ros_environment(ros_domain),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith('plant: invalid parameter ') and needle in lines[0], lines[0]


# --------------------------------------------------------------------------------------------
# The recorder's /clock and plant_truth readers are part of the start handshake
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_plant_waits_for_the_recorder_to_match_clock_and_truth(graph, tmp_path):
    """A recorder that answers the hello but never reads /clock: the plant must not start
    (a missed first /clock sample would be lost for good)."""
    sc = SpinStandScenario(nn='off', duration_s=0.003)
    params = scenario_parameters(sc, trace_path=tmp_path / 't.npz', wait_for_recorder=True,
                                 startup_timeout_s=15.0)
    pfile = write_params(graph.log_dir / 'params.yaml', params)
    graph.start('acker', peer_command('ack', '--no-clock', '--ts', repr(sc.ts_s)))
    for name in params:
        graph.start_node(name, params_files=[pfile])
    res = graph.wait(timeout_s=120, until=['plant'])
    plant = res.processes['plant']
    assert plant.returncode == 1 and not plant.stopped, plant.stderr
    assert ('plant: error: timeout: no matched subscription on /clock within 15 s (wall) of '
            'the start handshake') in plant.stderr
    assert not (tmp_path / 't.npz').exists()


# --------------------------------------------------------------------------------------------
# scripts/run_graph.py --spinstand
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_run_graph_spinstand_writes_the_stepwise_run(clean_env, tmp_path):
    sc = SpinStandScenario(demand='sine', frequency_hz=500.0, duration_s=0.01, nn='table2-node5',
                           seed=3, windage=False)
    r = subprocess.run(script_command(
        'run_graph.py', '--spinstand', '--demand', 'sine', '--frequency', '500', '--duration',
        '0.01', '--nn', 'table2-node5', '--seed', '3', '--no-windage', '--json',
        str(tmp_path / 'g.json'), '--trace', str(tmp_path / 'g.csv'), '--plot',
        str(tmp_path / 'g.png')), env=clean_env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    _assert_same(read_trace_csv(tmp_path / 'g.csv'), stepwise_run('section6', sc))
    out = json.loads((tmp_path / 'g.json').read_text())
    assert SpinStandScenario(**out['scenario']) == sc
    assert out['graph']['samples'] == sc.n_steps == 330 and out['error_rejection_periods'] == 2
    assert (tmp_path / 'g.png').stat().st_size > 0
    assert 'spin stand: sine 0.2 um at 500 Hz' in r.stdout


@pytest.mark.parametrize('args, needle', [
    (['--spinstand', '--frequency', '20000'], 'frequency_hz must lie in (0, Nyquist)'),
    (['--spinstand', '--nn', 'paper-sim'], '--nn paper-sim is tuned for --ts 0.0001'),
    (['--demand', 'step'], '--demand: only with --spinstand'),
])
@pytest.mark.graph
def test_run_graph_spinstand_usage_errors_exit_2(clean_env, args, needle):
    r = subprocess.run(script_command('run_graph.py', *args), env=clean_env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert needle in r.stderr
