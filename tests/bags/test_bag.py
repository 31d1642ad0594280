"""Bag writing and reading without a ROS graph: format, three readers, configuration, checks."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.serialization import deserialize_message

from hdd_bag import bag as hbag
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.describe import config_to_json
from hdd_common.jsonable import to_jsonable
from hdd_common.scenario import StepScenario
from hdd_common.stamps import step_to_ns, step_to_sec_nanosec
from hdd_nn.rbf import named_config, resolve_config
from hdd_plant.model import PlantParams
from hdd_plant.spinstand import SpinStandScenario
from hdd_ros.qos import message_type
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.loops import stepwise_run

TRACE_FIELDS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot',
                'pivot_velocity', 'weights')
DESCRIPTIONS = {t.name for t in tp.DESCRIPTION_TOPICS}


@pytest.fixture(scope='module')
def nn_run(tmp_path_factory):
    """A short NN run of the in-process loop written as a bag."""
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.02)
    tr = simulate(sc)
    path = tmp_path_factory.mktemp('bags') / 'nn_run'
    hbag.write_trace_bag(path, tr, sc, resolve_config(sc.nn), run_id='run-1')
    return sc, tr, path


def _three_samples() -> tuple[StepScenario, hbag.RunDescription]:
    sc = StepScenario(duration_s=0.0003, step_time_s=0.0)  # 3 samples
    _, desc = hbag.describe_run(sc, None, run_id='r3')
    return sc, desc


def test_the_bags_messages_are_what_rclpy_decodes(nn_run):
    """Every message in the bag is the graph's own type: rclpy (the generated hdd_interfaces
    classes) decodes the stored bytes to the run's values."""
    from hdd_bag.replay import raw_messages

    sc, tr, path = nn_run
    raw = raw_messages(path)
    for name in (tp.MEASUREMENT.name, tp.U_NN.name, tp.NN_STATE.name, tp.PLANT_TRUTH.name):
        cls = message_type(hbag.TOPICS_BY_NAME[name])
        for k, (t_ns, data) in enumerate(raw[name]):
            m = deserialize_message(data, cls)
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == step_to_sec_nanosec(
                k, sc.ts_s) and t_ns == step_to_ns(k, sc.ts_s)
            if name == tp.MEASUREMENT.name:
                assert (m.y_um, m.d_um) == (tr.y[k], tr.d[k])
            elif name == tp.U_NN.name:
                assert m.u_v == tr.u_nn[k]
            elif name == tp.NN_STATE.name:
                assert m.f_hat_v == tr.f_hat[k] and list(m.weights_v) == list(tr.weights[k])
            else:
                assert (m.pivot_um, m.pivot_velocity_um_s, m.f_true_v) == (
                    tr.pivot[k], tr.pivot_velocity[k], tr.f_true[k])
    (t_ns, data), = raw[tp.RUN_END.name]
    end = deserialize_message(data, message_type(tp.RUN_END))
    assert (end.run_id, end.samples) == ('run-1', sc.n_steps)
    assert t_ns == step_to_ns(sc.n_steps - 1, sc.ts_s)
    (_, data), = raw[tp.NN_DESCRIPTION.name]
    nd = deserialize_message(data, message_type(tp.NN_DESCRIPTION))
    assert nd.run_id == 'run-1' and nd.name == 'paper-sim'
    assert json.loads(nd.config_json) == to_jsonable(named_config('paper-sim'))


def test_new_bag_path_is_refused_if_it_exists(tmp_path):
    (tmp_path / 'old').mkdir()
    with pytest.raises(hbag.BagPathError, match='exists already'):
        hbag.check_new_bag_path(tmp_path / 'old')
    with pytest.raises(hbag.BagPathError, match='does not exist'):
        hbag.check_new_bag_path(tmp_path / 'no' / 'such' / 'bag')
    assert hbag.check_new_bag_path(tmp_path / 'new') == tmp_path / 'new'
    with pytest.raises(hbag.BagPathError):
        hbag.RunBagWriter(tmp_path / 'old', _three_samples()[1])
    assert list((tmp_path / 'old').iterdir()) == []


