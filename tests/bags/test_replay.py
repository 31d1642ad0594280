"""Replay: republishing a bag in sample order, and driving a live NN node open loop.

A replay runs on a private, reserved ROS domain unless ``--domain-id`` shares one; the tests
that listen to it or put foreign nodes beside it pass the test's own domain.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import threading
import time

import numpy as np
import pytest
import rclpy
from helpers import PY, private_domain, start, stop
from helpers.fakes import Listener
from helpers.foxglove_client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from hdd_bag import bag as hbag
from hdd_bag.replay import (
    config_difference,
    drive_config,
    nn_node_command,
    nn_node_parameters,
    raw_messages,
    sample_schedule,
)
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.jsonable import to_jsonable
from hdd_common.scenario import StepScenario
from hdd_common.stamps import step_to_ns
from hdd_nn.rbf import named_config, resolve_config
from hdd_ros.qos import message_type, qos_for
from hdd_studies.section5.loop import simulate

REPLAY = [PY, 'scripts/replay.py']
ANALYZE = [PY, 'scripts/analyze.py']


@pytest.fixture
def domain():
    with private_domain() as did:
        yield did


@pytest.fixture(scope='module')
def nn_bag(tmp_path_factory):
    """An NN run (bit-identical to the graph's, see test_recorder) as a bag."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.03)
    tr = simulate(sc)
    path = tmp_path_factory.mktemp('replay') / 'nn_run'
    hbag.write_trace_bag(path, tr, sc, resolve_config(sc.nn), run_id='source-run')
    return sc, tr, path


class Collector:
    """Subscribes to every graph topic and keeps (topic, stamp) in arrival order.

    Its readers keep the whole run (depth 10000): the replay's flow control (a window of
    samples, then wait for DDS acknowledgements) bounds what is in flight to the reader
    cache, not how far this process's Python callbacks may fall behind on a loaded machine.
    """

    def __init__(self) -> None:
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        self.node = Node('collector', context=self.ctx)
        self.got: dict[str, list[int]] = {}
        self.lock = threading.Lock()
        for t in (*tp.PER_SAMPLE_TOPICS, tp.RUN_END):
            qos = qos_for(t)
            qos.depth = 10000
            self.node.create_subscription(message_type(t), t.name,
                                          lambda m, n=t.name: self._on(n, m), qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _on(self, name, m) -> None:
        if name == tp.RUN_END.name:
            v = int(m.samples)
        else:
            st = m.clock if hasattr(m, 'clock') else m.header.stamp
            v = st.sec * 10**9 + st.nanosec
        with self.lock:
            self.got.setdefault(name, []).append(v)

    def _spin(self) -> None:
        while not self._stop:
            self.ex.spin_once(timeout_sec=0.05)

    def total(self) -> int:
        with self.lock:
            return sum(len(v) for v in self.got.values())

    def close(self) -> None:
        # the replay waited for DDS acknowledgements: everything is in the reader caches;
        # keep spinning until the callbacks have taken it all
        last, quiet = -1, 0
        while quiet < 10:
            n = self.total()
            quiet = quiet + 1 if n == last else 0
            last = n
            threading.Event().wait(0.03)
        self._stop = True
        self.th.join(timeout=10)
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_schedule_is_in_sample_order(nn_bag):
    sc, _, path = nn_bag
    samples, tail = sample_schedule(raw_messages(path), sc.ts_s)
    assert len(samples) == sc.n_steps
    for k, s in enumerate(samples):
        assert [n for n, _ in s] == [tp.MEASUREMENT.name, tp.CLOCK.name, tp.PLANT_TRUTH.name,
                                     tp.U_LINEAR.name, tp.U_NN.name, tp.NN_STATE.name]
        assert {hbag.frame_time_ns(hbag.decode(n, d)) for n, d in s} == {
            step_to_ns(k, sc.ts_s)}
    assert [n for n, _ in tail] == [tp.RUN_END.name]


@pytest.mark.graph
def test_republish_delivers_every_message_in_order(domain, nn_bag):
    sc, _, path = nn_bag
    col = Collector()
    try:
        rc, out, err = stop(start([*REPLAY, str(path), '--domain-id', str(domain)]), 120)
    finally:
        col.close()
    assert rc == 0, err
    assert f'{sc.n_steps} samples' in out and f'ROS_DOMAIN_ID {domain} (shared)' in out
    assert 'to 1 subscriber(s)' in out
    want = [step_to_ns(k, sc.ts_s) for k in range(sc.n_steps)]
    for t in tp.PER_SAMPLE_TOPICS:
        assert col.got.get(t.name) == want, t.name
    assert col.got[tp.RUN_END.name] == [sc.n_steps]


@pytest.mark.graph
def test_republish_at_a_rate(domain, tmp_path):
    sc = StepScenario(duration_s=0.005, step_time_s=0.001)
    hbag.write_trace_bag(tmp_path / 'b', simulate(sc), sc, None)
    col = Collector()
    try:
        rc, out, err = stop(start([*REPLAY, str(tmp_path / 'b'), '--rate', '0.5',
                                   '--domain-id', str(domain), '--topics', '/hdd/measurement',
                                   '/clock']), 120)
    finally:
        col.close()
    assert rc == 0, err
    assert col.got[tp.MEASUREMENT.name] == [step_to_ns(k, sc.ts_s) for k in range(sc.n_steps)]
    assert len(col.got[tp.CLOCK.name]) == sc.n_steps
    assert tp.U_LINEAR.name not in col.got


@pytest.mark.graph
def test_republish_without_a_subscriber_fails_with_one_line(nn_bag):
    _, _, path = nn_bag
    rc, out, err = stop(start([*REPLAY, str(path), '--wait-timeout', '2', '--private-domain']),
                        120)
    assert rc == 1
    line = _one_error_line(err)
    assert line.startswith('replay.py: error: no subscriber on /hdd/measurement within 2 s')
    assert 'nothing was published' in line
    assert '(private)' in out and 'republished' not in out


@pytest.mark.graph
def test_republish_runs_on_a_private_domain_by_default(domain, nn_bag):
    """With --private-domain a listener on the test's domain gets nothing."""
    _, _, path = nn_bag
    col = Collector()
    try:
        rc, out, err = stop(start([*REPLAY, str(path), '--wait-subscribers', '0',
                                   '--private-domain']), 120)
    finally:
        col.close()
    assert rc == 0, err
    assert '(private)' in out and f'ROS_DOMAIN_ID {domain} ' not in out
    assert col.got == {}


@pytest.mark.graph
def test_help_says_what_domain_id_does():
    rc, out, _ = stop(start([*REPLAY, '--help']), 60)
    assert rc == 0
    text = ' '.join(out.split())
    assert 'private, reserved ROS_DOMAIN_ID' in text and 'not reserved' in text


def _check_drive_bag(rec: hbag.RecordedRun, src_path, cfg) -> None:
    assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
    assert rec.open_loop and rec.plant_model == 'replay'
    assert rec.run['extra']['replay_of'] == str(src_path)
    assert rec.run['extra']['source_run_id'] == 'source-run'
    assert rec.scenario_dict['replay_of'] == str(src_path)
    assert rec.nn_config == cfg
    plant = [m for _, m in rec.messages[tp.PLANT_DESCRIPTION.name]]
    nn = [m for _, m in rec.messages[tp.NN_DESCRIPTION.name]]
    assert [m.plant_model for m in plant] == ['replay'] and [m.run_id for m in nn] == [
        rec.run_id]
    assert json.loads(nn[0].config_json) == to_jsonable(cfg)


@pytest.mark.graph
def test_drive_nn_with_the_recorded_config_reproduces_u_nl(nn_bag, tmp_path):
    sc, tr, path = nn_bag
    out = tmp_path / 'driven'
    rc, text, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out', str(out)]), 180)
    assert rc == 0, err
    assert '(private)' in text
    for read in (hbag.read_bag, hbag.read_bag_mcap):
        rec = read(out)
        _check_drive_bag(rec, path, named_config('paper-sim'))
        np.testing.assert_allclose(rec.trace.u_nn, tr.u_nn, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rec.trace.f_hat, tr.f_hat, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rec.trace.weights, tr.weights, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(rec.trace.y, tr.y)
        assert np.isnan(rec.trace.u_linear).all()  # not part of an NN replay
        assert rec.run['extra']['max_abs_du_v'] == 0.0
    assert 'max |u_NL - recorded u_NL| = 0 V' in text


@pytest.mark.graph
def test_drive_nn_with_a_new_config(nn_bag, tmp_path):
    sc, tr, path = nn_bag
    out = tmp_path / 'driven'
    new = {'gamma': [0.01, 0.01, 0.04]}
    rc, text, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out', str(out),
                                '--config-json', json.dumps(new)]), 180)
    assert rc == 0, err
    rec = hbag.read_bag(out)
    want = dataclasses.replace(named_config('paper-sim'), gamma=(0.01, 0.01, 0.04),
                               name='custom')
    assert rec.nn_config == want
    assert np.max(np.abs(rec.trace.u_nn - tr.u_nn)) > 1e-4
    # the same configuration in-process, open loop on the recorded y, d
    from hdd_nn.rbf import RbfCompensator
    nn = RbfCompensator(rec.nn_config)
    nn.reset()
    ref = np.array([nn.update(y, d)[0] for y, d in zip(tr.y, tr.d, strict=True)])
    np.testing.assert_allclose(rec.trace.u_nn, ref, rtol=0, atol=1e-12)


