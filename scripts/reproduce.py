#!/usr/bin/env python3
"""Reproduce the paper's Section 5 simulation study and write its report and figures.

By default every run goes through the ROS 2 graph (plant, controller and NN nodes as separate
processes) and is recorded to a rosbag2 MCAP bag under bags/; the report is computed from the
bags. ``--inprocess`` runs the same study with the in-process loop instead (no ROS, seconds).
"""

from __future__ import annotations

import sys

from hdd_studies.section5.reproduce_cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
