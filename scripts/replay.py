#!/usr/bin/env python3
"""Replay a recorded run: republish it in sample order with /clock, or drive a live NN node.

    replay.py BAG [--rate R] [--topics T ...] [--wait-subscribers N] [--wait-timeout S]
              [--domain-id N]
    replay.py BAG --drive nn --out NEW_BAG [--config NAME] [--config-json JSON] [--law LAW]
              [--use-running-node] [--domain-id N]

Runs on a private, reserved ROS_DOMAIN_ID unless --domain-id shares one. See
``docs/recording.md`` and :mod:`hdd_bag.replay`.
"""

from __future__ import annotations

import sys

from hdd_bag.replay import main

if __name__ == '__main__':
    sys.exit(main())
