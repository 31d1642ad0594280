"""Bags split into several ``.mcap`` files by size or simulated duration, as rosbag2 splits:
both readers give the unsplit bag's trace bit for bit, ``metadata.yaml`` lists the files as
rosbag2 Jazzy does, each file is a complete MCAP alone, and an unfinished split bag -- the
recorder SIGKILLed mid-run -- is recovered with every sample the chunk bound allows and the
run's ``ignored``/``foreign``/``malformed`` counts."""

from __future__ import annotations

import shutil
import signal
import struct

import numpy as np
import pytest
import yaml
from helpers import private_domain, start, stop
from helpers.fakes import FakePlant
from mcap.reader import make_reader

from hdd_bag import bag as hbag
from hdd_bag.recorder_node import recorder_command
from hdd_bag.replay import raw_messages
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.scenario import StepScenario
from hdd_common.stamps import NS_PER_S, ns_to_step, step_to_ns
from hdd_nn.rbf import resolve_config
from hdd_studies.section5.loop import simulate

READERS = (hbag.read_bag, hbag.read_bag_mcap)
SCENARIO = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.1)  # 1000 samples
CHUNK_S = 0.005  # 50 samples per chunk
SPLITS = {'size': {'max_bag_size_bytes': 65536}, 'duration': {'max_bag_duration_s': 0.02}}
TRACE_FIELDS = ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot', 'pivot_velocity',
                'weights')
COUNT_KINDS = hbag.COUNT_KINDS


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """The in-process run written unsplit, split by size and split by duration."""
    tmp = tmp_path_factory.mktemp('split')
    tr = simulate(SCENARIO)
    cfg = resolve_config(SCENARIO.nn)
    out = {}
    for name, split in (('unsplit', {}), *SPLITS.items()):
        out[name] = hbag.write_trace_bag(tmp / name, tr, SCENARIO, cfg, run_id='split',
                                         chunk_duration_s=CHUNK_S, **split)
    return tr, out


def _summary_start(f) -> int:
    """Offset of a finalised MCAP file's summary (= end of its data section), from its
    footer."""
    data = f.read_bytes()
    return struct.unpack_from('<Q', data, len(data) - 8 - 20)[0]


def test_an_unsplit_bag_keeps_one_file_named_after_the_bag(bags):
    _, b = bags
    path = b['unsplit']
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'unsplit.mcap']
    assert hbag.bag_files(path) == [path / 'unsplit.mcap']


@pytest.mark.slow
@pytest.mark.parametrize('kind', list(SPLITS))
def test_a_split_bag_reads_as_the_unsplit_one_bit_for_bit(bags, kind):
    tr, b = bags
    path = b[kind]
    files = hbag.bag_files(path)
    assert [f.name for f in files] == [f'{kind}_{i}.mcap' for i in range(len(files))]
    assert len(files) >= 4
    ref = hbag.read_bag(b['unsplit'])
    for read in READERS:
        rec = read(path)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        assert rec.run == ref.run and rec.custom_data == ref.custom_data
        assert rec.msgtypes == ref.msgtypes
        for f in TRACE_FIELDS:
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(tr, f), err_msg=f)
        for t in ref.messages:
            assert rec.log_times_ns(t).tolist() == ref.log_times_ns(t).tolist(), t
    # the replay's raw reader: the same bytes in the same order
    assert raw_messages(path) == raw_messages(b['unsplit'])


