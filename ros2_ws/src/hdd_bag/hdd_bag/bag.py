"""rosbag2 MCAP bags of servo runs: one import for every part of the bag code.

The code is split the way rosbags splits its rosbag2 package, one concept a module:

:mod:`hdd_bag.errors`
    The one-line errors (:class:`BagReadError`, :class:`UnfinishedBagError`,
    :class:`BagPathError`, :class:`SampleOrderError`).
:mod:`hdd_bag.frames`
    The graph's topics by name and the wire frames' stamps.
:mod:`hdd_bag.schemas`
    The type store: ``ros2msg`` schemas and RIHS01 hashes of the ``hdd_interfaces`` types.
:mod:`hdd_bag.qos`
    ``offered_qos_profiles``: a YAML sequence in ``metadata.yaml``, its text in the MCAP
    channel metadata.
:mod:`hdd_bag.metadata`
    ``metadata.yaml`` as rosbag2 Jazzy writes it (version 9) and the run's ``hdd_servo``
    records in its ``custom_data``.
:mod:`hdd_bag.storage`
    The MCAP files: chunks, splitting, the ``rosbag2`` record, checking, inspecting.
:mod:`hdd_bag.writer`
    :class:`RunBagWriter`, :func:`write_trace_bag`.
:mod:`hdd_bag.reader`
    :func:`read_bag`, :func:`read_bag_mcap`, :class:`RecordedRun`, :func:`check_run`.
:mod:`hdd_bag.recovery`
    :func:`recover_bag`.
:mod:`hdd_bag.info`
    ``scripts/bag.py`` (:func:`bag_main`): ``info`` and ``recover``.

Every name of those modules that callers use is importable from here (``from hdd_bag import
bag as hbag``), so callers need not know the split.
"""

from hdd_bag.errors import (
    RECOVER_HINT,
    BagPathError,
    BagReadError,
    SampleOrderError,
    UnfinishedBagError,
    one_line,
)
from hdd_bag.frames import (
    TOPICS_BY_NAME,
    TYPES,
    decode,
    frame_id_of,
    frame_time_ns,
    msg_time_ns,
    per_sample_topics,
)
from hdd_bag.info import bag_info, bag_main, format_bag_info
from hdd_bag.metadata import (
    BAG_FORMAT,
    COUNT_KINDS,
    KEY_CONTROLLER,
    KEY_FORMAT,
    KEY_NN_CONFIG,
    KEY_PLANT,
    KEY_RUN,
    KEY_RUN_ID,
    KEY_RUN_TOKEN,
    KEY_SCENARIO,
    REPLAY_MODEL,
    RUN_STATUSES,
    bag_metadata,
    bag_scenario,
    bagfile_information,
    config_from_custom,
    dump_yaml,
    nn_config_from_dict,
    recorded_counts,
    scenario_dict,
    scenario_from_dict,
)
from hdd_bag.qos import (
    bag_qos,
    default_offered_qos,
    dump_qos,
    parse_qos,
    qos_from_rclpy,
    qos_profiles,
)
from hdd_bag.reader import (
    RecordedRun,
    check_run,
    read_bag,
    read_bag_mcap,
    read_trace,
    trace_from_messages,
)
from hdd_bag.recovery import RecoveredBag, recover_bag
from hdd_bag.schemas import msgdef, typestore
from hdd_bag.storage import (
    COMPRESSIONS,
    DEFAULT_CHUNK_DURATION_S,
    DEFAULT_CHUNK_SIZE_BYTES,
    MCAP_MAGIC,
    MIN_SPLIT_SIZE_BYTES,
    PROGRESS_RECORD,
    McapBagStorage,
    bag_files,
    check_bag,
    check_mcap_file,
    inspect_mcap,
    mcap_file,
    mcap_files,
)
from hdd_bag.writer import (
    RunBagWriter,
    check_new_bag_path,
    check_split,
    describe_run,
    write_trace_bag,
)
from hdd_common.describe import RunDescription

_config_from_custom = config_from_custom  # the name an earlier version had

__all__ = [
    'BAG_FORMAT', 'COMPRESSIONS', 'COUNT_KINDS', 'DEFAULT_CHUNK_DURATION_S',
    'DEFAULT_CHUNK_SIZE_BYTES', 'KEY_CONTROLLER', 'KEY_FORMAT', 'KEY_NN_CONFIG', 'KEY_PLANT',
    'KEY_RUN', 'KEY_RUN_ID', 'KEY_RUN_TOKEN', 'KEY_SCENARIO', 'MCAP_MAGIC', 'MIN_SPLIT_SIZE_BYTES',
    'PROGRESS_RECORD', 'RECOVER_HINT', 'REPLAY_MODEL', 'RUN_STATUSES', 'TOPICS_BY_NAME', 'TYPES',
    'BagPathError', 'BagReadError', 'McapBagStorage', 'RecordedRun', 'RecoveredBag',
    'RunBagWriter', 'RunDescription', 'SampleOrderError', 'UnfinishedBagError', 'bag_files',
    'bag_info', 'bag_main', 'bag_metadata', 'bag_qos', 'bag_scenario', 'bagfile_information',
    'check_bag', 'check_mcap_file', 'check_new_bag_path', 'check_run', 'check_split',
    'config_from_custom', 'decode', 'default_offered_qos', 'describe_run', 'dump_qos',
    'dump_yaml', 'format_bag_info', 'frame_id_of', 'frame_time_ns', 'inspect_mcap',
    'mcap_file', 'mcap_files', 'msg_time_ns', 'msgdef', 'nn_config_from_dict', 'one_line',
    'parse_qos', 'per_sample_topics', 'qos_from_rclpy', 'qos_profiles', 'read_bag',
    'read_bag_mcap', 'read_trace', 'recorded_counts', 'recover_bag', 'scenario_dict',
    'scenario_from_dict', 'trace_from_messages', 'typestore', 'write_trace_bag',
]
