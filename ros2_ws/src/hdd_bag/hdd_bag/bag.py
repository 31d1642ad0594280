"""rosbag2 MCAP bags of servo runs: writing, reading back into a trace, checking, recovering.

A bag of this project is a rosbag2 directory ``PATH/`` holding ``metadata.yaml`` and
``PATH.mcap`` -- or, split by size or duration as rosbag2 splits, ``PATH_0.mcap``,
``PATH_1.mcap``, ..., each a complete MCAP -- (profile ``ros2``, schema encoding ``ros2msg``,
message encoding ``cdr``, channel metadata ``offered_qos_profiles`` and ``topic_type_hash``,
the ``rosbag2`` metadata record, message indexes and statistics, ``ros_distro: jazzy``),
written by :class:`McapBagStorage` with the ``mcap`` package's writer in chunks of bounded
simulated duration and size, each written to the file when it closes, so that ``ros2 bag info``
and ``ros2 bag play`` accept it and a writer killed with SIGKILL loses only its open chunk
(:func:`recover_bag` rebuilds a finalised bag from the rest; ``scripts/bag.py``:
:func:`bag_main`). The messages are the
graph's own ``hdd_interfaces`` types; each
channel's schema is the type's ``.msg`` text (:func:`hdd_common.wire.msg_definitions`) followed
by the definitions it depends on (``std_msgs/Header``, ``builtin_interfaces/Time``), so rosbags'
``AnyReader`` and ``mcap_ros2`` decode a bag without anything registered.

The run's configuration lives in the bag metadata, ``custom_data`` of ``metadata.yaml`` (the
same YAML is embedded in the MCAP ``rosbag2`` metadata record), every value a JSON text, and it
is taken from what the run's nodes announced (``hdd_interfaces/msg/*Description``, see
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
    The :class:`hdd_nn.rbf.RbfConfig` fields (``null`` when the add-on is off).
``hdd_servo.run``
    How the recording ended: ``status`` (one of :data:`RUN_STATUSES`), ``samples`` (samples
    whose every per-sample message is in the bag), ``expected_samples``, ``topics`` (the
    per-sample topics the run produces), ``counts``, per topic the messages ``ignored``,
    ``foreign`` and ``malformed`` (never written), the ``recorder`` and free-form ``extra``.

Log time of every message is the simulated time of its sample: ``header.stamp`` (t_{n-1} for
the run end, 0 for the descriptions), the ``clock`` field for ``/clock``. Nothing here imports
rclpy; the recorder node feeds the serialized bytes of its subscriptions to
:class:`RunBagWriter`, which reads stamps with :mod:`hdd_common.wire`, the graph's one codec.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hdd_common import registry, wire
from hdd_common import topics as tp
from hdd_common.describe import (
    RunDescription,
    config_to_json,
    controller_description,
    nn_description,
    plant_description,
    run_description,
    to_jsonable,
)
from hdd_common.stamps import NS_PER_S, ns_to_step, step_to_ns

BAG_FORMAT = 'hdd_servo/2'
KEY_FORMAT = 'hdd_servo.format'
KEY_RUN_ID = 'hdd_servo.run_id'
KEY_SCENARIO = 'hdd_servo.scenario'
KEY_PLANT = 'hdd_servo.plant'
KEY_CONTROLLER = 'hdd_servo.controller'
KEY_NN_CONFIG = 'hdd_servo.nn_config'
KEY_RUN = 'hdd_servo.run'

RUN_STATUSES = ('complete', 'interrupted', 'timeout', 'plant_lost', 'error', 'recovered')
"""``complete``: the run end arrived and every sample is in the bag; ``interrupted``: SIGINT or
SIGTERM; ``timeout``: nothing arrived for the recorder's timeout; ``plant_lost``: the plant's
publisher vanished; ``error``: the recording (or a replay drive) failed; the bag is still
finalised, and the analysis refuses it; ``recovered``: rebuilt by :func:`recover_bag` from an
unfinished bag (``samples``: those whose every message survived)."""

REPLAY_MODEL = 'replay'
"""``plant_model`` of an open-loop add-on drive (``replay.py --drive nn``), whose y is another
run's; every other bag's is a registered plant model."""

COUNT_KINDS = ('ignored', 'foreign', 'malformed')

TOPICS_BY_NAME = {t.name: t for t in tp.ALL_TOPICS}
TYPES = {t.type for t in tp.ALL_TOPICS}


class BagPathError(ValueError):
    """A bag path that must not be written (it exists already, or its parent is missing)."""


class SampleOrderError(ValueError):
    """A per-sample message that is not the next sample of its topic (stale, repeated,
    skipped or beyond the run): it is not written."""


def check_split(max_bag_size_bytes: Any, max_bag_duration_s: Any) -> None:
    """Check the split bounds of a bag (0: no split).

    Raises
    ------
    ValueError
        One line naming the value: a size that is not 0 or an integer of at least
        :data:`MIN_SPLIT_SIZE_BYTES`, a duration that is not 0 or positive and finite.
    """
    if not (isinstance(max_bag_size_bytes, int) and not isinstance(max_bag_size_bytes, bool)
            and (max_bag_size_bytes == 0 or max_bag_size_bytes >= MIN_SPLIT_SIZE_BYTES)):
        raise ValueError(f'max_bag_size_bytes must be 0 (no split) or an integer of at least '
                         f'{MIN_SPLIT_SIZE_BYTES}, got {max_bag_size_bytes!r}')
    if not (isinstance(max_bag_duration_s, int | float) and math.isfinite(max_bag_duration_s)
            and max_bag_duration_s >= 0):
        raise ValueError(f'max_bag_duration_s must be 0 (no split) or positive and finite, '
                         f'got {max_bag_duration_s!r}')


def check_new_bag_path(path: str | Path) -> Path:
    """Return ``path`` as a Path if a new bag can be created there, else raise.

    Raises
    ------
    BagPathError
        With a one-line message naming the path, if it exists (a bag is never overwritten)
        or its parent directory does not exist.
    """
    p = Path(path)
    if p.exists() or p.is_symlink():
        raise BagPathError(f'bag path {str(p)!r} exists already; refusing to overwrite it')
    parent = p.absolute().parent
    if not parent.is_dir():
        raise BagPathError(f'bag path {str(p)!r}: directory {str(parent)!r} does not exist')
    return p


def per_sample_topics(nn: bool) -> tuple[tp.Topic, ...]:
    """Per-sample topics a run produces: all of :data:`hdd_common.topics.PER_SAMPLE_TOPICS`
    with the NN, without the NN's (``u_nn``, ``nn_state``) when the add-on is off."""
    if nn:
        return tp.PER_SAMPLE_TOPICS
    return tuple(t for t in tp.PER_SAMPLE_TOPICS if t.publisher != 'nn')


# --------------------------------------------------------------------------------------------
# typestore, schemas and QoS
# --------------------------------------------------------------------------------------------

_TYPESTORE = None
_SEPARATOR = '=' * 80 + '\n'


def typestore():
    """The rosbags Jazzy typestore with the ``hdd_interfaces`` messages registered (from
    :func:`hdd_common.wire.msg_definitions`; created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict = {}
        for name, text in wire.msg_definitions().items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def msgdef(ros_type: str) -> tuple[str, str]:
    """``(ros2msg schema text, RIHS01 hash)`` of a type as written into the bag.

    The schema is the type's own ``.msg`` text, comments included, followed by the
    definitions it uses in rosbags' (and rosbag2's) concatenated form.
    """
    store = typestore()
    text, _ = store.generate_msgdef(ros_type, ros_version=2)
    own = wire.msg_definitions().get(ros_type)
    if own is not None:
        head, sep, rest = text.partition(_SEPARATOR)
        text = own.rstrip('\n') + '\n' + (sep + rest if sep else '')
    return text, store.hash_rihs01(ros_type)


def bag_qos(*, reliable: bool = True, transient_local: bool = False,
            depth: int = tp.LOCKSTEP_QOS_DEPTH, keep_all: bool = False):
    """A rosbags :class:`~rosbags.interfaces.Qos` for ``offered_qos_profiles``."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    # rosbag2 writes the default ("infinite") durations as the RMW's maximum, 2**63 - 1 ns.
    inf = QosTime(9223372036, 854775807)
    return Qos(
        history=QosHistory.KEEP_ALL if keep_all else QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                    else QosDurability.VOLATILE),
        deadline=inf,
        lifespan=inf,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=inf,
        avoid_ros_namespace_conventions=False,
    )


def qos_from_rclpy(profile):
    """rosbags :class:`~rosbags.interfaces.Qos` of an ``rclpy.qos.QoSProfile``.

    The enum values of rclpy and rosbags coincide (both mirror ``rmw_qos_*_policy_e``); a
    duration of 0 (the RMW default, i.e. infinite) is written as rosbag2 writes it,
    2**63 - 1 ns.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def dur(d) -> QosTime:
        ns = int(getattr(d, 'nanoseconds', d))
        if ns <= 0 or ns >= 2**63 - 1:
            ns = 2**63 - 1
        return QosTime(*divmod(ns, NS_PER_S))

    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=dur(profile.deadline),
        lifespan=dur(profile.lifespan),
        # the RMW resolves the system default to automatic; write what it uses
        liveliness=QosLiveliness(int(profile.liveliness) or QosLiveliness.AUTOMATIC.value),
        liveliness_lease_duration=dur(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def default_offered_qos(topic: tp.Topic):
    """The QoS the graph's publishers offer on ``topic`` (reliable keep-last; the run end
    and the descriptions transient local depth 1), used when the live QoS is not known."""
    latched = topic in tp.LATCHED_TOPICS
    return bag_qos(transient_local=latched, depth=1 if latched else tp.LOCKSTEP_QOS_DEPTH)


# --------------------------------------------------------------------------------------------
# configuration <-> JSON
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------

def decode(topic_name: str, data: bytes | memoryview):
    """The :mod:`hdd_common.wire` frame of a serialized message of a graph topic.

    Raises
    ------
    hdd_common.wire.WireError
        ``data`` is not a well-formed message of the topic's type.
    KeyError
        Not a topic of the graph.
    """
    return wire.codec(TOPICS_BY_NAME[topic_name].type).decode(data)


def frame_time_ns(f) -> int:
    """Stamp of a wire frame (``header.stamp``; ``clock`` for ``/clock``), ns."""
    return int(f.sec) * NS_PER_S + int(f.nanosec)


def _msg_time_ns(m) -> int:
    """Stamp of a decoded message: a reader's object or a wire frame."""
    st = m.header.stamp if hasattr(m, 'header') else m.clock if hasattr(m, 'clock') else m
    return int(st.sec) * NS_PER_S + int(st.nanosec)


