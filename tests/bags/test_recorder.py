"""The recorder node: lockstep recording, identity, finalisation on every kind of stop, bad input.

Each test runs in its own ROS domain (localhost discovery). The recorder is always the real
console-script process, started with ``bag_path`` only unless a test is about its
expectations: what it records comes from the run's announcements. The plant is either a fake
one in the test process (:class:`helpers.fakes.FakePlant`, whose controller and NN are a
second participant) or the real graph. Bags are read back with both readers. No assertion
depends on timing: waits are generous timeouts, and "the loop waits for the recorder" is
checked as an invariant (the plant is never more than one sample ahead of the recorder's
acknowledgements).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import time

import numpy as np
import pytest
from helpers import PY, gated_command, invalid_lines, private_domain, start, stop, wait_for_file
from helpers.fakes import FakePlant, Graph, Listener, SecondMaster

from hdd_bag import bag as hbag
from hdd_bag.recorder_node import recorder_command
from hdd_bringup.scenario_run import run_scenario
from hdd_common import topics as tp
from hdd_common.describe import new_run_id
from hdd_common.jsonable import to_jsonable
from hdd_common.scenario import StepScenario
from hdd_common.stamps import step_to_ns
from hdd_controller.linear import section6_controller
from hdd_nn.rbf import named_config
from hdd_plant.model import PlantParams
from hdd_plant.spinstand import SpinStandScenario
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.loops import stepwise_run

pytestmark = pytest.mark.graph  # every test here starts processes

READERS = (hbag.read_bag, hbag.read_bag_mcap)
TRACE_FIELDS = ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot', 'pivot_velocity',
                'weights')
COUNT_KINDS = ('ignored', 'foreign', 'malformed')


@pytest.fixture
def domain():
    with private_domain() as did:
        yield did


@pytest.fixture
def procs():
    """Processes started by a test; all stopped in teardown."""
    started = []
    yield started
    for p in started:
        if p.poll() is None:
            stop(p, timeout=1.0)


def _fake_values_match(rec: hbag.RecordedRun, fp: FakePlant, n: int) -> None:
    tr = rec.trace
    for c in ('y', 'd', 'u_linear', 'pivot', 'pivot_velocity', 'f_true'):
        np.testing.assert_array_equal(getattr(tr, c)[:n], fp.values[c][:n], err_msg=c)
    if fp.nn:
        np.testing.assert_array_equal(tr.u_nn[:n], fp.values['u_nn'][:n])
        np.testing.assert_array_equal(tr.f_hat[:n], fp.values['f_hat'][:n])
        np.testing.assert_array_equal(tr.weights[:n], fp.values['weights'][:n])


def _total(rec: hbag.RecordedRun, kind: str) -> int:
    return sum(rec.run[kind].values())


def _descriptions(rec: hbag.RecordedRun) -> dict[str, list[str]]:
    return {t.name: [m.run_id for _, m in rec.messages.get(t.name, [])]
            for t in tp.DESCRIPTION_TOPICS}


@pytest.mark.parametrize('nn', ['paper-sim', 'off'])
def test_every_sample_is_recorded_once_in_order(domain, procs, tmp_path, nn):
    sc = StepScenario(amplitude_um=0.5, nn=nn, duration_s=0.03)
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path)))  # bag_path only
    fp = FakePlant(sc)
    try:
        fp.run()
    finally:
        fp.close()
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 0, err
    assert fp.acks == list(range(sc.n_steps))
    expected = hbag.per_sample_topics(nn != 'off')
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete', rec.run
        assert hbag.check_run(rec) == []
        for t in expected:
            assert rec.msgtypes[t.name] == t.type
            want = [step_to_ns(k, sc.ts_s) for k in range(sc.n_steps)]
            assert rec.stamps_ns(t.name).tolist() == want, t.name
            assert rec.log_times_ns(t.name).tolist() == want, t.name
        assert len(rec.messages[tp.RECORDER_ACK.name]) == sc.n_steps
        assert [(m.run_id, int(m.samples)) for _, m in rec.messages[tp.RUN_END.name]] == \
            [(fp.run_id, sc.n_steps)]
        assert (tp.U_NN.name in rec.messages) == (nn != 'off')
        _fake_values_match(rec, fp, sc.n_steps)
        # the metadata is what the nodes announced
        assert rec.run_id == fp.run_id
        assert rec.scenario == sc and rec.plant_model == 'peng'
        assert rec.plant == {'model': 'peng', 'params': to_jsonable(fp.plant_params)}
        assert rec.nn_config == fp.nn_config
        assert rec.controller['kind'] == 'pid'
        assert rec.controller['kp_v_per_um'] == fp.pid.kp_v_per_um
        assert {k: sum(rec.run[k].values()) for k in COUNT_KINDS} == dict.fromkeys(
            COUNT_KINDS, 0)
        # the announcements are in the bag, once each
        want_desc = {tp.PLANT_DESCRIPTION.name: [fp.run_id],
                     tp.CONTROLLER_DESCRIPTION.name: [fp.run_id],
                     tp.NN_DESCRIPTION.name: [fp.run_id] if nn != 'off' else []}
        assert _descriptions(rec) == want_desc
    info = hbag.inspect_mcap(path)
    assert info['statistics']['channel_message_counts'][tp.MEASUREMENT.name] == sc.n_steps
    assert info['rosbag2']['custom_data'][hbag.KEY_RUN]
    assert info['offered_qos'][tp.PLANT_DESCRIPTION.name][0]['durability'] == 'transient_local'


def test_the_loop_waits_for_a_stalled_recorder(domain, procs, tmp_path):
    """SIGSTOP the recorder mid-run: the plant stops one sample ahead, nothing is dropped."""
    sc = StepScenario(nn='paper-sim', duration_s=0.04)
    path = tmp_path / 'run'
    rec_proc = start(recorder_command(path, timeout_s=120))
    procs.append(rec_proc)
    fp = FakePlant(sc)
    lead = []
    errors = []

    def drive():
        try:
            fp.handshake()
            for k in range(sc.n_steps):
                fp.step(k, timeout=120)
                lead.append(k - (fp.acks[-1] if fp.acks else -1))
            fp.finish(timeout=120)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    th = threading.Thread(target=drive)
    th.start()
    try:
        end = time.monotonic() + 120
        while fp.k_done < 100 and th.is_alive() and time.monotonic() < end:
            time.sleep(0.005)
        rec_proc.send_signal(signal.SIGSTOP)
        k_stop = fp.k_done
        time.sleep(1.0)
        k_stalled = fp.k_done
        rec_proc.send_signal(signal.SIGCONT)
        th.join(timeout=180)
    finally:
        rec_proc.send_signal(signal.SIGCONT)
        th.join(timeout=60)
        fp.close()
    assert not errors, errors
    # While the recorder was stopped the plant could not run more than one sample past the
    # last acknowledgement it had.
    assert k_stalled <= k_stop + 2
    assert max(lead) <= 1
    rc, _, err = stop(rec_proc, timeout=60)
    assert rc == 0, err
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        _fake_values_match(rec, fp, sc.n_steps)


def test_sigkill_mid_run_loses_at_most_one_chunk_and_recovers(domain, procs, tmp_path):
    """SIGKILL the recorder mid-run (chunks of 50 samples): the bag is unfinished and refused
    by the readers; recovered, it holds a prefix of the run, equal to what was sent, missing
    at most one chunk's worth of the samples the plant had acknowledged."""
    sc = StepScenario(nn='paper-sim', duration_s=0.08)  # 800 samples
    chunk_s = 0.005
    per_chunk = round(chunk_s / sc.ts_s)
    path = tmp_path / 'run'
    rec_proc = start(recorder_command(path, timeout_s=120, chunk_duration_s=chunk_s))
    procs.append(rec_proc)
    fp = FakePlant(sc)
    try:
        fp.handshake(timeout=120)
        for k in range(sc.n_steps):
            fp.step(k, timeout=120)
            if k == 576:  # ack(575) is in: a sample in the middle of a chunk
                break
        rec_proc.send_signal(signal.SIGKILL)
        rec_proc.wait(timeout=60)
        acked = fp.acks[-1] + 1
    finally:
        fp.close()
    assert rec_proc.returncode == -signal.SIGKILL
    assert acked >= 576 and fp.acks == list(range(acked))
    assert not (path / 'metadata.yaml').exists()
    for read in READERS:
        with pytest.raises(hbag.UnfinishedBagError, match='scripts/bag.py recover'):
            read(path)
    r = hbag.recover_bag(path, tmp_path / 'recovered')
    lost = acked - r.samples
    # plant_truth(k-1) arrives after measurement(k): a chunk boundary splits one sample
    assert 0 <= lost <= per_chunk + 1, (acked, r.samples)
    for read in READERS:
        rec = read(r.path)
        assert rec.run['status'] == 'recovered' and rec.run['samples'] == r.samples
        assert hbag.check_run(rec) == []
        assert rec.run_id == fp.run_id and rec.scenario == sc
        assert rec.nn_config == fp.nn_config
        assert len(rec.messages[tp.RECORDER_ACK.name]) == r.samples
        _fake_values_match(rec, fp, r.samples)


