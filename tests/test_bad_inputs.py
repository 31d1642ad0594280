"""Every entry point against bad input: one line naming the value, exit 2, no bag touched.

A table: a new case is a line. ``@TMP@`` is the test's temporary folder, ``@FILE@`` an
existing plain file in it, ``@BAG@`` a finished bag that no case may change.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from hdd_bringup.graph import ros_environment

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
    (_script('run_graph.py') + ['--timeout', '0'], 2, '--timeout must be positive'),
    (_script('run_graph.py') + ['--domain-id', '400'], 2, '--domain-id must lie in [0, 232]'),
    (_script('run_graph.py') + ['--bag', '@BAG@'], 2, 'exists already; refusing to overwrite'),
    (_script('run_graph.py') + ['--spinstand', '--frequency', '1e6'], 2, 'frequency_hz'),
    (_script('run_graph.py') + ['--trace', '@TMP@'], 2, 'is a directory'),
    (_script('reproduce.py') + ['--out', '@FILE@'], 2, "--out '@FILE@': is a file"),
    (_script('reproduce.py') + ['--bags', '@BAG@'], 2, 'exists already'),
    (_script('spinstand.py') + ['--out', '@FILE@/x'], 2, 'is a file, not a directory'),
    (_script('spinstand.py') + ['--json', '@TMP@'], 2, 'is a directory'),
    (_script('spinstand.py') + ['--loops', 'tenth'], 2, 'unknown loop(s) tenth'),
    (_script('baselines.py') + ['--loop', 'tenth'], 2, "--loop: invalid choice: 'tenth'"),
    (_script('baselines.py') + ['--loop', 'section5', '--json', '@TMP@'], 2,
     "--json '@TMP@': is a directory"),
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
    bag = tmp / 'bag'  # a bag directory no case may touch (any content will do)
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    (bag / 'bag.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(64))
    return tmp, tmp / 'plain.txt', bag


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