@pytest.mark.graph
def test_drive_nn_uses_a_running_node(domain, nn_bag, tmp_path):
    sc, tr, path = nn_bag
    cfg = to_jsonable(named_config('paper-sim'))
    node = start(nn_node_command(cfg, sc.ts_s))
    try:
        rc, _, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out',
                                 str(tmp_path / 'd'), '--use-running-node', '--domain-id',
                                 str(domain)]), 180)
        assert rc == 0, err
        nrc, _, nerr = stop(node, 60)
        assert nrc == 0, nerr
    finally:
        if node.poll() is None:
            stop(node, 1)
    rec = hbag.read_bag(tmp_path / 'd')
    assert rec.run['extra']['node'] == 'running'
    np.testing.assert_array_equal(rec.trace.u_nn, tr.u_nn)


@pytest.mark.graph
@pytest.mark.parametrize('foreign_run', ['another-run', ''])
def test_drive_beside_a_foreign_nn_node_uses_only_its_own(domain, nn_bag, tmp_path,
                                                          foreign_run):
    """A foreign nn_node with another Gamma on the drive's domain, serving another run or free
    (then it joins the drive's run too, as a reactive node joins the first run it sees, and
    answers with the awaited stamps): the drive pins the node it started and reproduces the
    recorded u_NL exactly."""
    sc, tr, path = nn_bag
    foreign_cfg = {**to_jsonable(named_config('paper-sim')), 'gamma': [0.15, 0.15, 0.1]}
    foreign = start(nn_node_command(foreign_cfg, sc.ts_s, run_id=foreign_run or None,
                                    startup_timeout_s=300.0))
    try:
        rc, text, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out',
                                    str(tmp_path / 'd'), '--domain-id', str(domain)]), 180)
    finally:
        _, _, ferr = stop(foreign, 5)
    assert rc == 0, err
    assert "RBF add-on 'paper-sim'" in ferr
    if foreign_run:
        assert 'joined run' not in ferr
    rec = hbag.read_bag(tmp_path / 'd')
    _check_drive_bag(rec, path, named_config('paper-sim'))
    np.testing.assert_allclose(rec.trace.u_nn, tr.u_nn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.trace.weights, tr.weights, rtol=0, atol=1e-12)
    if f'joined run {rec.run_id}' in ferr:  # its answers and outputs reached the drive
        assert 'message(s) of other publishers ignored' in text


