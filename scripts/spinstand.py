#!/usr/bin/env python3
"""Section 6 on a simulated spin stand: error rejection, PES spectra and step averages.

Runs the study of docs/spinstand.md on the batched engine for the Section 6 loop (spin-stand
plant, 10th-order controller, 33 kHz; linear and the four Table 2 configurations) and the
Section 5 loop (Peng plant, PID, 10 kHz), then writes OUT/report.md (Tables 3 and 4 analogues
with the paper's numbers) and the figures (Figs. 7-15 analogues) as PNG.
"""

from __future__ import annotations

import sys

from hdd_studies.spinstand.study_cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