def test_sigint_mid_run_leaves_a_finalised_bag(domain, procs, tmp_path):
    sc = StepScenario(nn='paper-sim', duration_s=0.06)
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path, timeout_s=120)))
    fp = FakePlant(sc)
    try:
        fp.run(upto=200)  # samples 0..199 published, ack(198) received; no run end
        procs[0].send_signal(signal.SIGINT)
        rc, _, err = stop(procs[0], timeout=60)
    finally:
        fp.close()
    assert rc == 130, err
    assert 'interrupted' in err
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'interrupted'
        assert rec.run['samples'] >= 199
        assert len(rec.messages[tp.MEASUREMENT.name]) == 200
        assert hbag.check_run(rec) == []
        assert rec.scenario == sc and rec.run_id == fp.run_id
        _fake_values_match(rec, fp, 199)


def test_plant_vanishing_finalises_the_bag(domain, procs, tmp_path):
    sc = StepScenario(nn='off', duration_s=0.06)
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path, timeout_s=120)))
    fp = FakePlant(sc)
    try:
        fp.run(upto=50)
    finally:
        fp.close()  # the plant's node goes away mid-run
    rc, _, err = stop(procs[0], timeout=120)
    assert rc == 1, err
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'plant_lost'
    assert rec.run['samples'] >= 49
    assert hbag.check_run(rec) == []
    assert len(hbag.read_bag_mcap(path).messages[tp.MEASUREMENT.name]) == 50


