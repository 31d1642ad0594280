#!/usr/bin/env python3
"""Inspect and recover rosbag2 MCAP bags of servo runs, in the manner of ``ros2 bag``.

    bag.py info BAG [--json PATH]
    bag.py recover BAG --out NEW_BAG [--compression none|zstd]

``recover`` rebuilds a finalised bag from an unfinished one (a recorder killed with SIGKILL):
every whole chunk, the metadata rebuilt from the recorded descriptions, run status
``recovered``. It never writes into the source. See ``docs/recording.md`` and
:func:`hdd_bag.bag.recover_bag`.
"""

from __future__ import annotations

import sys

from hdd_bag.bag import bag_main

if __name__ == '__main__':
    sys.exit(bag_main())
