"""Every entry point against bad input: one line naming the value, exit 2, no bag touched.

A table: a new case is a line. ``@TMP@`` is the test's temporary folder, ``@FILE@`` an
existing plain file in it, ``@BAG@`` a finished bag that no case may change.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import REPO

from hdd_bag import bag as hbag
from hdd_bringup.graph import ros_environment
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.scenario import StepScenario
from hdd_common.stamps import NS_PER_S, step_to_ns
from hdd_common.trace import write_trace_csv
from hdd_nn.rbf import resolve_config
from hdd_studies.section5.loop import simulate

pytestmark = pytest.mark.graph  # every test here starts processes

SCRIPTS = REPO / 'scripts'


def _script(name: str) -> list[str]:
    return [sys.executable, str(SCRIPTS / name)]


def _node(module: str) -> list[str]:
    return [sys.executable, '-m', module, '--ros-args']


# (argv, exit code, text the one line contains)
CASES = [
    (_script('simulate.py') + ['--duration', '1e12'], 2,
     'simulate.py: error: duration_s=1000000000000.0 gives 1e+16 samples'),
    (_script('simulate.py') + ['--duration', '3000'], 2,
     'an in-process run holds every sample in memory and is limited to 20,000,000'),
    (_script('simulate.py') + ['--ts', '1e-10'], 2, 'ts_s must lie in [1e-06, inf) s'),
    (_script('simulate.py') + ['--ts', 'nan'], 2, '--ts'),
    (_script('simulate.py') + ['--amplitude', '0'], 2, 'amplitude_um must be finite and '
                                                       'non-zero, got 0.0'),
    (_script('simulate.py') + ['--nn', 'nine'], 2, "invalid choice: 'nine'"),
    (_script('simulate.py') + ['--trace', '@TMP@'], 2, "--trace '@TMP@': is a directory"),
    (_script('simulate.py') + ['--json', '@TMP@'], 2, "--json '@TMP@': is a directory"),
    (_script('simulate.py') + ['--trace', '@TMP@/t.npz'], 2, 'must end in .csv'),
    (_script('simulate.py') + ['--plot', '@TMP@/p.txt'], 2, 'must end in .png, .pdf, .svg'),
    (_script('simulate.py') + ['--plot', '@TMP@/data.png'], 2,
     "--plot '@TMP@/data.png': exists and is not a png image; refusing to overwrite it"),
    (_script('simulate.py') + ['--json', '/nonexistent/m.json'], 2,
     "--json: directory '/nonexistent' does not exist"),
    (_script('run_graph.py') + ['--duration', '1e12'], 2, 'a run is limited to 100,000,000'),
    (_script('simulate.py') + ['--duration', '1.5e-4', '--step-time', '0'], 2,
     'leaves 1 sample(s) from the step on; the step metrics need at least 2'),
    (_script('run_graph.py') + ['--duration', '1e-4', '--step-time', '0'], 2,
     'leaves 1 sample(s) from the step on'),
    (_script('run_graph.py') + ['--log-dir', '@FILE@'], 2,
     "--log-dir '@FILE@': is a file, not a directory"),
    (_script('simulate.py') + ['--amplitude', '1e300'], 2,
     "--amplitude must lie in [-10000, 10000], got '1e300'"),
    (_script('simulate.py') + ['--nn', 'table2-node5'], 2,
     '--nn table2-node5 is tuned for --ts 3.0303030303030302e-05, not 0.0001'),
    (_script('run_graph.py') + ['--nn', 'table2-node5'], 2,
     '--nn table2-node5 is tuned for --ts 3.0303030303030302e-05, not 0.0001'),
    (_script('run_graph.py') + ['--namespace', 'drive1'], 2,
     "--namespace: namespace 'drive1': must be absolute"),
    (_script('run_graph.py') + ['--run-token', 'a b'], 2, "got 'a b'"),
    (_script('simulate.py') + ['--controller', 'lqr'], 2,
     "argument --controller: invalid choice: 'lqr'"),
    (_script('simulate.py') + ['--engine', 'fast'], 2,
     "argument --engine: invalid choice: 'fast'"),
    (_script('run_graph.py') + ['--timeout', '0'], 2, '--timeout must be positive'),
    (_script('run_graph.py') + ['--domain-id', '400'], 2, '--domain-id must lie in [0, 232]'),
    (_script('run_graph.py') + ['--bag', '@BAG@'], 2, 'exists already; refusing to overwrite'),
    (_script('run_graph.py') + ['--spinstand', '--frequency', '1e6'], 2, 'frequency_hz'),
    (_script('run_graph.py') + ['--trace', '@TMP@'], 2, 'is a directory'),
    (_script('run_graph.py') + ['--compose', '--hosts', 'netns'], 2,
     '--compose: one process on one host, not with --hosts netns'),
    ([sys.executable, '-m', 'hdd_bringup.compose', '--node', 'recorder'], 2,
     "hdd_bringup.compose: error: --node 'recorder': must be one of plant, controller, nn"),
    (_script('reproduce.py') + ['--out', '@FILE@'], 2, "--out '@FILE@': is a file"),
    (_script('reproduce.py') + ['--bags', '@BAG@'], 2, 'exists already'),
    (_script('spinstand.py') + ['--out', '@FILE@/x'], 2, 'is a file, not a directory'),
    (_script('spinstand.py') + ['--json', '@TMP@'], 2, 'is a directory'),
    (_script('spinstand.py') + ['--loops', 'tenth'], 2, 'unknown loop(s) tenth'),
    (_script('baselines.py') + ['--loop', 'tenth'], 2, "--loop: invalid choice: 'tenth'"),
    (_script('baselines.py') + ['--loop', 'section5', '--json', '@TMP@'], 2,
     "--json '@TMP@': is a directory"),
    (_script('montecarlo.py') + ['--tolerance', 'gain=150'], 2,
     "gain_pct must be a percentage in [0, 100), got 150.0"),
    (_script('montecarlo.py') + ['--compensators', 'linear,table2-node5'], 2,
     "table2-node5: its ts_s 3.0303e-05 s is not the section5 loop's 0.0001 s"),
    (_script('tune_gamma.py') + ['--central', 'abc'], 2, "not a comma-separated list: 'abc'"),
    (_script('bench.py') + ['--soak', '5'], 2, '--soak must lie in [1000, 100000000]'),
    (_script('bench.py') + ['--json', '/nonexistent/b.json'], 2,
     "--json: directory '/nonexistent' does not exist"),
    (_node('hdd_plant.plant_node') + ['-p', 'ts_s:=1e-10'], 2,
     'plant: invalid parameter ts_s=1e-10'),
    (_node('hdd_plant.plant_node') + ['-p', 'duration_s:=1e12'], 2,
     'plant: invalid parameter duration_s=1000000000000.0'),
    (_node('hdd_plant.plant_node') + ['-p', 'trace_path:=@TMP@/x.txt'], 2,
     "must end in '.npz' or '.csv'"),
    (_node('hdd_plant.plant_node') + ['--params-file', '@TMP@/missing.yaml'], 2,
     "plant: invalid parameter file '@TMP@/missing.yaml': No such file or directory"),
    (_node('hdd_plant.plant_node') + ['--params-file', '@TMP@/typo.yaml'], 2,
     "section 'plnt' reaches no node"),
    (_node('hdd_controller.controller_node') + ['-p', 'kind:=lqr'], 2,
     "controller: invalid parameter kind='lqr'"),
    (_node('hdd_controller.controller_node') + ['--params-file', '@TMP@/typo.yaml'], 2,
     "section 'plnt' reaches no node"),
    (_node('hdd_nn.nn_node') + ['-p', 'sigma:=2.0'], 2, 'nn: invalid parameter sigma=2.0'),
    (_node('hdd_nn.nn_node') + ['-p', "width_reading:='inverse'"], 2,
     "nn: invalid parameter width_reading='inverse'"),
    (_node('hdd_nn.nn_node') + ['--params-file', '@FILE@'], 2, 'not valid YAML'),
    (_script('analyze.py') + ['@BAG@'], 2, "'@BAG@/metadata.yaml': not rosbag2 metadata"),
    (_script('analyze.py') + ['@BAG@', '--reader', 'mcap'], 2,
     "'@BAG@/metadata.yaml': not rosbag2 metadata"),
    (_script('analyze.py') + ['@TMP@/none'], 2, "'@TMP@/none': no such bag directory"),
    (_script('replay.py') + ['@BAG@'], 2, "'@BAG@/metadata.yaml': not rosbag2 metadata"),
    (_script('replay.py') + ['@FILE@'], 2, "'@FILE@': not a rosbag2 bag directory (a file)"),
    (_script('bag.py') + ['info', '@BAG@'], 2, "'@BAG@/metadata.yaml': not rosbag2 metadata"),
    (_script('bag.py') + ['info', '@TMP@'], 2, "'@TMP@': not a rosbag2 bag directory"),
    (_script('bag.py') + ['info', '@BAG@', '--json', '@TMP@'], 2,
     "--json '@TMP@': is a directory"),
    (_script('bag.py') + ['recover', '@BAG@', '--out', '@BAG@'], 2,
     "--out: bag path '@BAG@' exists already"),
    (_script('bag.py') + ['recover', '@BAG@', '--out', '@TMP@/rec'], 2,
     "'@BAG@/bag.mcap': no whole chunk with a message; nothing to recover"),
    (_script('bag.py') + ['recover', '@TMP@/none', '--out', '@TMP@/rec'], 2,
     "'@TMP@/none': no such bag directory"),
    (_script('bag.py') + ['recover', '@BAG@'], 2, 'the following arguments are required: --out'),
    (_script('bag.py') + ['play', '@BAG@'], 2, "invalid choice: 'play'"),
    (_node('hdd_bag.recorder_node') + ['-p', "bag_path:=''"], 2,
     "recorder: invalid parameter bag_path=''"),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:='], 2,
     "recorder: invalid parameter bag_path='': an empty value"),
    (_node('hdd_bag.recorder_node') + ['--params-file', '@TMP@/missing.yaml'], 2,
     "recorder: invalid parameter file '@TMP@/missing.yaml': No such file or directory"),
    (_node('hdd_bag.recorder_node') + ['--params-file', '@TMP@/typo.yaml'], 2,
     "section 'plnt' reaches no node"),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@BAG@'], 2,
     'exists already; refusing to overwrite it'),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p', 'compression:=lz4'],
     2, "recorder: invalid parameter compression='lz4'"),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p',
                                       'chunk_duration_s:=0.0'], 2,
     'recorder: invalid parameter chunk_duration_s=0.0'),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p',
                                       'max_bag_size_bytes:=-1'], 2,
     'recorder: invalid parameter max_bag_size_bytes=-1: must be 0 (no split) or at least'),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p',
                                       'max_bag_size_bytes:=100'], 2,
     'recorder: invalid parameter max_bag_size_bytes=100'),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p',
                                       'max_bag_duration_s:=-0.5'], 2,
     'recorder: invalid parameter max_bag_duration_s=-0.5: must be 0 (no split)'),
    (_node('hdd_bag.recorder_node') + ['-p', 'bag_path:=@TMP@/new', '-p',
                                       'max_bag_duration_s:=.inf'], 2,
     'recorder: invalid parameter max_bag_duration_s=inf'),
    # recorded runs that hold nothing to fit or analyse (the inputs fixture makes them)
    (_script('certify.py') + ['--loop', 'section5', '--nn', 'paper-sim', '--trace',
                              '@TMP@/header.csv'], 2,
     "--trace '@TMP@/header.csv': the run has no samples"),
    (_script('certify.py') + ['--loop', 'section5', '--nn', 'paper-sim', '--trace',
                              '@TMP@/nan.csv'], 2,
     "--trace '@TMP@/nan.csv': y is not finite in 1 of 50 samples (first at sample 7: nan)"),
    (_script('certify.py') + ['--loop', 'section5', '--nn', 'paper-sim', '--bag',
                              '@TMP@/empty_run'], 2,
     "--bag '@TMP@/empty_run': the run has no samples"),
    (_script('analyze.py') + ['@TMP@/empty_run'], 1,
     "@TMP@/empty_run: the bag holds no sample of its run (status 'interrupted', 0 "
     'measurements); not analysed'),
    (_script('analyze.py') + ['@TMP@/empty_run', '--reader', 'mcap'], 1,
     "@TMP@/empty_run: the bag holds no sample of its run"),
]


def _tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.rglob('*')):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope='module')
def inputs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('bad')
    (tmp / 'plain.txt').write_text('not a figure, not a parameter file: [\n')
    (tmp / 'data.png').write_text('x,y\n1,2\n')
    (tmp / 'typo.yaml').write_text('plnt:\n  ros__parameters:\n    duration_s: 0.01\n')
    _recorded_inputs(tmp)
    bag = tmp / 'bag'  # a bag directory no case may touch (any content will do)
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (bag / 'bag.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(64))
    return tmp, tmp / 'plain.txt', bag


SHORT = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.005)  # 50 samples


def _recorded_inputs(tmp: Path) -> None:
    """``header.csv`` (a trace CSV without rows), ``nan.csv`` (a run with y NaN at sample 7),
    ``empty_run`` (a finalised bag of a run that stopped before its first sample)."""
    tr = simulate(SHORT)
    write_trace_csv(tr.head(0), tmp / 'header.csv')
    tr.y[7] = float('nan')
    write_trace_csv(tr, tmp / 'nan.csv')
    msgs, desc = hbag.describe_run(SHORT, resolve_config(SHORT.nn), run_id='empty')
    with hbag.RunBagWriter(tmp / 'empty_run', desc) as w:
        for name, data in msgs:
            w.write_raw(name, data)
        w.close('interrupted')


def _interrupted_bag(path: Path) -> tuple:
    """A bag of a run stopped mid-sample: every message of samples 0..48, only the
    measurement and /clock of sample 49 (status ``interrupted``, 49 samples)."""
    tr = simulate(SHORT)
    cut = SHORT.n_steps - 1
    msgs, desc = hbag.describe_run(SHORT, resolve_config(SHORT.nn), run_id='cut')
    with hbag.RunBagWriter(path, desc) as w:
        for name, data in msgs:
            w.write_raw(name, data)
        for k in range(SHORT.n_steps):
            s = divmod(step_to_ns(k, SHORT.ts_s), NS_PER_S)
            w.write_raw(tp.MEASUREMENT.name, wire.MEASUREMENT.encode(*s, tr.y[k], tr.d[k]))
            w.write_raw(tp.CLOCK.name, wire.CLOCK.encode(*s))
            if k == cut:
                break
            w.write_raw(tp.U_LINEAR.name, wire.CONTROL.encode(*s, tr.u_linear[k]))
            w.write_raw(tp.U_NN.name, wire.CONTROL.encode(*s, tr.u_nn[k]))
            w.write_raw(tp.NN_STATE.name, wire.NN_STATE.encode(
                *s, tr.f_hat[k], [float(x) for x in tr.weights[k]]))
            w.write_raw(tp.PLANT_TRUTH.name, wire.PLANT_TRUTH.encode(
                *s, tr.pivot[k], tr.pivot_velocity[k], tr.f_true[k]))
        w.close('interrupted')
    return tr, cut


def test_an_interrupted_bag_is_fitted_and_analysed_on_its_complete_samples(tmp_path):
    """A run stopped mid-sample has the plant truth of every complete sample: certify fits
    it, and analyze counts the samples its status counts."""
    path = tmp_path / 'cut'
    _, cut = _interrupted_bag(path)
    rec = hbag.read_bag(path)
    assert rec.run['samples'] == cut and rec.trace.y.size == cut + 1
    r = subprocess.run(_script('certify.py') + ['--loop', 'section5', '--nn', 'paper-sim',
                                                '--bag', str(path), '--no-lmi'],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert 'Theorem 1 certified' in r.stdout
    j = tmp_path / 'm.json'
    r = subprocess.run(_script('analyze.py') + [str(path), '--json', str(j)],
                       capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    assert f', {cut} samples' in r.stdout
    assert json.loads(j.read_text())[0]['steps'] == rec.run['samples'] == cut


@pytest.mark.parametrize('argv, code, needle', CASES,
                         ids=[f'{Path(c[0][1 if c[0][1] != "-m" else 2]).name}-{i}'
                              for i, c in enumerate(CASES)])
def test_bad_input_gives_one_line_and_touches_no_bag(inputs, ros_domain, argv, code, needle):
    tmp, plain, bag = inputs

    def sub(s: str) -> str:
        return s.replace('@TMP@', str(tmp)).replace('@FILE@', str(plain)).replace(
            '@BAG@', str(bag))

    before = _tree_digest(bag)
    env = ros_environment(ros_domain)
    r = subprocess.run([sub(a) for a in argv], env=env, capture_output=True, text=True,
                       timeout=300, cwd=tmp, stdin=subprocess.DEVNULL)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code, r.stderr
    assert len(lines) == 1, r.stderr
    assert sub(needle) in lines[0]
    assert 'Traceback' not in r.stderr
    assert _tree_digest(bag) == before
    assert sorted(os.listdir(bag)) == ['bag.mcap', 'metadata.yaml']