def test_timeout_without_a_plant_finalises_an_empty_bag(domain, procs, tmp_path):
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path, timeout_s=1.0, startup_timeout_s=1.0)))
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 1, err
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'timeout' and rec.run['samples'] == 0
        assert rec.scenario is None and rec.run_id is None
        assert not any(rec.messages.values())
        assert hbag.check_run(rec) == []


def test_existing_bag_path_is_refused(tmp_path, domain):
    path = tmp_path / 'run'
    path.mkdir()
    (path / 'keep.txt').write_text('mine')
    rc, out, err = stop(start(recorder_command(path)), timeout=60)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'exists already' in lines[0] and str(path) in lines[0]
    assert sorted(p.name for p in path.iterdir()) == ['keep.txt']


@pytest.mark.parametrize('args, text', [
    (['-p', "disturbance:='bogus'"], "disturbance='bogus'"),
    (['-p', 'timeout_s:=-1.0'], 'timeout_s=-1.0'),
    (['-p', "nn:='no-such-config'"], 'no-such-config'),
    (['-p', "plant_model:='vcm'"], "plant_model='vcm'"),
    (['-p', """nn_config_json:='{"gamm": [1]}'"""], "'gamm' is not one"),
    (['-p', 'typo_param:=1'], 'typo_param'),
])
def test_bad_parameters_give_one_line_and_exit_2(tmp_path, domain, args, text):
    path = tmp_path / 'run'
    cmd = [PY, '-m', 'hdd_bag.recorder_node', '--ros-args', '-p', f"bag_path:='{path}'",
           *args]
    rc, _, err = stop(start(cmd), timeout=60)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], err
    assert not path.exists()


