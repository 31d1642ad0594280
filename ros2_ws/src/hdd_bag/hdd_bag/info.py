"""``scripts/bag.py``: ``info`` (what ``ros2 bag info`` prints, and the run) and
``recover``."""

from __future__ import annotations

import json
from pathlib import Path

from hdd_bag.errors import BagPathError, BagReadError, one_line
from hdd_bag.metadata import (
    KEY_CONTROLLER,
    KEY_NN_CONFIG,
    KEY_RUN,
    KEY_RUN_ID,
    KEY_SCENARIO,
    bag_metadata,
)
from hdd_bag.recovery import recover_bag
from hdd_bag.storage import COMPRESSIONS, bag_files, inspect_mcap
from hdd_bag.writer import check_new_bag_path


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
                               f'({one_line(exc)})') from None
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
        f'Compression:       {", ".join(info["compression"]) or "none"} (MCAP chunks)',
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
    lines += ['Service:           0', 'Service information: ']  # a servo run has none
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
    """``bag.py info BAG [--json P|-] | recover BAG --out NEW``; returns the exit code."""
    import sys
    import time

    from hdd_common.cli import OneLineParser, check_output_path
    p = OneLineParser(prog='bag.py', description='Inspect and recover rosbag2 MCAP bags of '
                      'servo runs, in the manner of ros2 bag.')
    sub = p.add_subparsers(dest='command', required=True, metavar='{info,recover}')
    pi = sub.add_parser('info', help='topics, counts, duration, the run and its status')
    pi.add_argument('bag', type=Path, metavar='BAG')
    pi.add_argument('--json', type=Path, metavar='PATH',
                    help="also write the info as JSON ('-': only the JSON, to standard output)")
    pr = sub.add_parser('recover', help='rebuild a finalised bag from an unfinished one')
    pr.add_argument('bag', type=Path, metavar='BAG')
    pr.add_argument('--out', type=Path, metavar='NEW_BAG', required=True,
                    help='the new bag directory (must not exist)')
    pr.add_argument('--compression', choices=COMPRESSIONS, default='none')
    for sp in (pi, pr):
        sp.error = p.error  # one line, prog bag.py
    args = p.parse_args(argv)
    if args.command == 'info':
        to_stdout = args.json == Path('-')
        if args.json is not None and not to_stdout:
            check_output_path(p, '--json', args.json, suffixes=('.json',))
        try:
            info = bag_info(args.bag)
        except BagReadError as exc:
            p.error(str(exc))
        text = json.dumps(info, indent=2) + '\n'
        if to_stdout:
            sys.stdout.write(text)
            return 0
        print(format_bag_info(info))
        if args.json is not None:
            args.json.write_text(text)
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
        sys.stderr.write(f'bag.py: error: {one_line(exc)}\n')
        return 1
    print(f'recovered {r.samples} of {r.expected_samples} samples ({r.messages} messages, '
          f'{r.chunks} whole chunks; {r.lost_bytes} bytes after them dropped) from '
          f'{r.source} into {r.path} in {time.monotonic() - t0:.2f} s')
    return 0
