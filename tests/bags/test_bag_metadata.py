"""``metadata.yaml`` of every kind of bag has the structure rosbag2 Jazzy writes (version 9).

Each bag's metadata -- unsplit, split, recovered, replay-driven -- and the ``rosbag2`` record of
each of its MCAP files are parsed with a YAML loader and compared key by key, type by type,
with two references: a bag that rosbags' ``Writer(version=9)`` writes for the same topics and
types, and the field lists of rosbag2 Jazzy's ``rosbag2_storage`` YAML code
(``include/rosbag2_storage/yaml.hpp``: ``convert<BagMetadata>``, ``convert<TopicMetadata>``,
``convert<FileInformation>``; ``src/rosbag2_storage/qos.cpp``: ``convert<rclcpp::QoS>``, which
decodes ``offered_qos_profiles`` of version 9 only from a YAML sequence).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from helpers import PY, start, stop
from rosbags.rosbag2 import StoragePlugin, Writer

from hdd_bag import bag as hbag
from hdd_bag.replay import raw_messages
from hdd_common.scenario import StepScenario
from hdd_nn.rbf import resolve_config
from hdd_studies.section5.loop import simulate

# rosbag2 Jazzy, rosbag2_storage/include/rosbag2_storage/yaml.hpp and src/.../qos.cpp
ROSBAG2_BAG_KEYS = {'version', 'storage_identifier', 'duration', 'starting_time',
                    'message_count', 'topics_with_message_count', 'compression_format',
                    'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                    'ros_distro'}
ROSBAG2_TOPIC_INFO_KEYS = {'topic_metadata', 'message_count'}
ROSBAG2_TOPIC_KEYS = {'name', 'type', 'serialization_format', 'offered_qos_profiles',
                      'type_description_hash'}
ROSBAG2_FILE_KEYS = {'path', 'starting_time', 'duration', 'message_count'}
ROSBAG2_QOS_KEYS = {'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                    'liveliness', 'liveliness_lease_duration',
                    'avoid_ros_namespace_conventions'}
# rmw/qos_string_conversions.c (what rosbag2 writes for version 9), plus rosbag2's 'unknown'
RMW_POLICY_STRINGS = {
    'history': {'system_default', 'keep_last', 'keep_all', 'unknown'},
    'reliability': {'system_default', 'reliable', 'best_effort', 'unknown', 'best_available'},
    'durability': {'system_default', 'transient_local', 'volatile', 'unknown',
                   'best_available'},
    'liveliness': {'system_default', 'automatic', 'manual_by_topic', 'unknown',
                   'best_available'},
}

SCENARIO = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.01)


def structure(x: Any) -> Any:
    """Key structure and value types of parsed YAML: mappings key by key, a sequence as the
    structures its elements have (each distinct one once), scalars by type."""
    if isinstance(x, dict):
        return {k: structure(v) for k, v in x.items()}
    if isinstance(x, list):
        out: list = []
        for s in (structure(v) for v in x):
            if s not in out:
                out.append(s)
        return out
    return type(x).__name__


def rosbags_reference(path: Path, ours: dict) -> dict:
    """``rosbag2_bagfile_information`` of a bag rosbags' version-9 writer writes with the
    topics, types, QoS and custom data keys of ``ours`` (one message per topic)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def qos(p: dict) -> Qos:
        t = {k: QosTime(p[k]['sec'], p[k]['nsec'])
             for k in ('deadline', 'lifespan', 'liveliness_lease_duration')}
        return Qos(history=QosHistory[p['history'].upper()], depth=p['depth'],
                   reliability=QosReliability[p['reliability'].upper()],
                   durability=QosDurability[p['durability'].upper()],
                   liveliness=QosLiveliness[p['liveliness'].upper()],
                   avoid_ros_namespace_conventions=p['avoid_ros_namespace_conventions'], **t)

    msgs = raw_messages(path)
    ref = Path(tempfile.mkdtemp(prefix='rosbags_', dir=path.parent)) / 'reference'
    with Writer(ref, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for t in ours['topics_with_message_count']:
            tm = t['topic_metadata']
            conn = w.add_connection(tm['name'], tm['type'], typestore=hbag.typestore(),
                                    offered_qos_profiles=[qos(p) for p in
                                                          tm['offered_qos_profiles']])
            if msgs.get(tm['name']):
                w.write(conn, *msgs[tm['name']][0])
        for k in ours['custom_data']:
            w.set_custom_data(k, '{}')
    return yaml.safe_load((ref / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def check_rosbag2_v9(info: dict, reference: dict) -> None:
    """``info`` has the structure of ``reference`` (rosbags' version-9 writer) and of
    rosbag2 Jazzy's YAML code, field by field."""
    assert structure(info) == structure(reference)
    assert info['version'] == 9 and info['ros_distro'] == 'jazzy'
    assert set(info) == ROSBAG2_BAG_KEYS
    assert {f['path'] for f in info['files']} == set(info['relative_file_paths'])
    for f in info['files']:
        assert set(f) == ROSBAG2_FILE_KEYS
    assert all(isinstance(k, str) and isinstance(v, str)
               for k, v in info['custom_data'].items())
    for t in info['topics_with_message_count']:
        assert set(t) == ROSBAG2_TOPIC_INFO_KEYS
        tm = t['topic_metadata']
        assert set(tm) == ROSBAG2_TOPIC_KEYS
        assert tm['type_description_hash'].startswith('RIHS01_')
        profiles = tm['offered_qos_profiles']
        assert isinstance(profiles, list) and profiles, tm['name']  # a sequence (qos.cpp)
        for p in profiles:
            assert set(p) == ROSBAG2_QOS_KEYS
            for k, allowed in RMW_POLICY_STRINGS.items():
                assert p[k] in allowed, (tm['name'], k, p[k])
            for k in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                assert set(p[k]) == {'sec', 'nsec'}


def check_bag(path: Path) -> None:
    """``metadata.yaml`` and the ``rosbag2`` record of every storage file of ``path``."""
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    reference = rosbags_reference(path, info)
    check_rosbag2_v9(info, reference)
    for f in hbag.bag_files(path):
        record = hbag.inspect_mcap(f)['rosbag2']
        check_rosbag2_v9(record, reference)
        # the MCAP channel metadata keeps the text of the same sequence (the ros2 profile)
        for t in record['topics_with_message_count']:
            tm = t['topic_metadata']
            assert hbag.inspect_mcap(f)['offered_qos'][tm['name']] == tm['offered_qos_profiles']
    assert hbag.check_run(hbag.read_bag(path)) == []


@pytest.fixture(scope='module')
def nn_bag(tmp_path_factory):
    tr = simulate(SCENARIO)
    path = tmp_path_factory.mktemp('meta') / 'run'
    hbag.write_trace_bag(path, tr, SCENARIO, resolve_config(SCENARIO.nn))
    return tr, path


def test_the_structure_check_tells_a_string_qos_from_a_sequence(nn_bag):
    """The comparison fails on metadata whose QoS is a YAML string (as rosbag2 would)."""
    _, path = nn_bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    reference = rosbags_reference(path, info)
    tm = info['topics_with_message_count'][0]['topic_metadata']
    tm['offered_qos_profiles'] = hbag.dump_qos([hbag.bag_qos()])
    with pytest.raises(AssertionError):
        check_rosbag2_v9(info, reference)


def test_an_in_process_bag_has_rosbag2_v9_metadata(nn_bag):
    check_bag(nn_bag[1])


@pytest.mark.slow
@pytest.mark.parametrize('split', [{'max_bag_duration_s': 0.004},
                                   {'max_bag_size_bytes': hbag.MIN_SPLIT_SIZE_BYTES}])
def test_a_split_bag_has_rosbag2_v9_metadata(tmp_path, nn_bag, split):
    tr, _ = nn_bag
    path = tmp_path / 'split'
    hbag.write_trace_bag(path, tr, SCENARIO, resolve_config(SCENARIO.nn),
                         chunk_duration_s=0.001, **split)
    assert len(hbag.bag_files(path)) > 1
    check_bag(path)


def test_a_recovered_bag_has_rosbag2_v9_metadata(tmp_path, nn_bag):
    tr, _ = nn_bag
    src = tmp_path / 'src'
    hbag.write_trace_bag(src, tr, SCENARIO, resolve_config(SCENARIO.nn), chunk_duration_s=0.001)
    cut = tmp_path / 'cut'
    cut.mkdir()
    data = (src / 'src.mcap').read_bytes()
    (cut / 'cut.mcap').write_bytes(data[:len(data) * 2 // 3])  # no summary, no metadata.yaml
    out = tmp_path / 'recovered'
    r = hbag.recover_bag(cut, out)
    assert 0 < r.samples < SCENARIO.n_steps
    check_bag(out)


@pytest.mark.graph
def test_a_replay_driven_bag_has_rosbag2_v9_metadata(tmp_path, nn_bag):
    _, path = nn_bag
    src = tmp_path / 'src'
    shutil.copytree(path, src)
    out = tmp_path / 'driven'
    rc, text, err = stop(start([PY, 'scripts/replay.py', str(src), '--drive', 'nn', '--out',
                                str(out)]), 180)
    assert rc == 0, err
    check_bag(out)
