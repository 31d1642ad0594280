#!/usr/bin/env python3
"""Metrics and the paper's Figs. 3-4 analogues from recorded bags, each run labelled from its
announcements (step metrics of a Section 5 run, the error rejection of a spin-stand sine run,
the comparison with its source of an open-loop NN replay).

    analyze.py BAG... [--json PATH] [--plot DIR] [--window MS] [--reader rosbags|mcap]

See ``docs/recording.md`` and :mod:`hdd_studies.analysis`.
"""

from __future__ import annotations

import sys

from hdd_studies.analysis import main

if __name__ == '__main__':
    sys.exit(main())
