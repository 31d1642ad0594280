"""The MCAP storage of a bag: writing files in bounded chunks, checking and inspecting them.

A bag of this project is a rosbag2 directory ``PATH/`` holding ``metadata.yaml`` and
``PATH.mcap`` -- or, split by size or duration as rosbag2 splits, ``PATH_0.mcap``,
``PATH_1.mcap``, ..., each a complete MCAP -- with what rosbag2 Jazzy's MCAP storage writes:
profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr``, channel metadata
``offered_qos_profiles`` and ``topic_type_hash``, the ``rosbag2`` metadata record, message
indexes and statistics. :class:`McapBagStorage` writes it with the ``mcap`` package's writer
in chunks of bounded simulated duration and size, each written to the file when it closes, so
a writer killed with SIGKILL loses only its open chunk. :func:`bag_files` checks a bag's files
(magic at both ends: a file without its closing magic is unfinished); :func:`inspect_mcap`
lists what ``ros2 bag`` relies on in one file.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hdd_bag.errors import BagReadError, unfinished_error
from hdd_bag.metadata import bag_metadata, bagfile_information, dump_yaml
from hdd_bag.qos import dump_qos, qos_profiles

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

MCAP_MAGIC = b'\x89MCAP0\r\n'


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
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(info).strip()})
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
        profiles = qos_profiles(offered_qos_profiles)  # ValueError: not a sequence of QoS maps
        cid = self._register(topic, msgtype, msgdef, qos, rihs01)
        self._connections.append((topic, msgtype, msgdef, qos, rihs01))
        self.topics.append({'name': topic, 'type': msgtype, 'serialization_format': 'cdr',
                            'offered_qos_profiles': profiles,
                            'type_description_hash': rihs01})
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
        """``rosbag2_bagfile_information`` as rosbag2 Jazzy writes it (every file so far;
        :func:`hdd_bag.metadata.bagfile_information`)."""
        return bagfile_information(
            self.files, [(tm, self.counts[i + 1]) for i, tm in enumerate(self.topics)],
            self.custom_data)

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
        tmp.write_text(dump_yaml({'rosbag2_bagfile_information': info}), 'utf-8')
        tmp.replace(meta)


def mcap_file(path: str | Path) -> Path:
    """The first ``.mcap`` file of a bag directory (the only one unless it is split; from
    ``metadata.yaml``, checked with :func:`bag_files`)."""
    return check_bag(path)


def mcap_files(path: str | Path) -> list[Path]:
    """Every ``.mcap`` file of a bag directory, in order (:func:`bag_files`)."""
    return bag_files(path)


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
        raise unfinished_error(f, 'no MCAP summary and footer', bag or f.parent)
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


def scan_records(fh, size: int):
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
