#!/usr/bin/env python3
"""Run one scenario on the distributed graph: plant, controller and NN as separate processes.

Section 5 (default): takes the same scenario flags as ``simulate.py`` and writes the same
outputs (``--json``, ``--trace``, ``--plot``). ``--spinstand``: one Section 6 spin-stand
scenario (sine, step or d = 0 demand; spin-stand plant with the disk disturbances, the Section 6
controller, a Table 2 NN set), the one ``hdd_studies.spinstand.loops.stepwise_run`` computes in
process. The trace is built from the values that crossed the wire. The nodes run on a private
ROS_DOMAIN_ID with localhost discovery; every process is stopped on success, on failure and on
Ctrl-C/SIGTERM. ``--hosts netns`` (root only) runs each node and the recorder in a network
namespace of its own, as separate hosts joined by a private bridge, DDS over UDPv4 only,
discovering each other by multicast (``--discovery subnet``) or static peers (``static``); every
namespace is removed at the end (``hdd_bringup.netns``, ``docs/deployment.md``). ``--compose``
runs plant, controller and NN as nodes of one process (``hdd_bringup.compose``: each its own
node, parameters, topics and pairing; the recorder of ``--bag`` stays a process), in less time
per sample, on one host. Exit status: 0
success, 1 a node failed (or the namespaces could not be made), 2 usage error, 130 interrupted.
"""

from __future__ import annotations

import sys

from hdd_studies.graph_cli import build_parser, parse_args, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, parse_args(p, argv))


if __name__ == '__main__':
    sys.exit(main())
