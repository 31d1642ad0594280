"""The baseline add-ons (leaky integrator, disturbance observer) and their batched twins."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from hdd_common import registry
from hdd_common.protocols import Compensator
from hdd_common.scenario import StepScenario
from hdd_controller.registry import build_controller
from hdd_nn.baselines import (
    DobCompensator,
    DobConfig,
    LeakyIntegrator,
    LeakyIntegratorConfig,
    delay_taps,
    dob_state_space,
    rbf_small_signal_gain,
)
from hdd_nn.batch import BatchLeakyIntegrator
from hdd_nn.rbf import CONFIG_NAMES, NonFiniteError, RbfCompensator, named_config
from hdd_plant.model import GAIN_UM_S2_PER_V
from hdd_plant.spinstand import (
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_TS_S,
    SpinStandScenario,
    zoh_frequency_response,
    zoh_model,
)
from hdd_studies.design.loops import addon_gain
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.loops import batched_runs, stepwise_run

TS6 = SPINSTAND_TS_S
DELAY6 = SPINSTAND_DELAY_S / SPINSTAND_TS_S
# The batched plants use numpy's arctan/exp (last-bit differences from math's).
TOL = 1e-12

DOB5 = DobConfig(bandwidth_hz=200.0, gain_um_s2_per_v=GAIN_UM_S2_PER_V, ts_s=1e-4,
                 controller_kind='pid', name='dob5')
DOB6 = DobConfig(bandwidth_hz=150.0, gain_um_s2_per_v=SPINSTAND_GAIN_UM_S2_PER_V, ts_s=TS6,
                 delay_samples=DELAY6, controller_kind='section6', q_order=3, name='dob6')


# --------------------------------------------------------------------------------------------
# configurations
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('kw, needle', [
    (dict(gain_v_per_um=0.0), 'gain_v_per_um must be > 0, got 0.0'),
    (dict(gain_v_per_um=float('nan')), 'gain_v_per_um must be finite'),
    (dict(gain_v_per_um='1'), "gain_v_per_um must be a real number, got '1'"),
    (dict(sigma=1.0), 'sigma must be below 1, got 1.0'),
    (dict(sigma=-1e-3), 'sigma must be >= 0, got -0.001'),
    (dict(ts_s=0.0), 'ts_s must be > 0, got 0.0'),
    (dict(name=3), 'name must be a string, got 3'),
    (dict(matched_to=None), 'matched_to must be a string, got None'),
])
def test_leaky_integrator_config_refuses(kw, needle):
    base = dict(gain_v_per_um=1e-3, sigma=1e-4)
    with pytest.raises(ValueError, match='^' + needle.replace('(', r'\(').replace(')', r'\)')):
        LeakyIntegratorConfig(**{**base, **kw})


@pytest.mark.parametrize('kw, needle', [
    (dict(bandwidth_hz=0.0), 'bandwidth_hz must be > 0, got 0.0'),
    (dict(bandwidth_hz=6000.0), 'bandwidth_hz must be below 5000, got 6000.0'),
    (dict(gain_um_s2_per_v=-1.0), 'gain_um_s2_per_v must be > 0, got -1.0'),
    (dict(ts_s=None), 'ts_s must be a positive sample period, got None'),
    (dict(q_order=0), 'q_order must be an integer in 1..8, got 0'),
    (dict(q_order=2.0), 'q_order must be an integer in 1..8, got 2.0'),
    (dict(delay_samples=-0.5), 'delay_samples must be >= 0, got -0.5'),
    (dict(delay_samples=16.0), 'delay_samples must be below 16, got 16.0'),
    (dict(controller_kind='pi'), 'controller_kind must be one of pid, section6, got'),
    (dict(observed='u'), "observed must be one of y, e, got 'u'"),
    (dict(name=None), 'name must be a string, got None'),
])
def test_dob_config_refuses(kw, needle):
    with pytest.raises(ValueError, match='^' + needle):
        dataclasses.replace(DOB5, **kw)


def test_kinds_are_class_attributes():
    assert (LeakyIntegratorConfig.kind, DobConfig.kind) == ('leaky-integrator', 'dob')
    assert 'kind' not in {f.name for f in dataclasses.fields(DobConfig)}


@pytest.mark.parametrize('name', CONFIG_NAMES)
def test_matched_integrator_copies_gain_sigma_and_ts(name):
    rbf = named_config(name)
    # sum_i Gamma_ii s_i(0, 0)^2, node by node
    g = sum(gm * math.exp(-(cy / sy) ** 2 - (cdy / sdy) ** 2) ** 2 for gm, cy, cdy, sy, sdy
            in zip(rbf.gamma, rbf.centers_y_um, rbf.centers_dy_um, rbf.widths_y_um,
                   rbf.widths_dy_um, strict=True))
    li = LeakyIntegratorConfig.matched(name)
    assert li.gain_v_per_um == pytest.approx(g, rel=1e-14)
    assert (li.sigma, li.ts_s, li.matched_to, li.name) == (rbf.sigma, rbf.ts_s, name,
                                                           f'li-{name}')
    assert rbf_small_signal_gain(rbf) == pytest.approx(addon_gain(rbf), rel=1e-15)
    assert LeakyIntegratorConfig.matched(rbf, gain_scale=3.0).gain_v_per_um == \
        pytest.approx(3.0 * g, rel=1e-14)


def test_matched_refuses_the_printed_law_and_unknown_names():
    with pytest.raises(ValueError, match="law='printed'"):
        LeakyIntegratorConfig.matched(dataclasses.replace(named_config('paper-sim'),
                                                          law='printed'))
    with pytest.raises(ValueError, match="unknown RBF configuration 'nine'"):
        LeakyIntegratorConfig.matched('nine')


# --------------------------------------------------------------------------------------------
# scalar cores
# --------------------------------------------------------------------------------------------

def _run(obj, y, d):
    out = np.array([obj.update(float(a), float(b)) for a, b in zip(y, d, strict=True)])
    return out[:, 0], out[:, 1]


@pytest.mark.parametrize('sigma', [0.0, 1e-3, 0.2])
def test_leaky_integrator_is_its_difference_equation(sigma):
    rng = np.random.default_rng(3)
    y, d = rng.standard_normal(400), rng.standard_normal(400)
    g = 0.37
    u, f = _run(LeakyIntegrator(LeakyIntegratorConfig(gain_v_per_um=g, sigma=sigma)), y, d)
    ref = signal.lfilter([0.0, g], [1.0, -(1.0 - sigma)], y - d)  # f(k) from e(k-1)
    np.testing.assert_allclose(f, ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(u, -f)


@pytest.mark.parametrize('name', ['table2-nodes235', 'table2-all9', 'paper-sim'])
def test_leaky_integrator_is_the_rbf_at_small_signals(name):
    """Errors far inside the Gaussians: the RBF's f_hat is the matched integrator's, up to
    terms of second order in the error (1e-4 of the widths here)."""
    rbf = named_config(name)
    scale = 1e-4 * min(rbf.widths_y_um)
    k = np.arange(3000)
    y = scale * np.sin(2 * math.pi * k / 700.0)
    d = np.zeros_like(y)
    _, f_rbf = _run(RbfCompensator(rbf), y, d)
    _, f_li = _run(LeakyIntegrator(LeakyIntegratorConfig.matched(rbf)), y, d)
    peak = np.max(np.abs(f_li))
    assert peak > 0.0
    np.testing.assert_allclose(f_rbf, f_li, rtol=0, atol=5e-3 * peak)


@pytest.mark.parametrize('make', [
    lambda: LeakyIntegrator(LeakyIntegratorConfig(gain_v_per_um=0.1, sigma=0.01)),
    lambda: DobCompensator(DOB5), lambda: DobCompensator(DOB6),
])
def test_protocol_weights_and_non_finite_inputs(make):
    obj = make()
    assert isinstance(obj, Compensator)
    rng = np.random.default_rng(5)
    y, d = 0.1 * rng.standard_normal(60), 0.1 * rng.standard_normal(60)
    ref = make()
    u_ref, f_ref = _run(ref, y, d)
    for k in range(60):
        if k in (20, 41):
            for bad in ((math.nan, 0.0), (0.0, math.inf)):
                with pytest.raises(NonFiniteError, match='non-finite input'):
                    obj.update(*bad)
        u, f = obj.update(float(y[k]), float(d[k]))
        assert (u, f) == (u_ref[k], f_ref[k])  # the refused samples changed nothing
        w = obj.weights_v
        assert w.shape == (obj.n_nodes,)
        assert w[-1] == f  # the state that produced this output
        w[-1] = 99.0
        assert obj.weights_v[-1] == f  # a copy
    obj.reset()
    np.testing.assert_array_equal(_run(obj, y, d)[0], u_ref)


def test_leaky_integrator_refuses_an_overflowing_update():
    obj = LeakyIntegrator(LeakyIntegratorConfig(gain_v_per_um=1e300, sigma=0.0))
    obj.update(1e8, 0.0)  # f_hat(1) = 1e308
    with pytest.raises(NonFiniteError, match='f_hat\\(2\\) is not finite'):
        obj.update(1e8, 0.0)
    assert obj.weights_v[0] == 0.0 and obj.k == 1


@pytest.mark.parametrize('delay', [0.0, 0.163, 1.0, 2.7])
def test_delay_taps_are_the_sampled_double_integrator(delay):
    """K Ts^2 D(z) / (1 - z^-1)^2 is the exact ZOH model of K/s^2 with that input delay."""
    ts, k_gain = 1e-4, 2.0e8
    taps = delay_taps(delay)
    assert taps.sum() == pytest.approx(1.0, abs=1e-15)
    f = np.array([3.0, 170.0, 1234.0, 4100.0])
    z = np.exp(2j * math.pi * f * ts)
    m, dl = int(delay), delay - int(delay)
    exact = zoh_model(k_gain, (), dl * ts, ts)
    p_exact = zoh_frequency_response(exact, f, ts) * z ** -m
    d_z = sum(t * z ** -(j + 1) for j, t in enumerate(taps))
    np.testing.assert_allclose(k_gain * ts ** 2 * d_z / (1 - 1 / z) ** 2, p_exact, rtol=1e-9)


def _nominal_loop(cfg: DobConfig, n: int, f_v: float, dob: bool) -> tuple[np.ndarray, ...]:
    """The DOB's own nominal plant (exact ZOH K/s^2 with its delay) under its controller kind,
    a demand step at sample 10 and a constant matched disturbance ``f_v``."""
    ts = cfg.ts_s
    m, dl = int(cfg.delay_samples), cfg.delay_samples - int(cfg.delay_samples)
    phi, g0, g1, c = zoh_model(cfg.gain_um_s2_per_v, (), dl * ts, ts)
    ctrl = build_controller(cfg.controller_kind, {'ts_s': ts})
    obs = DobCompensator(cfg) if dob else None
    x = np.zeros(2)
    u_hist = [0.0] * (m + 2)  # u(k), ..., u(k - m - 1); the last two feed the hold
    ys, fs = [], []
    for k in range(n):
        y = float(c @ x)
        d = 0.05 if k >= 10 else 0.0
        u = ctrl.update(y, d)
        f_hat = 0.0
        if obs is not None:
            u_nl, f_hat = obs.update(y, d)
            u += u_nl
        u_hist = [u + f_v, *u_hist[:-1]]
        x = phi @ x + g0 * u_hist[m] + g1 * u_hist[m + 1]
        ys.append(y)
        fs.append(f_hat)
    return np.array(ys), np.array(fs)


@pytest.mark.parametrize('cfg', [DOB5, dataclasses.replace(DOB5, delay_samples=0.6),
                                 DOB6], ids=['pid', 'pid-delay', 'section6'])
def test_dob_on_its_nominal_plant(cfg):
    """y observed: the demand step's response is the linear loop's (f_hat stays at rounding
    level); a constant matched disturbance is estimated (f_hat -> f) and cancelled."""
    n = 4000
    y_lin, _ = _nominal_loop(cfg, n, 0.0, dob=False)
    y_dob, f_hat = _nominal_loop(cfg, n, 0.0, dob=True)
    scale = np.max(np.abs(y_lin))
    np.testing.assert_allclose(y_dob, y_lin, rtol=0, atol=1e-9 * scale)
    f_v = 2e-3
    y_f, f_hat = _nominal_loop(cfg, n, f_v, dob=True)
    assert f_hat[-1] == pytest.approx(f_v, rel=1e-6)
    if cfg.controller_kind == 'section6':  # no integrator: the offset f_v / (K C(1)) is gone
        y_nf, _ = _nominal_loop(cfg, n, f_v, dob=False)
        assert abs(y_nf[-1] - 0.05) > 1e3 * abs(y_f[-1] - 0.05)


@pytest.mark.parametrize('observed', ['y', 'e'])
@pytest.mark.parametrize('base', [DOB5, DOB6], ids=['pid', 'section6'])
def test_dob_state_space_is_the_object(base, observed):
    cfg = dataclasses.replace(base, observed=observed)
    rng = np.random.default_rng(11)
    y, d = 0.2 * rng.standard_normal(300), 0.1 * rng.standard_normal(300)
    u_obj, _ = _run(DobCompensator(cfg), y, d)
    ctrl = build_controller(cfg.controller_kind, {'ts_s': cfg.ts_s})
    a, b, c, dd = dob_state_space(cfg)
    s = np.zeros(a.shape[0])
    v = y - d if observed == 'e' else y
    s[0] = s[1] = v[0]  # v(-1) = v(-2) := v(0)
    u_ss = []
    for k in range(y.size):
        inp = np.array([v[k], ctrl.update(float(y[k]), float(d[k]))])
        u_ss.append(c @ s + dd @ inp)
        s = a @ s + b @ inp
    np.testing.assert_allclose(u_ss, u_obj, rtol=0, atol=1e-9 * np.max(np.abs(u_obj)))


@pytest.mark.parametrize('q_order, delay', [(1, 0.0), (2, DELAY6), (4, 2.5)])
def test_dob_low_frequency_gain(q_order, delay):
    """1 - Q D = T (z - 1) + ..., and at_gain inverts C(1) / T."""
    cfg = dataclasses.replace(DOB6, q_order=q_order, delay_samples=delay)
    w = 2 * math.pi * 0.05 * TS6
    z = np.exp(1j * w)
    a = cfg.pole
    qd = ((1 - a) / (1 - a / z)) ** q_order * sum(
        t * z ** -(j + 1) for j, t in enumerate(delay_taps(delay)))
    assert abs(1 - qd) / abs(z - 1) == pytest.approx(cfg.lag_samples, rel=1e-4)
    c_dc = 1.94
    g = 0.01
    back = DobConfig.at_gain(g, c_dc, **{f.name: getattr(cfg, f.name)
                                         for f in dataclasses.fields(cfg)
                                         if f.name != 'bandwidth_hz'})
    assert back.low_frequency_gain_v_per_um(c_dc) == pytest.approx(g, rel=1e-12)
    with pytest.raises(ValueError, match='the most the nominal delay allows'):
        DobConfig.at_gain(10.0 * c_dc, c_dc, gain_um_s2_per_v=1.0, ts_s=TS6,
                          delay_samples=2.5)


# --------------------------------------------------------------------------------------------
# batched twins
# --------------------------------------------------------------------------------------------

LI5 = LeakyIntegratorConfig.matched('paper-sim')
LI6 = LeakyIntegratorConfig.matched('table2-nodes235')


def _twin(cfgs):
    """The batched twin of runs of several kinds, as the studies build it."""
    return registry.batch_compensators(cfgs)


def _scalar(cfg):
    if isinstance(cfg, LeakyIntegratorConfig):
        return LeakyIntegrator(cfg)
    if isinstance(cfg, DobConfig):
        return DobCompensator(cfg)
    return RbfCompensator(cfg)


def test_batched_twins_over_section5_steps():
    """Run i of a batch = the scalar object in the in-process Section 5 loop (full f_V)."""
    cfgs = [LI5, DOB5, dataclasses.replace(DOB5, observed='e', q_order=3), named_config(
        'paper-sim'), dataclasses.replace(LI5, sigma=0.0, gain_v_per_um=0.02)]
    amps = [0.1, 0.5, 1.0, 0.5, 1.0]
    scen = [StepScenario(amplitude_um=a, duration_s=0.02) for a in amps]
    dem = np.array([[s.demand_um(k) for k in range(s.n_steps)] for s in scen])
    for twin in (_twin(cfgs), BatchLeakyIntegrator([LI5, None, None, None, cfgs[4]])):
        out = batched_runs('section5', [None] * 5, [0] * 5, dem, rro=False, windage=False,
                           noise=False, record=('y', 'u_nn', 'f_hat', 'weights'),
                           nn_batch=twin)
        for i, (c, s) in enumerate(zip(cfgs, scen, strict=True)):
            if isinstance(twin, BatchLeakyIntegrator) and not isinstance(
                    c, LeakyIntegratorConfig):
                continue
            tr = simulate(s, compensator=_scalar(c))
            n = tr.weights.shape[1]
            np.testing.assert_allclose(out['y'][i], tr.y, rtol=0, atol=TOL)
            np.testing.assert_allclose(out['u_nn'][i], tr.u_nn, rtol=0, atol=TOL)
            np.testing.assert_allclose(out['f_hat'][i], tr.f_hat, rtol=0, atol=TOL)
            np.testing.assert_allclose(out['weights'][i, :, :n], tr.weights, rtol=0, atol=TOL)


def test_batched_twins_over_section6_sines():
    """Run i of a batch = the scalar object in the step-by-step Section 6 loop (every
    disturbance on), with a run of no add-on in the batch."""
    cfgs = [LI6, DOB6, dataclasses.replace(DOB6, observed='e', bandwidth_hz=60.0,
                                           q_order=2), None,
            named_config('table2-all9')]
    sc = [SpinStandScenario(demand='sine', frequency_hz=f, duration_s=0.02, seed=s)
          for f, s in ((30.0, 1), (713.0, 2), (3100.0, 3), (300.0, 4), (55.0, 5))]
    dem = np.array([[s.demand_um(k) for k in range(s.n_steps)] for s in sc])
    out = batched_runs('section6', [None] * 5, [s.seed for s in sc], dem,
                       record=('y', 'u_nn', 'f_hat', 'weights'), nn_batch=_twin(cfgs))
    for i, (c, s) in enumerate(zip(cfgs, sc, strict=True)):
        tr = stepwise_run('section6', s, compensator=None if c is None else _scalar(c))
        np.testing.assert_allclose(out['y'][i], tr.y, rtol=0, atol=TOL)
        np.testing.assert_allclose(out['u_nn'][i], tr.u_nn, rtol=0, atol=TOL)
        np.testing.assert_allclose(out['f_hat'][i], tr.f_hat, rtol=0, atol=TOL)
        n = tr.weights.shape[1]
        if n:
            np.testing.assert_allclose(out['weights'][i, :, :n], tr.weights, rtol=0, atol=TOL)
    assert np.max(np.abs(out['u_nn'][:3])) > 1e-3  # the add-ons acted


@pytest.mark.parametrize('name, cls', [('li-table2-nodes235', LeakyIntegrator),
                                       ('li-paper-sim', LeakyIntegrator),
                                       ('dob-section5', DobCompensator),
                                       ('dob-section6', DobCompensator)])
def test_registered_parts(name, cls):
    """Both baselines are registry parts: named configurations, the node's parameters (the
    configuration's fields), the object and its batched twin."""
    cfg = registry.resolve_config(name)
    part = registry.compensator_for(cfg)
    assert part.name == type(cfg).kind and part.problems() == []
    assert isinstance(registry.build_compensator(cfg), cls)
    values = {p.name: getattr(cfg, p.name) for p in part.params}
    assert part.from_values(values, name=cfg.name, ts_s=cfg.ts_s) == cfg
    assert part.from_dict(registry.config_dict(cfg)) == cfg
    assert part.batch([cfg, None]).n_runs == 2
    if isinstance(cfg, LeakyIntegratorConfig):
        assert cfg == LeakyIntegratorConfig.matched(cfg.matched_to, name=name)
