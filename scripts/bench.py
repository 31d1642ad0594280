#!/usr/bin/env python3
"""Speed of the distributed loop against its floor (a benchmark, not a test).

The ping-pong floor, the graph's and the in-process loop's time per sample (interleaved,
median over ``--repeats`` runs), the spin-stand study's wall time and the design tools'
figures, each against its target; ``--soak [N]`` alone: the memory of every node over a long
run. What each figure measures: ``hdd_studies.bench`` (``ros2_ws/src/hdd_studies/hdd_studies/
bench/__init__.py``) and docs/performance.md.

Usage::

    python scripts/bench.py --json results/bench.json
"""

from __future__ import annotations

import sys

from hdd_studies.bench.cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
