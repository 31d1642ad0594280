#!/usr/bin/env python3
"""Sweep the Section 5 adaptation gain Gamma and print the settling/overshoot grid (Markdown).

The paper gives no Gamma for Section 5; this is the sweep behind the value chosen for
``hdd_nn.rbf.PAPER_SIM_GAMMA`` (see docs/reproduction.md).
"""

from __future__ import annotations

import sys

from hdd_studies.section5.gamma_cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