@pytest.mark.graph
def test_a_running_node_with_another_config_is_refused(domain, nn_bag, tmp_path):
    """--use-running-node: the node that joins announces another Gamma than requested: one
    line naming the field, exit 1, no bag."""
    sc, _, path = nn_bag
    other = {**to_jsonable(named_config('paper-sim')), 'gamma': [0.15, 0.15, 0.1]}
    node = start(nn_node_command(other, sc.ts_s, timeout_s=5.0))
    try:
        rc, _, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out',
                                 str(tmp_path / 'd'), '--use-running-node', '--domain-id',
                                 str(domain)]), 180)
    finally:
        stop(node, 1)
    assert rc == 1
    line = _one_error_line(err)
    assert line.startswith('replay.py: error: the NN node of run ')
    assert ('announces gamma [0.15, 0.15, 0.1], requested '
            f'{list(named_config("paper-sim").gamma)!r}') in line
    assert not (tmp_path / 'd').exists()


@pytest.mark.graph
def test_a_drive_that_fails_mid_run_leaves_a_bag_that_says_so(domain, tmp_path):
    """The NN node stops answering mid-drive: exit 1 with one line, the bag's status is
    'error', and the analysis refuses it with one line."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.5)  # 5000 samples
    src = tmp_path / 'src'
    hbag.write_trace_bag(src, simulate(sc), sc, resolve_config(sc.nn))
    cfg = to_jsonable(named_config('paper-sim'))
    node = start(nn_node_command(cfg, sc.ts_s, timeout_s=60.0))
    listener = Listener()
    out = tmp_path / 'd'
    try:
        drive = start([*REPLAY, str(src), '--drive', 'nn', '--out', str(out),
                       '--use-running-node', '--domain-id', str(domain), '--timeout', '3'])
        listener.wait_for(100)
        node.send_signal(signal.SIGSTOP)
        rc, _, err = stop(drive, 120)
    finally:
        node.send_signal(signal.SIGCONT)
        stop(node, 1)
        listener.close()
    assert rc == 1
    line = _one_error_line(err)
    # The node publishes u_nn then nn_state each step: SIGSTOP can land between the two.
    timeout = re.compile(r'timeout: no message on /hdd/(u_nn, /hdd/nn_state|u_nn|nn_state) '
                         r'for step \d+ ')
    prefix = 'replay.py: error: '
    assert line.startswith(prefix) and timeout.match(line[len(prefix):])
    for read in (hbag.read_bag, hbag.read_bag_mcap):
        rec = read(out)
        assert rec.run['status'] == 'error' and rec.open_loop
        assert timeout.match(rec.run['extra']['error'])
        assert 100 <= rec.run['samples'] < sc.n_steps
    arc, aout, aerr = stop(start([*ANALYZE, str(out)]), 60)
    assert arc == 1 and aout == ''
    aline = _one_error_line(aerr)
    assert aline.startswith(f'analyze.py: error: {out}: ') and 'failed' in aline


def test_nn_node_parameters_name_every_field():
    cfg = to_jsonable(named_config('paper-sim'))
    args = nn_node_parameters(cfg, 1e-4, run_id='r1')
    text = ' '.join(args)
    for f in ('centers_y_um', 'centers_dy_um', 'widths_y_um', 'widths_dy_um', 'gamma',
              'sigma', 'law', 'config', 'ts_s', 'width_reading', 'input_unit'):
        assert f'{f}:=' in text
    assert "config:='paper-sim'" in text and "run_id:='r1'" in text
    assert "config:='custom'" in ' '.join(nn_node_parameters({**cfg, 'name': 'mine'}, 1e-4))
    assert 'run_id' not in ' '.join(nn_node_parameters(cfg, 1e-4))


def test_drive_config():
    rec = to_jsonable(named_config('paper-sim'))
    assert drive_config(rec) == rec
    assert drive_config(None, 'table2-node5')['name'] == 'table2-node5'
    assert drive_config(rec, law='printed')['law'] == 'printed'
    with pytest.raises(ValueError, match='without the NN'):
        drive_config(None)
    with pytest.raises(ValueError, match='unknown field'):
        drive_config(rec, config_json='{"gamm": [1, 2, 3]}')
    with pytest.raises(ValueError, match='invalid RBF configuration'):
        drive_config(rec, config_json='{"gamma": [1, 2]}')


def test_config_difference():
    a = to_jsonable(named_config('paper-sim'))
    assert config_difference(a, {**a, 'name': 'custom', 'ts_s': None}) is None
    assert config_difference(a, {**a, 'sigma': 0.5}) == ('sigma', a['sigma'], 0.5)
    assert config_difference(a, {**a, 'gamma': (1.0, 1.0, 1.0)})[0] == 'gamma'


@pytest.mark.parametrize('extra, text', [
    (['--out', 'x'], '--out needs --drive nn'),
    (['--use-running-node'], '--use-running-node needs --drive nn'),
    (['--drive', 'nn'], '--drive nn needs --out'),
    (['--rate', '-1'], '--rate must be positive'),
    (['--wait-timeout', '0'], '--wait-timeout must be positive'),
    (['--domain-id', '999'], '--domain-id must lie in [0, 232]'),
    (['--drive', 'nn', '--out', '@BAG@'], 'exists already'),
    (['--drive', 'nn', '--out', '@NEW@', '--config', 'nope'], "--config must be one of"),
    (['--drive', 'nn', '--out', '@NEW@', '--config-json', '{"x": 1}'], 'unknown field'),
    (['--topics', '/nope'], 'not a topic of the graph'),
])
@pytest.mark.graph
def test_bad_input_gives_one_line_and_exit_2(nn_bag, tmp_path, extra, text):
    _, _, path = nn_bag
    extra = [str(path) if a == '@BAG@' else str(tmp_path / 'new') if a == '@NEW@' else a
             for a in extra]
    rc, _, err = stop(start([*REPLAY, str(path), *extra]), 60)
    assert rc == 2
    assert text in _one_error_line(err)
    assert not (tmp_path / 'new').exists()


@pytest.mark.graph
def test_missing_bag_gives_one_line_and_exit_2(tmp_path):
    rc, _, err = stop(start([*REPLAY, str(tmp_path / 'none')]), 60)
    assert rc == 2 and 'no metadata.yaml' in _one_error_line(err)


@pytest.mark.graph
def test_drive_nn_reproduces_a_run_recorded_from_the_graph(tmp_path):
    """End to end: graph + recorder (via hdd_bringup.graph), then the NN replay of that bag."""
    from hdd_bringup.graph import reserve_domain_id
    from hdd_studies.section5.graph_study import run_recorded

    sc = StepScenario(amplitude_um=1.0, nn='paper-sim', duration_s=0.02)
    path = tmp_path / 'graph_run'
    with reserve_domain_id() as did:
        run = run_recorded(sc, path, domain_id=did)
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
    assert rec.run_id == run.run_id
    np.testing.assert_array_equal(rec.trace.y, run.trace.y)  # bag == the plant's wire record
    np.testing.assert_array_equal(rec.trace.u_nn, run.trace.u_nn)
    rc, _, err = stop(start([*REPLAY, str(path), '--drive', 'nn', '--out',
                             str(tmp_path / 'driven')]), 180)
    assert rc == 0, err
    new = hbag.read_bag(tmp_path / 'driven')
    assert new.run['extra']['source_run_id'] == run.run_id
    np.testing.assert_allclose(new.trace.u_nn, rec.trace.u_nn, rtol=0, atol=1e-12)
    np.testing.assert_allclose(new.trace.weights, rec.trace.weights, rtol=0, atol=1e-12)
    # the measurements went out byte for byte as recorded
    src = [d for _, d in raw_messages(path, [tp.MEASUREMENT.name])[tp.MEASUREMENT.name]
           if not wire.MEASUREMENT.decode(d).frame_id]
    assert [d for _, d in raw_messages(tmp_path / 'driven', [tp.MEASUREMENT.name])[
        tp.MEASUREMENT.name]] == src


# --------------------------------------------------------------------------------------------
# replay as ros2 bag play: the environment's domain, --loop, --start-offset, --foxglove
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_replay_as_the_readme_shows_it_reaches_a_subscriber_on_the_environments_domain(
        domain, nn_bag):
    """``replay.py BAG`` and nothing else: the environment's ROS_DOMAIN_ID (the test's, in
    this process's environment), every message of every topic counted."""
    sc, _, path = nn_bag
    col = Collector()
    try:
        rc, out, err = stop(start([*REPLAY, str(path)]), 120)
    finally:
        col.close()
    assert rc == 0, err
    assert f'on ROS_DOMAIN_ID {domain} (environment)' in out
    assert 'replay: waiting up to 30 s for 1 subscriber(s) on /hdd/measurement' in out
    assert '--wait-subscribers 0 publishes without waiting' in out
    assert f'replay: {sc.n_steps} samples of {path}' in out
    want = [step_to_ns(k, sc.ts_s) for k in range(sc.n_steps)]
    for t in tp.PER_SAMPLE_TOPICS:
        assert col.got.get(t.name) == want, t.name  # /clock at the recorded sim time
    assert col.got[tp.RUN_END.name] == [sc.n_steps]
    assert col.total() == len(tp.PER_SAMPLE_TOPICS) * sc.n_steps + 1