@pytest.mark.slow
@pytest.mark.parametrize('kind', list(SPLITS))
def test_metadata_lists_every_file_with_its_own_counts_and_times(bags, kind):
    _, b = bags
    path = b[kind]
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    names = sorted((p.name for p in path.glob('*.mcap')),
                   key=lambda n: int(n.rsplit('_', 1)[1].split('.')[0]))
    assert info['relative_file_paths'] == names
    assert [f['path'] for f in info['files']] == names
    assert sum(f['message_count'] for f in info['files']) == info['message_count']
    unsplit = yaml.safe_load((b['unsplit'] / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert info['message_count'] == unsplit['message_count']
    assert info['topics_with_message_count'] == unsplit['topics_with_message_count']
    bound = SPLITS[kind]
    for i, entry in enumerate(info['files']):
        f = path / entry['path']
        with open(f, 'rb') as fh:  # each file alone: a complete, indexed MCAP
            r = make_reader(fh)
            s = r.get_summary()
            st = s.statistics
            rosbag2 = [m for m in r.iter_metadata() if m.name == 'rosbag2']
        assert st.message_count == entry['message_count']
        assert st.message_start_time == entry['starting_time']['nanoseconds_since_epoch']
        assert st.message_end_time - st.message_start_time == entry['duration']['nanoseconds']
        # every channel registered so far is registered again in each new file (the run end,
        # written last, gets its channel in the last file)
        chans = {ch.topic for ch in s.channels.values()}
        assert {t.name for t in (*hbag.per_sample_topics(True), *tp.DESCRIPTION_TOPICS)} \
            <= chans <= {t['topic_metadata']['name'] for t in info['topics_with_message_count']}
        assert len(rosbag2) == 1
        own = yaml.safe_load(rosbag2[0].metadata['serialized_metadata'])
        assert own['relative_file_paths'] == names[:i + 1]  # the bag as of this file's end
        last = i == len(info['files']) - 1
        assert own['custom_data'][hbag.KEY_SCENARIO] == info['custom_data'][hbag.KEY_SCENARIO]
        assert (own['custom_data'] == info['custom_data']) == last
        alone = hbag.read_bag_mcap(f)  # the independent reader takes a file alone
        assert len(alone.messages[tp.MEASUREMENT.name]) == st.channel_message_counts[
            next(c for c, ch in s.channels.items() if ch.topic == tp.MEASUREMENT.name)]
        if 'max_bag_duration_s' in bound:
            assert entry['duration']['nanoseconds'] < bound['max_bag_duration_s'] * NS_PER_S
        elif not last:  # split at the first sample at which the chunks reach the bound
            # (then the rosbag2 record, the data end and the summary)
            data = next(m.offset for m in s.metadata_indexes if m.name == 'rosbag2')
            assert bound['max_bag_size_bytes'] <= data <= bound['max_bag_size_bytes'] + 2048
            assert _summary_start(f) > data
    # bag.py info shows every file and sums the chunks
    bi = hbag.bag_info(path)
    assert bi['files'] == names and len(bi['file_info']) == len(names)
    assert bi['chunk_count'] == sum(x['chunk_count'] for x in bi['file_info'])
    assert bi['size_bytes'] == sum((path / n).stat().st_size for n in names)
    text = hbag.format_bag_info(bi)
    assert all(n in text for n in names)


def _write_until(path, tr, desc, crash_at, copy_to, counts_at, **split):
    """Write the run as the recorder does, count a foreign message at each sample of
    ``counts_at``, and copy the bag directory as it is on disk just after sample ``crash_at``
    (what a SIGKILL would leave); return the counts so far and the first sample of the open
    chunk then (the samples before it are on disk)."""
    ts = SCENARIO.ts_s
    want = {}
    with hbag.RunBagWriter(path, desc, chunk_duration_s=CHUNK_S, **split) as w:
        for name, data in hbag.describe_run(SCENARIO, resolve_config(SCENARIO.nn),
                                            run_id='split')[0]:
            w.write_raw(name, data)
        w.flush()
        for k in range(tr.step.size):
            s = divmod(step_to_ns(k, ts), NS_PER_S)
            if k in counts_at:
                w.count('foreign', tp.U_LINEAR.name)
            w.write_raw(tp.MEASUREMENT.name, wire.MEASUREMENT.encode(*s, float(tr.y[k]),
                                                                     float(tr.d[k])))
            w.write_raw(tp.CLOCK.name, wire.CLOCK.encode(*s))
            w.write_raw(tp.U_LINEAR.name, wire.CONTROL.encode(*s, float(tr.u_linear[k])))
            w.write_raw(tp.U_NN.name, wire.CONTROL.encode(*s, float(tr.u_nn[k])))
            w.write_raw(tp.NN_STATE.name, wire.NN_STATE.encode(
                *s, float(tr.f_hat[k]), [float(x) for x in tr.weights[k]]))
            w.write_raw(tp.PLANT_TRUTH.name, wire.PLANT_TRUTH.encode(
                *s, float(tr.pivot[k]), float(tr.pivot_velocity[k]), float(tr.f_true[k])))
            if k == crash_at:
                shutil.copytree(path, copy_to)
                want = {kind: dict(getattr(w, kind)) for kind in COUNT_KINDS}
                on_disk = ns_to_step(w.storage.open_chunk_start_ns, ts)
    return want, on_disk


@pytest.mark.slow
@pytest.mark.parametrize('kind', list(SPLITS))
def test_an_unfinished_split_bag_is_recovered_whole_files_and_whole_chunks(tmp_path, kind):
    """The image of a split bag mid-run: complete files and a cut one; recovered, every
    sample of every closed chunk, the counts as of the last closed chunk."""
    tr = simulate(SCENARIO)
    _, desc = hbag.describe_run(SCENARIO, resolve_config(SCENARIO.nn),
                                run_id='split')
    crash_at = 734  # in the middle of a chunk, in the fourth or a later file
    per_chunk = round(CHUNK_S / SCENARIO.ts_s)
    counts_at = (3, 260, 690)  # all before the last closed chunk (700)
    img = tmp_path / 'image' / 'b'  # the directory as the writer left it, files b_0.mcap, ...
    img.parent.mkdir()
    want, on_disk = _write_until(tmp_path / 'b', tr, desc, crash_at, img, counts_at,
                                 **SPLITS[kind])
    assert crash_at + 1 - per_chunk <= on_disk <= crash_at
    assert want == {'ignored': {}, 'foreign': {tp.U_LINEAR.name: 3}, 'malformed': {}}
    files = sorted(img.glob('*.mcap'))
    assert not (img / 'metadata.yaml').exists() and len(files) >= 4
    for read in READERS:
        with pytest.raises(hbag.UnfinishedBagError, match='scripts/bag.py recover'):
            read(img)
    # every file but the open one is complete
    for i in range(len(files) - 1):
        hbag.check_mcap_file(img / f'b_{i}.mcap')
    with pytest.raises(hbag.UnfinishedBagError):
        hbag.check_mcap_file(img / f'b_{len(files) - 1}.mcap')
    r = hbag.recover_bag(img, tmp_path / 'recovered')
    assert r.files == len(files)
    assert r.samples == on_disk  # every sample of every closed chunk
    assert r.counts == want
    for read in READERS:
        rec = read(r.path)
        assert rec.run['status'] == 'recovered' and hbag.check_run(rec) == []
        assert rec.run['samples'] == r.samples and rec.run['extra']['counts_recovered']
        for k in COUNT_KINDS:
            assert rec.run[k] == want[k], k
        for f in TRACE_FIELDS:
            np.testing.assert_array_equal(getattr(rec.trace, f), getattr(tr, f)[:r.samples],
                                          err_msg=f)


@pytest.mark.graph
def test_sigkilled_recorder_on_a_split_bag_keeps_acked_samples_and_counts(tmp_path):
    """The real recorder, chunks of 50 samples, files of 200 samples, SIGKILLed mid-run
    after malformed, stale and foreign u_linear messages: recovered, every acknowledged
    sample but at most one chunk's (+ 1), and the counts."""
    sc = StepScenario(nn='paper-sim', duration_s=0.08)  # 800 samples
    per_chunk = round(CHUNK_S / sc.ts_s)
    path = tmp_path / 'run'
    inject = (0, 5, 250)
    with private_domain():
        rec_proc = start(recorder_command(path, timeout_s=120, chunk_duration_s=CHUNK_S,
                                          max_bag_duration_s=0.02))
        fp = FakePlant(sc)
        try:
            fp.handshake(timeout=120)
            for k in range(sc.n_steps):
                fp.step(k, timeout=120, inject=k in inject)
                if k == 576:  # ack(575) is in: a sample in the middle of a chunk
                    break
            rec_proc.send_signal(signal.SIGKILL)
            rec_proc.wait(timeout=60)
            acked = fp.acks[-1] + 1
        finally:
            fp.close()
            if rec_proc.poll() is None:
                stop(rec_proc, timeout=1.0)
    assert rec_proc.returncode == -signal.SIGKILL
    assert acked >= 576 and fp.acks == list(range(acked))
    names = sorted(p.name for p in path.iterdir())
    assert names == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']  # 200 samples a file
    r = hbag.recover_bag(path, tmp_path / 'recovered')
    print(f'acknowledged {acked}, recovered {r.samples} from {r.files} files, '
          f'{r.chunks} chunks; {r.lost_bytes} bytes lost; counts {r.counts}')
    assert 0 <= acked - r.samples <= per_chunk + 1, (acked, r.samples)
    assert r.samples >= 400  # the two complete files at least
    want = {kind: sum(FakePlant.injected(k)[kind] for k in inject) for kind in COUNT_KINDS}
    for read in READERS:
        rec = read(r.path)
        assert rec.run['status'] == 'recovered' and hbag.check_run(rec) == []
        assert rec.run_id == fp.run_id and rec.scenario == sc
        assert len(rec.messages[tp.RECORDER_ACK.name]) == r.samples
        for kind in COUNT_KINDS:
            assert rec.run[kind] == ({tp.U_LINEAR.name: want[kind]} if want[kind] else {}), \
                (kind, rec.run)
        tr = rec.trace  # (a row more if a sample's later messages were cut: not complete)
        assert r.samples <= len(tr.y) <= r.samples + 1
        for c in ('y', 'd', 'u_linear', 'u_nn', 'f_hat', 'pivot', 'f_true'):
            np.testing.assert_array_equal(getattr(tr, c)[:r.samples],
                                          fp.values[c][:r.samples], err_msg=c)


@pytest.mark.parametrize('size, duration', [(-1, 0.0), (100, 0.0), (1.5, 0.0), (0, -0.5),
                                            (0, float('nan')), (0, float('inf'))])
def test_bad_split_values_are_refused_naming_the_value(tmp_path, size, duration):
    _, desc = hbag.describe_run(SCENARIO)
    with pytest.raises(ValueError, match='max_bag_(size_bytes|duration_s) must be 0') as e:
        hbag.RunBagWriter(tmp_path / 'b', desc, max_bag_size_bytes=size,
                          max_bag_duration_s=duration)
    assert repr(size if 'size' in str(e.value) else duration) in str(e.value)
    assert not (tmp_path / 'b').exists()