def _frame_id(m) -> str:
    h = getattr(m, 'header', None)
    return h.frame_id if h is not None else getattr(m, 'frame_id', '')


# --------------------------------------------------------------------------------------------
# the MCAP storage: bounded chunks, each written to the file when it closes
# --------------------------------------------------------------------------------------------

DEFAULT_CHUNK_DURATION_S = 0.1
"""Default bound on the simulated time one chunk spans (log times t with t - t_first < it)."""
DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
"""Default bound on a chunk's uncompressed size (exceeded by at most one sample's messages)."""
COMPRESSIONS = ('none', 'zstd')
MIN_SPLIT_SIZE_BYTES = 16384
"""Smallest non-zero ``max_bag_size_bytes``: a file's fixed part (schemas, channels, summary,
the ``rosbag2`` record) is some 20 kB, so a much smaller bound would give a file per sample."""
PROGRESS_RECORD = 'hdd_servo.counts'
"""Name of the MCAP metadata record a :class:`RunBagWriter` writes after a chunk when the
run's ``ignored``/``foreign``/``malformed`` counts changed (and once per file): keys
``ignored``, ``foreign``, ``malformed`` (JSON objects topic -> count, the messages not
written so far); what :func:`recover_bag` gives a recovered bag."""

_INF_NS = 2**63 - 1


def _dump_yaml(data: Any) -> str:
    from io import StringIO

    from ruamel.yaml import YAML
    y = YAML(typ='safe')
    y.default_flow_style = False
    s = StringIO()
    y.dump(data, s)
    return s.getvalue()


def dump_qos(qos: Sequence | str) -> str:
    """``offered_qos_profiles`` text (rosbag2 version 9) of rosbags ``Qos`` profiles; a
    text (e.g. copied from another bag) is kept as it is."""
    if isinstance(qos, str):
        return qos
    from rosbags.rosbag2.metadata import dump_qos_v9
    dumped = dump_qos_v9(list(qos))
    return dumped if isinstance(dumped, str) else _dump_yaml(dumped).strip()


