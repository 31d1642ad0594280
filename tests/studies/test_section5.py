"""The paper's Section 5 claims, reproduced by the in-process loop, and simulate.py's CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO

from hdd_common.scenario import StepScenario
from hdd_common.trace import read_trace_csv
from hdd_studies.section5.loop import simulate, trace_metrics

ROOT = REPO
AMPLITUDES = (0.1, 0.5, 1.0)


@pytest.fixture(scope='module')
def study():
    out = {}
    for a in AMPLITUDES:
        for case, (dist, nn) in {'nominal': ('none', 'off'), 'unc': ('full', 'off'),
                                 'nn': ('full', 'paper-sim')}.items():
            sc = StepScenario(amplitude_um=a, disturbance=dist, nn=nn)
            out[a, case] = trace_metrics(simulate(sc), sc)
    return out


@pytest.mark.parametrize('a', AMPLITUDES)
def test_nominal_pid_overshoot_and_settling(study, a):
    m = study[a, 'nominal']
    assert 0.55 <= m['overshoot'] <= 0.65, m
    assert 1.8e-3 <= m['settling_time_s'] <= 2.6e-3, m


@pytest.mark.parametrize('a', AMPLITUDES)
def test_uncompensated_settles_slowly(study, a):
    assert study[a, 'unc']['settling_time_s'] >= 3.0e-3, study[a, 'unc']


@pytest.mark.parametrize('a', AMPLITUDES)
def test_nn_recovers_nominal(study, a):
    m = study[a, 'nn']
    assert m['settling_time_s'] <= 2.3e-3, m
    assert m['overshoot'] <= study[a, 'nominal']['overshoot'], (m, study[a, 'nominal'])


def test_nominal_is_linear_in_amplitude(study):
    # With f_V = 0 the loop is linear: the relative metrics do not depend on the step height.
    o = [study[a, 'nominal']['overshoot'] for a in AMPLITUDES]
    np.testing.assert_allclose(o, o[0], rtol=1e-9)


def _run(*args):
    return subprocess.run([sys.executable, str(ROOT / 'scripts' / 'simulate.py'), *args],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.graph
def test_simulate_cli_writes_outputs(tmp_path):
    r = _run('--amplitude', '0.5', '--disturbance', 'full', '--nn', 'paper-sim',
             '--duration', '0.02', '--json', str(tmp_path / 'm.json'),
             '--trace', str(tmp_path / 't.csv'), '--plot', str(tmp_path / 'p.png'))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / 'm.json').read_text())
    for key in ('settling_time_s', 'overshoot', 'steady_state_error_um', 'steps'):
        assert key in m
    assert m['steps'] == 200
    tr = read_trace_csv(tmp_path / 't.csv')
    sc = StepScenario(amplitude_um=0.5, disturbance='full', nn='paper-sim', duration_s=0.02)
    ref = simulate(sc)
    np.testing.assert_array_equal(tr.y, ref.y)
    np.testing.assert_array_equal(tr.u_nn, ref.u_nn)
    np.testing.assert_array_equal(tr.f_hat, ref.f_hat)
    assert (tmp_path / 'p.png').stat().st_size > 1000


@pytest.mark.parametrize('args, needle', [
    (['--amplitude', 'abc'], '--amplitude'),
    (['--amplitude', 'nan'], '--amplitude'),
    (['--amplitude', '0'], 'amplitude_um'),
    (['--disturbance', 'wind'], 'wind'),
    (['--nn', 'big'], 'big'),
    (['--duration', '-1'], '--duration'),
    (['--json', '/nonexistent/dir/m.json'], '/nonexistent/dir'),
    (['--substeps', '0'], '--substeps'),
])
@pytest.mark.graph
def test_simulate_cli_rejects_bad_values(args, needle):
    r = _run(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
