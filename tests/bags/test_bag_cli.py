"""Bounded loss on SIGKILL, ``scripts/bag.py info`` and ``recover``, unfinished and damaged bags
refused by every reader with one line, chunk compression and the Jazzy metadata."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO
from mcap.reader import make_reader

from hdd_bag import bag as hbag
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.scenario import StepScenario
from hdd_common.stamps import NS_PER_S, step_to_ns
from hdd_nn.rbf import resolve_config
from hdd_studies.section5.loop import simulate

SCRIPTS = REPO / 'scripts'
TS_S = 1e-4
CHUNK_S = 0.01  # 100 samples per chunk
KILL_AT = 1234  # the child stops after acknowledging this sample (index)
SCENARIO = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.2)  # 2000 samples
TRACE_FIELDS = ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot', 'pivot_velocity',
                'weights')

# The child writes the in-process run through RunBagWriter exactly as the recorder does
# (descriptions, flush, then each sample's messages as they would arrive, an ack once a
# sample is complete), prints every ack, and after KILL_AT blocks as a stalled recorder.
CHILD = r'''
import math, sys
from hdd_common import topics as tp, wire
from hdd_common.scenario import StepScenario
from hdd_common.stamps import NS_PER_S, step_to_ns, step_to_sec_nanosec
from hdd_bag import bag as hbag
from hdd_nn.rbf import resolve_config
from hdd_studies.section5.loop import simulate
sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.2)
bag, chunk_s, kill_at = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
tr = simulate(sc)
msgs, desc = hbag.describe_run(sc, resolve_config(sc.nn), run_id='killed')
w = hbag.RunBagWriter(bag, desc, recorder='test child', chunk_duration_s=chunk_s).open()
for name, data in msgs:
    w.write_raw(name, data)
w.flush()
for k in range(tr.step.size):
    s = divmod(step_to_ns(k, sc.ts_s), NS_PER_S)
    out = [(tp.MEASUREMENT.name, wire.MEASUREMENT.encode(*s, float(tr.y[k]), float(tr.d[k]))),
           (tp.CLOCK.name, wire.CLOCK.encode(*s)),
           (tp.PLANT_TRUTH.name, wire.PLANT_TRUTH.encode(
               *s, float(tr.pivot[k]), float(tr.pivot_velocity[k]), float(tr.f_true[k]))),
           (tp.U_LINEAR.name, wire.CONTROL.encode(*s, float(tr.u_linear[k]))),
           (tp.U_NN.name, wire.CONTROL.encode(*s, float(tr.u_nn[k]))),
           (tp.NN_STATE.name, wire.NN_STATE.encode(*s, float(tr.f_hat[k]),
                                                   [float(x) for x in tr.weights[k]]))]
    for name, data in out:
        for done in w.write_raw(name, data):
            ack = wire.RECORDER_ACK.encode(*step_to_sec_nanosec(done, sc.ts_s))
            w.write_raw(tp.RECORDER_ACK.name, ack)
            print(done, flush=True)
    if k == kill_at:
        print('stalled', flush=True)
        sys.stdin.read()
'''


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.rglob('*')):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def _run(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True,
                          timeout=300, cwd=cwd, stdin=subprocess.DEVNULL)


@pytest.fixture(scope='module')
def killed(tmp_path_factory):
    """A bag whose writer was SIGKILLed after acknowledging sample KILL_AT."""
    tmp = tmp_path_factory.mktemp('killed')
    bag = tmp / 'killed'
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(bag), str(CHUNK_S),
                              str(KILL_AT)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    acked = -1
    try:
        for line in child.stdout:
            if line.strip() == 'stalled':
                break
            acked = int(line)
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL, child.stderr.read()
    return bag, acked + 1, tmp


@pytest.mark.graph
def test_a_sigkilled_writer_loses_at_most_the_open_chunk(killed):
    bag, acked, tmp = killed
    assert acked == KILL_AT + 1
    assert sorted(p.name for p in bag.iterdir()) == ['killed.mcap']  # no metadata.yaml
    before = _digest(bag)
    out = tmp / 'recovered'
    r = hbag.recover_bag(bag, out)
    assert _digest(bag) == before  # the source is only read
    per_chunk = round(CHUNK_S / TS_S)
    lost = acked - r.samples
    assert 0 <= lost <= per_chunk, (acked, r.samples)
    assert r.samples % per_chunk == 0  # whole chunks of whole samples survive
    ref = simulate(SCENARIO)
    for read in (hbag.read_bag, hbag.read_bag_mcap):
        rec = read(out)
        assert rec.run['status'] == 'recovered' and rec.run['samples'] == r.samples
        assert rec.run['expected_samples'] == SCENARIO.n_steps
        assert rec.run_id == 'killed' and rec.scenario == SCENARIO
        assert rec.nn_config == resolve_config(SCENARIO.nn)
        assert hbag.check_run(rec) == []
        n = len(rec.trace.y)
        assert n == r.samples
        for f in TRACE_FIELDS:  # a prefix of the in-process run, bit for bit
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f)[:n],
                                          err_msg=f)
    info = hbag.inspect_mcap(out)
    assert info['statistics']['chunk_count'] >= 1
    # one rosbag2 record, last; the counts records of the writer after chunks
    assert info['metadata_indexes'][-1] == 'rosbag2'
    assert set(info['metadata_indexes'][:-1]) == {hbag.PROGRESS_RECORD}


def test_chunks_are_bounded_in_simulated_time(tmp_path):
    """Every chunk of a finalised bag spans less than chunk_duration_s of log time."""
    tr = simulate(SCENARIO)
    path = tmp_path / 'b'
    hbag.write_trace_bag(path, tr, SCENARIO, resolve_config(SCENARIO.nn))
    with open(hbag.mcap_file(path), 'rb') as fh:
        idx = make_reader(fh).get_summary().chunk_indexes
    span = [c.message_end_time - c.message_start_time for c in idx]
    assert max(span) < hbag.DEFAULT_CHUNK_DURATION_S * 1e9
    assert len(idx) == SCENARIO.n_steps // round(hbag.DEFAULT_CHUNK_DURATION_S / TS_S)


@pytest.mark.graph
def test_unfinished_bag_is_refused_by_every_reader_naming_recover(killed):
    bag, _, tmp = killed
    before = _digest(bag)
    for argv in ([str(SCRIPTS / 'analyze.py'), str(bag)],
                 [str(SCRIPTS / 'analyze.py'), str(bag), '--reader', 'mcap'],
                 [str(SCRIPTS / 'replay.py'), str(bag)],
                 [str(SCRIPTS / 'bag.py'), 'info', str(bag)]):
        r = _run(*argv, cwd=tmp)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert 'scripts/bag.py recover' in lines[0] and 'killed.mcap' in lines[0]
    assert _digest(bag) == before


@pytest.mark.graph
def test_bag_py_recover_and_info(killed):
    bag, acked, tmp = killed
    out = tmp / 'via_cli'
    r = _run(str(SCRIPTS / 'bag.py'), 'recover', str(bag), '--out', str(out),
             '--compression', 'zstd')
    assert r.returncode == 0, r.stderr
    assert 'recovered' in r.stdout and str(out) in r.stdout
    again = _run(str(SCRIPTS / 'bag.py'), 'recover', str(bag), '--out', str(out))
    assert again.returncode == 2 and 'exists already' in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    into_source = _run(str(SCRIPTS / 'bag.py'), 'recover', str(bag), '--out', str(bag))
    assert into_source.returncode == 2
    j = tmp / 'info.json'
    r = _run(str(SCRIPTS / 'bag.py'), 'info', str(out), '--json', str(j))
    assert r.returncode == 0, r.stderr
    for text in ('Files:', 'Bag size:', 'Storage id:        mcap', 'ROS Distro:        jazzy',
                 'Duration:', 'Start:', 'End:', 'Messages:', 'Topic information: Topic: ',
                 'Type: hdd_interfaces/msg/Measurement', 'Serialization Format: cdr',
                 'Status:            recovered', 'Run:               killed'):
        assert text in r.stdout, text
    info = json.loads(j.read_text())
    assert info['compression'] == ['zstd'] and info['ros_distro'] == 'jazzy'
    counts = {t['name']: t['count'] for t in info['topics']}
    n = info['run']['samples']
    assert counts['/hdd/measurement'] >= n and counts['/hdd/recorder_ack'] == n
    assert 0 <= acked - n <= round(CHUNK_S / TS_S)
    assert all(t['type_description_hash'].startswith('RIHS01_') for t in info['topics'])
    # a recovered bag is analysed like any other
    r = _run(str(SCRIPTS / 'analyze.py'), str(out))
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_compressed_bags_read_with_both_readers(tmp_path, compression):
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.03)
    tr = simulate(sc)
    msgs, desc = hbag.describe_run(sc, resolve_config(sc.nn), run_id='z')
    path = tmp_path / 'z'
    ref_path = tmp_path / 'ref'
    hbag.write_trace_bag(ref_path, tr, sc, resolve_config(sc.nn), run_id='z')
    with hbag.RunBagWriter(path, desc, compression=compression,
                           chunk_duration_s=0.005) as w:
        for name, data in msgs:
            w.write_raw(name, data)
        # copy the reference bag's raw messages in file order
        with open(hbag.mcap_file(ref_path), 'rb') as fh:
            for _s, ch, m in make_reader(fh).iter_messages(log_time_order=True):
                if ch.topic not in {t.name for t in tp.DESCRIPTION_TOPICS}:
                    w.write_raw(ch.topic, m.data)
    info = hbag.inspect_mcap(path)
    assert info['chunk_compressions'] == ({'zstd'} if compression == 'zstd' else set())
    assert info['statistics']['chunk_count'] >= 6
    for read in (hbag.read_bag, hbag.read_bag_mcap):
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        np.testing.assert_array_equal(rec.trace.y, tr.y)
        np.testing.assert_array_equal(rec.trace.weights, tr.weights)


def _damaged(tmp: Path) -> dict[str, Path]:
    """Bags that no reader may take: each a directory."""
    sc = StepScenario(duration_s=0.003)
    good = tmp / 'good'
    hbag.write_trace_bag(good, simulate(sc), sc)
    data = (good / 'good.mcap').read_bytes()
    meta = (good / 'metadata.yaml').read_text()
    out = {}
    for name, mcap, yml in (('truncated', data[:len(data) // 2], meta),
                            ('empty', b'', meta),
                            ('missing', None, meta),
                            ('garbage', b'not an mcap file at all', meta),
                            ('badyaml', data, 'rosbag2_bagfile_information: [\n'),
                            ('notrosbag2', data, 'something: else\n')):
        d = tmp / name
        d.mkdir()
        if mcap is not None:
            (d / 'good.mcap').write_bytes(mcap)
        (d / 'metadata.yaml').write_text(yml)
        out[name] = d
    return out


@pytest.fixture(scope='module')
def damaged(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('damaged')
    return _damaged(tmp), tmp


_KINDS = ('truncated', 'empty', 'missing', 'garbage', 'badyaml', 'notrosbag2')
# recover reads the MCAP records themselves: a cut file or one beside a broken metadata.yaml
# is recovered (tested elsewhere), not refused.
_DAMAGED_CASES = [(kind, tool) for tool in ('analyze', 'analyze-mcap', 'replay', 'info', 'recover')
                  for kind in _KINDS
                  if not (tool == 'recover' and kind in ('truncated', 'badyaml', 'notrosbag2'))]


@pytest.mark.graph
@pytest.mark.parametrize('kind, tool', _DAMAGED_CASES)
def test_damaged_bags_give_one_line_and_exit_2(damaged, kind, tool):
    bags, tmp = damaged
    bag = bags[kind]
    argv = {'analyze': ['analyze.py', str(bag)],
            'analyze-mcap': ['analyze.py', str(bag), '--reader', 'mcap'],
            'replay': ['replay.py', str(bag)],
            'info': ['bag.py', 'info', str(bag)],
            'recover': ['bag.py', 'recover', str(bag), '--out', str(tmp / f'r_{kind}')]}[tool]
    before = _digest(bag)
    r = _run(str(SCRIPTS / argv[0]), *argv[1:], cwd=tmp)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert 'Traceback' not in r.stderr
    assert str(bag) in lines[0]
    assert _digest(bag) == before
    assert not (tmp / f'r_{kind}').exists()


@pytest.mark.parametrize('kind', ['truncated', 'badyaml', 'notrosbag2'])
def test_recover_takes_what_a_cut_file_holds(damaged, kind):
    bags, tmp = damaged
    r = hbag.recover_bag(bags[kind], tmp / f'rec_{kind}')
    rec = hbag.read_bag(r.path)
    assert rec.run['status'] == 'recovered' and hbag.check_run(rec) == []


def test_the_writer_keeps_no_state_per_completed_sample(tmp_path):
    """``_seen`` holds only samples not yet complete: flat memory on long runs."""
    sc = StepScenario(duration_s=0.05)
    tr = simulate(sc)
    _, desc = hbag.describe_run(sc)
    with hbag.RunBagWriter(tmp_path / 'm', desc) as w:
        sizes = []
        for k in range(tr.step.size):
            s = divmod(step_to_ns(k, sc.ts_s), NS_PER_S)
            w.write_raw(tp.MEASUREMENT.name, wire.MEASUREMENT.encode(*s, 0.0, 0.0))
            w.write_raw(tp.CLOCK.name, wire.CLOCK.encode(*s))
            w.write_raw(tp.PLANT_TRUTH.name, wire.PLANT_TRUTH.encode(*s, 0.0, 0.0, 0.0))
            sizes.append(len(w._seen))
            w.write_raw(tp.U_LINEAR.name, wire.CONTROL.encode(*s, 0.0))
            sizes.append(len(w._seen))
        assert max(sizes) == 1 and sizes[-1] == 0
        assert w.complete_samples == tr.step.size
    assert os.path.isfile(tmp_path / 'm' / 'metadata.yaml')


@pytest.mark.graph
def test_bag_py_info_json_to_stdout_and_the_ros2_bag_info_fields(tmp_path):
    """``info --json -`` writes only the JSON, to standard output; ``info`` prints what
    ``ros2 bag info`` prints: files, size, storage, distro, duration, start and end, messages,
    each topic with type, count and format, the services, and the chunk compression."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.01)
    bag = tmp_path / 'b'
    hbag.write_trace_bag(bag, simulate(sc), sc, resolve_config(sc.nn), compression='zstd',
                         max_bag_duration_s=0.004)
    r = _run(str(SCRIPTS / 'bag.py'), 'info', str(bag), '--json', '-')
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info == json.loads(json.dumps(hbag.bag_info(bag)))
    assert info['files'] == ['b_0.mcap', 'b_1.mcap', 'b_2.mcap']
    r = _run(str(SCRIPTS / 'bag.py'), 'info', str(bag))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[:3] == ['Files:             b_0.mcap', '                   b_1.mcap',
                         '                   b_2.mcap']
    for text in ('Bag size:          ', 'Storage id:        mcap', 'ROS Distro:        jazzy',
                 f'Duration:          {info["duration_ns"] / 1e9:.9f}s', 'Start:             ',
                 'End:               ', f'Messages:          {info["message_count"]}',
                 'Compression:       zstd (MCAP chunks)', 'Service:           0',
                 'Service information: '):
        assert any(line.startswith(text) for line in lines), text
    topics = [line for line in lines if 'Topic: ' in line]
    assert len(topics) == len(info['topics'])
    for t in info['topics']:
        assert any(f'Topic: {t["name"]} ' in line and f'Type: {t["type"]} ' in line
                   and f'Count: {t["count"]} |' in line for line in topics), t['name']