class McapBagStorage:
    """A rosbag2 (Jazzy) MCAP bag -- one ``.mcap`` file, or several when split -- and its
    ``metadata.yaml``, written with the ``mcap`` package's writer so that chunking is under
    control.

    Each file has what rosbag2's MCAP storage writes: profile ``ros2``, ``ros2msg`` schemas,
    ``cdr`` channels with metadata ``offered_qos_profiles`` and ``topic_type_hash``, message
    indexes per chunk, chunk indexes, statistics and the ``rosbag2`` metadata record (the
    YAML of the bag's metadata as of that file's end, ``ros_distro: jazzy``).

    A chunk is closed -- written and handed to the kernel (``write(2)``; no ``fsync``) -- before
    a message whose log time is later than the chunk's last one if the chunk then spans
    ``chunk_duration_ns`` of log time or holds ``chunk_size_bytes`` of messages, and on
    :meth:`flush`. Messages of one log time (one sample) are therefore never split over two
    chunks, and a process killed with SIGKILL loses at most the open chunk.

    Splitting (as ``ros2 bag record --max-bag-size / --max-bag-duration``): with
    ``max_bag_size_bytes`` or ``max_bag_duration_ns`` non-zero, the files are
    ``NAME_0.mcap``, ``NAME_1.mcap``, ... (rosbag2's names); before a message whose log time
    is later than the open chunk's last one, if the open file then holds at least
    ``max_bag_size_bytes`` (closed chunks plus the open chunk's uncompressed messages) or
    spans ``max_bag_duration_ns`` of log time, the open chunk is closed, the file is
    finalised (the ``rosbag2`` record, summary and footer: it is a complete MCAP alone) and
    the next one is opened with every schema and channel registered again. Without splitting
    the one file is ``NAME.mcap``.

    After every chunk that closes, ``progress()`` (if given) is asked for a ``dict`` of str to
    str; it is written as an MCAP metadata record :data:`PROGRESS_RECORD` right after the
    chunk when it differs from the last one written into the open file (so once per file at
    least), for :func:`recover_bag` to read back from an unfinished file.
    """

    def __init__(self, path: Path, *, chunk_duration_ns: int, chunk_size_bytes: int,
                 compression: str = 'none', max_bag_size_bytes: int = 0,
                 max_bag_duration_ns: int = 0, progress=None,
                 split_custom_data=None) -> None:
        from mcap.writer import CompressionType
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {", ".join(COMPRESSIONS)}, got '
                             f'{compression!r}')
        if not (chunk_duration_ns > 0 and chunk_size_bytes > 0):
            raise ValueError('chunk duration and size must be positive')
        if max_bag_size_bytes < 0 or max_bag_duration_ns < 0:
            raise ValueError('split size and duration must be 0 (no split) or positive')
        self.path = path
        self._chunk_extra = 0  # bytes of schema and channel records in the open chunk
        self._chunk_messages = 0
        self.chunk_duration_ns = int(chunk_duration_ns)
        self.chunk_size_bytes = int(chunk_size_bytes)
        self.compression = compression
        self._ctype = CompressionType.ZSTD if compression == 'zstd' else CompressionType.NONE
        self.max_bag_size_bytes = int(max_bag_size_bytes)
        self.max_bag_duration_ns = int(max_bag_duration_ns)
        self.split = bool(self.max_bag_size_bytes or self.max_bag_duration_ns)
        self.progress = progress
        self.split_custom_data = split_custom_data
        path.mkdir(mode=0o755)  # FileExistsError: never overwrite
        self._connections: list[tuple[str, str, str, str, str]] = []
        self.topics: list[dict] = []  # topic_metadata of metadata.yaml, per channel id - 1
        self.counts: dict[int, int] = {}
        self.custom_data: dict[str, str] = {}
        self.t_min = _INF_NS
        self.t_max = 0
        self.files: list[dict] = []  # ``files`` of metadata.yaml, the open file last
        self.file_sizes: list[int] = []  # sizes of the closed files
        self._chunk_first: int | None = None
        self._chunk_last = 0
        self._chunk_bytes = 0
        self.chunks = 0
        self.max_chunk_bytes = 0
        self.closed = False
        self._open_file()

    # -- files ------------------------------------------------------------------------------
    @property
    def open_chunk_start_ns(self) -> int | None:
        """Log time of the open chunk's first message (None: no open chunk): what a SIGKILL
        now would take away starts there."""
        return self._chunk_first

    @property
    def file(self) -> Path:
        """The open (after :meth:`close`: the last) ``.mcap`` file."""
        return self.path / self.files[-1]['path']

    def _open_file(self) -> None:
        from mcap.writer import Writer
        i = len(self.files)
        name = f'{self.path.name}_{i}.mcap' if self.split else f'{self.path.name}.mcap'
        self._fh = open(self.path / name, 'xb')  # noqa: SIM115 - closed in _finish_file()
        self._mcap = Writer(self._fh, chunk_size=2**62,  # chunks are closed here
                            compression=self._ctype)
        self._mcap.start(profile='ros2', library='hdd_bag.bag (mcap python writer)')
        self._schemas: dict[str, int] = {}
        for topic, msgtype, text, qos, rihs01 in self._connections:
            self._register(topic, msgtype, text, qos, rihs01)
        self.files.append({'path': name, 't_min': _INF_NS, 't_max': 0, 'message_count': 0})
        self._last_progress: dict | None = None

    def _register(self, topic: str, msgtype: str, text: str, qos: str, rihs01: str) -> int:
        sid = self._schemas.get(msgtype)
        data = text.encode('utf-8')
        if sid is None:
            sid = self._mcap.register_schema(msgtype, 'ros2msg', data)
            self._schemas[msgtype] = sid
            # the schema record (in the open chunk): opcode, length, id, three strings
            self._chunk_extra += 9 + 2 + 12 + len(msgtype.encode()) + 7 + len(data)
        meta = {'offered_qos_profiles': qos, 'topic_type_hash': rihs01}
        self._chunk_extra += 9 + 4 + 8 + len(topic.encode()) + 3 + 4 + sum(
            8 + len(k.encode()) + len(v.encode()) for k, v in meta.items())
        return self._mcap.register_channel(topic, 'cdr', sid, meta)

    def _finish_file(self) -> None:
        """Write the ``rosbag2`` record, summary and footer of the open file and close it."""
        info = self.metadata()
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': _dump_yaml(info).strip()})
        self._mcap.finish()
        self._fh.close()
        self.file_sizes.append(self.file.stat().st_size)

    def _split_due(self, t_ns: int) -> bool:
        if not self.split:
            return False
        f = self.files[-1]
        if self.max_bag_duration_ns and t_ns - f['t_min'] >= self.max_bag_duration_ns:
            return True
        return bool(self.max_bag_size_bytes
                    and self.file_bytes() >= self.max_bag_size_bytes)

    def file_bytes(self) -> int:
        """Bytes of the open file's data section once the open chunk is written: what is in
        the file plus the open chunk uncompressed (its records, message indexes and
        header); ``max_bag_size_bytes`` bounds it."""
        if self._chunk_first is None:
            return self._fh.tell()
        return (self._fh.tell() + 60 + self._chunk_extra + self._chunk_bytes
                + 16 * self._chunk_messages + 15 * len(self._connections))

    # -- writing ----------------------------------------------------------------------------
    def add_connection(self, topic: str, msgtype: str, *, msgdef: str, rihs01: str,
                       offered_qos_profiles: Sequence | str) -> int:
        """Register a channel (and its schema once per type); returns the channel id."""
        qos = dump_qos(offered_qos_profiles)
        cid = self._register(topic, msgtype, msgdef, qos, rihs01)
        self._connections.append((topic, msgtype, msgdef, qos, rihs01))
        self.topics.append({'name': topic, 'type': msgtype, 'serialization_format': 'cdr',
                            'offered_qos_profiles': qos, 'type_description_hash': rihs01})
        self.counts[cid] = 0
        return cid

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of the metadata."""
        self.custom_data[key] = value

    def write(self, cid: int, t_ns: int, data: bytes) -> None:
        """Write one message (log time = publish time = ``t_ns``)."""
        first = self._chunk_first
        if first is not None and t_ns > self._chunk_last:
            split = self._split_due(t_ns)
            if (split or t_ns - first >= self.chunk_duration_ns
                    or self._chunk_bytes >= self.chunk_size_bytes):
                self.flush()
                first = None
                if split:
                    if self.split_custom_data is not None:
                        self.custom_data.update(self.split_custom_data(self.files[-1]['path']))
                    self._finish_file()
                    self._open_file()
        self._mcap.add_message(cid, t_ns, data, t_ns)
        if first is None:
            self._chunk_first = t_ns
        self._chunk_last = max(self._chunk_last, t_ns)
        self._chunk_bytes += len(data) + 31  # + the message record's header
        self._chunk_messages += 1
        self.counts[cid] += 1
        self.t_min = min(self.t_min, t_ns)
        self.t_max = max(self.t_max, t_ns)
        f = self.files[-1]
        f['message_count'] += 1
        f['t_min'] = min(f['t_min'], t_ns)
        f['t_max'] = max(f['t_max'], t_ns)

    def flush(self) -> None:
        """Close the open chunk (if it holds a message), write the progress record if it
        changed, and hand the file to the kernel."""
        wrote = self._chunk_first is not None
        if wrote:
            self.chunks += 1
            self.max_chunk_bytes = max(self.max_chunk_bytes, self._chunk_bytes)
        self._mcap.flush()
        self._chunk_first = None
        self._chunk_bytes = 0
        self._chunk_messages = 0
        if wrote:  # an empty chunk is not written: its schemas and channels stay in it
            self._chunk_extra = 0
        if wrote and self.progress is not None:
            rec = dict(self.progress())
            if rec != self._last_progress:
                self._mcap.add_metadata(PROGRESS_RECORD, rec)
                self._fh.flush()
                self._last_progress = rec

    def metadata(self) -> dict:
        """``rosbag2_bagfile_information`` as rosbag2 Jazzy writes it (every file so far)."""
        count = sum(self.counts.values())
        start = self.t_min if count else 0
        duration = max(0, self.t_max - start) if count else 0
        files = []
        for f in self.files:
            n = f['message_count']
            files.append({'path': f['path'],
                          'starting_time': {'nanoseconds_since_epoch': f['t_min'] if n else 0},
                          'duration': {'nanoseconds': f['t_max'] - f['t_min'] if n else 0},
                          'message_count': n})
        return {
            'version': 9,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': tm, 'message_count': self.counts[i + 1]}
                for i, tm in enumerate(self.topics)],
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f['path'] for f in self.files],
            'files': files,
            'custom_data': dict(self.custom_data) or None,
            'ros_distro': 'jazzy',
        }

    def close(self) -> None:
        """Write the last file's ``rosbag2`` record and summary, then ``metadata.yaml``.
        Idempotent."""
        if self.closed:
            return
        self.closed = True
        self.flush()
        self._finish_file()
        info = self.metadata()
        meta = self.path / 'metadata.yaml'
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(_dump_yaml({'rosbag2_bagfile_information': info}), 'utf-8')
        tmp.replace(meta)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

class RunBagWriter:
    """Writes one run into a new rosbag2 MCAP bag and tracks which samples are complete.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist, see :func:`check_new_bag_path`).
    description : RunDescription, optional
        The run as its nodes announced it (:func:`hdd_common.describe.run_description`):
        gives t_k <-> k, the expected number of samples and the metadata. None: a bag of no
        run (a recorder that never joined one); every ``hdd_servo`` record is then ``null``.
    expected_topics : sequence of Topic, optional
        Per-sample topics of the run; a sample is complete once each has delivered its
        message (default :func:`per_sample_topics` of ``description.use_nn``).
    recorder : str
        Who writes the bag (stored in ``hdd_servo.run``).
    chunk_duration_s : float
        Bound on the simulated time one MCAP chunk spans (default
        :data:`DEFAULT_CHUNK_DURATION_S`, 100 ms).
    chunk_size_bytes : int
        Bound on a chunk's uncompressed size (default :data:`DEFAULT_CHUNK_SIZE_BYTES`,
        1 MiB; exceeded by at most one sample's messages).
    compression : str
        ``'none'`` or ``'zstd'`` (chunk compression, which rosbag2 and Foxglove read).
    max_bag_size_bytes : int
        Split the bag into ``NAME_0.mcap``, ``NAME_1.mcap``, ... once a file holds this many
        bytes (0: no split; else at least :data:`MIN_SPLIT_SIZE_BYTES`), as rosbag2's
        ``--max-bag-size``; see :class:`McapBagStorage`.
    max_bag_duration_s : float
        Split once a file spans this much simulated time (0: no split), as rosbag2's
        ``--max-bag-duration``.

    Attributes
    ----------
    ignored, foreign, malformed : dict of str to int
        Per topic, messages the writer's user did not write (stale, out of order or
        duplicated; from another publisher; undecodable or non-finite); stored in
        ``hdd_servo.run``.

    Notes
    -----
    Use :meth:`open` (or ``with``) before writing; :meth:`close` writes the MCAP summary
    (statistics, chunk and metadata indexes) and ``metadata.yaml``. A chunk is written to the
    file when it closes (:class:`McapBagStorage`): at a sample boundary once it spans
    ``chunk_duration_s`` or holds ``chunk_size_bytes``, and on :meth:`flush`. A writer killed
    with SIGKILL leaves an unfinished file that loses only its open chunk;
    :func:`recover_bag` rebuilds a finalised bag from the rest.
    """

    def __init__(self, path: str | Path, description: RunDescription | None = None, *,
                 expected_topics: Sequence[tp.Topic] | None = None,
                 recorder: str = 'hdd_bag.bag',
                 chunk_duration_s: float = DEFAULT_CHUNK_DURATION_S,
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
                 compression: str = 'none', max_bag_size_bytes: int = 0,
                 max_bag_duration_s: float = 0.0) -> None:
        if description is not None and not isinstance(description, RunDescription):
            raise TypeError('description must be a hdd_common.describe.RunDescription (see '
                            f'describe_run), got {type(description).__name__}')
        self.path = check_new_bag_path(path)
        self.description = description
        nn = bool(description and description.use_nn)
        self.expected = tuple(expected_topics if expected_topics is not None
                              else per_sample_topics(nn) if description is not None else ())
        self._expected_names = frozenset(t.name for t in self.expected)
        self.ts_s = description.ts_s if description is not None else math.nan
        self.n_samples = description.n_samples if description is not None else 0
        self.recorder = recorder
        if not (math.isfinite(chunk_duration_s) and chunk_duration_s > 0):
            raise ValueError(f'chunk_duration_s must be positive, got {chunk_duration_s!r}')
        if not (isinstance(chunk_size_bytes, int) and chunk_size_bytes > 0):
            raise ValueError(f'chunk_size_bytes must be a positive integer, got '
                             f'{chunk_size_bytes!r}')
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {", ".join(COMPRESSIONS)}, got '
                             f'{compression!r}')
        check_split(max_bag_size_bytes, max_bag_duration_s)
        self.chunk_duration_ns = max(1, round(chunk_duration_s * NS_PER_S))
        self.chunk_size_bytes = chunk_size_bytes
        self.compression = compression
        self.max_bag_size_bytes = int(max_bag_size_bytes)
        self.max_bag_duration_ns = round(max_bag_duration_s * NS_PER_S)
        self.extra: dict[str, Any] = {}
        self._writer = None
        self._conns: dict[str, Any] = {}
        self._seen: dict[int, set[str]] = {}
        self._next_k: dict[str, int] = {}
        self.complete_samples = 0
        self.run_end_samples: int | None = None
        self.counts: dict[str, int] = {}
        self.ignored: dict[str, int] = {}
        self.foreign: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self.closed = False

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> RunBagWriter:
        """Create the bag directory and its MCAP file."""
        self.path = check_new_bag_path(self.path)
        self._writer = McapBagStorage(self.path, chunk_duration_ns=self.chunk_duration_ns,
                                      chunk_size_bytes=self.chunk_size_bytes,
                                      compression=self.compression,
                                      max_bag_size_bytes=self.max_bag_size_bytes,
                                      max_bag_duration_ns=self.max_bag_duration_ns,
                                      progress=self.progress_record,
                                      split_custom_data=self._split_custom_data)
        self._set_custom_data(self.run_record('interrupted'))
        return self

    def progress_record(self) -> dict[str, str]:
        """The :data:`PROGRESS_RECORD` metadata: the counts so far."""
        return {k: json.dumps(getattr(self, k), sort_keys=True) for k in COUNT_KINDS}

    def _split_custom_data(self, file_name: str) -> dict[str, str]:
        # a file that is not the last: the run so far, as if it had stopped here
        run = self.run_record('interrupted')
        run['extra'] = {**self.extra, 'split_file': file_name, 'continued': True}
        return self._set_custom_data(run)

    def _set_custom_data(self, run: dict) -> dict[str, str]:
        d = self.description
        custom = {
            KEY_FORMAT: BAG_FORMAT,
            KEY_RUN_ID: json.dumps(d.run_id if d else None),
            KEY_SCENARIO: config_to_json(bag_scenario(d) if d else None),
            KEY_PLANT: config_to_json({'model': d.plant_model, 'params': d.plant_params}
                                      if d else None),
            KEY_CONTROLLER: config_to_json(d.controller if d else None),
            KEY_NN_CONFIG: config_to_json(d.nn_config if d else None),
            KEY_RUN: config_to_json(run),
        }
        for k, v in custom.items():
            self._writer.set_custom_data(k, v)
        return custom

    def flush(self) -> None:
        """Close the open chunk and write it to the file now (e.g. after the descriptions,
        so that they and the channels survive a SIGKILL before the first chunk fills)."""
        if self.is_open:
            self._writer.flush()

    @property
    def storage(self) -> McapBagStorage | None:
        """The MCAP storage (chunk counts, sizes); None before :meth:`open`."""
        return self._writer

    def __enter__(self) -> RunBagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.closed:
            self.close('error' if exc_type is not None else None)

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing."""
        return self._writer is not None and not self.closed

    def status(self) -> str:
        """``complete`` once the run end arrived and every sample is in, else ``interrupted``."""
        if (self.run_end_samples is not None
                and self.complete_samples >= self.run_end_samples):
            return 'complete'
        return 'interrupted'

    def count(self, kind: str, topic_name: str, n: int = 1) -> None:
        """Count a message that was not written (``kind`` one of :data:`COUNT_KINDS`)."""
        d = getattr(self, kind)
        d[topic_name] = d.get(topic_name, 0) + n

    def run_record(self, status: str) -> dict:
        """The ``hdd_servo.run`` record for ``status``."""
        return {
            'status': status,
            'samples': self.complete_samples,
            'expected_samples': self.n_samples,
            'run_end_samples': self.run_end_samples,
            'topics': [t.name for t in self.expected],
            'counts': self.counts,
            'ignored': self.ignored,
            'foreign': self.foreign,
            'malformed': self.malformed,
            'recorder': self.recorder,
            'extra': self.extra,
        }

    def close(self, status: str | None = None) -> None:
        """Finalise the bag: record the configuration and how the run ended, write the MCAP
        summary and ``metadata.yaml``. Idempotent.

        Parameters
        ----------
        status : str, optional
            One of :data:`RUN_STATUSES` (default :meth:`status`).
        """
        if self.closed or self._writer is None:
            return
        status = status or self.status()
        if status not in RUN_STATUSES:
            raise ValueError(f'status must be one of {", ".join(RUN_STATUSES)}, got {status!r}')
        self._set_custom_data(self.run_record(status))
        self.closed = True
        self._writer.close()

    # -- connections ------------------------------------------------------------------------
    def has_topic(self, name: str) -> bool:
        """Whether ``name`` is registered (has a channel) in the bag."""
        return name in self._conns

    def add_topic(self, topic: tp.Topic | str, qos: Iterable = ()) -> None:
        """Register ``topic`` with its publishers' offered QoS profiles (rosbags ``Qos``, or
        one ``offered_qos_profiles`` text copied from another bag).

        Called implicitly with :func:`default_offered_qos` by :meth:`write_raw` when the
        topic is not registered yet. A second call for the same topic is ignored.
        """
        topic = TOPICS_BY_NAME[topic] if isinstance(topic, str) else topic
        if topic.name in self._conns:
            return
        qos = list(qos) or [default_offered_qos(topic)]
        text, rihs01 = msgdef(topic.type)
        self._conns[topic.name] = self._writer.add_connection(
            topic.name, topic.type, msgdef=text, rihs01=rihs01,
            offered_qos_profiles=qos[0] if isinstance(qos[0], str) else qos)
        self.counts.setdefault(topic.name, 0)

    # -- writing ----------------------------------------------------------------------------
    def sample_of(self, topic_name: str, frame) -> int | None:
        """Sample index of a per-sample frame of this run (None for other topics)."""
        if topic_name not in self._expected_names:
            return None
        return ns_to_step(frame_time_ns(frame), self.ts_s)

    def accepts(self, topic_name: str, frame) -> bool:
        """Whether a per-sample frame is the next sample of its topic (other topics: True)."""
        k = self.sample_of(topic_name, frame)
        return k is None or (k == self._next_k.get(topic_name, 0) and k < self.n_samples
                             and frame_time_ns(frame) == step_to_ns(k, self.ts_s))

    def write_raw(self, topic_name: str, data: bytes | memoryview, frame=None) -> list[int]:
        """Write one serialized (CDR) message of the run.

        Parameters
        ----------
        topic_name : str
            One of the graph's topics (:data:`hdd_common.topics.ALL_TOPICS`).
        data : bytes
            The message as CDR, encapsulation header included (what raw subscriptions
            deliver).
        frame : tuple, optional
            ``data`` decoded by :mod:`hdd_common.wire` (decoded here if not given).

        Returns
        -------
        list of int
            Sample indices that became complete with this message, in increasing order;
            empty for handshake messages (``frame_id 'hello/<run id>'``), which are not
            written.

        Raises
        ------
        ValueError
            An unknown topic, or a ``frame_id`` that is neither empty nor a hello.
        hdd_common.wire.WireError
            ``data`` does not decode.
        SampleOrderError
            A per-sample message that is not the next sample of its topic (a repeated,
            stale or skipped sample, a stamp off the sample grid, or one beyond the run):
            nothing may be lost or duplicated. It is not written.
        """
        if topic_name not in TOPICS_BY_NAME:
            raise ValueError(f'not a topic of the graph: {topic_name!r}')
        if frame is None:
            frame = decode(topic_name, data)
        fid = getattr(frame, 'frame_id', '')
        if fid:
            if wire.hello_run_id(fid) is not None:
                return []
            raise ValueError(f'{topic_name}: unknown frame_id {fid!r}')
        t_ns = frame_time_ns(frame)
        k = self.sample_of(topic_name, frame)
        if k is not None:
            want = self._next_k.get(topic_name, 0)
            if k != want or k >= self.n_samples or t_ns != step_to_ns(k, self.ts_s):
                raise SampleOrderError(f'{topic_name}: got sample {k} (t = {t_ns} ns), '
                                       f'expected sample {want} of {self.n_samples}')
            self._next_k[topic_name] = k + 1
        if topic_name not in self._conns:
            self.add_topic(topic_name)
        self._writer.write(self._conns[topic_name], t_ns, bytes(data))
        self.counts[topic_name] = self.counts.get(topic_name, 0) + 1
        if topic_name == tp.RUN_END.name:
            self.run_end_samples = int(frame.samples)
        if k is None:
            return []
        seen = self._seen.setdefault(k, set())
        seen.add(topic_name)
        done = []
        while self._seen.get(self.complete_samples) is not None and \
                len(self._seen[self.complete_samples]) == len(self._expected_names):
            del self._seen[self.complete_samples]
            done.append(self.complete_samples)
            self.complete_samples += 1
        return done

    def write_values(self, topic_name: str, sec: int, nanosec: int, *values: Any) -> list[int]:
        """Encode a message with :mod:`hdd_common.wire` and :meth:`write_raw` it."""
        c = wire.codec(TOPICS_BY_NAME[topic_name].type)
        return self.write_raw(topic_name, c.encode(sec, nanosec, *values))


