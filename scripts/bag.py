#!/usr/bin/env python3
"""Inspect and recover rosbag2 MCAP bags of servo runs, in the manner of ``ros2 bag``.

    bag.py info BAG [--json PATH]
    bag.py recover BAG --out NEW_BAG [--compression none|zstd]

``recover`` rebuilds a finalised bag from an unfinished one (a recorder killed with SIGKILL):
every whole chunk, the metadata rebuilt from the recorded descriptions, run status
``recovered``, and the run's ignored/foreign/malformed counts as of the last closed chunk.
Both take split bags (``NAME_0.mcap``, ``NAME_1.mcap``, ...): ``info`` lists every file,
``recover`` keeps every finalised file and the whole chunks of the cut one. It never writes
into the source. See ``docs/recording.md`` and
:func:`hdd_bag.bag.recover_bag`.
"""

from __future__ import annotations

import sys

from hdd_bag.bag import bag_main

if __name__ == '__main__':
    sys.exit(bag_main())
