"""scripts/run_graph.py --bag: the recorded bag equals the run's trace and holds what the nodes
announced, for a Section 5 and a spin-stand run; existing paths refused."""

import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO

from hdd_bag import bag as hbag
from hdd_common.scenario import StepScenario
from hdd_common.trace import read_trace_csv
from hdd_nn.rbf import named_config
from hdd_plant.spinstand import SpinStandScenario
from hdd_studies import analysis
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.loops import stepwise_run

pytestmark = pytest.mark.graph  # every test here starts processes

ROOT = REPO
RUN_GRAPH = ROOT / 'scripts' / 'run_graph.py'


def test_run_graph_records_the_run(tmp_path):
    bag, csv, js = tmp_path / 'run', tmp_path / 'trace.csv', tmp_path / 'run.json'
    r = subprocess.run([sys.executable, str(RUN_GRAPH), '--amplitude', '0.5', '--nn',
                        'paper-sim', '--duration', '0.02', '--bag', str(bag), '--trace',
                        str(csv), '--json', str(js)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert f'bag: {bag}' in r.stdout
    wire = read_trace_csv(csv)
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.02)
    ref = simulate(sc)
    run_id = json.loads(js.read_text())['graph']['run_id']
    for reader in (hbag.read_bag, hbag.read_bag_mcap):
        rec = reader(bag)
        assert rec.run['status'] == 'complete' and rec.run['samples'] == 200
        assert hbag.check_run(rec) == []
        assert rec.run_id == run_id and rec.scenario == sc
        assert rec.nn_config == named_config('paper-sim')
        for f in ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat'):
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(wire, f), err_msg=f)
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)


def test_run_graph_records_a_spinstand_run(tmp_path):
    bag, csv = tmp_path / 'ss', tmp_path / 'trace.csv'
    r = subprocess.run([sys.executable, str(RUN_GRAPH), '--spinstand', '--demand', 'sine',
                        '--frequency', '500', '--duration', '0.01', '--nn', 'table2-node5',
                        '--seed', '3', '--bag', str(bag), '--trace', str(csv)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    sc = SpinStandScenario(demand='sine', frequency_hz=500.0, duration_s=0.01,
                           nn='table2-node5', seed=3)
    ref = stepwise_run('section6', sc)
    wire = read_trace_csv(csv)
    rec = hbag.read_bag(bag)
    assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
    assert rec.scenario == sc and rec.plant_model == 'spinstand'
    for f in ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat'):
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(wire, f), err_msg=f)
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)
    # analysed like the run_graph.py line says
    m = analysis.bag_metrics(rec)
    line = [ln for ln in r.stdout.splitlines() if 'error rejection' in ln][0]
    assert f"error rejection {m['error_rejection_db']:.2f} dB" in line


def test_run_graph_refuses_an_existing_bag_before_starting(tmp_path):
    bag = tmp_path / 'old'
    bag.mkdir()
    (bag / 'keep.txt').write_text('recorded before')
    r = subprocess.run([sys.executable, str(RUN_GRAPH), '--bag', str(bag)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bag) in lines[0], r.stderr
    assert (bag / 'keep.txt').read_text() == 'recorded before'
    assert sorted(p.name for p in bag.iterdir()) == ['keep.txt']
