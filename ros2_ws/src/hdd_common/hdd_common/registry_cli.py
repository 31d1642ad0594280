"""``scripts/parts.py``: what the registry holds, and what it could not load.

    parts.py [KIND] [--json PATH|-]

Prints every registered plant model, controller kind and add-on kind (or those of ``KIND``)
with its package, its description, its parameters (default and unit) and, for an add-on, its
named configurations; then every problem line (a name clash, a broken entry point, a
malformed part). Exit status 0, or 2 when there is a problem (a broken plug-in is a bad input).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hdd_common import registry
from hdd_common.cli import OneLineParser
from hdd_common.exits import EXIT_OK, EXIT_USAGE


def listing(kinds: tuple[str, ...]) -> dict:
    """``{kind: [part description, ...], 'problems': [...]}`` (JSON-able)."""
    out: dict = {}
    for kind in kinds:
        rows = []
        for part in registry.parts(kind).values():
            row = part.describe()
            if isinstance(part, registry.CompensatorPart):
                row['configs'] = list(part.configs)
                row['default_config'] = part.default_config
            if isinstance(part, registry.PlantPart):
                row['controller'] = part.controller
            rows.append(row)
        out[kind] = rows
    out['problems'] = registry.problems()
    return out


def format_listing(data: dict) -> str:
    """The human-readable form of :func:`listing`."""
    lines = []
    for kind in registry.GROUPS:
        if kind not in data:
            continue
        lines.append(f'{kind}s ({registry.GROUPS[kind]}):')
        for row in data[kind]:
            default = ' [default]' if registry.DEFAULTS[kind] == row['name'] else ''
            lines.append(f"  {row['name']}{default} (package {row['package']}): "
                         f"{row['description']}")
            for p in row['params']:
                unit = f" {p['unit']}" if p['unit'] else ''
                lines.append(f"      {p['name']} = {p['default']!r}{unit}: {p['description']}")
            if row.get('configs'):
                lines.append(f"      configurations: {', '.join(row['configs'])}")
    for problem in data['problems']:
        lines.append(f'problem: {problem}')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``scripts/parts.py``."""
    p = OneLineParser(prog='parts.py', description=__doc__.split('\n\n')[0])
    p.add_argument('kind', nargs='?', choices=tuple(registry.GROUPS),
                   help='only this kind of part (default: every kind)')
    p.add_argument('--json', metavar='PATH',
                   help="write the listing as JSON to PATH ('-': standard output)")
    args = p.parse_args(argv)
    kinds = (args.kind,) if args.kind else tuple(registry.GROUPS)
    data = listing(kinds)
    if args.json == '-':
        sys.stdout.write(json.dumps(data, indent=2, allow_nan=True) + '\n')
    else:
        if args.json is not None:
            path = Path(args.json)
            if path.is_dir() or not path.parent.is_dir():
                p.error(f'--json {args.json!r}: not a file in an existing directory')
            path.write_text(json.dumps(data, indent=2, allow_nan=True) + '\n')
        print(format_listing(data))
    for problem in data['problems']:
        sys.stderr.write(f'parts.py: error: {problem}\n')
    return EXIT_USAGE if data['problems'] else EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