# --------------------------------------------------------------------------------------------
# descriptions of an in-process run
# --------------------------------------------------------------------------------------------

def describe_run(scenario: Any, nn_config: Any = None, *, run_id: str = 'in-process',
                 controller: tuple[str, Any, dict] | None = None, substeps: int | None = None,
                 plant_model: str | None = None) -> tuple[list[tuple[str, bytes]],
                                                          RunDescription]:
    """The description messages an in-process run's nodes would have announced.

    Parameters
    ----------
    scenario : StepScenario or SpinStandScenario
        The run.
    nn_config : RbfConfig, optional
        The add-on (None: off).
    run_id : str
        The run id to announce.
    controller : (kind, core, params), optional
        As :func:`hdd_common.describe.controller_description` takes it (default: the plant
        model's controller kind with its default parameters: the paper's PID for a
        ``StepScenario``, the Section 6 controller for a spin stand).
    substeps : int, optional
        The plant's sub-steps (its default if None).

    Returns
    -------
    messages : list of (topic, bytes)
        Plant, controller and (with the add-on) NN description, serialized.
    description : RunDescription
        What :func:`hdd_common.describe.run_description` makes of them.
    """
    part = registry.plant_for(scenario)
    model = plant_model or part.name
    values = dataclasses.asdict(scenario)
    if substeps is not None:
        values['substeps'] = substeps
    pparams = part.build(values, nn=scenario.nn)[1].params
    if controller is None:
        ctrl_part = registry.controller(part.controller)
        params = {'ts_s': scenario.ts_s, **ctrl_part.defaults()}
        controller = (ctrl_part.name, ctrl_part.build(params), params)
    nn_on = nn_config is not None
    plant_scenario = dataclasses.replace(scenario, nn='on' if nn_on else 'off')
    pd = plant_description(model, plant_scenario, pparams, use_nn=nn_on,
                           wait_for_recorder=False)
    msgs = [(tp.PLANT_DESCRIPTION.name, wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *pd)),
            (tp.CONTROLLER_DESCRIPTION.name, wire.CONTROLLER_DESCRIPTION.encode(
                0, 0, run_id, *controller_description(*controller)))]
    if nn_on:
        msgs.append((tp.NN_DESCRIPTION.name,
                     wire.NN_DESCRIPTION.encode(0, 0, run_id, *nn_description(nn_config))))
    frames = {name: decode(name, data) for name, data in msgs}
    desc = run_description(frames[tp.PLANT_DESCRIPTION.name],
                           frames[tp.CONTROLLER_DESCRIPTION.name],
                           frames.get(tp.NN_DESCRIPTION.name))
    return msgs, desc


