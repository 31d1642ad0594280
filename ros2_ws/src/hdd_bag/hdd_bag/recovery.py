"""Recovering an unfinished bag (its recorder killed): :func:`recover_bag` rebuilds a
complete, finalised bag from every whole chunk whose CRC matches (``scripts/bag.py recover``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hdd_bag.errors import BagReadError, SampleOrderError, one_line
from hdd_bag.frames import TOPICS_BY_NAME, decode
from hdd_bag.metadata import COUNT_KINDS, bag_metadata
from hdd_bag.qos import parse_qos
from hdd_bag.storage import MCAP_MAGIC, PROGRESS_RECORD, scan_records
from hdd_bag.writer import RunBagWriter, check_new_bag_path
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.describe import run_description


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


def source_files(src: Path) -> list[Path]:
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


def counts_of(record: dict[str, str] | None) -> dict[str, dict[str, int]] | None:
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


def _is_qos_text(text: str | None) -> bool:
    """Whether a recorded channel's ``offered_qos_profiles`` is a sequence of QoS maps (else
    the recovered topic gets the graph's default profile)."""
    if not text:
        return False
    try:
        return bool(parse_qos(text))
    except ValueError:
        return False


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
    files = source_files(src)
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
            for pos, opcode, body in scan_records(fh, size):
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
                                       f'({one_line(exc)})') from None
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
    counts = counts_of(progress)
    w = RunBagWriter(dst, desc, recorder=recorder, compression=compression)
    with w:
        for topic, qos in qos_of.items():
            if topic in TOPICS_BY_NAME:
                w.add_topic(topic, [qos] if _is_qos_text(qos) else ())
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
