"""What a bag says about itself: ``metadata.yaml`` (rosbag2 Jazzy, version 9) and the run's
records in its ``custom_data``.

``metadata.yaml`` holds ``rosbag2_bagfile_information`` exactly as rosbag2 Jazzy writes it
(:func:`bagfile_information`; the same YAML is the MCAP ``rosbag2`` record of every storage
file). Its ``custom_data`` carries the run's configuration, every value a JSON text, taken from
what the run's nodes announced (``hdd_interfaces/msg/*Description``, see
:mod:`hdd_common.describe`), never from a recorder's parameters:

``hdd_servo.format``
    :data:`BAG_FORMAT`.
``hdd_servo.run_id``
    The run id the plant announced.
``hdd_servo.scenario``
    The scenario dataclass's fields (``StepScenario`` or ``SpinStandScenario``) with
    ``plant_model`` and ``nn`` = the NN's configuration name (``'off'`` without the NN).
``hdd_servo.plant``
    ``model`` and ``params`` (every field of the plant's parameter dataclass).
``hdd_servo.controller``
    The controller's description: ``kind``, ``ts_s``, the PID gains, ``sos``.
``hdd_servo.nn_config``
    The add-on configuration's fields (``null`` when the add-on is off).
``hdd_servo.run``
    How the recording ended: ``status`` (one of :data:`RUN_STATUSES`), ``samples`` (samples
    whose every per-sample message is in the bag), ``expected_samples``, ``topics`` (the
    per-sample topics the run produces), ``counts``, per topic the messages ``ignored``,
    ``foreign`` and ``malformed`` (never written), the ``recorder`` and free-form ``extra``.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hdd_bag.errors import BagReadError, one_line, unfinished_error
from hdd_common import registry
from hdd_common import topics as tp
from hdd_common.describe import RunDescription
from hdd_common.jsonable import to_jsonable

BAG_FORMAT = 'hdd_servo/2'
KEY_FORMAT = 'hdd_servo.format'
KEY_RUN_ID = 'hdd_servo.run_id'
KEY_RUN_TOKEN = 'hdd_servo.run_token'
KEY_SCENARIO = 'hdd_servo.scenario'
KEY_PLANT = 'hdd_servo.plant'
KEY_CONTROLLER = 'hdd_servo.controller'
KEY_NN_CONFIG = 'hdd_servo.nn_config'
KEY_RUN = 'hdd_servo.run'

RUN_STATUSES = ('complete', 'interrupted', 'timeout', 'plant_lost', 'collision', 'error',
                'recovered')
"""``complete``: the run end arrived and every sample is in the bag; ``interrupted``: SIGINT or
SIGTERM; ``timeout``: nothing arrived for the recorder's timeout; ``plant_lost``: the plant's
publisher vanished; ``collision``: the plant stopped the run because a second peer answered it
(``hdd_lockstep.pairing``); ``error``: the recording (or a replay drive) failed; the bag is still
finalised, and the analysis refuses it; ``recovered``: rebuilt by :func:`recover_bag` from an
unfinished bag (``samples``: those whose every message survived)."""

REPLAY_MODEL = 'replay'
"""``plant_model`` of an open-loop add-on drive (``replay.py --drive nn``), whose y is another
run's; every other bag's is a registered plant model."""

COUNT_KINDS = tp.COUNT_KINDS



def dump_yaml(data: Any) -> str:
    """Block-style YAML of plain data (the writer of ``metadata.yaml`` and the QoS texts)."""
    from io import StringIO

    from ruamel.yaml import YAML
    y = YAML(typ='safe')
    y.default_flow_style = False
    s = StringIO()
    y.dump(data, s)
    return s.getvalue()


ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9


def bagfile_information(files: Sequence[dict], topics: Sequence[tuple[dict, int]],
                        custom_data: dict[str, str]) -> dict:
    """``rosbag2_bagfile_information`` as rosbag2 Jazzy writes it (version 9), field by
    field (``rosbag2_storage``'s YAML encoding of ``BagMetadata``).

    Parameters
    ----------
    files : sequence of dict
        Per storage file, in order: ``path``, ``message_count`` and the first and last log
        time ``t_min``, ``t_max`` (ns; ignored without a message).
    topics : sequence of (dict, int)
        Per channel: its ``topic_metadata`` (``name``, ``type``, ``serialization_format``,
        ``offered_qos_profiles`` as a list of QoS maps, see :func:`hdd_bag.qos.qos_profiles`,
        ``type_description_hash``) and its message count.
    custom_data : dict
        str -> str (``null`` in the YAML when empty, as rosbag2 writes an empty map).
    """
    used = [f for f in files if f['message_count']]
    count = sum(f['message_count'] for f in files)
    start = min((f['t_min'] for f in used), default=0)
    end = max((f['t_max'] for f in used), default=0)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': max(0, end - start)},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [{'topic_metadata': tm, 'message_count': n}
                                      for tm, n in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': [{'path': f['path'],
                   'starting_time': {'nanoseconds_since_epoch':
                                     f['t_min'] if f['message_count'] else 0},
                   'duration': {'nanoseconds':
                                f['t_max'] - f['t_min'] if f['message_count'] else 0},
                   'message_count': f['message_count']} for f in files],
        'custom_data': dict(custom_data) or None,
        'ros_distro': ROS_DISTRO,
    }


def scenario_dict(scenario: Any, plant_model: str | None = None) -> dict:
    """The ``hdd_servo.scenario`` dict of a scenario object: its fields and ``plant_model``
    (the registered model whose scenarios are of its type, unless given)."""
    d = to_jsonable(scenario)
    d['plant_model'] = plant_model or registry.plant_for(scenario).name
    return d


def scenario_from_dict(d: dict | None):
    """The scenario object of a ``hdd_servo.scenario`` dict (unknown keys ignored).

    ``plant_model`` names the registered plant model whose scenario type it is (none: the
    default model, a bag of format 1); for a replay (:data:`REPLAY_MODEL`) the model of
    ``source_plant_model``. None stays None (a bag of a recorder that never joined a run).
    """
    if d is None:
        return None
    model = d.get('plant_model', registry.DEFAULTS['plant'])
    if model == REPLAY_MODEL:
        model = d.get('source_plant_model', registry.DEFAULTS['plant'])
    try:
        cls = registry.plant(model).scenario_type
    except registry.RegistryError as exc:
        raise ValueError(f'unknown plant_model {model!r} in {KEY_SCENARIO}: {exc}') from None
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in d.items() if k in names})


def nn_config_from_dict(d: dict | None):
    """The add-on configuration of a ``hdd_servo.nn_config`` dict (None stays None): of its
    ``kind`` (an RBF configuration if it names none, :data:`hdd_common.registry.
    LEGACY_COMPENSATOR`).

    Lists become tuples, so the result equals the configuration that was recorded.
    """
    if d is None:
        return None
    return registry.config_from_dict(d)


def bag_scenario(desc: RunDescription) -> dict:
    """``hdd_servo.scenario`` of an announced run: the plant's scenario fields, its
    ``plant_model``, and ``nn`` = the NN's configuration name (``'off'`` without it)."""
    d = dict(desc.scenario)
    d['nn'] = (desc.nn_config.get('name') or 'custom') if desc.nn_config is not None else 'off'
    d['plant_model'] = desc.plant_model
    return d


def config_from_custom(custom: dict[str, str], path: Path):
    """``(scenario, nn_config dict, run record)`` of a bag's ``custom_data``.

    Raises
    ------
    ValueError
        Not a bag of this project, or of another format.
    BagReadError
        Malformed ``hdd_servo`` records.
    """
    if KEY_SCENARIO not in custom:
        raise ValueError(f'bag {str(path)!r} has no {KEY_SCENARIO} record; not a run of this '
                         'project')
    fmt = custom.get(KEY_FORMAT)
    if fmt != BAG_FORMAT:
        raise ValueError(f'bag {str(path)!r} is of format {fmt!r}, this version reads '
                         f'{BAG_FORMAT!r} (typed hdd_interfaces messages); record it again')
    try:
        scenario = scenario_from_dict(json.loads(custom[KEY_SCENARIO]))
        nn = json.loads(custom.get(KEY_NN_CONFIG, 'null'))
        run = json.loads(custom.get(KEY_RUN, '{}'))
    except (TypeError, json.JSONDecodeError) as exc:
        raise BagReadError(f'bag {str(path)!r}: malformed run metadata '
                           f'({one_line(exc)})') from None
    if not isinstance(run, dict) or not (nn is None or isinstance(nn, dict)):
        raise BagReadError(f'bag {str(path)!r}: malformed run metadata ({KEY_RUN} or '
                           f'{KEY_NN_CONFIG} is not an object)')
    return scenario, nn, run


def bag_metadata(path: str | Path) -> dict:
    """``rosbag2_bagfile_information`` of a bag directory's ``metadata.yaml``.

    Raises
    ------
    BagReadError
        No directory, no or a malformed ``metadata.yaml`` (an unfinished bag:
        :class:`UnfinishedBagError`).
    """
    import yaml
    p = Path(path)
    if not p.exists():
        raise BagReadError(f'{str(p)!r}: no such bag directory (no metadata.yaml)')
    if not p.is_dir():
        raise BagReadError(f'{str(p)!r}: not a rosbag2 bag directory (a file)')
    meta = p / 'metadata.yaml'
    if not meta.is_file():
        mcaps = sorted(p.glob('*.mcap'))
        if mcaps:
            raise unfinished_error(mcaps[0], 'no metadata.yaml', p)
        raise BagReadError(f'{str(p)!r}: not a rosbag2 bag directory (no metadata.yaml)')
    try:
        doc = yaml.safe_load(meta.read_text('utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise BagReadError(f'{str(meta)!r}: malformed YAML ({one_line(exc)})') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get('relative_file_paths'), list):
        raise BagReadError(f'{str(meta)!r}: not rosbag2 metadata (no '
                           'rosbag2_bagfile_information with relative_file_paths)')
    custom = info.get('custom_data')
    if custom is not None and not isinstance(custom, dict):
        raise BagReadError(f'{str(meta)!r}: custom_data is not a mapping')
    return info


def recorded_counts(path: str | Path) -> dict[str, int]:
    """The recorder's totals of ignored, foreign and malformed messages of a finished bag
    (``hdd_servo.run`` ``counts``, summed over the topics)."""
    custom = bag_metadata(path).get('custom_data') or {}
    try:
        run = json.loads(custom.get(KEY_RUN, '{}'))
    except (TypeError, ValueError):
        run = {}
    counts = run.get('counts', {}) if isinstance(run, dict) else {}
    return {kind: sum(v for v in (counts.get(kind) or {}).values()
                      if isinstance(v, int)) for kind in COUNT_KINDS}