@pytest.mark.parametrize('reader', [hbag.read_bag, hbag.read_bag_mcap])
def test_both_readers_give_back_the_trace_exactly(nn_run, reader):
    sc, tr, path = nn_run
    rec = reader(path)
    assert rec.scenario == sc and rec.plant_model == 'peng' and rec.run_id == 'run-1'
    assert rec.nn_config == named_config('paper-sim')
    assert rec.plant == {'model': 'peng', 'params': to_jsonable(PlantParams(
        ts_s=sc.ts_s, disturbance=sc.disturbance))}
    assert rec.controller['kind'] == 'pid' and rec.controller['ts_s'] == sc.ts_s
    assert rec.run['status'] == 'complete' and rec.run['samples'] == sc.n_steps
    for f in TRACE_FIELDS:
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(tr, f), err_msg=f)
    assert hbag.check_run(rec) == []
    n = sc.n_steps
    want_types = {t.name: t.type for t in (*tp.PER_SAMPLE_TOPICS, tp.RUN_END,
                                           *tp.DESCRIPTION_TOPICS)}
    assert rec.msgtypes == want_types
    for name in want_types:
        items = rec.messages[name]
        assert len(items) == (n if name not in DESCRIPTIONS | {tp.RUN_END.name} else 1)
    for t in tp.PER_SAMPLE_TOPICS:
        want = np.array([step_to_ns(k, sc.ts_s) for k in range(n)])
        np.testing.assert_array_equal(rec.stamps_ns(t.name), want)
        np.testing.assert_array_equal(rec.log_times_ns(t.name), want)
    end = rec.messages[tp.RUN_END.name][0][1]
    assert (end.run_id, int(end.samples)) == ('run-1', n)
    state = rec.messages[tp.NN_STATE.name][0][1]
    assert len(state.weights_v) == 3
    plant = rec.messages[tp.PLANT_DESCRIPTION.name][0][1]
    assert (plant.run_id, plant.plant_model, int(plant.n_samples), bool(plant.use_nn)) == (
        'run-1', 'peng', n, True)


