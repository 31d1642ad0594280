"""Spin-stand plant: frequency-response claims, describing function vs 1/(1+L), disturbances."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hdd_controller.linear import section6_controller
from hdd_plant import model
from hdd_plant.spinstand import (
    NOISE_PSD_UM2_PER_HZ,
    RRO_AMPLITUDES_UM,
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_SECTIONS,
    SPINSTAND_TS_S,
    WINDAGE_PSD_UM2_S4_PER_HZ,
    SpinDisk,
    SpinStandParams,
    SpinStandPlant,
    SpinStandScenario,
    peng_law,
    pivot_linearisation,
    zoh_frequency_response,
    zoh_model,
)
from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.measure import (
    closed_loop_poles,
    error_rejection_db,
    first_harmonic,
    margins,
    snap_frequency,
)

TS = 1.0 / 33000.0
QUIET = dict(rro=False, windage=False, noise=False)


# --------------------------------------------------------------------------------------------
# Frequency-response claims of the Section 6 loop
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def s6_margins():
    spec = LOOPS['section6']
    return margins(spec.loop_response, 1.0, 0.999 * 0.5 / TS)


def test_section6_loop_crosses_over_at_1460_hz(s6_margins):
    assert s6_margins['crossover_hz'] == pytest.approx(1460.0, abs=5.0)


def test_section6_phase_margin_near_33_deg(s6_margins):
    assert s6_margins['phase_margin_deg'] == pytest.approx(33.0, abs=0.5)


def test_section6_gain_margin_near_4_7_db(s6_margins):
    assert s6_margins['gain_margin_db'] == pytest.approx(4.7, abs=0.2)
    # next to the crossover (the classical reading), not at the phase-stabilised 5.9 kHz mode
    assert 2500.0 < s6_margins['phase_crossover_hz'] < 3500.0
    assert s6_margins['min_gain_margin_db'] > 3.0


def test_section6_closed_loop_is_stable():
    spec = LOOPS['section6']
    poles = closed_loop_poles(spec.plant_model(), spec.controller())
    assert np.max(np.abs(poles)) < 0.999


def test_linear_error_rejection_peak_near_paper():
    spec = LOOPS['section6']
    f = np.linspace(6000.0, 6300.0, 3001)
    s_db = 20.0 * np.log10(np.abs(1.0 / (1.0 + spec.loop_response(f))))
    assert s_db.max() == pytest.approx(13.6, abs=0.3)


def test_rigid_body_alone_gives_the_notes_margins():
    """K/s^2 with ZOH and no delay: PM ~37 deg, GM ~7.4 dB (why delay and modes are needed)."""
    ctrl = section6_controller()

    def loop(f):
        return zoh_frequency_response(zoh_model(1.0, (), 0.0, TS), f, TS) \
            * ctrl.frequency_response(f)

    k = 1.0 / abs(loop(np.array([1460.0]))[0])
    m = margins(lambda f: k * loop(f), 10.0, 16000.0)
    assert m['phase_margin_deg'] == pytest.approx(36.7, abs=0.5)
    assert m['gain_margin_db'] == pytest.approx(7.35, abs=0.2)


def test_simulated_plant_matches_its_sampled_model():
    """Open-loop sine into the plant (friction, bias, disturbances off) vs its sampled model."""
    p = SpinStandParams(disturbance='none', **QUIET)
    m = zoh_model(p.gain_um_s2_per_v, SPINSTAND_SECTIONS, p.delay_s, TS)
    for f_target in (200.0, 3000.0, 7100.0):
        f, nw, _ = snap_frequency(f_target, TS, 660)
        plant = SpinStandPlant(p)
        n = round(0.4 / TS) + nw  # the 6.6 kHz mode decays at 62.5 /s: let it die out
        u = 1e-3 * np.sin(2 * math.pi * f * np.arange(n) * TS)
        y = np.empty(n)
        for k in range(n):
            y[k] = plant.y_um
            plant.step(float(u[k]))
        # the double integrator drifts (no feedback): compare increments' response instead
        dy = np.diff(y)
        du = first_harmonic(u[-nw:], f, TS, n - nw)
        dyh = first_harmonic(dy[-nw:], f, TS, n - 1 - nw)
        z = np.exp(2j * math.pi * f * TS)
        p_sim = dyh / du / (z - 1.0)  # dy(k) = y(k+1) - y(k) -> (z - 1) Y
        p_an = zoh_frequency_response(m, [f], TS)[0]
        assert abs(p_sim - p_an) / abs(p_an) < 1e-6


# --------------------------------------------------------------------------------------------
# First-harmonic error rejection on a linear loop against 1/(1 + L)
# --------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_first_harmonic_error_rejection_matches_sensitivity():
    spec = LOOPS['section6']
    amp = 0.2
    n_settle = round(0.2 / TS)  # slowest closed-loop pole |z| = 0.997: transient < 1e-8
    targets = (10.0, 100.0, 713.0, 1460.0, 3100.0, 6150.0)
    n_window = 3300
    snapped = [snap_frequency(f, TS, n_window) for f in targets]
    n = n_settle + n_window
    k = np.arange(n)
    dem = np.array([amp * np.sin(2 * math.pi * f * (k * TS)) for f, _, _ in snapped])
    out = batched_runs('section6', ['linear'] * len(targets), [0] * len(targets), dem,
                       disturbance='none', **QUIET)
    e = out['y'] - out['d']
    f_ex = np.array([s[0] for s in snapped])
    s_an = 20 * np.log10(np.abs(1 / (1 + spec.loop_response(f_ex))))
    for i, (f, nw, _) in enumerate(snapped):
        er = error_rejection_db(first_harmonic(e[i, n - nw:], f, TS, n - nw), amp)
        assert er == pytest.approx(s_an[i], abs=0.1), f
        assert er == pytest.approx(s_an[i], abs=1e-3), f  # in fact exact to rounding


# --------------------------------------------------------------------------------------------
# Disturbances: seeded, switchable, amplitudes
# --------------------------------------------------------------------------------------------

def test_disk_is_seeded_and_per_sample_equals_bulk():
    p = SpinStandParams(seed=7)
    a = SpinDisk(p)
    r_b, w_b, n_b = a.sequences(500)
    a.reset()
    w_s = np.array([a.windage_um_s2() for _ in range(500)])
    n_s = np.array([a.noise_um() for _ in range(500)])
    r_s = np.array([a.rro_um(k) for k in range(500)])
    np.testing.assert_array_equal(w_b, w_s)
    np.testing.assert_array_equal(n_b, n_s)
    np.testing.assert_allclose(r_b, r_s, rtol=0, atol=1e-15)
    b = SpinDisk(dataclasses.replace(p, seed=8))
    assert not np.allclose(b.sequences(500)[1], w_b)
    c = SpinDisk(p)
    np.testing.assert_array_equal(c.sequences(500)[1], w_b)


def test_each_disturbance_switches_off():
    for off in ('rro', 'windage', 'noise'):
        p = SpinStandParams(seed=3, **{off: False})
        r, w, n = SpinDisk(p).sequences(200)
        got = {'rro': r, 'windage': w, 'noise': n}
        assert not np.any(got[off])
        for other in {'rro', 'windage', 'noise'} - {off}:
            assert np.any(got[other])


def test_disturbance_amplitudes_follow_the_benchmark():
    p = SpinStandParams(seed=1)
    r, w, n = SpinDisk(p).sequences(66000)
    assert np.std(w) == pytest.approx(math.sqrt(WINDAGE_PSD_UM2_S4_PER_HZ / (2 * TS)),
                                      rel=0.02)
    assert np.std(n) == pytest.approx(math.sqrt(NOISE_PSD_UM2_PER_HZ / (2 * TS)), rel=0.02)
    # RRO: 55 Hz and harmonics with the benchmark amplitudes (whole revolutions: 600 samples)
    assert p.rro_frequencies_hz == pytest.approx((55.0, 110.0, 165.0))
    for h, a in enumerate(RRO_AMPLITUDES_UM, start=1):
        ph = first_harmonic(r[:6000], 55.0 * h, TS, 0)
        assert abs(ph) == pytest.approx(a, rel=1e-9)


# --------------------------------------------------------------------------------------------
# Plant: parameters, pivot law, state, convergence
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('kw', [
    dict(delay_s=TS), dict(delay_s=-1e-6), dict(substeps=1), dict(seed=-1),
    dict(disturbance='windy'), dict(pivot_scaling='amps'), dict(rro=1),
    dict(gain_um_s2_per_v=0.0), dict(rro_amplitudes_um=(0.1, math.nan)),
])
def test_params_are_validated(kw):
    with pytest.raises(ValueError):
        SpinStandParams(**kw)


def test_peng_law_at_peng_gain_is_the_plant_model():
    law = peng_law('full', model.GAIN_UM_S2_PER_V)
    assert law.kb_um_s2 == -model.GAIN_UM_S2_PER_V * model.BIAS_AMPLITUDE_V
    assert law.cyu_um_s2_per_um_v == model.FRICTION_YU_UM_S2_PER_UM_V
    assert law.syu_um_s2_per_um_v == model.STATIC_YU_UM_S2_PER_UM_V
    assert (law.fc_um_s2, law.s0_um_s2) == (model.FRICTION_COULOMB_UM_S2, model.STATIC_UM_S2)
    volt = peng_law('full', model.GAIN_UM_S2_PER_V, 'volt')
    assert dataclasses.asdict(volt) == dataclasses.asdict(law)
    half = peng_law('full', 0.5 * model.GAIN_UM_S2_PER_V, 'volt')
    assert half.fc_um_s2 == pytest.approx(0.5 * law.fc_um_s2)
    assert peng_law('full', 0.5 * model.GAIN_UM_S2_PER_V).fc_um_s2 == law.fc_um_s2


def test_reset_state_and_stiction():
    plant = SpinStandPlant(SpinStandParams(**QUIET))
    assert plant.stuck and plant.y_um == 0.0 and plant.pivot_velocity_um_s == 0.0
    # a tiny input stays below break-away: stuck, f_V = -u (friction holds the pivot)
    for _ in range(5):
        plant.step(1e-4)
    assert plant.stuck and plant.pivot_um == 0.0
    assert plant.f_true_v == pytest.approx(-1e-4, rel=1e-12)
    plant.step(0.05)
    plant.step(0.05)
    assert not plant.stuck and plant.pivot_velocity_um_s > 0.0
    with pytest.raises(ValueError):
        plant.step(math.inf)


def test_step_response_converges_in_substeps():
    """1 um step, friction and bias on, no disturbances: 4 sub-steps vs 32 agree to 1e-4.

    The sub-step scheme is second order (measured: max |y4 - y128| = 5.7e-5 um, |y8 - y128|
    = 1.3e-5 um); without friction and bias it is exact.
    """
    sc = SpinStandScenario(demand='step', amplitude_um=1.0, duration_s=0.01, **QUIET)
    ys = {}
    for m in (4, 32):
        plant = SpinStandPlant(sc.plant_params(substeps=m))
        ctrl = section6_controller()
        y = []
        for k in range(sc.n_steps):
            y.append(plant.y_um)
            plant.step(ctrl.update(plant.y_um, sc.demand_um(k)))
        ys[m] = np.array(y)
    assert np.max(np.abs(ys[4] - ys[32])) < 1e-4


def test_scenario_validation_and_demand():
    sc = SpinStandScenario(demand='sine', frequency_hz=55.0, amplitude_um=0.2)
    assert sc.demand_um(0) == 0.0
    assert sc.demand_um(150) == pytest.approx(0.2, rel=1e-12)  # a quarter of 600 samples
    st = SpinStandScenario(demand='step', amplitude_um=1.0, step_time_s=0.001)
    assert st.demand_um(32) == 0.0 and st.demand_um(33) == 1.0
    for kw in (dict(demand='ramp'), dict(frequency_hz=20000.0), dict(duration_s=0.0),
               dict(seed=-2), dict(nn='')):
        with pytest.raises(ValueError):
            SpinStandScenario(**kw)


@pytest.mark.parametrize('scaling, ratio', [('torque', 1.0),
                                            ('volt', SPINSTAND_GAIN_UM_S2_PER_V / 2.35e8)])
def test_small_signal_spring_of_peng_bias(scaling, ratio):
    """pivot_linearisation: the slope of Peng's printed bias -0.02887 atan(0.5886 y) at 0 (in
    accelerations of the scaling) and the viscous 282.6 x 4.255e-9 x 2.35e8 1/s; zoh_model
    with them has the DC gain K / k of K/(s^2 + c s + k) and without them is unchanged."""
    law = peng_law('full', SPINSTAND_GAIN_UM_S2_PER_V, scaling)
    k, c = pivot_linearisation(law)
    assert k == pytest.approx(2.35e8 * 0.02887 * 0.5886 * ratio, rel=1e-3)
    assert c == pytest.approx(282.6 * 4.255e-9 * 2.35e8 * ratio, rel=1e-3)
    ts = SPINSTAND_TS_S
    spring = zoh_model(SPINSTAND_GAIN_UM_S2_PER_V, SPINSTAND_SECTIONS, SPINSTAND_DELAY_S, ts,
                       k, c)
    p0 = zoh_frequency_response(spring, np.array([1e-6]), ts)[0]
    assert p0.real == pytest.approx(SPINSTAND_GAIN_UM_S2_PER_V / k, rel=1e-6)
    rigid = zoh_model(SPINSTAND_GAIN_UM_S2_PER_V, SPINSTAND_SECTIONS, SPINSTAND_DELAY_S, ts)
    zero = zoh_model(SPINSTAND_GAIN_UM_S2_PER_V, SPINSTAND_SECTIONS, SPINSTAND_DELAY_S, ts,
                     0.0, 0.0)
    for a, b in zip(rigid, zero, strict=True):
        np.testing.assert_array_equal(a, b)
    assert pivot_linearisation(peng_law('none', SPINSTAND_GAIN_UM_S2_PER_V, scaling)) == \
        (0.0, 0.0)
