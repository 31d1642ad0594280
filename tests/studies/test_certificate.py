"""Theorem 1 certificate: the closed loop, the LMI against the frequency test, the limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hdd_nn.rbf import named_config
from hdd_plant.spinstand import zoh_frequency_response
from hdd_studies.design import certificate as cert
from hdd_studies.design.loops import addon_gain, build_loop, spectral_radius
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import closed_loop_poles


@pytest.fixture(scope='module')
def loops():
    return {name: build_loop(name) for name in ('section5', 'section6')}


@pytest.mark.parametrize('name', ['section5', 'section6'])
def test_matched_transfer_is_p_over_one_plus_pc(loops, name):
    loop, spec = loops[name], LOOPS[name]
    f = np.geomspace(5.0, 0.45 / spec.ts_s, 40)
    p = zoh_frequency_response(spec.plant_model(), f, spec.ts_s)
    c = spec.controller().frequency_response(f)
    g = loop.matched_response(2 * np.pi * f * spec.ts_s)
    np.testing.assert_allclose(g, p / (1.0 + p * c), rtol=1e-8)


@pytest.mark.parametrize('name', ['section5', 'section6'])
def test_closed_loop_poles_are_the_study_poles(loops, name):
    spec = LOOPS[name]
    ref = np.sort_complex(closed_loop_poles(spec.plant_model(), spec.controller()))
    got = np.linalg.eigvals(loops[name].a)
    # Section 5 carries a zero delay state (one extra pole at 0).
    got = np.sort_complex(got[np.argsort(np.abs(got))[got.size - ref.size:]])
    np.testing.assert_allclose(got, ref, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize('law', ['descent', 'printed'])
@pytest.mark.parametrize('factor', [0.5, 0.9, 1.1, 2.0])
def test_lmi_agrees_with_frequency_test(loops, law, factor):
    """Either side of the (FDI) limit, the SDP (small slack) gives the same verdict."""
    loop = loops['section5']
    cfg = dataclasses.replace(named_config('paper-sim'), law=law)
    sign = 1.0 if law == 'descent' else -1.0
    gmax = cert.max_certified_gamma(loop, cfg.sigma, 3, sign)
    gamma = factor * gmax
    fdi = cert.fdi_certified(loop, gamma, cfg.sigma, 3, sign)
    assert fdi == (factor < 1.0)
    assert cert.lmi_certified(loop, gamma, cfg.sigma, 3, sign).feasible == fdi


@pytest.mark.slow
def test_lmi_agrees_on_section6(loops):
    loop = loops['section6']
    cfg = named_config('table2-nodes235')
    gmax = cert.max_certified_gamma(loop, cfg.sigma, 3, 1.0)
    assert cert.lmi_certified(loop, 0.8 * gmax, cfg.sigma, 3, 1.0).feasible


@pytest.mark.parametrize('name, sigma, law', [('section5', 1e-6, 1.0), ('section5', 1e-3, -1.0),
                                              ('section6', 1.2e-4, 1.0),
                                              ('section6', 0.05, -1.0)])
def test_max_certified_gamma_is_the_boundary(loops, name, sigma, law):
    loop = loops[name]
    g = cert.max_certified_gamma(loop, sigma, 3, law)
    assert g > 0.0
    assert cert.fdi_margin(loop, 0.999 * g, sigma, 3, law) < 0.0
    assert cert.fdi_margin(loop, 1.001 * g, sigma, 3, law) > 0.0


@pytest.mark.parametrize('gamma', [1e-4, 1e-3])
def test_min_certified_sigma_is_the_boundary(loops, gamma):
    loop = loops['section6']
    s = cert.min_certified_sigma(loop, gamma, 3, 1.0)
    assert s is not None and 0.0 < s < 1.0
    assert cert.fdi_margin(loop, gamma, 1.001 * s, 3, 1.0) < 0.0
    assert cert.fdi_margin(loop, gamma, 0.999 * s, 3, 1.0) > 0.0


@pytest.mark.parametrize('name, sign', [('section5', 1.0), ('section6', 1.0),
                                        ('section5', -1.0)])
def test_linear_stability_limit_is_where_a_pole_leaves(loops, name, sign):
    loop = loops[name]
    g = cert.linear_stability_gain_limit(loop, 1e-4, sign)
    assert 0.0 < g < np.inf
    assert spectral_radius(loop, 0.99 * g, 1e-4, sign) < 1.0
    assert spectral_radius(loop, 1.01 * g, 1e-4, sign) > 1.0


def test_addon_gain_is_gamma_times_basis_at_origin():
    cfg = named_config('table2-node5')  # one centred node: s(0, 0) = 1
    assert addon_gain(cfg) == pytest.approx(cfg.gamma[0])
    cfg = named_config('paper-sim')
    s0 = np.exp(-(0.167 / 0.158) ** 2 - (0.033 / 0.0707) ** 2)
    assert addon_gain(cfg) == pytest.approx(cfg.gamma[2] + 2 * cfg.gamma[0] * s0 ** 2)


@pytest.mark.parametrize('noise', [0.0, 1e-4])
def test_fit_recovers_known_weights(noise):
    cfg = named_config('paper-sim')
    rng = np.random.default_rng(7)
    y = 0.2 * np.cumsum(rng.standard_normal(800)) / 20.0
    d = np.zeros_like(y)
    dy = np.concatenate([[0.0], np.diff(y)])
    w = np.array([0.01, -0.02, 0.005])
    f = cert.rbf_basis(cfg, y, dy) @ w + noise * rng.standard_normal(y.size)
    fit = cert.fit_ideal_weights(cfg, y, d, f)
    np.testing.assert_allclose(fit.w_star_v, w, atol=max(1e-12, 50 * noise))
    assert fit.eps_bound_v <= 5 * noise + 1e-12
    assert fit.region_e_um == pytest.approx(np.max(np.abs(y)))


def test_ultimate_bound_where_certified(loops):
    """Gamma well inside the certified range: a finite bound, larger with a larger eps."""
    loop = loops['section5']
    cfg = named_config('paper-sim')
    gmax = cert.max_certified_gamma(loop, cfg.sigma, 3, 1.0)
    scale = 0.1 * gmax / max(cfg.gamma)
    small = cert.FitResult((0.01, 0.01, 0.0), 1e-3, 1e-4, 1.0, 0.5, 100)
    big = dataclasses.replace(small, eps_bound_v=1e-2)
    b1 = cert.ultimate_bound(loop, cfg, small, gamma_scale=scale)
    b2 = cert.ultimate_bound(loop, cfg, big, gamma_scale=scale)
    assert b1 is not None and b2 is not None
    assert 0.0 < b1['y_um'] < b2['y_um']
    assert cert.ultimate_bound(loop, cfg, small, gamma_scale=10 * gmax / max(cfg.gamma)) \
        is None


@pytest.mark.parametrize('argv, word', [
    (['--loop', 'section5', '--nn', 'paper-sim', '--sigma', '2'], '--sigma'),
    (['--loop', 'section7', '--nn', 'paper-sim'], '--loop'),
    (['--loop', 'section5', '--nn', 'nine'], '--nn'),
    (['--loop', 'section5', '--nn', 'paper-sim', '--trace', '/nonexistent.csv'], '--trace'),
    (['--loop', 'section5', '--nn', 'paper-sim', '--bag', '/nonexistent'], '--bag'),
])
def test_certify_cli_bad_input_is_one_line(capsys, argv, word):
    with pytest.raises(SystemExit) as exc:
        _certify(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and word in err


def _certify(argv):
    """``scripts/certify.py`` with ``argv``: its parser and its run, from the package."""
    from hdd_studies.design.certify_cli import build_parser, run
    p = build_parser('certify.py')
    return run(p, p.parse_args(argv))


def test_certify_fits_the_ideal_weights_on_a_recorded_bag(tmp_path):
    """--bag gives the fit of the run it holds: a bag of the in-process reference run fits
    exactly as that run does."""
    import json

    from hdd_bag import bag as hbag
    from hdd_common.scenario import StepScenario
    from hdd_nn.rbf import named_config
    from hdd_studies.section5.loop import simulate

    sc = StepScenario(amplitude_um=1.0, nn='paper-sim', duration_s=0.06)
    tr = simulate(sc)
    hbag.write_trace_bag(tmp_path / 'b', tr, sc, named_config('paper-sim'))
    assert _certify(['--loop', 'section5', '--nn', 'paper-sim', '--bag', str(tmp_path / 'b'),
                     '--no-lmi', '--json', str(tmp_path / 'c.json')]) == 0
    out = json.loads((tmp_path / 'c.json').read_text())
    fit = cert.fit_ideal_weights(named_config('paper-sim'), tr.y, tr.d, tr.f_true)
    assert out['fit']['eps_bound_v'] == pytest.approx(fit.eps_bound_v, rel=1e-12)
    assert out['fit']['w_star_v'] == pytest.approx(list(fit.w_star_v), rel=1e-12)
