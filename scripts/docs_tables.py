#!/usr/bin/env python3
"""Render the results tables of README.md and docs/*.md from docs/results/*.json.

Every results table of the docs sits between ``<!-- table: NAME (from docs/results/X.json) -->``
and ``<!-- end table -->`` and is rendered from that JSON, a named run of one of the project's
tools (hdd_studies.docs_tables). The nodes' parameter files under ros2_ws/src/*/config/ are
generated from the registry (hdd_nn.params_files) and checked alike.

Usage::

    scripts/docs_tables.py --check     # exit 1 naming the first table or file that differs
    scripts/docs_tables.py --write     # re-render every table and parameter file in place
    scripts/docs_tables.py --record docs/results/X.json --from OUT.json \\
        --command 'scripts/spinstand.py --json OUT.json'   # wrap a tool's output as a run
"""

from __future__ import annotations

import sys
from pathlib import Path

from hdd_studies.docs_tables.cli import build_parser, run

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__, ROOT)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