def write_trace_bag(path: str | Path, trace, scenario: Any, nn_config: Any = None,
                    recorder: str = 'hdd_bag.bag.write_trace_bag', *,
                    run_id: str = 'in-process', controller=None,
                    substeps: int | None = None, **storage: Any) -> Path:
    """Write an in-process :class:`hdd_common.trace.Trace` as a bag of the graph's topics.

    The bag has the same topics, types, stamps, descriptions and configuration records as one
    recorded from the graph (without the recorder's acknowledgements), so the analysis and
    replay tools take either.

    Parameters
    ----------
    path : path-like
        New bag directory.
    trace : Trace
        The run; ``weights`` gives ``nn_state`` when the add-on is on.
    scenario : StepScenario or SpinStandScenario
        Its scenario.
    nn_config : RbfConfig, optional
        The add-on's configuration (None: off; then ``u_nn``/``nn_state`` are not written).
    run_id, controller, substeps
        See :func:`describe_run`.
    **storage
        ``chunk_duration_s``, ``chunk_size_bytes``, ``compression``, ``max_bag_size_bytes``,
        ``max_bag_duration_s`` of :class:`RunBagWriter`.

    Returns
    -------
    Path
        The bag directory.
    """
    msgs, desc = describe_run(scenario, nn_config, run_id=run_id, controller=controller,
                              substeps=substeps)
    nn = nn_config is not None
    ts_s = scenario.ts_s
    n = int(trace.step.size)
    enc_m, enc_c, enc_n = wire.MEASUREMENT.encode, wire.CONTROL.encode, wire.NN_STATE.encode
    enc_t, enc_k = wire.PLANT_TRUTH.encode, wire.CLOCK.encode
    with RunBagWriter(path, dataclasses.replace(desc, n_samples=n), recorder=recorder,
                      **storage) as bw:
        for name, data in msgs:
            bw.write_raw(name, data)
        for k in range(n):
            s = divmod(step_to_ns(k, ts_s), NS_PER_S)
            bw.write_raw(tp.MEASUREMENT.name, enc_m(*s, float(trace.y[k]), float(trace.d[k])))
            bw.write_raw(tp.CLOCK.name, enc_k(*s))
            bw.write_raw(tp.U_LINEAR.name, enc_c(*s, float(trace.u_linear[k])))
            if nn:
                w = [float(x) for x in trace.weights[k]] if trace.weights.size else []
                bw.write_raw(tp.U_NN.name, enc_c(*s, float(trace.u_nn[k])))
                bw.write_raw(tp.NN_STATE.name, enc_n(*s, float(trace.f_hat[k]), w))
            piv = float(trace.pivot[k]) if trace.pivot is not None else math.nan
            vel = (float(trace.pivot_velocity[k]) if trace.pivot_velocity is not None
                   else math.nan)
            bw.write_raw(tp.PLANT_TRUTH.name, enc_t(*s, piv, vel, float(trace.f_true[k])))
        last = divmod(step_to_ns(max(n - 1, 0), ts_s), NS_PER_S)
        bw.write_raw(tp.RUN_END.name, wire.RUN_END.encode(*last, desc.run_id, n))
    return Path(path)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

@dataclass
class RecordedRun:
    """A bag read back: configuration, the messages per topic, and the run as a trace.

    Attributes
    ----------
    path : Path
        The bag directory.
    scenario : StepScenario or SpinStandScenario or None
        The recorded scenario (None: the recorder never joined a run).
    nn_config_dict : dict or None
        The recorded NN configuration as stored (see :attr:`nn_config` for the object).
    run : dict
        The ``hdd_servo.run`` record (status, samples, counts, ...).
    messages : dict
        ``topic -> [(log_time_ns, msg), ...]`` in bag order; ``msg`` as the reader decoded it
        (fields named as in the ``.msg`` files: ``y_um``, ``u_v``, ``weights_v``, ...).
    msgtypes : dict
        ``topic -> type name`` from the bag's channels.
    reader : str
        ``'rosbags'`` or ``'mcap'``.
    custom_data : dict
        Every ``custom_data`` entry of the bag metadata (JSON texts).
    """

    path: Path
    scenario: Any
    nn_config_dict: dict | None
    run: dict
    messages: dict[str, list[tuple[int, Any]]]
    msgtypes: dict[str, str] = field(default_factory=dict)
    reader: str = 'rosbags'
    custom_data: dict[str, str] = field(default_factory=dict)
    _trace: Any = None

    def _custom(self, key: str) -> Any:
        text = self.custom_data.get(key)
        return json.loads(text) if text is not None else None

    @property
    def run_id(self) -> str | None:
        """The run id the plant (or the replay driver) announced."""
        return self._custom(KEY_RUN_ID)

    @property
    def scenario_dict(self) -> dict | None:
        """``hdd_servo.scenario`` as stored (with ``plant_model``)."""
        return self._custom(KEY_SCENARIO)

    @property
    def plant_model(self) -> str | None:
        """The registered plant model, or :data:`REPLAY_MODEL` (None: no run)."""
        d = self.scenario_dict
        if d is None:
            return None
        return d.get('plant_model', registry.DEFAULTS['plant'])

    @property
    def plant(self) -> dict | None:
        """``hdd_servo.plant``: ``model`` and ``params``."""
        return self._custom(KEY_PLANT)

    @property
    def controller(self) -> dict | None:
        """``hdd_servo.controller``: the controller's description."""
        return self._custom(KEY_CONTROLLER)

    @property
    def nn_config(self):
        """The recorded add-on configuration, e.g. an :class:`hdd_nn.rbf.RbfConfig` (None: the
        add-on was off)."""
        return nn_config_from_dict(self.nn_config_dict)

    @property
    def nn_on(self) -> bool:
        """Whether the run had the NN add-on."""
        return self.nn_config_dict is not None

    @property
    def open_loop(self) -> bool:
        """An open-loop NN replay (``replay.py --drive nn``): its y is another run's."""
        return self.plant_model == REPLAY_MODEL

    @property
    def label(self) -> str:
        """Short human-readable name: amplitude, disturbance, NN mode."""
        s = self.scenario
        if s is None:
            return 'no run'
        return f'{s.amplitude_um:g} um, {s.disturbance}, nn={s.nn}'

    @property
    def trace(self):
        """The run as a :class:`hdd_common.trace.Trace` (see :func:`trace_from_messages`)."""
        if self._trace is None:
            if self.scenario is None:
                raise ValueError(f'bag {str(self.path)!r} holds no run')
            self._trace = trace_from_messages(self.messages, self.scenario.ts_s)
        return self._trace

    def stamps_ns(self, topic: str) -> np.ndarray:
        """Stamps (``header.stamp``, or ``clock`` for ``/clock``) of a topic's messages."""
        return np.array([_msg_time_ns(m) for _, m in self.messages.get(topic, [])],
                        dtype=np.int64)

    def log_times_ns(self, topic: str) -> np.ndarray:
        """Log times of a topic's messages."""
        return np.array([t for t, _ in self.messages.get(topic, [])], dtype=np.int64)


def _config_from_custom(custom: dict[str, str], path: Path):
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
                           f'({_one_line(exc)})') from None
    if not isinstance(run, dict) or not (nn is None or isinstance(nn, dict)):
        raise BagReadError(f'bag {str(path)!r}: malformed run metadata ({KEY_RUN} or '
                           f'{KEY_NN_CONFIG} is not an object)')
    return scenario, nn, run


def mcap_file(path: str | Path) -> Path:
    """The first ``.mcap`` file of a bag directory (the only one unless it is split; from
    ``metadata.yaml``, checked with :func:`bag_files`)."""
    return check_bag(path)


def mcap_files(path: str | Path) -> list[Path]:
    """Every ``.mcap`` file of a bag directory, in order (:func:`bag_files`)."""
    return bag_files(path)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> RecordedRun:
    """Read a bag with rosbags' :class:`~rosbags.highlevel.AnyReader`.

    The types come from the definitions stored in the bag (nothing is registered).

    Parameters
    ----------
    path : path-like
        Bag directory.
    topics : iterable of str, optional
        Only these topics (default all).
    """
    from rosbags.highlevel import AnyReader
    p = Path(path)
    f = check_bag(p)  # every file checked; named in the error
    custom = dict(bag_metadata(p).get('custom_data') or {})
    scenario, nn, run = _config_from_custom(custom, p)
    want = set(topics) if topics is not None else None
    msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with AnyReader([p]) as r:
            conns = [c for c in r.connections if want is None or c.topic in want]
            for c in conns:
                types[c.topic] = c.msgtype
                msgs.setdefault(c.topic, [])
            if conns:  # an empty selection would mean "all" to rosbags
                for c, t_ns, raw in r.messages(connections=conns):
                    msgs[c.topic].append((t_ns, r.deserialize(raw, c.msgtype)))
    except Exception as exc:  # noqa: BLE001 - whatever rosbags raises on a damaged file
        raise BagReadError(f'{str(f)!r}: cannot read the bag ({_one_line(exc)})') from None
    return RecordedRun(p, scenario, nn, run, msgs, types, 'rosbags', custom)


def read_bag_mcap(path: str | Path, topics: Iterable[str] | None = None) -> RecordedRun:
    """Read a bag with the ``mcap`` reader and the ``mcap-ros2-support`` decoder.

    Independent of rosbags: the configuration comes from the MCAP ``rosbag2`` metadata
    record (``serialized_metadata``), the messages are decoded from the embedded ``ros2msg``
    schemas.
    """
    p = Path(path)
    if p.is_dir() or not p.exists():
        files = bag_files(p)
    else:
        files, p = [check_mcap_file(p)], p.parent
    msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    custom: dict[str, str] = {}
    want = list(topics) if topics is not None else None
    for f in files:  # in order: a split bag's files follow each other in log time
        try:
            custom = _read_mcap(f, want, msgs, types)
        except Exception as exc:  # noqa: BLE001 - whatever the reader raises on a damaged file
            raise BagReadError(f'{str(f)!r}: cannot read the bag ({_one_line(exc)})') from None
    # the last file's rosbag2 record is the bag's final metadata
    scenario, nn, run = _config_from_custom(custom, files[-1])
    return RecordedRun(p, scenario, nn, run, msgs, types, 'mcap', custom)


