"""The VCM plant core (hdd_plant.model, hdd_plant.flex): G_r, stick-slip, integration accuracy."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from hdd_common.scenario import DISTURBANCES
from hdd_controller.linear import PidController, PidParams
from hdd_plant.flex import (
    GR_SECTIONS,
    FlexDiscretisation,
    cascade_state_space,
    frequency_response,
    hermite_discretisation,
    state_space_frequency_response,
)
from hdd_plant.model import (
    DEFAULT_SUBSTEPS,
    PlantParams,
    VcmPlant,
    bias_force_v,
    disturbance_force_v,
    static_threshold_um_s2,
)

TS = 1e-4
# The paper's numbers, written out again so a typo in the module cannot hide.
K = 2.35e8
T_S0 = 1.65e4


def closed_loop(amplitude_um, params, n_samples=600, k_step=10):
    """1 um-style step (at 1 ms, 60 ms long) under the PID (13); per-sample traces."""
    plant = VcmPlant(params)
    pid = PidController(PidParams(ts_s=params.ts_s))
    out = {key: np.empty(n_samples) for key in ('y', 'pivot', 'vel', 'f', 'u')}
    out['stuck'] = np.empty(n_samples, bool)
    out['zeros'] = np.empty(n_samples, int)
    for k in range(n_samples):
        out['y'][k] = plant.y_um
        out['pivot'][k] = plant.pivot_um
        out['vel'][k] = plant.pivot_velocity_um_s
        out['stuck'][k] = plant.stuck
        out['zeros'][k] = plant.velocity_zero_count
        u = pid.update(plant.y_um, amplitude_um if k >= k_step else 0.0)
        plant.step(u)
        out['u'][k] = u
        out['f'][k] = plant.f_true_v
    return out


# --------------------------------------------------------------------------------------------
# G_r
# --------------------------------------------------------------------------------------------

def test_gr_dc_gain_is_one():
    a, b, c, d = cascade_state_space()
    assert d == 0.0
    assert_allclose(frequency_response(0.0), 1.0, rtol=1e-15)
    assert_allclose(-c @ np.linalg.solve(a, b), 1.0, rtol=1e-12)


def test_gr_realisation_matches_product_of_sections():
    a, b, c, d = cascade_state_space()
    f = np.logspace(0, np.log10(50e3), 400)
    direct = np.ones(f.shape, complex)
    for sec in GR_SECTIONS:
        s = 2j * np.pi * f
        direct *= (sec.b2 * s**2 + sec.b1 * s + sec.b0) / (s**2 + sec.a1 * s + sec.a0)
    assert_allclose(frequency_response(f), direct, rtol=1e-13)
    assert_allclose(state_space_frequency_response(f, a, b, c, d), direct, rtol=1e-10)
    # Well conditioned by construction (the polynomial-product realisation is ~1e10).
    assert np.linalg.cond(a) < 10.0


def _gr_reference(y_fun, t_end):
    a, b, c, _ = cascade_state_space()
    sol = solve_ivp(lambda t, x: a @ x + b * y_fun(t), (0.0, t_end), np.zeros(a.shape[0]),
                    method='DOP853', rtol=1e-12, atol=1e-14, dense_output=True)
    return sol, c


@pytest.mark.parametrize('substeps', [1, 3])
def test_gr_discretisation_is_exact_for_cubic_input(substeps):
    # A cubic y_bar is reproduced exactly by its Hermite pieces, so only rounding remains.
    n = 30

    def y(t):
        return 0.2 + 3e3 * t - 4e7 * t**2 + 2e11 * t**3

    def v(t):
        return 3e3 - 8e7 * t + 6e11 * t**2

    flex = FlexDiscretisation(TS, substeps)
    sol, c = _gr_reference(y, n * TS)
    x = np.zeros(flex.n_states)
    ref = sol.sol(np.arange(1, n + 1) * TS)
    for k in range(n):
        t = k * TS + np.arange(substeps + 1) * TS / substeps
        x, y_out = flex.advance(x, y(t), v(t))
        assert_allclose(x, ref[:, k], rtol=0, atol=1e-9 * np.abs(ref).max())
        assert_allclose(y_out, c @ ref[:, k], rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(('f_hz', 'substeps'), [
    (700.0, 1), (700.0, 4), (3000.0, 2), (3000.0, 8), (9000.0, 16), (9000.0, 32)])
def test_gr_discretisation_converges_for_smooth_input(f_hz, substeps):
    # Hermite interpolation error ~ (h w)^4 / 384 (measured ratio 0.14-1.3), and nothing
    # else: also above Nyquist (9 kHz, next to the G_r modes).
    w = 2 * np.pi * f_hz
    n = 40
    flex = FlexDiscretisation(TS, substeps)
    sol, c = _gr_reference(lambda t: np.sin(w * t), n * TS)
    x = np.zeros(flex.n_states)
    err = 0.0
    for k in range(n):
        t = k * TS + np.arange(substeps + 1) * TS / substeps
        x, y_out = flex.advance(x, np.sin(w * t), w * np.cos(w * t))
        err = max(err, abs(y_out - c @ sol.sol((k + 1) * TS)))
    assert err < 2.0 * (w * TS / substeps) ** 4 / 384


def test_hermite_discretisation_of_constant_input_is_zoh():
    a, b, _, _ = cascade_state_space()
    h = 3.7e-5
    phi, g = hermite_discretisation(a, b, h)
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n] = a * h, b * h
    e = expm(m)
    assert_allclose(phi, e[:n, :n], rtol=1e-12, atol=1e-15)
    # y0 = y1 = 1, v0 = v1 = 0 is the constant input 1.
    assert_allclose(g[:, 0] + g[:, 2], e[:n, n], rtol=1e-10, atol=1e-15)


# --------------------------------------------------------------------------------------------
# Parameters and API
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize(('field', 'value'), [
    ('ts_s', 0.0), ('ts_s', -1e-4), ('ts_s', math.nan), ('ts_s', math.inf), ('ts_s', '1e-4'),
    ('substeps', 0), ('substeps', -2), ('substeps', 1.5), ('substeps', True),
    ('disturbance', 'coulomb'), ('disturbance', None)])
def test_invalid_params_raise_naming_field_and_value(field, value):
    with pytest.raises(ValueError) as err:
        PlantParams(**{field: value})
    assert field in str(err.value)
    assert repr(value) in str(err.value)


@pytest.mark.parametrize('u', [math.nan, math.inf, -math.inf])
def test_non_finite_input_raises_and_keeps_state(u):
    plant = VcmPlant()
    plant.step(0.01)
    before = (plant.k, plant.y_um, plant.pivot_um, plant.pivot_velocity_um_s)
    with pytest.raises(ValueError, match='u_v'):
        plant.step(u)
    assert (plant.k, plant.y_um, plant.pivot_um, plant.pivot_velocity_um_s) == before


@pytest.mark.parametrize('disturbance', DISTURBANCES)
def test_reset_restores_initial_state_and_runs_repeat_exactly(disturbance):
    plant = VcmPlant(PlantParams(disturbance=disturbance))
    friction = disturbance in ('friction', 'full')
    assert (plant.k, plant.y_um, plant.pivot_um, plant.pivot_velocity_um_s) == (0, 0, 0, 0)
    assert plant.stuck is friction
    assert plant.static_threshold_um_s2 == T_S0
    us = 0.02 * np.sin(np.arange(50) * 0.3)
    runs = []
    for _ in range(2):
        plant.reset()
        trace = []
        for u in us:
            plant.step(u)
            trace.append((plant.y_um, plant.pivot_um, plant.pivot_velocity_um_s,
                          plant.f_true_v, plant.stuck))
        runs.append(trace)
        assert plant.k == len(us)
    assert runs[0] == runs[1]
    plant.reset()
    assert (plant.k, plant.y_um, plant.pivot_um, plant.f_true_v) == (0, 0.0, 0.0, 0.0)
    assert plant.stuck is friction
    assert plant.static_threshold_um_s2 == T_S0


# --------------------------------------------------------------------------------------------
# Linear case and f_V
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('substeps', [1, 2, 5])
def test_no_disturbance_is_double_integrator_then_gr(substeps):
    # Reference: ZOH discretisation of K/s^2 in series with G_r (12 states, one expm).
    a, b, c, _ = cascade_state_space()
    n = a.shape[0]
    big = np.zeros((n + 3, n + 3))
    big[0, 1] = 1.0            # y_bar' = v
    big[1, n + 2] = K          # v' = K u
    big[2:n + 2, 0] = b        # G_r driven by y_bar
    big[2:n + 2, 2:n + 2] = a
    e = expm(big * TS)
    phi, gam = e[:n + 2, :n + 2], e[:n + 2, n + 2]
    plant = VcmPlant(PlantParams(substeps=substeps, disturbance='none'))
    rng = np.random.default_rng(7)
    xs = np.zeros(n + 2)
    for u in rng.normal(0.0, 0.02, 300):
        plant.step(u)
        xs = phi @ xs + gam * u
        assert_allclose(plant.pivot_um, xs[0], rtol=1e-10, atol=1e-12)
        assert_allclose(plant.pivot_velocity_um_s, xs[1], rtol=1e-10, atol=1e-9)
        assert_allclose(plant.y_um, c @ xs[2:], rtol=1e-10, atol=1e-12)
        assert plant.f_true_v == 0.0
        assert not plant.stuck


def _interval_mean_f(y0, v0, u, disturbance):
    """Mean of the analytic f_V over one sample from (y0, v0), by a tight solve_ivp quadrature."""
    def rhs(t, s):
        f = disturbance_force_v(s[0], s[1], u, disturbance)
        return [s[1], K * (u + f), f]
    sol = solve_ivp(rhs, (0.0, TS), [y0, v0, 0.0], method='DOP853', rtol=1e-12, atol=1e-15)
    return sol.y[2, -1] / TS, sol.y[1, -1]


@pytest.mark.parametrize('disturbance', ['bias', 'full', 'friction'])
@pytest.mark.parametrize(('substeps', 'rtol_u'), [(DEFAULT_SUBSTEPS, 5e-4), (4, 2e-6)])
def test_f_true_is_mean_of_analytic_f_v_when_not_switching(disturbance, substeps, rtol_u):
    # The error is the RK4 error of the velocity change; it is largest (1.5e-4 |u| at one
    # sub-step) in the braking interval, where y_bar moves 0.7 um across the atan's curvature.
    tr = closed_loop(1.0, PlantParams(substeps=substeps, disturbance=disturbance),
                     n_samples=120)
    checked = 0
    for k in range(10, 119):
        no_switch = (tr['zeros'][k + 1] == tr['zeros'][k] and not tr['stuck'][k]
                     and not tr['stuck'][k + 1] and tr['vel'][k] != 0.0)
        if not no_switch:
            continue
        f_mean, v_end = _interval_mean_f(tr['pivot'][k], tr['vel'][k], tr['u'][k], disturbance)
        assert_allclose(tr['f'][k], f_mean, rtol=0, atol=rtol_u * abs(tr['u'][k]) + 1e-12)
        # ... which is exactly the velocity change expressed in volts, minus u.
        assert_allclose(tr['f'][k], (tr['vel'][k + 1] - tr['vel'][k]) / (K * TS) - tr['u'][k],
                        rtol=0, atol=1e-15)
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize('disturbance', ['friction', 'full'])
def test_f_true_while_stuck_is_minus_u(disturbance):
    tr = closed_loop(0.1, PlantParams(disturbance=disturbance), n_samples=400)
    both = tr['stuck'][:-1] & tr['stuck'][1:]
    assert both.sum() > 50
    assert_array_equal(tr['f'][:-1][both], -tr['u'][:-1][both])
    assert_array_equal(np.diff(tr['pivot'])[both], 0.0)


# --------------------------------------------------------------------------------------------
# Stick-slip
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('disturbance', ['friction', 'full'])
@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_sticks_while_drive_below_threshold_and_breaks_away_above(disturbance, sign):
    plant = VcmPlant(PlantParams(disturbance=disturbance))
    u_below = sign * 0.999 * T_S0 / K     # at y_bar = 0 the atan term is 0: T_e = K u
    for _ in range(30):
        plant.step(u_below)
        assert plant.stuck
        assert (plant.pivot_um, plant.pivot_velocity_um_s, plant.y_um) == (0.0, 0.0, 0.0)
        assert plant.f_true_v == -u_below
    plant.step(sign * 1.001 * T_S0 / K)
    assert not plant.stuck
    assert sign * plant.pivot_velocity_um_s > 0.0
    assert sign * plant.pivot_um > 0.0


@pytest.mark.parametrize('disturbance', ['friction', 'full'])
def test_threshold_taken_at_the_moment_of_sticking(disturbance):
    # Push, then hold a small u0 that cannot sustain sliding: the pivot sticks at y0 with
    # T_s = 1.293e6 |u0 y0| + 1.65e4, and T_e = K (u + bias(y0)) is compared with it.
    plant = VcmPlant(PlantParams(disturbance=disturbance))
    plant.step(0.02)
    u0 = 5e-5
    for _ in range(200):
        plant.step(u0)
        if plant.stuck:
            break
    assert plant.stuck and plant.velocity_zero_count >= 1
    y0 = plant.pivot_um
    t_s = 1.293e6 * abs(u0 * y0) + 1.65e4
    assert_allclose(plant.static_threshold_um_s2, t_s, rtol=1e-14)
    assert_allclose(static_threshold_um_s2(u0, y0), t_s, rtol=1e-14)
    bias = bias_force_v(y0) if disturbance == 'full' else 0.0
    for sign in (1.0, -1.0):
        u = sign * 0.999 * t_s / K - bias
        for _ in range(5):
            plant.step(u)
            assert plant.stuck and plant.pivot_um == y0
        assert_allclose(plant.static_threshold_um_s2, t_s, rtol=1e-14)
    plant.step(-1.001 * t_s / K - bias)
    assert not plant.stuck and plant.pivot_um < y0


def test_break_away_that_cannot_slide_resticks_with_new_u0():
    # Far out (|y| > K / 1.175e6 = 200 um) sliding friction at 0+ can exceed a T_e that beats
    # the old T_s: the pivot re-sticks at once and T_s is re-taken with u0 = u.
    plant = VcmPlant(PlantParams(disturbance='friction'))
    for _ in range(10):
        plant.step(1.0)
    while not plant.stuck:
        plant.step(0.0)
    y0 = plant.pivot_um
    assert y0 > 200.0 and plant.static_threshold_um_s2 == T_S0
    u = 20000.0 / K
    assert 1.175e6 * y0 * u + 15000.0 >= K * u > T_S0
    plant.step(u)
    assert plant.stuck and plant.pivot_um == y0
    assert_allclose(plant.static_threshold_um_s2, 1.293e6 * u * y0 + 1.65e4, rtol=1e-14)


@pytest.mark.parametrize('substeps', [DEFAULT_SUBSTEPS, 8])
@pytest.mark.parametrize('amplitude', [0.1, 1.0])
def test_velocity_never_crosses_zero_unchecked(substeps, amplitude):
    tr = closed_loop(amplitude, PlantParams(substeps=substeps))
    v, zeros, stuck = tr['vel'], tr['zeros'], tr['stuck']
    reached_zero = (v[:-1] != 0.0) & ((v[:-1] * v[1:] < 0.0) | (v[1:] == 0.0))
    assert reached_zero.sum() > 10
    assert np.all(np.diff(zeros)[reached_zero] >= 1)
    assert np.all(v[stuck] == 0.0)
    assert np.all(np.diff(tr['pivot'])[stuck[:-1] & stuck[1:]] == 0.0)


def _potential(y):
    # K * integral of 0.02887 atan(0.5886 y) dy: the bias force is a restoring spring.
    c = 0.5886
    return K * 0.02887 * (y * np.arctan(c * y) - np.log1p((c * y) ** 2) / (2 * c))


@pytest.mark.parametrize('disturbance', ['friction', 'full'])
@pytest.mark.parametrize('push', [0.02, -0.05])
def test_friction_dissipates_energy_and_ends_stuck(disturbance, push):
    plant = VcmPlant(PlantParams(disturbance=disturbance))
    plant.step(push)
    bias = disturbance == 'full'

    def energy():
        return 0.5 * plant.pivot_velocity_um_s**2 + (_potential(plant.pivot_um) if bias else 0.0)

    e_prev = energy()
    assert e_prev > 0.0
    for _ in range(400):
        plant.step(0.0)
        e = energy()
        assert e <= e_prev * (1.0 + 1e-12)
        e_prev = e
    assert plant.stuck and plant.pivot_velocity_um_s == 0.0
    assert np.sign(plant.pivot_um) == np.sign(push)


def test_friction_and_bias_oppose_the_push():
    # 0.5 ms of a constant push: well inside a quarter period of the bias spring (~0.8 ms).
    u = 0.01
    end = {}
    for dist in DISTURBANCES:
        plant = VcmPlant(PlantParams(disturbance=dist))
        for _ in range(5):
            plant.step(u)
            assert plant.pivot_velocity_um_s > 0.0
        end[dist] = plant.pivot_um
    assert end['full'] < end['friction'] < end['none']
    assert end['full'] < end['bias'] < end['none']


# --------------------------------------------------------------------------------------------
# Integration accuracy in closed loop (PID (13), full disturbance)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('amplitude', [0.1, 0.5, 1.0])
def test_doubling_substeps_moves_output_by_less_than_half_percent(amplitude):
    coarse = closed_loop(amplitude, PlantParams(substeps=DEFAULT_SUBSTEPS))['y']
    fine = closed_loop(amplitude, PlantParams(substeps=2 * DEFAULT_SUBSTEPS))['y']
    assert np.max(np.abs(fine - coarse)) < 0.005 * amplitude


def _reference_loop(amplitude_um, n_samples=600, k_step=10):
    """Independent reference: solve_ivp (DOP853, events) on the 12-state pivot + G_r ODE.

    G_r is driven by y_bar itself (no Hermite pieces); velocity zeros are terminal events.
    """
    a, b, c, _ = cascade_state_space()
    pid = PidController(PidParams())
    tol = {'method': 'DOP853', 'rtol': 1e-11, 'atol': 1e-12}

    def bias_acc(y):
        return -K * 0.02887 * math.atan(0.5886 * y)

    def sliding(u, s):
        def rhs(t, x):
            y, v = x[0], x[1]
            acc = (K * u + bias_acc(y)
                   - (abs(1.175e6 * y * u + 0.01 * v * v) + 15000.0) * s - 282.6 * v)
            return np.concatenate(([v, acc], a @ x[2:] + b * y))
        return rhs

    def stuck_rhs(t, x):
        return np.concatenate(([0.0, 0.0], a @ x[2:] + b * x[0]))

    def velocity(t, x):
        return x[1]
    velocity.terminal = True

    x = np.zeros(2 + a.shape[0])
    stuck, s, t_s = True, 1.0, 1.65e4
    ys = np.empty(n_samples)
    for k in range(n_samples):
        ys[k] = c @ x[2:]
        u = pid.update(ys[k], amplitude_um if k >= k_step else 0.0)
        if stuck:
            te = K * u + bias_acc(x[0])
            if abs(te) > t_s:
                s = math.copysign(1.0, te)
                if abs(te) > abs(1.175e6 * x[0] * u) + 15000.0:
                    stuck = False
                else:
                    t_s = 1.293e6 * abs(u * x[0]) + 1.65e4
        t = 0.0
        while t < TS:
            if stuck:
                x = solve_ivp(stuck_rhs, (t, TS), x, **tol).y[:, -1]
                break
            velocity.direction = -s
            sol = solve_ivp(sliding(u, s), (t, TS), x, events=velocity, **tol)
            if sol.status != 1:
                x = sol.y[:, -1]
                break
            t, x = sol.t_events[0][0], sol.y_events[0][0].copy()
            x[1] = 0.0
            te = K * u + bias_acc(x[0])
            thr = 1.293e6 * abs(u * x[0]) + 1.65e4
            if abs(te) <= thr:
                stuck, t_s = True, thr
            else:
                s = math.copysign(1.0, te)
    return ys


@pytest.fixture(scope='module')
def reference_1um():
    return _reference_loop(1.0)


@pytest.mark.slow
@pytest.mark.parametrize('factor', [1, 64])
def test_integrator_matches_independent_reference(reference_1um, factor):
    y = closed_loop(1.0, PlantParams(substeps=factor * DEFAULT_SUBSTEPS))['y']
    assert np.max(np.abs(y - reference_1um)) < 0.005 * 1.0


def test_fine_substepping_converges_to_reference(reference_1um):
    # 64x default and the event-driven DOP853 reference agree far inside the criterion.
    y = closed_loop(1.0, PlantParams(substeps=64 * DEFAULT_SUBSTEPS))['y']
    assert np.max(np.abs(y - reference_1um)) < 1e-7
