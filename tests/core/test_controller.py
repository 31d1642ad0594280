"""Tests of hdd_controller.linear: the PID of eq. (13), SOS controllers, the Section 6 design."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hdd_controller.linear import (
    SECTION6_DEN_FACTORS,
    SECTION6_GAIN,
    SECTION6_NUM_FACTORS,
    SECTION6_TS_S,
    SECTION6_ZPK,
    PidController,
    PidParams,
    SosController,
    section6_controller,
)

TS = 1e-4
KP, KD, KI, N = 0.0605, 2.8876e-5, 50.0, 10.0


def run(ctrl, e: np.ndarray) -> np.ndarray:
    """u_L over an error sequence, fed as y = e, d = 0."""
    ctrl.reset()
    return np.array([ctrl.update(float(v), 0.0) for v in e])


def pid_13(f_hz: np.ndarray, ts_s: float = TS) -> np.ndarray:
    """Eq. (13) evaluated literally on the unit circle (without the minus sign)."""
    z = np.exp(2j * np.pi * f_hz * ts_s)
    return KP + KD * (z - 1) / (ts_s * (z / N + z - 1 / N)) + KI * ts_s * z / (z - 1)


def section6_direct(f_hz: np.ndarray) -> np.ndarray:
    """The Section 6 controller as the product of its printed factors (polyval each)."""
    z = np.exp(2j * np.pi * f_hz * SECTION6_TS_S)
    h = np.full(z.shape, SECTION6_GAIN, dtype=complex)
    for factor in SECTION6_NUM_FACTORS:
        h *= np.polyval(factor, z)
    for factor in SECTION6_DEN_FACTORS:
        h /= np.polyval(factor, z)
    return h


def log_grid(ts_s: float, n: int = 400) -> np.ndarray:
    return np.geomspace(1.0, 0.5 / ts_s, n)


# ------------------------------------------------------------------------------------------
# PidParams
# ------------------------------------------------------------------------------------------

def test_pid_params_defaults_are_section5():
    p = PidParams()
    assert (p.kp_v_per_um, p.kd_v_s_per_um, p.ki_v_per_um_s, p.n_filter, p.ts_s) == (
        KP, KD, KI, N, TS)


@pytest.mark.parametrize('field, value', [
    ('ts_s', 0.0), ('ts_s', -1e-4), ('ts_s', math.nan), ('ts_s', math.inf),
    ('n_filter', 0.0), ('n_filter', -10.0), ('kp_v_per_um', math.inf),
    ('kd_v_s_per_um', math.nan), ('ki_v_per_um_s', -math.inf), ('kp_v_per_um', 'big'),
])
def test_pid_params_invalid(field, value):
    with pytest.raises(ValueError, match=field) as info:
        PidParams(**{field: value})
    assert repr(value) in str(info.value)


# ------------------------------------------------------------------------------------------
# PID time and frequency domain
# ------------------------------------------------------------------------------------------

def test_pid_matches_lfilter_on_its_transfer_function():
    rng = np.random.default_rng(13)
    y = rng.normal(size=5000)
    d = np.repeat(rng.normal(size=50), 100)  # piecewise-constant demand
    pid = PidController(PidParams())
    u = np.array([pid.update(float(a), float(b)) for a, b in zip(y, d, strict=True)])
    num, den = pid.transfer_function()
    ref = -signal.lfilter(num, den, y - d)
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_pid_impulse_response_hand_computed():
    # e = delta(k). P: kp delta; D: kdN/Ts/(N+1) at k=0, then -(kdN/Ts) N/(N+1)^(k+1);
    # I: ki Ts for all k >= 0.
    u = run(PidController(PidParams()), np.r_[1.0, np.zeros(5)])
    g = KD * N / TS
    expected = [-(KP + g / (N + 1) + KI * TS)]
    expected += [-(-g * N / (N + 1) ** (k + 1) + KI * TS) for k in range(1, 6)]
    np.testing.assert_allclose(u, expected, rtol=1e-13, atol=1e-16)
    # The same numbers by hand: kdN/Ts = 2.8876 V/um.
    assert u[0] == pytest.approx(-(0.0605 + 2.8876 / 11 + 0.005), abs=1e-15)  # -0.3280091
    assert u[1] == pytest.approx(28.876 / 121 - 0.005, abs=1e-15)  # 0.2336446


def test_pid_step_response_hand_computed():
    # e = 1 for k >= 0: u(k) = -(kp + (kdN/Ts)/(N+1)^(k+1) + ki Ts (k+1)).
    k = np.arange(8)
    u = run(PidController(PidParams()), np.ones(k.size))
    expected = -(KP + KD * N / TS / (N + 1) ** (k + 1) + KI * TS * (k + 1))
    np.testing.assert_allclose(u, expected, rtol=1e-13)


def test_pid_transfer_function_and_frequency_response_match_eq13():
    pid = PidController(PidParams())
    f = log_grid(TS)
    direct = pid_13(f)
    z = np.exp(2j * np.pi * f * TS)
    num, den = pid.transfer_function()
    np.testing.assert_allclose(pid.frequency_response(f), direct, rtol=1e-12)
    np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z), direct, rtol=1e-9)
    assert den[0] == 1.0 and num.shape == den.shape == (3,)


def test_pid_as_sos_matches_pid():
    pid = PidController(PidParams())
    sos = SosController.from_tf(*pid.transfer_function(), TS)
    f = log_grid(TS)
    np.testing.assert_allclose(sos.frequency_response(f), pid_13(f), rtol=1e-9)
    e = np.random.default_rng(2).normal(size=3000)
    ref = run(pid, e)
    np.testing.assert_allclose(run(sos, e), ref, rtol=0, atol=1e-11 * np.max(np.abs(ref)))


def test_pid_reset_restores_zero_state():
    pid = PidController(PidParams())
    e = np.random.default_rng(3).normal(size=50)
    first = run(pid, e)
    for v in e[:17]:
        pid.update(float(v), 0.3)
    np.testing.assert_array_equal(run(pid, e), first)


@pytest.mark.parametrize('y, d', [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0)])
def test_pid_non_finite_input_raises_and_keeps_state(y, d):
    pid = PidController(PidParams())
    fresh = PidController(PidParams())
    for v in (0.1, 0.2):
        pid.update(v, 0.0)
        fresh.update(v, 0.0)
    with pytest.raises(FloatingPointError, match=r'u_L\(2\)'):
        pid.update(y, d)
    assert pid.update(0.3, 0.0) == fresh.update(0.3, 0.0)


# ------------------------------------------------------------------------------------------
# Section 6 controller
# ------------------------------------------------------------------------------------------

def test_section6_structure():
    z, p, k = SECTION6_ZPK
    assert k == 5.52
    assert z.size == 10 and p.size == 10
    assert np.all(np.abs(p) < 1.0)
    assert np.min(np.abs(p - 1.0)) > 0.1  # no integrator
    outside = z[np.abs(z) > 1.0]
    assert outside.size == 2 and np.all(outside.imag != 0.0)
    np.testing.assert_allclose(np.abs(outside) ** 2, 1.03, rtol=1e-14)
    np.testing.assert_allclose(outside.sum().real, 0.45, rtol=1e-14)
    ctrl = section6_controller()
    assert ctrl.n_sections == 5 and ctrl.ts_s == SECTION6_TS_S


def _polyprod(factors) -> np.ndarray:
    out = np.array([1.0])
    for f in factors:
        out = np.polymul(out, f)
    return out


def test_section6_roots_reproduce_the_printed_factors():
    z, p, _ = SECTION6_ZPK
    np.testing.assert_allclose(np.poly(z).real, _polyprod(SECTION6_NUM_FACTORS), atol=1e-12)
    np.testing.assert_allclose(np.poly(p).real, _polyprod(SECTION6_DEN_FACTORS), atol=1e-12)


def test_section6_frequency_response_matches_factors():
    # Required: SOS response vs the printed factors to 1e-9 relative on 1 Hz .. Nyquist. At
    # Nyquist itself C has its zero z = -1, where a relative error is undefined: that point
    # is checked absolutely.
    ctrl = section6_controller()
    nyq = 0.5 / SECTION6_TS_S
    f = np.geomspace(1.0, nyq, 500)[:-1]
    direct = section6_direct(f)
    np.testing.assert_allclose(ctrl.frequency_response(f), direct, rtol=1e-9)
    peak = np.max(np.abs(direct))
    assert abs(ctrl.frequency_response(nyq)) < 1e-12 * peak
    assert abs(section6_direct(np.array([nyq]))[0]) < 1e-12 * peak


def test_section6_time_response_matches_filters():
    ctrl = section6_controller()
    e = np.random.default_rng(6).normal(size=4000)
    u = run(ctrl, e)
    # Same structure as sosfilt (direct form II transposed): identical to rounding.
    ref_sos = -signal.sosfilt(ctrl.sos, e)
    np.testing.assert_allclose(u, ref_sos, rtol=0, atol=1e-13 * np.max(np.abs(ref_sos)))
    # The expanded 10th-order polynomial in direct form is less accurate, hence the tolerance.
    b, a = signal.zpk2tf(*SECTION6_ZPK)
    ref_tf = -signal.lfilter(b, a, e)
    np.testing.assert_allclose(u, ref_tf, rtol=0, atol=1e-9 * np.max(np.abs(ref_tf)))


# ------------------------------------------------------------------------------------------
# SosController: construction and strictly proper controllers
# ------------------------------------------------------------------------------------------

def test_strictly_proper_zpk_is_delayed_not_advanced():
    # C(z) = 2 (z - 0.3) / ((z - 0.5)(z - 0.2)(z - 0.1)): relative degree 2, so the impulse
    # response starts at k = 2 with the gain.
    ctrl = SosController.from_zpk([0.3], [0.5, 0.2, 0.1], 2.0, TS)
    u = -run(ctrl, np.r_[1.0, np.zeros(30)])
    b, a = signal.zpk2tf([0.3], [0.5, 0.2, 0.1], 2.0)
    _, h = signal.dimpulse((b, a, TS), n=31)
    np.testing.assert_allclose(u, h[0].ravel(), rtol=1e-12, atol=1e-15)
    assert u[0] == 0.0 and u[1] == 0.0 and u[2] == 2.0
    f = log_grid(TS)
    z = np.exp(2j * np.pi * f * TS)
    np.testing.assert_allclose(ctrl.frequency_response(f),
                               np.polyval(b, z) / np.polyval(a, z), rtol=1e-9)


def test_from_tf_strictly_proper_and_from_sos_roundtrip():
    ctrl = SosController.from_tf([0.0, 1.0], [1.0, -0.5], TS)  # 1 / (z - 0.5)
    np.testing.assert_allclose(-run(ctrl, np.r_[1.0, np.zeros(4)]),
                               [0.0, 1.0, 0.5, 0.25, 0.125])
    again = SosController.from_sos(ctrl.sos, TS)
    assert again.zpk[0].size == 0
    np.testing.assert_allclose(again.zpk[1], [0.5])
    assert again.zpk[2] == 1.0


def test_from_sos_normalises_a0_and_matches_sosfilt():
    sos = np.array([[2.0, 0.4, 0.1, 2.0, -0.6, 0.2], [1.0, -0.3, 0.0, 1.0, 0.1, 0.0]])
    ctrl = SosController.from_sos(sos, TS)
    np.testing.assert_allclose(ctrl.sos[0], [1.0, 0.2, 0.05, 1.0, -0.3, 0.1])
    e = np.random.default_rng(4).normal(size=200)
    ref = -signal.sosfilt(sos / sos[:, 3:4], e)  # sosfilt itself insists on a0 = 1
    np.testing.assert_allclose(run(ctrl, e), ref, rtol=1e-13, atol=1e-15)


def test_constant_gain_controller():
    ctrl = SosController.from_zpk([], [], 0.25, TS)
    assert ctrl.update(2.0, 1.0) == -0.25
    np.testing.assert_allclose(ctrl.frequency_response([10.0, 100.0]), 0.25)


def test_sos_attribute_is_a_copy():
    ctrl = section6_controller()
    ctrl.sos[0, 0] = 1e6
    assert ctrl.sos[0, 0] == pytest.approx(SECTION6_GAIN)


@pytest.mark.parametrize('call, message', [
    (lambda: SosController.from_zpk([0.1, 0.2], [0.5], 1.0, TS), 'improper'),
    (lambda: SosController.from_tf([1.0, 0.0, 1.0], [1.0, -0.5], TS), 'improper'),
    (lambda: SosController.from_zpk([math.nan], [0.5], 1.0, TS), 'zeros must be finite'),
    (lambda: SosController.from_zpk([], [math.inf], 1.0, TS), 'poles must be finite'),
    (lambda: SosController.from_zpk([], [0.5], math.nan, TS), 'gain'),
    (lambda: SosController.from_zpk([], [0.5], 1.0 + 1.0j, TS), 'gain'),
    (lambda: SosController.from_zpk([0.2 + 0.3j], [0.5, 0.4], 1.0, TS), 'conjugate'),
    (lambda: SosController.from_zpk([], [0.5j, 0.5j], 1.0, TS), 'conjugate'),
    (lambda: SosController.from_tf([1.0, math.nan], [1.0, -0.5], TS), 'num'),
    (lambda: SosController.from_tf([1.0], [0.0, 0.0], TS), 'den'),
    (lambda: SosController.from_sos([[1.0, 0, 0, 1.0, math.inf, 0]], TS), 'finite'),
    (lambda: SosController.from_sos([[1.0, 0, 0, 0.0, 0.1, 0]], TS), 'a0'),
    (lambda: SosController.from_sos([[1.0, 0, 0, 1.0, 0.1]], TS), 'shape'),
    (lambda: SosController.from_zpk([], [0.5], 1.0, 0.0), 'ts_s'),
    (lambda: section6_controller(ts_s=math.nan), 'ts_s'),
])
def test_sos_invalid_inputs_raise(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_sos_non_finite_input_raises_and_keeps_state():
    ctrl = section6_controller()
    fresh = section6_controller()
    for v in (0.1, -0.2, 0.05):
        ctrl.update(v, 0.0)
        fresh.update(v, 0.0)
    with pytest.raises(FloatingPointError, match=r'u_L\(3\) = nan'):
        ctrl.update(math.nan, 0.0)
    assert ctrl.update(0.3, 0.1) == fresh.update(0.3, 0.1)


@pytest.mark.parametrize('make', [lambda: PidController(PidParams()),
                                  lambda: section6_controller()],
                         ids=['pid', 'section6'])
def test_state_space_realises_the_frequency_response(make):
    ctrl = make()
    a, b, c, d = ctrl.state_space()
    f_hz = np.array([1.0, 37.0, 420.0, 2900.0])
    z = np.exp(2j * np.pi * f_hz * ctrl.ts_s)
    h = np.array([c @ np.linalg.solve(zk * np.eye(len(b)) - a, b) + d for zk in z])
    np.testing.assert_allclose(h, ctrl.frequency_response(f_hz), rtol=1e-9)
