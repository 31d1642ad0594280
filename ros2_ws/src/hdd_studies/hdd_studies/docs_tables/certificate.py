"""Renderers of Theorem 1 (``scripts/certify.py``, ``scripts/map.py``)."""

from __future__ import annotations

from collections.abc import Sequence

from hdd_studies.docs_tables.render import _block, _bullet, _f, _g, _table, table
from hdd_studies.docs_tables.results import Result


@table('certificate')
def _certificate(results: Sequence[Result]) -> str:
    """docs/certificate.md: the paper's configurations against Theorem 1."""
    (res,) = results
    rows = []
    for c in res.data:
        sig = c['min_certified_sigma']
        rows.append([c['loop'], c['nn'], c['law'], str(c['n_nodes']),
                     _g(c['gamma_max_v_per_um']), _g(c['sigma']),
                     'yes' if c['certified'] else 'no', _g(c['max_certified_gamma']),
                     _g(c['gamma_over_max_certified']), 'none' if sig is None else _g(sig),
                     _g(c['addon_small_signal_gain']), _g(c['linear_stability_gain_limit'])])
    return _block(_table(['loop', 'nn', 'law', 'l', 'gamma', 'sigma', 'certified',
                          'largest certified gamma', 'x over', 'smallest certified sigma', 'g',
                          'linear limit of g'], rows), results)


@table('certificate-lmi')
def _certificate_lmi(results: Sequence[Result]) -> str:
    """docs/certificate.md: the LMI beside the frequency test, and the bound at half the
    largest certified Gamma."""
    (res,) = results
    rows = []
    for c in res.data:
        half = c.get('at_half_max_certified_gamma') or {}
        bound = half.get('ultimate_bound_y_um')
        rows.append([c['loop'], c['nn'], c['lmi_status'],
                     'yes' if c['lmi_agrees_with_fdi'] else 'no',
                     'feasible' if c['lmi_at_0.9_max_certified_gamma'] else 'infeasible',
                     'feasible' if c['lmi_at_1.1_max_certified_gamma'] else 'infeasible',
                     'none' if bound is None else f'{bound:,.0f}',
                     '-' if bound is None else ('yes' if half['bound_inside_region'] else 'no'),
                     _g(c['fit']['eps_bound_v'], 2), _g(c['fit']['region_e_um'], 2)])
    return _block(_table(['loop', 'nn', 'LMI at the configuration', 'agrees with (FDI)',
                          'at 0.9 x largest certified gamma', 'at 1.1 x',
                          '\\|y\\| bound at half of it (um)', 'inside the fit region',
                          'fit eps (V)', 'fit region max\\|y - d\\| (um)'], rows), results)


@table('certificate-maps', 2)
def _certificate_maps(results: Sequence[Result]) -> str:
    """docs/certificate.md: what the two maps of scripts/map.py found."""
    rows = []
    for r in results:
        d = r.data
        cert, rho = d['certified'], d['spectral_radius']
        n = sum(len(row) for row in cert)
        stable = sum(1 for row in rho for x in row if x is not None and x < 1.0)
        rows.append([d['loop'], d['nn'], f"{len(cert)} x {len(cert[0])}",
                     f'{sum(map(sum, cert)):,} of {n:,}', f'{stable:,}',
                     _f(d['elapsed_s'])])
    return _block(_table(['loop', 'nn', 'grid (Gamma x sigma)', 'certified cells',
                          'linearly stable cells', 'cells computed in (s)'], rows), results)


@table('readme-certificate')
def _readme_certificate(results: Sequence[Result]) -> str:
    (res,) = results
    s5 = next(c for c in res.data if c['loop'] == 'section5' and c['law'] == 'descent')
    cert = [c['nn'] for c in res.data if c['certified']]
    none = 'none of the paper\'s configurations is certified' if not cert else (
        f"certified: {', '.join(cert)}")
    margin = min(c['linear_stability_gain_limit'] / c['addon_small_signal_gain']
                 for c in res.data if c['law'] == 'descent')
    text = (f"Theorem 1 (`docs/certificate.md`): {none} (Section 5's Gamma is "
            f"{s5['gamma_over_max_certified']:.0e} x the largest certified one); their "
            'linearised loops (weight law `descent`) are stable with margin (the add-on gain g '
            f'{margin:.1f} x or more below its limit)')
    return _bullet(text.replace('e+0', 'e'), results)


