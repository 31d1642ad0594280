#!/usr/bin/env python3
"""The RBF add-on against baselines of the same low-frequency gain, on one loop.

Puts the loop's RBF configurations (Section 5: 'paper-sim' and the s5-* sets; Section 6: the
four Table 2 sets under every reading) beside the leaky integrator of the same small-signal
gain, disturbance observers, and the add-ons at the gains that reach the paper's 15 and 20 dB
at 10 Hz, every add-on resolved through the registry (hdd_common.registry; --nn adds any
registered one). Measured on the batched engine as the Section 6 study measures, with the
linearised prediction, the stability limit and Theorem 1's verdict beside each
(docs/baselines.md). Writes OUT/baselines_<loop>.md and the figures; --json writes
{"rows": [...], "gain_needed": [...]}.

Usage::

    python scripts/baselines.py --loop section6 --out results/baselines \\
        --json results/baselines/section6.json
"""

from __future__ import annotations

import sys

from hdd_studies.baselines.cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv), argv)


if __name__ == '__main__':
    sys.exit(main())