def _read_mcap(f: Path, want: list[str] | None, msgs: dict[str, list],
               types: dict[str, str]) -> dict[str, str]:
    """Add one MCAP file's messages to ``msgs`` (and its types); return the ``custom_data``
    of its ``rosbag2`` record."""
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    custom: dict[str, str] = {}
    with open(f, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for rec in reader.iter_metadata():
            if rec.name == 'rosbag2':
                info = yaml.safe_load(rec.metadata['serialized_metadata'])
                custom = dict(info.get('custom_data') or {})
        summary = reader.get_summary()
        if summary is not None:
            for ch in summary.channels.values():
                if want is None or ch.topic in want:
                    types[ch.topic] = summary.schemas[ch.schema_id].name
                    msgs.setdefault(ch.topic, [])
        if want is None or want:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=want, log_time_order=True):
                msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return custom


def _by_step(items: list[tuple[int, Any]], ts_s: float) -> dict[int, Any]:
    return {ns_to_step(_msg_time_ns(m), ts_s): m for _, m in items}


def trace_from_messages(messages: dict[str, list[tuple[int, Any]]], ts_s: float):
    """Assemble a :class:`hdd_common.trace.Trace` from a run's messages.

    Messages are either a reader's decoded objects or :mod:`hdd_common.wire` frames (the
    field names are the same). One row per recorded measurement, k = 0 .. n-1; a value whose
    message is not in the bag (the last sample of a run stopped mid-step, or u_L of an
    open-loop replay) is NaN. ``weights`` are ``nn_state``'s ``weights_v`` (shape (n, 0)
    without the add-on); ``u_nn``/``f_hat`` are 0 without it, as in the in-process loop.
    """
    from hdd_common.trace import Trace

    meas = _by_step(messages.get(tp.MEASUREMENT.name, []), ts_s)
    n = len(meas)
    if sorted(meas) != list(range(n)):
        raise ValueError(f'measurement samples are not 0..{n - 1}')
    ul = _by_step(messages.get(tp.U_LINEAR.name, []), ts_s)
    unn = _by_step(messages.get(tp.U_NN.name, []), ts_s)
    st = _by_step(messages.get(tp.NN_STATE.name, []), ts_s)
    truth = _by_step(messages.get(tp.PLANT_TRUTH.name, []), ts_s)
    nn_on = tp.U_NN.name in messages or tp.NN_STATE.name in messages
    n_w = max((len(m.weights_v) for m in st.values()), default=0)
    tr = Trace.empty(n, n_w)
    nan = math.nan
    tr.t[:] = [step_to_ns(k, ts_s) * 1e-9 for k in range(n)]  # as hdd_studies.section5.loop
    for k in range(n):
        m = meas[k]
        tr.y[k], tr.d[k] = float(m.y_um), float(m.d_um)
        tr.u_linear[k] = float(ul[k].u_v) if k in ul else nan
        if nn_on:
            tr.u_nn[k] = float(unn[k].u_v) if k in unn else nan
            if k in st:
                tr.f_hat[k] = float(st[k].f_hat_v)
                tr.weights[k] = np.asarray(st[k].weights_v, dtype=float)
            else:
                tr.f_hat[k] = nan
                tr.weights[k] = nan
        if k in truth:
            g = truth[k]
            tr.pivot[k] = float(g.pivot_um)
            tr.pivot_velocity[k] = float(g.pivot_velocity_um_s)
            tr.f_true[k] = float(g.f_true_v)
        else:
            tr.pivot[k] = tr.pivot_velocity[k] = tr.f_true[k] = nan
    return tr


def read_trace(path: str | Path):
    """``(trace, scenario, run)`` of a bag (rosbags reader)."""
    r = read_bag(path)
    return r.trace, r.scenario, r.run


def check_run(rec: RecordedRun) -> list[str]:
    """Consistency problems of a recorded run (empty list: none).

    Checks that every per-sample topic of the run has exactly one message per sample, in
    sample order k = 0, 1, ..., with log time equal to the stamp; that no handshake message
    was recorded; that each topic holds at least the ``samples`` the recorder counted complete
    and at most one message per measurement (a run stopped mid-sample lacks only the last
    samples' later messages); that the descriptions in the bag are of the bag's run; and that
    a run marked ``complete`` holds the announced number of samples on every topic and the
    run end of its run.
    """
    if rec.scenario is None:
        return [] if rec.run.get('samples', 0) == 0 else ['samples recorded without a run']
    problems = []
    ts_s = rec.scenario.ts_s
    names = rec.run.get('topics') or [t.name for t in per_sample_topics(rec.nn_on)]
    n = len(rec.messages.get(tp.MEASUREMENT.name, []))
    done = int(rec.run.get('samples', 0))
    for name in names:
        items = rec.messages.get(name, [])
        ks = [ns_to_step(_msg_time_ns(m), ts_s) for _, m in items]
        if ks != list(range(len(ks))):
            problems.append(f'{name}: samples not 0..{len(ks) - 1} in order')
        if not (done <= len(ks) <= n):
            problems.append(f'{name}: {len(ks)} messages; {done} complete samples, '
                            f'{n} measurements')
        for t, m in items:
            if t != _msg_time_ns(m):
                problems.append(f'{name}: log time {t} != stamp {_msg_time_ns(m)}')
                break
            if _frame_id(m):
                problems.append(f'{name}: a message with frame_id {_frame_id(m)!r} recorded')
                break
    for t in tp.DESCRIPTION_TOPICS:
        for _, m in rec.messages.get(t.name, []):
            if m.run_id != rec.run_id:
                problems.append(f'{t.name}: description of run {m.run_id!r}, the bag is of '
                                f'{rec.run_id!r}')
    acks = rec.messages.get(tp.RECORDER_ACK.name)
    if acks is not None and len(acks) != done:
        problems.append(f'{tp.RECORDER_ACK.name}: {len(acks)} acks for {done} complete samples')
    if rec.run.get('status') == 'complete':
        want = int(rec.run.get('expected_samples', n))
        if n != want:
            problems.append(f'complete run with {n} samples, {want} announced')
        for name in names:
            c = len(rec.messages.get(name, []))
            if c != n:
                problems.append(f'{name}: {c} messages in a complete run of {n} samples')
        ends = rec.messages.get(tp.RUN_END.name, [])
        if (len(ends) != 1 or int(ends[0][1].samples) != n
                or ends[0][1].run_id != rec.run_id):
            problems.append('run end missing or wrong: '
                            f'{[(m.run_id, int(m.samples)) for _, m in ends]}')
    return problems


def inspect_mcap(path: str | Path) -> dict:
    """What ``ros2 bag info``/``play`` rely on in a bag's MCAP file, as plain data.

    Parameters
    ----------
    path : path-like
        Bag directory (or its ``.mcap`` file).

    Returns
    -------
    dict
        ``profile``; ``schema_encodings`` and ``message_encodings`` (sets); ``schemas``
        (type name -> schema text); ``channel_metadata_keys`` (topic -> sorted keys);
        ``offered_qos`` (topic -> parsed YAML list); ``topic_type_hash`` (topic -> the
        channel's RIHS01 hash); ``statistics`` (message, channel, chunk,
        metadata counts, start/end time, per-topic counts) or None; ``chunk_indexes``
        (count); ``message_indexed_topics`` (topics with message-index offsets in every chunk
        index); ``metadata_indexes`` (names); ``rosbag2`` (the parsed ``serialized_metadata``
        of the ``rosbag2`` metadata record, or None).
    """
    import yaml
    from mcap.reader import make_reader
    p = Path(path)
    f = mcap_file(p) if p.is_dir() else p
    with open(f, 'rb') as fh:
        r = make_reader(fh)
        header = r.get_header()
        s = r.get_summary()
        rosbag2 = None
        for rec in r.iter_metadata():
            if rec.name == 'rosbag2':
                rosbag2 = yaml.safe_load(rec.metadata['serialized_metadata'])
    if s is None:
        return {'profile': header.profile, 'statistics': None}
    topic_of = {cid: ch.topic for cid, ch in s.channels.items()}
    stats = None
    if s.statistics is not None:
        st = s.statistics
        stats = {'message_count': st.message_count, 'channel_count': st.channel_count,
                 'schema_count': st.schema_count, 'chunk_count': st.chunk_count,
                 'metadata_count': st.metadata_count,
                 'message_start_time': st.message_start_time,
                 'message_end_time': st.message_end_time,
                 'channel_message_counts': {topic_of[c]: n for c, n in
                                            st.channel_message_counts.items()}}
    indexed = None
    for ci in s.chunk_indexes:
        here = {topic_of[c] for c in ci.message_index_offsets}
        indexed = here if indexed is None else indexed & here
    return {
        'profile': header.profile,
        'library': header.library,
        'schema_encodings': {sc.encoding for sc in s.schemas.values()},
        'schemas': {sc.name: sc.data.decode('utf-8') for sc in s.schemas.values()},
        'message_encodings': {ch.message_encoding for ch in s.channels.values()},
        'channel_metadata_keys': {ch.topic: sorted(ch.metadata) for ch in s.channels.values()},
        'offered_qos': {ch.topic: yaml.safe_load(ch.metadata.get('offered_qos_profiles', ''))
                        for ch in s.channels.values()},
        'topic_type_hash': {ch.topic: ch.metadata.get('topic_type_hash')
                            for ch in s.channels.values()},
        'statistics': stats,
        'chunk_indexes': len(s.chunk_indexes),
        'chunk_compressions': {ci.compression for ci in s.chunk_indexes if ci.compression},
        'message_indexed_topics': sorted(indexed or ()),
        'metadata_indexes': [m.name for m in s.metadata_indexes],
        'rosbag2': rosbag2,
    }


# --------------------------------------------------------------------------------------------
# checking, recovering and describing bags
# --------------------------------------------------------------------------------------------

MCAP_MAGIC = b'\x89MCAP0\r\n'
RECOVER_HINT = 'scripts/bag.py recover'


class BagReadError(ValueError):
    """A bag that cannot be read: missing, empty, truncated or not an MCAP, or a malformed
    ``metadata.yaml``. The message is one line naming the file (bad input: exit 2)."""


