"""The command line of ``scripts/certify.py``: Theorem 1's certificate of an add-on on a loop,
from an in-process run, a recorded trace or a bag, printed as a few lines and written as JSON.

The certificate itself is :mod:`hdd_studies.design.certificate`; this module reads its flags,
fits the ideal weights on the recorded run they name and formats the verdict
(:func:`format_certificate`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from hdd_common.cli import OneLineParser, check_output_path
from hdd_nn.rbf import CONFIG_NAMES, resolve_config
from hdd_studies.design.certificate import certify, fit_ideal_weights, reference_run
from hdd_studies.design.loops import LOOP_NAMES, build_loop
from hdd_studies.engine import add_engine_argument, engine_from_args

__all__ = ['build_parser', 'format_certificate', 'run']


def _sigma(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--sigma must be a number, got {text!r}') from None
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise argparse.ArgumentTypeError(f'--sigma must lie in (0, 1), got {text!r}')
    return v


def _fmt(v) -> str:
    if v is None:
        return 'none'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def format_certificate(out: dict, fit) -> str:
    """The verdict of :func:`hdd_studies.design.certificate.certify` as five lines.

    Parameters
    ----------
    out : dict
        The certificate.
    fit : IdealFit
        The ideal-weight fit it was given (its bound and region).

    Returns
    -------
    str
        Loop and add-on, the Theorem 1 verdict, the certified Gamma and sigma, the linearised
        loop's limit and the ultimate bound (no trailing newline).
    """
    return '\n'.join((
        f"{out['loop']} / {out['nn']} (l = {out['n_nodes']}, law {out['law']}): "
        f"lambda_max(Gamma) = {out['gamma_max_v_per_um']:.4g} V/um per sample, "
        f"sigma = {out['sigma']:.4g}",
        f"  Theorem 1 certified: {_fmt(out['certified'])} (frequency test "
        f"{_fmt(out['certified_fdi'])}, LMI {_fmt(out.get('certified_lmi'))})",
        f"  largest certified Gamma at this sigma: {_fmt(out['max_certified_gamma'])} "
        f"({_fmt(out['gamma_over_max_certified'])} x over); smallest certified sigma at "
        f"this Gamma: {_fmt(out['min_certified_sigma'])}",
        f"  linearised loop: add-on gain {_fmt(out['addon_small_signal_gain'])}, stable up "
        f"to {_fmt(out['linear_stability_gain_limit'])} V/um per sample",
        f"  ultimate bound |y| <= {_fmt(out['ultimate_bound_y_um'])} um "
        f"(fit eps = {_fmt(fit.eps_bound_v)} V over |y - d| <= {_fmt(fit.region_e_um)} um)"))


def build_parser(doc: str) -> OneLineParser:
    """The flags of ``scripts/certify.py``; ``doc``, the script's docstring, gives the
    description (its first paragraph)."""
    p = OneLineParser(prog='certify.py', description=doc.split('\n\n')[0])
    p.add_argument('--loop', choices=LOOP_NAMES, required=True)
    p.add_argument('--nn', choices=CONFIG_NAMES, required=True,
                   help='add-on configuration (node set, Gamma, sigma)')
    p.add_argument('--sigma', type=_sigma, help="forgetting factor per sample (default: the "
                   "configuration's)")
    p.add_argument('--law', choices=('descent', 'printed'),
                   help="weight-law sign (default: the configuration's, 'descent')")
    p.add_argument('--trace', type=Path, metavar='CSV',
                   help='recorded trace (scripts/simulate.py --trace) for the ideal-weight fit '
                        '(default: an in-process run)')
    p.add_argument('--bag', type=Path, metavar='BAG',
                   help='recorded bag (run_graph.py --bag, the recorder) for the ideal-weight '
                        'fit, read with the rosbags reader; its f_true is the plant truth')
    p.add_argument('--no-lmi', action='store_true', help='frequency-domain test only')
    p.add_argument('--json', type=Path, metavar='PATH', help='write the verdict as JSON')
    add_engine_argument(p)
    return p


def run(p: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Check the flags (one-line usage errors through ``p``), certify, print the verdict and
    write its JSON; exit code 0."""
    check_output_path(p, '--json', args.json)
    if args.trace is not None and not args.trace.is_file():
        p.error(f'--trace {str(args.trace)!r}: no such file')
    if args.trace is not None and args.bag is not None:
        p.error('--trace and --bag: give one recorded run, not two')
    cfg = resolve_config(args.nn)
    if args.law is not None:
        cfg = dataclasses.replace(cfg, law=args.law)
    loop = build_loop(args.loop)
    if args.trace is not None:
        from hdd_common.trace import read_trace_csv
        try:
            tr = read_trace_csv(args.trace)
        except (OSError, ValueError, KeyError) as exc:
            p.error(f'--trace {str(args.trace)!r}: {exc}')
        y, d, f = tr.y, tr.d, tr.f_true
        _check_run(p, f'--trace {str(args.trace)!r}', y, d, f)
    elif args.bag is not None:
        from hdd_bag import bag as hbag
        try:
            rec = hbag.read_bag(args.bag)
            tr = rec.complete_trace  # a stopped run's last sample lacks its truth
        except (OSError, ValueError, KeyError) as exc:  # BagReadError is a ValueError
            p.error(f'--bag {str(args.bag)!r}: {exc}')
        if rec.open_loop or (tr.f_true.size and not np.isfinite(tr.f_true).any()):
            p.error(f'--bag {str(args.bag)!r}: the run has no plant truth (an open-loop '
                    'replay?); the fit needs f_true')
        y, d, f = tr.y, tr.d, tr.f_true
        _check_run(p, f'--bag {str(args.bag)!r}', y, d, f)
    else:  # the one case that runs a loop
        engine_from_args(p, args)
        y, d, f = reference_run(args.loop, cfg)
    fit = fit_ideal_weights(cfg, y, d, f)
    out = certify(loop, cfg, sigma=args.sigma, fit=fit, lmi=not args.no_lmi)
    print(format_certificate(out, fit))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2, allow_nan=True) + '\n')
    return 0


def _check_run(p, what: str, y, d, f) -> None:
    """A recorded run the ideal-weight fit can take: samples, every value finite."""
    if y.size == 0:
        p.error(f'{what}: the run has no samples; the fit needs a recorded run')
    for name, v in (('y', y), ('d', d), ('f_true', f)):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            p.error(f'{what}: {name} is not finite in {bad.size} of {v.size} samples (first at '
                    f'sample {bad[0]}: {float(v[bad[0]])!r}); the fit needs finite values')
