#!/usr/bin/env python3
"""Monte Carlo robustness study: how each compensator fares over a population of drives.

N drives are drawn within tolerances of the plant parameters (gain, each flexible mode's
frequency and damping, the friction and bias levels; uniform spreads, defaults in
docs/robustness.md), each with its own disturbance realisation, and every named compensator
runs on every drive. Section 5: step metrics of a 1 um step (Peng VCM, PID); Section 6: error
rejection at 10 Hz, 30 Hz and its peak (spin stand, 10th-order controller). Prints per
compensator the 5/50/95th percentiles, the paired difference to the linear loop and the
unstable (and unsettled) fractions; writes box plots, and the whole result with --json.

The chunks of drives run on a Dask cluster: an embedded one of this machine, or the one of
--scheduler (or $HDD_SERVO_SCHEDULER); the results do not depend on the workers or the
chunking (docs/deployment.md).
"""

from __future__ import annotations

import sys

from hdd_studies.montecarlo.cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
