"""Measurement library: first harmonic, bandwidth, spectra, margins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdd_studies.spinstand.measure import (
    amplitude_spectrum,
    bandwidth_3db,
    error_rejection_db,
    first_harmonic,
    log_grid,
    margins,
    peak,
    sigma3,
    snap_frequency,
    step_average,
    value_at,
    welch_psd,
)

TS = 1.0 / 33000.0


def test_snap_gives_whole_cycles_in_whole_samples():
    for f in (10.0, 13.7, 713.6, 1850.0, 6144.7):
        fs, nw, cyc = snap_frequency(f, TS, 3300)
        assert 1650 <= nw <= 3300 and cyc >= 1
        assert fs * nw * TS == pytest.approx(cyc, abs=1e-9)
        assert abs(fs - f) <= 0.5 / (nw * TS)  # never worse than half a window bin
    assert snap_frequency(10.0, TS, 3300) == (10.0, 3300, 1)
    with pytest.raises(ValueError):
        snap_frequency(5.0, TS, 3300)


def test_first_harmonic_reads_amplitude_and_phase_and_rejects_harmonics():
    fs, nw, _ = snap_frequency(123.4, TS, 5000)
    k0 = 777
    k = k0 + np.arange(nw)
    w = 2 * math.pi * fs * k * TS
    x = 0.2 * np.sin(w + 0.3) + 0.05 * np.sin(3 * w) + 0.01 + 0.02 * np.cos(2 * w)
    e = first_harmonic(x, fs, TS, k0)
    assert abs(e) == pytest.approx(0.2, rel=1e-12)
    assert np.angle(e) == pytest.approx(0.3 - math.pi / 2, abs=1e-12)
    assert error_rejection_db(e, 0.2) == pytest.approx(0.0, abs=1e-10)
    # batched over rows with per-row frequency and start
    xs = np.vstack([x, 2 * x])
    np.testing.assert_allclose(np.abs(first_harmonic(xs, [fs, fs], TS, [k0, k0])),
                               [0.2, 0.4], rtol=1e-12)


def test_bandwidth_interpolates_in_log_frequency():
    f = np.array([100.0, 400.0, 1600.0])
    er = np.array([-20.0, -6.0, 0.0])
    # -3 dB halfway (in dB) between 400 and 1600 Hz -> geometric mean 800 Hz
    assert bandwidth_3db(f, er) == pytest.approx(800.0, rel=1e-12)
    assert math.isnan(bandwidth_3db(f, er - 10.0))
    assert bandwidth_3db(f, er + 30.0) == 100.0
    assert peak(f, er) == (0.0, 1600.0)
    assert log_grid(10.0, 1000.0, 3) == pytest.approx([10.0, 100.0, 1000.0])


def test_amplitude_spectrum_reads_a_sine_and_welch_reads_white_noise():
    n = 6600
    k = np.arange(n)
    x = 0.01 * np.sin(2 * math.pi * 830.0 * k * TS)
    f, a = amplitude_spectrum(np.vstack([x, x]), TS, 3300)
    assert f[1] == pytest.approx(10.0)
    assert value_at(f, a, 830.0) == pytest.approx(0.01, rel=1e-9)
    rng = np.random.default_rng(0)
    sig = 0.003
    noise = sig * rng.standard_normal((8, n))
    f, p = welch_psd(noise, TS, 3300)
    assert np.median(p[5:-5]) == pytest.approx(2 * sig**2 * TS, rel=0.05)
    assert sigma3(noise) == pytest.approx(3 * sig, rel=0.01)


def test_step_average_envelope():
    y = np.array([[0.0, 1.0], [2.0, 3.0]])
    av = step_average(y)
    np.testing.assert_array_equal(av['mean'], [1.0, 2.0])
    np.testing.assert_array_equal(av['lo'], [0.0, 1.0])
    np.testing.assert_array_equal(av['hi'], [2.0, 3.0])


def test_margins_of_a_known_loop():
    """L(s) = 2 / (s + 1)^3: GM 20 log10(4) at w = sqrt(3), PM from (w^2 + 1)^(3/2) = 2."""
    def loop(f):
        s = 2j * math.pi * np.asarray(f)
        return 2.0 / (s + 1.0) ** 3

    m = margins(loop, 1e-3, 10.0)
    wc = math.sqrt(2 ** (2 / 3) - 1)
    assert m['crossover_hz'] == pytest.approx(wc / (2 * math.pi), rel=1e-8)
    assert m['phase_margin_deg'] == pytest.approx(180 - 3 * math.degrees(math.atan(wc)),
                                                  abs=1e-6)
    assert m['gain_margin_db'] == pytest.approx(20 * math.log10(4.0), abs=1e-8)
    assert m['phase_crossover_hz'] == pytest.approx(math.sqrt(3) / (2 * math.pi), rel=1e-8)