class UnfinishedBagError(BagReadError):
    """A bag whose writer never finalised it (no ``metadata.yaml`` or no MCAP summary, e.g.
    the recorder was killed with SIGKILL): :func:`recover_bag` (``scripts/bag.py recover``)
    rebuilds a finalised bag from its complete chunks."""


def _one_line(text: Any) -> str:
    return ' '.join(str(text).split())


def _unfinished(f: Path, why: str, bag: Path) -> UnfinishedBagError:
    return UnfinishedBagError(f'{str(f)!r}: unfinished bag ({why}; the writer did not '
                              f'finalise it, e.g. killed with SIGKILL); rebuild a finalised '
                              f'copy with {RECOVER_HINT} {bag} --out NEW_BAG')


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
            raise _unfinished(mcaps[0], 'no metadata.yaml', p)
        raise BagReadError(f'{str(p)!r}: not a rosbag2 bag directory (no metadata.yaml)')
    try:
        doc = yaml.safe_load(meta.read_text('utf-8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise BagReadError(f'{str(meta)!r}: malformed YAML ({_one_line(exc)})') from None
    info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get('relative_file_paths'), list):
        raise BagReadError(f'{str(meta)!r}: not rosbag2 metadata (no '
                           'rosbag2_bagfile_information with relative_file_paths)')
    custom = info.get('custom_data')
    if custom is not None and not isinstance(custom, dict):
        raise BagReadError(f'{str(meta)!r}: custom_data is not a mapping')
    return info


def check_mcap_file(f: Path, bag: Path | None = None) -> Path:
    """Check that ``f`` is a whole MCAP file (magic at both ends); return it.

    Raises
    ------
    BagReadError
        Missing, empty or not an MCAP file; :class:`UnfinishedBagError` without the closing
        magic (a file cut off, or never finalised).
    """
    if not f.is_file():
        raise BagReadError(f'{str(f)!r}: no such storage file')
    size = f.stat().st_size
    if size == 0:
        raise BagReadError(f'{str(f)!r}: empty file, not an MCAP file')
    with open(f, 'rb') as fh:
        head = fh.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagReadError(f'{str(f)!r}: not an MCAP file (no MCAP magic)')
        fh.seek(max(0, size - len(MCAP_MAGIC)))
        tail = fh.read()
    if size < 2 * len(MCAP_MAGIC) + 9 or tail != MCAP_MAGIC:
        raise _unfinished(f, 'no MCAP summary and footer', bag or f.parent)
    return f


def bag_files(path: str | Path) -> list[Path]:
    """Check a bag directory (``metadata.yaml`` and every ``.mcap`` it lists, whole); return
    the storage files in order (one, ``NAME.mcap``, or those of a split bag,
    ``NAME_0.mcap``, ``NAME_1.mcap``, ...).

    Raises
    ------
    BagReadError
        See :func:`bag_metadata` and :func:`check_mcap_file`; also ``relative_file_paths``
        empty or naming anything but files of the directory.
    """
    p = Path(path)
    info = bag_metadata(p)
    files = info['relative_file_paths']
    if not files or not all(isinstance(x, str) and x and Path(x).name == x for x in files):
        raise BagReadError(f'{str(p / "metadata.yaml")!r}: relative_file_paths must list the '
                           f'storage files of the bag directory, it lists {files!r}')
    return [check_mcap_file(p / x, p) for x in files]


def check_bag(path: str | Path) -> Path:
    """Check a bag directory as :func:`bag_files` does; return its first storage file (the
    only one unless the bag is split)."""
    return bag_files(path)[0]


@dataclass
class RecoveredBag:
    """What :func:`recover_bag` made: the new bag and what it kept."""

    path: Path
    source: Path
    chunks: int
    messages: int
    samples: int
    expected_samples: int
    lost_bytes: int
    status: str
    files: int = 1
    counts: dict[str, dict[str, int]] = field(default_factory=dict)


def _scan_records(fh, size: int):
    """``(offset, opcode, body)`` of every whole record after the magic, in file order; stops
    at the first record that runs past the end of the file."""
    import struct
    pos = len(MCAP_MAGIC)
    fh.seek(pos)
    while pos + 9 <= size:
        head = fh.read(9)
        opcode, length = struct.unpack('<BQ', head)
        if pos + 9 + length > size:
            return
        yield pos, opcode, fh.read(length)
        pos += 9 + length


def _source_files(src: Path) -> list[Path]:
    """The storage files of an unfinished (or finalised) bag, in order: those
    ``metadata.yaml`` lists, or without a readable one the directory's ``NAME.mcap`` or
    ``NAME_0.mcap``, ``NAME_1.mcap``, ... (a split bag's)."""
    import re
    if not src.is_dir():
        return [src]
    try:
        info = bag_metadata(src)
        return [src / f for f in info['relative_file_paths']]
    except BagReadError:  # no or a malformed metadata.yaml: the directory's .mcap files
        pass
    found = sorted(src.glob('*.mcap'))
    if len(found) <= 1:
        return found
    split = [re.fullmatch(r'(.*)_(\d+)\.mcap', f.name) for f in found]
    stems = {m.group(1) for m in split if m is not None}
    if None in split or len(stems) != 1:
        raise BagReadError(f'{str(src)!r}: needs one .mcap file or the files NAME_0.mcap, '
                           f'NAME_1.mcap, ... of a split bag, has {[f.name for f in found]!r}')
    by_index = sorted((int(m.group(2)), f) for m, f in zip(split, found, strict=True))
    if [i for i, _ in by_index] != list(range(len(by_index))):
        raise BagReadError(f'{str(src)!r}: the files of a split bag must be numbered 0, 1, '
                           f'..., has {[f.name for _, f in by_index]!r}')
    return [f for _, f in by_index]


def _counts_of(record: dict[str, str] | None) -> dict[str, dict[str, int]] | None:
    """The counts of a :data:`PROGRESS_RECORD` (None if absent or malformed)."""
    if record is None:
        return None
    out = {}
    try:
        for kind in COUNT_KINDS:
            d = json.loads(record[kind])
            if not (isinstance(d, dict) and all(isinstance(k, str) and isinstance(v, int)
                                                for k, v in d.items())):
                return None
            out[kind] = d
    except (KeyError, TypeError, json.JSONDecodeError):
        return None
    return out


def recover_bag(source: str | Path, out: str | Path, *, compression: str = 'none',
                recorder: str = 'scripts/bag.py recover') -> RecoveredBag:
    """Rebuild a complete, finalised bag ``out`` from an unfinished (or cut) one.

    Reads the source's storage files in order (one ``NAME.mcap``, or a split bag's
    ``NAME_0.mcap``, ``NAME_1.mcap``, ...) record by record without seeking to a summary
    (the last file may have none), keeps every whole chunk whose CRC matches up to the first
    file that ends without its data end (cut) or holds a damaged chunk, and writes the
    schemas, channels (with their QoS metadata) and messages, in order, into a new,
    unsplit bag through :class:`RunBagWriter`. The run's configuration is rebuilt from the
    recorded description messages (:func:`hdd_common.describe.run_description`), the
    ``hdd_servo.run`` record says ``status 'recovered'`` with the samples whose every
    message survived; the per-topic ``ignored``/``foreign``/``malformed`` counts are those of
    the last :data:`PROGRESS_RECORD` kept (written by the recorder after each chunk in which
    they changed; ``extra.counts_recovered`` says whether there was one), plus the messages
    recover itself could not write. Per-sample messages of a sample whose measurement was
    lost are dropped (``extra.dropped_unmeasured``), so the result passes :func:`check_run`.
    The source is only read.

    Raises
    ------
    BagPathError
        ``out`` exists (or its parent does not).
    BagReadError
        The source has no ``.mcap`` file, it is not an MCAP file, or no whole chunk with a
        message survived (nothing is created then).
    """
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import breakup_chunk

    src = Path(source)
    dst = check_new_bag_path(out)
    if not src.exists():
        raise BagReadError(f'{str(src)!r}: no such bag directory')
    files = _source_files(src)
    if not files:
        raise BagReadError(f'{str(src)!r}: needs one .mcap file, has none')
    qos_of: dict[str, str | None] = {}  # topic -> offered_qos_profiles, first seen
    messages: list[tuple[str, int, bytes]] = []
    progress: dict[str, str] | None = None
    chunks = 0
    lost = 0
    read_files = 0
    for i, f in enumerate(files):
        if not f.is_file():
            raise BagReadError(f'{str(f)!r}: no such storage file')
        size = f.stat().st_size
        channels: dict[int, Any] = {}
        end = len(MCAP_MAGIC)
        whole = False
        with open(f, 'rb') as fh:
            if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagReadError(f'{str(f)!r}: not an MCAP file (no MCAP magic)')
            read_files += 1
            for pos, opcode, body in _scan_records(fh, size):
                try:
                    recs: list = []
                    if opcode == Opcode.CHUNK:
                        recs = breakup_chunk(Chunk.read(ReadDataStream(BytesIO(body))),
                                             validate_crc=True)
                        chunks += 1
                    elif opcode == Opcode.SCHEMA:
                        recs = [Schema.read(ReadDataStream(BytesIO(body)))]
                    elif opcode == Opcode.CHANNEL:
                        recs = [Channel.read(ReadDataStream(BytesIO(body)))]
                    elif opcode == Opcode.METADATA:
                        recs = [Metadata.read(ReadDataStream(BytesIO(body)))]
                    elif opcode == Opcode.DATA_END:
                        end = pos + 9 + len(body)
                        whole = True
                        break
                except (McapError, ValueError, EOFError, IndexError) as exc:
                    if opcode == Opcode.CHUNK:
                        break  # a damaged chunk: keep what came before
                    raise BagReadError(f'{str(f)!r}: damaged record at byte {pos} '
                                       f'({_one_line(exc)})') from None
                for r in recs:
                    if isinstance(r, Channel):
                        channels[r.id] = r
                        qos_of.setdefault(r.topic, r.metadata.get('offered_qos_profiles'))
                    elif isinstance(r, Message) and r.channel_id in channels:
                        messages.append((channels[r.channel_id].topic, r.log_time, r.data))
                    elif isinstance(r, Metadata) and r.name == PROGRESS_RECORD:
                        progress = r.metadata
                end = pos + 9 + len(body)
        if not whole:  # the file written last (cut), or a damaged one: nothing after it
            lost += size - end + sum(g.stat().st_size for g in files[i + 1:] if g.is_file())
            break
    if not messages:
        raise BagReadError(f'{str(files[0])!r}: no whole chunk with a message; nothing to '
                           'recover')
    frames: dict[str, Any] = {}
    for name, _t, data in messages:
        if name in (t.name for t in tp.DESCRIPTION_TOPICS) and name not in frames:
            try:
                frames[name] = decode(name, data)
            except wire.WireError:
                continue
    plant = frames.get(tp.PLANT_DESCRIPTION.name)
    desc = None
    if plant is not None:
        desc = run_description(plant, frames.get(tp.CONTROLLER_DESCRIPTION.name),
                               frames.get(tp.NN_DESCRIPTION.name))
    counts = _counts_of(progress)
    w = RunBagWriter(dst, desc, recorder=recorder, compression=compression)
    with w:
        for topic, qos in qos_of.items():
            if topic in TOPICS_BY_NAME:
                w.add_topic(topic, [qos] if qos else ())
        for kind, per in (counts or {}).items():
            getattr(w, kind).update(per)
        # The recorder writes messages as they are taken, topic by topic, so a chunk boundary
        # can leave a later topic's message of sample k in the kept chunks and the
        # measurement of k in the lost one: keep per-sample messages of measured samples only.
        measured = sum(1 for name, _t, _d in messages if name == tp.MEASUREMENT.name)
        dropped = 0
        for name, _t, data in messages:
            if name not in TOPICS_BY_NAME:
                continue
            try:
                frame = decode(name, data)
                k = w.sample_of(name, frame)
                if k is not None and k >= measured:
                    dropped += 1
                    continue
                w.write_raw(name, data, frame)
            except (SampleOrderError, ValueError, wire.WireError):
                w.count('ignored', name)
        w.extra.update({'recovered_from': str(src), 'files': read_files, 'chunks': chunks,
                        'lost_bytes': lost, 'dropped_unmeasured': dropped,
                        'counts_recovered': counts is not None})
        w.close('recovered')
    return RecoveredBag(dst, src, chunks, sum(w.counts.values()), w.complete_samples,
                        w.n_samples, lost, 'recovered', read_files,
                        {k: dict(getattr(w, k)) for k in COUNT_KINDS})


def bag_info(path: str | Path) -> dict:
    """What ``scripts/bag.py info`` shows, as plain data (from ``metadata.yaml`` and the
    MCAP summaries): files, size, storage, duration, start and end, message count, chunks
    (summed over the files), topics with type, count and serialization format, the run's
    description and status, and ``file_info``: per storage file its size, messages, chunks
    and first and last log time (from the file's own statistics)."""
    p = Path(path)
    files = bag_files(p)
    meta = bag_metadata(p)
    start = int(meta.get('starting_time', {}).get('nanoseconds_since_epoch', 0))
    dur = int(meta.get('duration', {}).get('nanoseconds', 0))
    custom = meta.get('custom_data') or {}

    def js(key):
        try:
            return json.loads(custom[key]) if key in custom else None
        except (TypeError, json.JSONDecodeError):
            return None

    chunk_count = 0
    compressions: set[str] = set()
    per_file = []
    for f in files:
        try:
            mc = inspect_mcap(f)
        except Exception as exc:  # noqa: BLE001 - any reader failure is a damaged file
            raise BagReadError(f'{str(f)!r}: cannot read the MCAP summary '
                               f'({_one_line(exc)})') from None
        st = mc.get('statistics') or {}
        chunk_count += int(st.get('chunk_count') or 0)
        compressions |= set(mc.get('chunk_compressions', ()))
        per_file.append({'path': f.name, 'size_bytes': f.stat().st_size,
                         'message_count': st.get('message_count'),
                         'chunk_count': st.get('chunk_count'),
                         'start_ns': st.get('message_start_time'),
                         'end_ns': st.get('message_end_time')})
    topics = [{'name': t['topic_metadata']['name'], 'type': t['topic_metadata']['type'],
               'count': int(t['message_count']),
               'serialization_format': t['topic_metadata'].get('serialization_format', ''),
               'type_description_hash': t['topic_metadata'].get('type_description_hash')}
              for t in meta.get('topics_with_message_count') or []]
    return {
        'path': str(p),
        'files': list(meta['relative_file_paths']),
        'size_bytes': sum((p / x).stat().st_size for x in meta['relative_file_paths']),
        'storage_identifier': meta.get('storage_identifier'),
        'ros_distro': meta.get('ros_distro'),
        'duration_ns': dur,
        'start_ns': start,
        'end_ns': start + dur,
        'message_count': int(meta.get('message_count', 0)),
        'chunk_count': chunk_count,
        'compression': sorted(compressions),
        'file_info': per_file,
        'topics': topics,
        'run_id': js(KEY_RUN_ID),
        'scenario': js(KEY_SCENARIO),
        'controller_kind': (js(KEY_CONTROLLER) or {}).get('kind'),
        'nn': (js(KEY_NN_CONFIG) or {}).get('name') if js(KEY_NN_CONFIG) else 'off',
        'run': js(KEY_RUN),
    }


def _fmt_time(ns: int) -> str:
    import datetime
    t = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.UTC)
    return f'{t.strftime("%b %d %Y %H:%M:%S.%f")[:-3]} ({ns / 1e9:.9f})'