@pytest.mark.graph
def test_loop_and_start_offset(domain, nn_bag):
    """``--loop --start-offset 0.02``: from sample 200 to the end, again and again, until
    SIGINT (exit 130)."""
    sc, _, path = nn_bag
    k0 = 200
    want = [step_to_ns(k, sc.ts_s) for k in range(k0, sc.n_steps)]
    col = Collector()
    try:
        proc = start([*REPLAY, str(path), '--loop', '--start-offset', '0.02',
                      '--topics', tp.MEASUREMENT.name, tp.CLOCK.name])
        end = time.monotonic() + 120
        while len(col.got.get(tp.MEASUREMENT.name, [])) < 2 * len(want) + 1:
            assert proc.poll() is None and time.monotonic() < end
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        rc, out, err = stop(proc, 60)
    finally:
        col.close()
    assert rc == 130, err
    got = col.got[tp.MEASUREMENT.name]
    assert got[:2 * len(want)] == want + want
    assert got[2 * len(want)] == want[0]


@pytest.mark.graph
def test_republish_to_a_foxglove_client(nn_bag):
    """``--foxglove 127.0.0.1:0 --private-domain``: nobody on ROS, the Foxglove client that
    subscribes to the measurements is the subscriber waited for, and it gets every one."""
    sc, tr, path = nn_bag
    proc = start([*REPLAY, str(path), '--private-domain', '--foxglove', '127.0.0.1:0'])
    try:
        line = ''
        while 'serving on ws://' not in line:
            line = proc.stdout.readline()
            assert line, proc.stderr.read()
        url = re.search(r'ws://127\.0\.0\.1:\d+', line).group(0)
        client = Client(url, [tp.MEASUREMENT.name, tp.U_NN.name])
        rc, out, err = stop(proc, 120)
    finally:
        stop(proc, 10)
    deadline = time.monotonic() + 30
    while len(client.messages(tp.U_NN.name)) < sc.n_steps and time.monotonic() < deadline:
        time.sleep(0.05)
    client.close()
    assert rc == 0, err
    meas = client.messages(tp.MEASUREMENT.name)
    assert [t for t, _ in meas] == [step_to_ns(k, sc.ts_s) for k in range(sc.n_steps)]
    assert [wire.MEASUREMENT.decode(d).y_um for _, d in meas] == list(tr.y)
    assert [wire.CONTROL.decode(d).u_v for _, d in client.messages(tp.U_NN.name)] == list(
        tr.u_nn)