# --------------------------------------------------------------------------------------------
# expectations and identity
# --------------------------------------------------------------------------------------------

GAMMA = json.dumps({'gamma': [9.0, 9.0, 9.0]})


@pytest.mark.parametrize('args, text', [
    (['-p', "nn:='off'"], "nn='off': run {rid} announces nn 'paper-sim'"),
    (['-p', 'amplitude_um:=1.0'], 'amplitude_um=1.0: run {rid} announces amplitude_um 0.5'),
    (['-p', 'ts_s:=0.0002'], 'ts_s=0.0002: run {rid} announces ts_s 0.0001'),
    (['-p', "plant_model:='spinstand'"],
     "plant_model='spinstand': run {rid} announces plant_model 'peng'"),
    (['-p', f"nn_config_json:='{GAMMA}'"],
     'nn_config_json: run {rid} announces gamma {gamma}, expected [9.0, 9.0, 9.0]'),
])
def test_an_announcement_that_contradicts_an_expectation_exits_2(domain, procs, tmp_path,
                                                                 args, text):
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.01)
    path = tmp_path / 'run'
    procs.append(start([*recorder_command(path), *args]))
    fp = FakePlant(sc)
    try:
        end = time.monotonic() + 60
        while procs[0].poll() is None and time.monotonic() < end:
            try:
                fp.handshake(timeout=0.5)
            except TimeoutError:
                pass
    finally:
        fp.close()
    rc, _, err = stop(procs[0], timeout=30)
    assert rc == 2, err
    want = 'recorder: invalid parameter ' + text.format(
        rid=fp.run_id, gamma=list(named_config('paper-sim').gamma))
    assert invalid_lines(err) == [want], err
    assert not path.exists()  # no bag: the run never started
    assert not fp.hello_acked


def test_matching_expectations_record_the_run(domain, procs, tmp_path):
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.01)
    path = tmp_path / 'run'
    fp = FakePlant(sc)
    procs.append(start(recorder_command(path, sc, named_config('paper-sim'),
                                        run_id=fp.run_id)))
    try:
        fp.run()
    finally:
        fp.close()
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 0, err
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'complete' and rec.scenario == sc


def test_malformed_foreign_and_stale_messages_are_counted(domain, procs, tmp_path):
    """Truncated and non-finite u_linear of the pinned controller, a stale copy, a stranger's
    u_linear: each counted, none written, the recording complete and exact."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.02)
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path, timeout_s=120)))
    fp = FakePlant(sc)
    at = (0, 5, 150)
    try:
        fp.run(inject_at=at)
    finally:
        fp.close()
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 0, err
    want = {kind: sum(FakePlant.injected(k)[kind] for k in at) for kind in COUNT_KINDS}
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        _fake_values_match(rec, fp, sc.n_steps)
        for kind in COUNT_KINDS:
            assert rec.run[kind] == ({tp.U_LINEAR.name: want[kind]} if want[kind] else {}), \
                (kind, rec.run)
        assert len(rec.messages[tp.U_LINEAR.name]) == sc.n_steps
    assert f"malformed {want['malformed']}" in err and f"foreign {want['foreign']}" in err


def test_a_second_plant_mid_run_is_ignored(domain, procs, tmp_path):
    """Another plant announces its run and probes with hellos mid-run (the bug where a second
    graph made the recorder exit 2): counted as foreign, the recording complete and exact."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.02)
    path = tmp_path / 'run'
    procs.append(start(recorder_command(path, timeout_s=120)))
    fp = FakePlant(sc)
    other = SecondMaster(StepScenario(ts_s=2e-4, duration_s=0.01))
    try:
        fp.handshake()
        for k in range(sc.n_steps):
            if k == 100:
                other.probe(hellos=5)
            fp.step(k)
        fp.finish()
    finally:
        fp.close()
        other.close()
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 0, err
    assert 'another plant announces run ' + other.run_id in err
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        _fake_values_match(rec, fp, sc.n_steps)
        assert rec.run_id == fp.run_id and rec.scenario == sc
        assert rec.run['foreign'] == {tp.MEASUREMENT.name: 6, tp.PLANT_DESCRIPTION.name: 1}
        assert _descriptions(rec)[tp.PLANT_DESCRIPTION.name] == [fp.run_id]