def test_a_plain_rosbags_reader_decodes_with_the_msg_texts_registered(nn_run):
    """A rosbags user who registers the package's .msg texts on a Jazzy typestore (not the
    definitions in the bag) decodes every message."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    sc, tr, path = nn_run
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in wire.msg_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    got: dict[str, list] = {}
    with Reader(path) as r:
        for conn, _, raw in r.messages():
            got.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert [m.y_um for m in got[tp.MEASUREMENT.name]] == list(tr.y)
    assert [m.u_v for m in got[tp.U_LINEAR.name]] == list(tr.u_linear)
    np.testing.assert_array_equal([m.weights_v for m in got[tp.NN_STATE.name]], tr.weights)
    assert [m.clock.nanosec for m in got[tp.CLOCK.name]] == [
        step_to_sec_nanosec(k, sc.ts_s)[1] for k in range(sc.n_steps)]
    assert got[tp.CONTROLLER_DESCRIPTION.name][0].kind == 'pid'


def test_bag_has_what_ros2_bag_needs(nn_run):
    sc, _, path = nn_run
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', f'{path.name}.mcap']
    info = hbag.inspect_mcap(path)
    assert info['profile'] == 'ros2'
    assert info['schema_encodings'] == {'ros2msg'}
    assert info['message_encodings'] == {'cdr'}
    # the schema is the package's .msg text, then the definitions it uses
    for name, text in wire.msg_definitions().items():
        if name in info['schemas']:
            schema = info['schemas'][name]
            assert schema.startswith(text), name
            assert '\nMSG: std_msgs/Header\n' in schema
            assert '\nMSG: builtin_interfaces/Time\n' in schema
    topics = {t.name for t in (*tp.PER_SAMPLE_TOPICS, tp.RUN_END, *tp.DESCRIPTION_TOPICS)}
    assert set(info['channel_metadata_keys']) == topics
    assert all(v == ['offered_qos_profiles', 'topic_type_hash']
               for v in info['channel_metadata_keys'].values())
    latched = {t.name for t in tp.LATCHED_TOPICS}
    for name, profiles in info['offered_qos'].items():
        assert profiles and profiles[0]['reliability'] == 'reliable', name
        assert profiles[0]['durability'] == ('transient_local' if name in latched
                                             else 'volatile')
    st = info['statistics']
    n = sc.n_steps
    total = 6 * n + 1 + 3
    assert st['message_count'] == total
    assert st['channel_message_counts'] == {
        t: (1 if t in latched else n) for t in topics}
    assert st['message_start_time'] == 0
    assert st['message_end_time'] == step_to_ns(n - 1, sc.ts_s)
    assert st['chunk_count'] >= 1 and info['chunk_indexes'] == st['chunk_count']
    assert set(info['message_indexed_topics']) == topics
    # one rosbag2 record, last; before it the writer's counts records (after chunks)
    assert info['metadata_indexes'][-1] == 'rosbag2'
    assert set(info['metadata_indexes'][:-1]) == {hbag.PROGRESS_RECORD}
    rb = info['rosbag2']
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert rb == meta
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['ros_distro'] == 'jazzy'
    hashes_meta = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
                   for t in meta['topics_with_message_count']}
    assert info['topic_type_hash'] == hashes_meta
    assert meta['relative_file_paths'] == [f'{path.name}.mcap']
    assert meta['message_count'] == total
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == st['channel_message_counts']
    # the type hashes are rosidl's (share/hdd_interfaces/msg/<Name>.json of the build)
    share = Path(sys.prefix) / 'share' / 'hdd_interfaces' / 'msg'
    for t in meta['topics_with_message_count']:
        tm = t['topic_metadata']
        assert tm['serialization_format'] == 'cdr'
        assert tm['type_description_hash'].startswith('RIHS01_')
        if tm['type'].startswith('hdd_interfaces/'):
            desc = json.loads((share / f"{tm['type'].rsplit('/', 1)[1]}.json").read_text())
            hashes = {h['type_name']: h['hash_string'] for h in desc['type_hashes']}
            assert tm['type_description_hash'] == hashes[tm['type']], tm['type']
    custom = meta['custom_data']
    assert custom[hbag.KEY_FORMAT] == hbag.BAG_FORMAT
    assert json.loads(custom[hbag.KEY_SCENARIO]) == {**dataclasses.asdict(sc),
                                                     'plant_model': 'peng'}
    assert json.loads(custom[hbag.KEY_RUN_ID]) == 'run-1'
    assert json.loads(custom[hbag.KEY_PLANT])['model'] == 'peng'
    assert json.loads(custom[hbag.KEY_CONTROLLER])['kind'] == 'pid'
    assert json.loads(custom[hbag.KEY_NN_CONFIG]) == to_jsonable(named_config('paper-sim'))
    run = json.loads(custom[hbag.KEY_RUN])
    assert {k: run[k] for k in ('ignored', 'foreign', 'malformed')} == {
        'ignored': {}, 'foreign': {}, 'malformed': {}}


def test_run_without_nn_has_no_nn_topics(tmp_path):
    sc = StepScenario(amplitude_um=1.0, disturbance='none', duration_s=0.005)
    tr = simulate(sc)
    hbag.write_trace_bag(tmp_path / 'b', tr, sc, None)
    rec = hbag.read_bag(tmp_path / 'b')
    assert tp.U_NN.name not in rec.messages and tp.NN_STATE.name not in rec.messages
    assert tp.NN_DESCRIPTION.name not in rec.messages
    assert rec.nn_config is None and not rec.nn_on and rec.scenario == sc
    assert rec.trace.weights.shape == (sc.n_steps, 0)
    np.testing.assert_array_equal(rec.trace.u_nn, 0.0)
    np.testing.assert_array_equal(rec.trace.y, tr.y)
    assert hbag.check_run(rec) == []


@pytest.mark.parametrize('reader', [hbag.read_bag, hbag.read_bag_mcap])
def test_a_spinstand_run_reads_back_as_a_spinstand_scenario(tmp_path, reader):
    sc = SpinStandScenario(demand='sine', frequency_hz=500.0, duration_s=0.004,
                           nn='table2-node5', seed=3)
    tr = stepwise_run('section6', sc)
    hbag.write_trace_bag(tmp_path / 'ss', tr, sc, named_config(sc.nn))
    rec = reader(tmp_path / 'ss')
    assert isinstance(rec.scenario, SpinStandScenario) and rec.scenario == sc
    assert rec.plant_model == 'spinstand'
    assert rec.plant == {'model': 'spinstand', 'params': to_jsonable(sc.plant_params())}
    assert rec.controller['kind'] == 'section6'
    for f in ('y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'weights', 'pivot'):
        np.testing.assert_array_equal(getattr(rec.trace, f), getattr(tr, f), err_msg=f)
    assert hbag.check_run(rec) == []


def test_scenario_dicts_give_back_their_class():
    step = StepScenario(amplitude_um=0.1, nn='paper-sim')
    spin = SpinStandScenario(demand='step', amplitude_um=0.1, step_time_s=0.001)
    for sc in (step, spin):
        d = json.loads(config_to_json(hbag.scenario_dict(sc)))
        assert hbag.scenario_from_dict(d) == sc and type(hbag.scenario_from_dict(d)) is type(sc)
    d = hbag.scenario_dict(step)
    assert d['plant_model'] == 'peng'
    assert hbag.scenario_from_dict({**hbag.scenario_dict(spin), 'plant_model': 'replay',
                                    'source_plant_model': 'spinstand'}) == spin
    with pytest.raises(ValueError, match='unknown plant_model'):
        hbag.scenario_from_dict({'plant_model': 'vcm'})
    assert hbag.scenario_from_dict(None) is None


def test_writer_tracks_samples_and_refuses_gaps(tmp_path):
    sc, desc = _three_samples()
    w = hbag.RunBagWriter(tmp_path / 'b', desc).open()
    meas = [wire.MEASUREMENT.encode(*step_to_sec_nanosec(k, sc.ts_s), 0.5, 1.0)
            for k in range(3)]
    ctrl = [wire.CONTROL.encode(*step_to_sec_nanosec(k, sc.ts_s), 0.25) for k in range(3)]
    truth = [wire.PLANT_TRUTH.encode(*step_to_sec_nanosec(k, sc.ts_s), 0.0, 0.0, 0.0)
             for k in range(3)]
    assert w.write_raw(tp.MEASUREMENT.name, wire.MEASUREMENT.hello('r3', 0)) == []
    assert w.write_raw(tp.MEASUREMENT.name, meas[0]) == []
    assert w.write_raw(tp.U_LINEAR.name, ctrl[0]) == []
    assert w.write_raw(tp.PLANT_TRUTH.name, truth[0]) == []
    assert w.write_raw(tp.CLOCK.name, wire.CLOCK.encode(0, 0)) == [0]
    with pytest.raises(hbag.SampleOrderError, match='expected sample 1'):
        w.write_raw(tp.MEASUREMENT.name, meas[2])
    with pytest.raises(hbag.SampleOrderError, match='expected sample 1'):
        w.write_raw(tp.U_LINEAR.name, ctrl[0])
    far = wire.CONTROL.encode(*step_to_sec_nanosec(3, sc.ts_s), 0.25)
    assert not w.accepts(tp.U_LINEAR.name, wire.CONTROL.decode(far))  # beyond the run
    off_grid = wire.CONTROL.encode(0, 100_001, 0.25)
    assert not w.accepts(tp.U_LINEAR.name, wire.CONTROL.decode(off_grid))
    assert w.accepts(tp.U_LINEAR.name, wire.CONTROL.decode(ctrl[1]))
    with pytest.raises(ValueError, match='not a topic'):
        w.write_raw('/elsewhere', meas[1])
    with pytest.raises(wire.WireError):
        w.write_raw(tp.U_LINEAR.name, ctrl[1][:9])
    with pytest.raises(ValueError, match='unknown frame_id'):
        w.write_raw(tp.U_LINEAR.name, wire.CONTROL.encode(0, 100_000, 0.25, frame_id='x'))
    assert w.status() == 'interrupted'
    w.count('ignored', tp.U_LINEAR.name, 2)
    w.close()
    rec = hbag.read_bag(tmp_path / 'b')
    assert rec.run['status'] == 'interrupted' and rec.run['samples'] == 1
    assert rec.run['ignored'] == {tp.U_LINEAR.name: 2}
    assert len(rec.messages[tp.MEASUREMENT.name]) == 1  # the hello was not written


def test_writer_finalises_on_an_exception(tmp_path):
    sc, desc = _three_samples()
    with pytest.raises(RuntimeError), hbag.RunBagWriter(tmp_path / 'b', desc) as w:
        w.write_values(tp.MEASUREMENT.name, 0, 0, 0.0, 0.0)
        raise RuntimeError('boom')
    rec = hbag.read_bag(tmp_path / 'b')
    assert rec.run['status'] == 'error' and rec.scenario == sc
    assert len(hbag.read_bag_mcap(tmp_path / 'b').messages[tp.MEASUREMENT.name]) == 1


def test_a_bag_of_no_run(tmp_path):
    with hbag.RunBagWriter(tmp_path / 'b') as w:
        w.close('timeout')
    rec = hbag.read_bag(tmp_path / 'b')
    assert rec.scenario is None and rec.run_id is None and rec.plant_model is None
    assert rec.run['status'] == 'timeout' and hbag.check_run(rec) == []
    with pytest.raises(ValueError, match='holds no run'):
        _ = rec.trace


def test_a_bag_of_the_old_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="format 'hdd_servo/1'"):
        hbag._config_from_custom({hbag.KEY_FORMAT: 'hdd_servo/1', hbag.KEY_SCENARIO: '{}'},
                                 tmp_path)


def test_nn_config_round_trips_exactly():
    cfg = dataclasses.replace(named_config('table2-nodes235'), law='printed')
    back = hbag.nn_config_from_dict(json.loads(config_to_json(cfg)))
    assert back == cfg
    assert hbag.nn_config_from_dict(None) is None


def test_check_run_reports_problems(nn_run, tmp_path):
    sc, _, path = nn_run
    rec = hbag.read_bag(path)
    del rec.messages[tp.U_LINEAR.name][5]
    problems = hbag.check_run(rec)
    assert any('u_linear' in p and 'not 0..' in p for p in problems)
    rec = hbag.read_bag(path)
    rec.messages[tp.RUN_END.name].clear()
    assert any('run end' in p for p in hbag.check_run(rec))
    rec = hbag.read_bag(path)
    rec.custom_data[hbag.KEY_RUN_ID] = json.dumps('another')
    problems = hbag.check_run(rec)
    assert any('description of run' in p for p in problems)
    assert any('run end' in p for p in problems)