@pytest.mark.parametrize('extra, env, text', [
    (['--start-offset', '1'], {}, '--start-offset 1 s is past the last sample of the bag'),
    (['--start-offset', '-1'], {}, '--start-offset must be >= 0'),
    (['--private-domain', '--domain-id', '3'], {}, 'exclude each other'),
    (['--drive', 'nn', '--out', '@NEW@', '--loop'], {}, '--loop: only when republishing'),
    (['--foxglove', 'x:y'], {}, '--foxglove: expected [HOST:]PORT'),
    ([], {'ROS_DOMAIN_ID': 'abc'}, "ROS_DOMAIN_ID='abc' in the environment is not a domain id"),
])
@pytest.mark.graph
def test_bad_republish_input_gives_one_line_and_exit_2(nn_bag, tmp_path, extra, env, text):
    _, _, path = nn_bag
    extra = [str(tmp_path / 'new') if a == '@NEW@' else a for a in extra]
    rc, _, err = stop(start([*REPLAY, str(path), *extra], env={**os.environ, **env}), 60)
    assert rc == 2
    assert text in _one_error_line(err)
    assert not (tmp_path / 'new').exists()


class _Pub:
    def __init__(self, matched) -> None:
        self.matched = matched

    def get_subscription_count(self) -> int:
        return self.matched()