def test_the_recorder_joins_the_run_it_is_given(domain, procs, tmp_path):
    """With ``run_id`` the recorder ignores the hellos of another run that came first."""
    sc = StepScenario(amplitude_um=0.5, nn='off', duration_s=0.01)
    path = tmp_path / 'run'
    rid = new_run_id()
    procs.append(start(recorder_command(path, run_id=rid, timeout_s=60)))
    other = SecondMaster(StepScenario(duration_s=0.01))
    fp = None
    try:
        other.probe(hellos=5)  # matched and delivered before the run the recorder wants
        fp = FakePlant(sc, run_id=rid)
        fp.run()
    finally:
        other.close()
        if fp is not None:
            fp.close()
    rc, _, err = stop(procs[0], timeout=60)
    assert rc == 0, err
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'complete' and rec.run_id == rid
    assert rec.run['foreign'] == {tp.MEASUREMENT.name: 6}
    _fake_values_match(rec, fp, sc.n_steps)


# --------------------------------------------------------------------------------------------
# with the real graph
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('nn', ['paper-sim', 'off'])
def test_real_graph_bag_equals_the_in_process_run(domain, tmp_path, nn):
    sc = StepScenario(amplitude_um=0.5, nn=nn, disturbance='full', duration_s=0.03)
    path = tmp_path / 'run'
    rid = new_run_id()
    g = Graph(sc, path, run_id=rid)  # the recorder gets bag_path only
    try:
        res = g.wait(timeout=180)
    finally:
        g.close()
    assert {k: v[0] for k, v in res.items()} == dict.fromkeys(res, 0), \
        {k: v[2][-400:] for k, v in res.items()}
    ref = simulate(sc)
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        for f in TRACE_FIELDS:
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)
        assert rec.run_id == rid and rec.scenario == sc
        assert rec.plant == {'model': 'peng', 'params': to_jsonable(
            PlantParams(ts_s=sc.ts_s, disturbance=sc.disturbance))}
        assert rec.nn_config == (named_config(nn) if nn != 'off' else None)
        assert rec.controller['kind'] == 'pid' and len(rec.controller['sos']) == 1