def format_bag_info(info: dict) -> str:
    """``info`` laid out the way ``ros2 bag info`` prints a bag (then the run)."""
    def size(n: int) -> str:
        for unit in ('B', 'KiB', 'MiB', 'GiB'):
            if n < 1024 or unit == 'GiB':
                return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
            n /= 1024
        return str(n)  # pragma: no cover

    lines = [
        f'Files:             {info["files"][0] if info["files"] else ""}',
        *(f'                   {x}' for x in info['files'][1:]),
        f'Bag size:          {size(info["size_bytes"])}',
        f'Storage id:        {info["storage_identifier"]}',
        f'ROS Distro:        {info["ros_distro"]}',
        f'Duration:          {info["duration_ns"] / 1e9:.9f}s',
        f'Start:             {_fmt_time(info["start_ns"])}',
        f'End:               {_fmt_time(info["end_ns"])}',
        f'Messages:          {info["message_count"]}',
        f'Chunks:            {info["chunk_count"]}'
        + (f' ({", ".join(info["compression"])})' if info['compression'] else ''),
    ]
    w_name = max((len(t['name']) for t in info['topics']), default=0)
    w_type = max((len(t['type']) for t in info['topics']), default=0)
    for i, t in enumerate(info['topics']):
        head = 'Topic information: ' if i == 0 else '                   '
        lines.append(f'{head}Topic: {t["name"]:<{w_name}} | Type: {t["type"]:<{w_type}} | '
                     f'Count: {t["count"]} | Serialization Format: '
                     f'{t["serialization_format"]}')
    if not info['topics']:
        lines.append('Topic information: ')
    run = info['run'] or {}
    sc = info['scenario']
    lines.append(f'Run:               {info["run_id"]}' if info['run_id'] else
                 'Run:               (no run)')
    if sc is not None:
        desc = ', '.join(f'{k} {sc[k]}' for k in ('plant_model', 'amplitude_um', 'disturbance',
                                                  'duration_s', 'ts_s') if k in sc)
        lines.append(f'Scenario:          {desc}')
        lines.append(f'Controller / NN:   {info["controller_kind"]} / {info["nn"]}')
    lines.append(f'Status:            {run.get("status")} ({run.get("samples")} of '
                 f'{run.get("expected_samples")} samples; recorder {run.get("recorder")})')
    return '\n'.join(lines)


def bag_main(argv: list[str] | None = None) -> int:
    """``bag.py info BAG [--json P] | recover BAG --out NEW``; returns the exit code."""
    import sys
    import time

    from hdd_common.cli import OneLineParser, check_output_path
    p = OneLineParser(prog='bag.py', description='Inspect and recover rosbag2 MCAP bags of '
                      'servo runs, in the manner of ros2 bag.')
    sub = p.add_subparsers(dest='command', required=True, metavar='{info,recover}')
    pi = sub.add_parser('info', help='topics, counts, duration, the run and its status')
    pi.add_argument('bag', type=Path, metavar='BAG')
    pi.add_argument('--json', type=Path, metavar='PATH', help='also write the info as JSON')
    pr = sub.add_parser('recover', help='rebuild a finalised bag from an unfinished one')
    pr.add_argument('bag', type=Path, metavar='BAG')
    pr.add_argument('--out', type=Path, metavar='NEW_BAG', required=True,
                    help='the new bag directory (must not exist)')
    pr.add_argument('--compression', choices=COMPRESSIONS, default='none')
    for sp in (pi, pr):
        sp.error = p.error  # one line, prog bag.py
    args = p.parse_args(argv)
    if args.command == 'info':
        if args.json is not None:
            check_output_path(p, '--json', args.json, suffixes=('.json',))
        try:
            info = bag_info(args.bag)
        except BagReadError as exc:
            p.error(str(exc))
        print(format_bag_info(info))
        if args.json is not None:
            args.json.write_text(json.dumps(info, indent=2) + '\n')
        return 0
    try:
        check_new_bag_path(args.out)
    except BagPathError as exc:
        p.error(f'--out: {exc}')
    t0 = time.monotonic()
    try:
        r = recover_bag(args.bag, args.out, compression=args.compression)
    except (BagReadError, BagPathError) as exc:
        p.error(str(exc))
    except OSError as exc:
        sys.stderr.write(f'bag.py: error: {_one_line(exc)}\n')
        return 1
    print(f'recovered {r.samples} of {r.expected_samples} samples ({r.messages} messages, '
          f'{r.chunks} whole chunks; {r.lost_bytes} bytes after them dropped) from '
          f'{r.source} into {r.path} in {time.monotonic() - t0:.2f} s')
    return 0