class _Graph:
    """A node whose discovered readers per topic follow ``timeline`` [(from_s, {topic: n})]."""

    def __init__(self, timeline) -> None:
        self.t0 = time.monotonic()
        self.timeline = timeline

    def now(self) -> dict:
        t = time.monotonic() - self.t0
        return [seen for since, seen in self.timeline if since <= t][-1]

    def count_subscribers(self, topic: str) -> int:
        return self.now().get(topic, 0)


def test_the_first_sample_waits_until_discovery_is_quiet_and_every_reader_matched():
    """A reader of plant_truth announced 0.2 s after the measurement reader matched is waited
    for (as are the DISCOVERY_SETTLE_S of quiet after it); without one, only the quiet."""
    from hdd_bag.play import DISCOVERY_SETTLE_S, wait_for_subscribers

    m, p = tp.MEASUREMENT.name, tp.PLANT_TRUTH.name
    g = _Graph([(0.0, {m: 1}), (0.2, {m: 1, p: 1})])
    pubs = {m: _Pub(lambda: 1), p: _Pub(lambda: g.count_subscribers(p))}
    t0 = time.monotonic()
    assert wait_for_subscribers(g, pubs, 1, 10.0) == m
    assert time.monotonic() - t0 >= 0.2 + DISCOVERY_SETTLE_S
    # A reader discovered but never matched: the wait ends at the timeout, not before.
    g = _Graph([(0.0, {m: 1, p: 1})])
    pubs = {m: _Pub(lambda: 1), p: _Pub(lambda: 0)}
    t0 = time.monotonic()
    wait_for_subscribers(g, pubs, 1, 1.0)
    assert time.monotonic() - t0 >= 1.0
