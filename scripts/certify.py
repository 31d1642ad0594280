#!/usr/bin/env python3
"""Theorem 1 certificate of an NN add-on on the Section 5 or Section 6 loop.

Checks the appendix's sufficient conditions (26) two ways (an LMI solved with cvxpy +
Clarabel, and the frequency-domain condition it reduces to), and prints the largest certified
Gamma, the smallest certified sigma, the linearised loop's stability limit and, where the
conditions hold, the ultimate bound on |y| from ideal weights fitted on a recorded run
(an in-process run, a ``--trace`` CSV or a recorded ``--bag``). See docs/certificate.md.

Usage::

    python scripts/certify.py --loop section5 --nn paper-sim --json results/cert.json
"""

from __future__ import annotations

import sys

from hdd_studies.design.certify_cli import build_parser, run


def main(argv: list[str] | None = None) -> int:
    p = build_parser(__doc__)
    return run(p, p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
