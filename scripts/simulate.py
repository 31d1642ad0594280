#!/usr/bin/env python3
"""Run one Section 5 scenario in one process (plant, PID, optional RBF add-on).

--json, --trace and --plot are derived outputs: an existing file of their kind is
overwritten. The run is held in memory, so it is limited to 20,000,000 samples.
"""

from __future__ import annotations

import sys

from hdd_common.cli import OneLineParser, exit_on_failure
from hdd_nn.rbf import NonFiniteError
from hdd_studies.engine import add_engine_argument, engine_from_args
from hdd_studies.section5.cli import (
    add_scenario_arguments,
    controller_from_args,
    format_metrics,
    scenario_from_args,
    write_outputs,
)
from hdd_studies.section5.loop import simulate

MAX_INPROCESS_SAMPLES = 20_000_000  # about 2 GB of trace arrays


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog='simulate.py', description=__doc__)
    add_scenario_arguments(p)
    add_engine_argument(p)
    args = p.parse_args(argv)
    scenario = scenario_from_args(p, args, max_samples=MAX_INPROCESS_SAMPLES)
    engine_from_args(p, args)
    with exit_on_failure('simulate.py', (NonFiniteError,)):
        trace = simulate(scenario, substeps=args.substeps,
                         controller=controller_from_args(args, scenario.ts_s))
    metrics = write_outputs(trace, scenario, args)
    print(f'{scenario.amplitude_um:g} um, disturbance {scenario.disturbance}, nn {scenario.nn}: '
          + format_metrics(metrics))
    return 0


if __name__ == '__main__':
    sys.exit(main())
