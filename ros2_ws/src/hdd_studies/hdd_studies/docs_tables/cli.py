"""``scripts/docs_tables.py``: check, re-render or record the docs' results tables."""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from hdd_common.cli import OneLineParser


def build_parser(doc: str, root: Path) -> OneLineParser:
    """The flags of ``scripts/docs_tables.py`` (``doc``: its help text; ``root``: the default
    repository root)."""
    p = OneLineParser(prog='docs_tables.py', description=doc.split('\n\n')[0])
    mode = p.add_mutually_exclusive_group()
    mode.add_argument('--check', action='store_true',
                      help='write nothing; exit 1 naming the first table or parameter file '
                           'that differs from its rendering (the default)')
    mode.add_argument('--write', action='store_true',
                      help='re-render every table and parameter file in place')
    mode.add_argument('--record', type=Path, metavar='JSON',
                      help='write a results JSON from --from (what the tool wrote) and '
                           '--command (what ran)')
    p.add_argument('--root', type=Path, default=root,
                   help='the repository root (default: this checkout)')
    p.add_argument('--from', dest='sources', type=Path, action='append', metavar='FILE',
                   help='with --record: the tool\'s output (repeat for a run of several '
                        'commands: the data is then the list)')
    p.add_argument('--command', dest='commands', action='append', metavar='CMD',
                   help='with --record: the command that wrote each --from, in order')
    p.add_argument('--parse', choices=('json', 'tune-gamma'), default='json',
                   help="with --record: how to read --from ('tune-gamma': the Markdown grid "
                        'scripts/tune_gamma.py prints)')
    p.add_argument('--commit', help='with --record: the commit the tool ran at (default HEAD)')
    p.add_argument('--date', help='with --record: the date it ran (default today, UTC)')
    return p


def run(p: OneLineParser, args: argparse.Namespace) -> int:
    """Check, write or record; the exit code (0, 1 a table differs, 2 a bad file)."""
    from hdd_studies import docs_tables as dt

    if args.record is not None:
        return _record(p, args, dt)
    if args.sources or args.commands or args.commit or args.date:
        p.error('--from, --command, --commit and --date go with --record')
    try:
        if args.write:
            for path in dt.write(args.root):
                print(f'wrote {path}')
            return 0
        bad = dt.check(args.root)
    except dt.DocsTablesError as exc:
        print(f'docs_tables.py: error: {exc}', file=sys.stderr)
        return 2
    if bad:
        print(f'docs_tables.py: {bad[0]} (scripts/docs_tables.py --write re-renders it; '
              f'{len(bad)} in all)', file=sys.stderr)
        return 1
    return 0


def _record(p: OneLineParser, args, dt) -> int:
    if not args.sources or not args.commands or len(args.sources) != len(args.commands):
        p.error('--record needs one --command for each --from')
    data = []
    for src in args.sources:
        try:
            text = src.read_text()
        except OSError as exc:
            p.error(f'--from: cannot read {str(src)!r} ({exc.strerror})')
        try:
            data.append(dt.parse_gamma_sweep(text) if args.parse == 'tune-gamma'
                        else json.loads(text))
        except (ValueError, dt.DocsTablesError) as exc:
            p.error(f'--from: {str(src)!r} is not {args.parse} output ({exc})')
    commit = args.commit or dt.git_commit(args.root)
    date = args.date or datetime.datetime.now(datetime.UTC).date().isoformat()
    cmd = args.commands[0] if len(args.commands) == 1 else args.commands
    out = dt.record(args.record, data[0] if len(data) == 1 else data, cmd, commit, date)
    print(f'wrote {out}')
    return 0