def test_real_graph_with_zstd_chunks_of_10_ms(domain, tmp_path):
    """The recorder's chunking and compression parameters on the real graph: zstd chunks of
    100 samples (the descriptions' own chunk first), read exactly by both readers."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.05)
    path = tmp_path / 'run'
    rid = new_run_id()
    run_scenario(sc, extra=[('recorder', recorder_command(
        path, sc, run_id=rid, compression='zstd', chunk_duration_s=0.01))],
        wait_for_recorder=True, run_id=rid, domain_id=domain)
    ref = simulate(sc)
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        np.testing.assert_array_equal(rec.trace.y, ref.y)
        np.testing.assert_array_equal(rec.trace.u_nn, ref.u_nn)
    info = hbag.inspect_mcap(path)
    assert info['chunk_compressions'] == {'zstd'}
    assert info['statistics']['chunk_count'] == 1 + sc.n_steps // 100


def test_spinstand_graph_is_recorded_like_a_section5_run(domain, tmp_path):
    """A spin-stand sine run (Table 2 NN set from its parameter file) beside a recorder with
    only bag_path: the bag holds the SpinStandScenario and what the nodes ran, and its trace
    is the stepwise reference bit for bit."""
    sc = SpinStandScenario(demand='sine', amplitude_um=0.2, frequency_hz=300.0,
                           duration_s=0.01, nn='table2-nodes235', seed=7)
    path = tmp_path / 'ss'
    run = run_scenario(sc, extra=[('recorder', recorder_command(path))],
                       wait_for_recorder=True, domain_id=domain)
    ref = stepwise_run('section6', sc)
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        assert isinstance(rec.scenario, SpinStandScenario) and rec.scenario == sc
        assert rec.plant_model == 'spinstand' and rec.run_id == run.run_id
        assert rec.plant == {'model': 'spinstand', 'params': to_jsonable(sc.plant_params())}
        assert rec.nn_config == named_config(sc.nn)
        assert rec.controller['kind'] == 'section6'
        np.testing.assert_array_equal(np.asarray(rec.controller['sos'], dtype=float),
                                      np.asarray(section6_controller(sc.ts_s).sos))
        for f in ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'weights', 'pivot',
                  'pivot_velocity'):
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)
        # the plant's own wire record says the same
        np.testing.assert_array_equal(rec.trace.y, run.trace.y)


def test_a_second_plant_started_mid_run_leaves_the_recording_intact(domain, tmp_path):
    """A real second plant on the domain while the first graph runs: it cannot start (the
    first graph's peers serve their own run) and the first recording stays exact."""
    # No long first run to outlast the second plant's start: it imports its modules in
    # advance, and the first loop is held (its controller stopped: the plant waits for
    # u_linear, the recorder runs on) from the second plant's start until it has gone.
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.5)  # 5000 samples
    path = tmp_path / 'run'
    listener = Listener()
    g = Graph(sc, path, run_id=new_run_id(), plant_timeout_s=60.0)
    gate = tmp_path / 'plant2.go'
    second = start(gated_command([PY, '-m', 'hdd_plant.plant_node', '--ros-args', '-p',
                                  'wait_for_recorder:=true', '-p', 'duration_s:=0.01', '-p',
                                  'startup_timeout_s:=20.0', '-p',
                                  f"run_id:='{new_run_id()}'"], gate))
    try:
        wait_for_file(gate.with_suffix('.imported'), second)
        listener.wait_for(300)
        g.signal(signal.SIGSTOP, ['controller'])
        try:
            gate.touch()
            rc2, _, err2 = stop(second, timeout=60)
        finally:
            g.signal(signal.SIGCONT, ['controller'])
        res = g.wait(timeout=300)
    finally:
        g.close()
        listener.close()
        if second is not None and second.poll() is None:
            stop(second, 1)
    assert {k: v[0] for k, v in res.items()} == dict.fromkeys(res, 0), \
        {k: v[2][-400:] for k, v in res.items()}
    assert rc2 == 1, err2
    assert 'plant: error: collision: another plant runs ' in err2  # it met the first one
    ref = simulate(sc)
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
    for f in TRACE_FIELDS:
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(ref, f), err_msg=f)


def test_ctrl_c_on_the_whole_graph_leaves_a_readable_bag(domain, tmp_path):
    sc = StepScenario(nn='paper-sim', duration_s=2.0)  # 20000 samples: long enough to stop
    path = tmp_path / 'run'
    listener = Listener()
    g = Graph(sc, path)
    try:
        listener.wait_for(300)
        g.signal(signal.SIGINT)  # as Ctrl-C: every process at once
        res = g.wait(timeout=120)
    finally:
        g.close()
        listener.close()
    assert res['recorder'][0] == 130, res['recorder'][2]
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'interrupted'
        # the listener saw measurement(299): the plant had ack(297)
        assert 298 <= rec.run['samples'] < sc.n_steps
        assert hbag.check_run(rec) == []
    ref = simulate(dataclasses.replace(sc, duration_s=0.05))
    n = min(500, rec.run['samples'])
    np.testing.assert_array_equal(rec.trace.y[:n], ref.y[:n])


def test_a_node_failure_leaves_a_readable_bag(domain, tmp_path):
    """The controller dies (SIGKILL) mid-run: the plant times out and exits, the recorder
    notices the plant is gone and finalises."""
    sc = StepScenario(nn='off', duration_s=2.0)
    path = tmp_path / 'run'
    listener = Listener()
    g = Graph(sc, path, plant_timeout_s=3.0)
    try:
        listener.wait_for(300)
        g.signal(signal.SIGKILL, ['controller'])
        res = g.wait(timeout=120)
    finally:
        g.close()
        listener.close()
    assert res['plant'][0] == 1
    assert res['recorder'][0] == 1, res['recorder'][2]
    rec = hbag.read_bag(path)
    assert rec.run['status'] == 'plant_lost'
    assert rec.run['samples'] >= 298
    assert hbag.check_run(rec) == []
    assert hbag.read_bag_mcap(path).run == rec.run
