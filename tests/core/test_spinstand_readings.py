"""Issue 10: the readings of Table 1, the LDV measurement, track bias and drift, the DSA
emulation, the adaptation time, and the bag round trip of the new configuration fields."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import numpy.testing as npt
import pytest

from hdd_bag.bag import nn_config_from_dict
from hdd_common.describe import config_to_json
from hdd_nn.rbf import (
    DEFAULT_READING,
    INPUT_UNITS,
    READINGS,
    TABLE2_NODE_SETS,
    WIDTH_READINGS,
    RbfConfig,
    named_config,
    table1_config,
)
from hdd_plant.batch import BatchSpinStand
from hdd_plant.spinstand import SpinDisk, SpinStandParams, SpinStandPlant
from hdd_studies.spinstand.measure import dsa_spectrum, line_at, settle_time

TS = 1.0 / 33000.0


@pytest.mark.parametrize('reading', list(READINGS))
def test_reading_sets_widths_gamma_and_labels(reading):
    wr, unit = READINGS[reading]
    scale = INPUT_UNITS[unit]
    cfg = table1_config(TABLE2_NODE_SETS['table2-all9'], reading=reading)
    base = table1_config(TABLE2_NODE_SETS['table2-all9'])
    npt.assert_allclose(cfg.widths_y_um, WIDTH_READINGS[wr][0] * scale, rtol=1e-15)
    npt.assert_allclose(cfg.widths_dy_um, WIDTH_READINGS[wr][1] * scale, rtol=1e-15)
    npt.assert_allclose(np.array(cfg.gamma) * scale, base.gamma, rtol=1e-15)
    assert cfg.centers_y_um == base.centers_y_um
    assert (cfg.width_reading, cfg.input_unit) == (wr, unit)


def test_named_config_follows_the_default_reading_literal():
    assert DEFAULT_READING == 'literal'
    cfg = named_config('table2-nodes235')
    assert cfg.widths_y_um[0] == 20.0 / math.sqrt(17.0)
    assert cfg.widths_dy_um[0] == 20.0 / math.sqrt(5.17)
    assert (cfg.width_reading, cfg.input_unit) == ('literal', 'um')
    assert cfg == table1_config((2, 3, 5), name='table2-nodes235', reading='literal')
    assert WIDTH_READINGS['product'][1] / WIDTH_READINGS['product'][0] == pytest.approx(
        1.0 / math.sqrt(5.0), rel=1e-14)


@pytest.mark.parametrize('reading', ['ldv', 'product'])
def test_reading_round_trips_through_bag_json_and_old_bags_read(reading):
    cfg = table1_config((2, 3, 5), reading=reading, name='x')
    assert nn_config_from_dict(json.loads(config_to_json(cfg))) == cfg
    old = json.loads(config_to_json(cfg))
    del old['width_reading'], old['input_unit']
    back = nn_config_from_dict(old)
    assert (back.width_reading, back.input_unit) == ('', 'um')
    with pytest.raises(ValueError):
        dataclasses.replace(cfg, input_unit='mV')


def test_rbf_config_rejects_unknown_width_reading():
    with pytest.raises(ValueError):
        RbfConfig((0.0,), (0.0,), (1.0,), (1.0,), (1e-3,), 1e-4, width_reading='inverse')


@pytest.mark.parametrize('measurement', ['ldv', 'pes'])
def test_ldv_has_no_runout_and_its_own_noise_floor(measurement):
    p = SpinStandParams(measurement=measurement, windage=False, seed=3)
    r, _, n = SpinDisk(p).sequences(3300)
    if measurement == 'ldv':
        assert not r.any()
        assert np.std(n) == pytest.approx(1e-3, rel=0.05)
    else:
        assert np.max(np.abs(r)) > 0.03
        assert np.std(n) == pytest.approx(p.noise_sigma_um, rel=0.05)


def test_track_bias_and_drift_are_seeded_and_leave_old_streams_alone():
    base = SpinStandParams(seed=5)
    on = dataclasses.replace(base, track_bias=True, drift=True)
    r0, w0, n0 = SpinDisk(base).sequences(500)
    r1, w1, n1 = SpinDisk(on).sequences(500)
    npt.assert_array_equal(r0, r1)
    npt.assert_array_equal(n0, n1)
    extra = w1 - w0
    amp = on.drift_rms_um_s2 / math.sqrt(2.0)  # each of the four sines
    assert np.all(np.abs(extra - on.track_bias_um_s2) <= 4.0 * amp * (1 + 1e-9))
    assert np.ptp(extra) > 0.0
    # per-sample and bulk draws agree
    d = SpinDisk(on)
    per = np.array([d.torque_um_s2(k) for k in range(500)])
    npt.assert_allclose(per, w1, rtol=1e-12, atol=1e-6)
    assert not np.array_equal(SpinDisk(dataclasses.replace(on, seed=6)).sequences(500)[1], w1)


def test_batched_plant_matches_stepwise_with_ldv_bias_and_drift():
    p = SpinStandParams(measurement='ldv', track_bias=True, drift=True, seed=2)
    n = 400
    ref = SpinStandPlant(p)
    bat = BatchSpinStand([p], n)
    u = 0.05 * np.sin(np.arange(n) * 0.3)
    for k in range(n):
        npt.assert_allclose(bat.y_um[0], ref.y_um, atol=1e-12)
        ref.step(u[k])
        bat.step(u[k:k + 1])


@pytest.mark.parametrize('span,lines', [(3200.0, 400), (12800.0, 400)])
def test_dsa_reads_a_sine_on_a_line_and_a_dc_offset_on_the_first_line(span, lines):
    n = round(lines / span / TS)
    f0 = 5 / (n * TS)
    k = np.arange(4 * n)
    f, a = dsa_spectrum(0.3 * np.sin(2 * np.pi * f0 * k * TS), TS, span, lines)
    assert line_at(f, a, f0)[1] == pytest.approx(0.3, rel=1e-9)
    f, a = dsa_spectrum(np.full(4 * n, 0.1), TS, span, lines)
    assert a[1] == pytest.approx(0.1, rel=1e-9)  # Hann: a DC level reads in full on line 1
    assert a[3] == pytest.approx(0.0, abs=1e-12)


def test_settle_time_is_the_last_exit_from_the_band():
    t = np.arange(10) * 1e-3
    x = np.array([1.0, 0.5, 0.2, 0.3, 0.05, 0.01, 0.0, 0.0, 0.0, 0.0])
    assert settle_time(t, x, 0.1) == pytest.approx(4e-3)
    assert settle_time(t, np.zeros(10), 0.1) == 0.0


def test_readings_mixed_in_one_batch_equal_their_own_batches():
    """Per-run K, law coefficients and controller sections: runs of the 'um' and 'ldv-volt'
    readings advanced together give the samples they give alone (to the last bits that the
    matrix product and numpy's vector exp/arctan may change with the batch size)."""
    from hdd_studies.spinstand.loops import batched_runs

    cfgs = [table1_config((2, 3, 5), reading='literal'), table1_config((5,), reading='ldv'),
            None]
    units = [INPUT_UNITS[c.input_unit] if c else 2.0 for c in cfgs]
    n = 300
    dem = 0.2 * np.sin(2 * np.pi * 700.0 * TS * np.arange(n))[None, :].repeat(3, axis=0)
    kw = dict(record=('y', 'u_nn', 'f_true'), measurement='ldv', track_bias=True, drift=True)
    mixed = batched_runs('section6', cfgs, [1, 1, 2], dem, sensor_um_per_unit=units,
                         weight_groups=[0, 1, -1], **kw)
    for i in range(3):
        alone = batched_runs('section6', [cfgs[i]], [[1, 1, 2][i]], dem[i:i + 1],
                             sensor_um_per_unit=units[i], **kw)
        for key in kw['record']:
            npt.assert_allclose(mixed[key][i], alone[key][0], rtol=0, atol=1e-12, err_msg=key)
    assert mixed['weights_mean'].shape == (2, n, 3)
    assert np.any(mixed['weights_mean'][1, -1, :1]) and not np.any(mixed['weights_mean'][1, :, 1:])


def test_nn_node_declares_the_reading_labels_and_bags_carry_them():
    from hdd_common.describe import nn_description
    from hdd_nn import nn_node

    names = nn_node.all_param_names()
    assert 'width_reading' in names and 'input_unit' in names
    base = table1_config((5,), reading='ldv', name='x')
    specs = {p.name: p for p in nn_node.field_params(base)}
    assert (specs['width_reading'].default, specs['input_unit'].default) == ('literal',
                                                                            'ldv-volt')
    assert all(specs[f].description for f in ('width_reading', 'input_unit'))
    cfg_json = json.loads(nn_description(base)[-1])
    assert (cfg_json['width_reading'], cfg_json['input_unit']) == ('literal', 'ldv-volt')


def test_bands_are_as_dense_as_the_peak_needs_and_other_readings_run_fewer_runs():
    from hdd_studies.spinstand.loops import LOOPS
    from hdd_studies.spinstand.plan import resonance_band
    from hdd_studies.spinstand.study import StudyConfig, reading_configs

    assert len(resonance_band(LOOPS['section6'], 6143.0, 6)) == 49  # the narrow resonant peak
    assert len(resonance_band(LOOPS['section5'], 1517.0, 6)) == 13  # a broad hump
    items = reading_configs(StudyConfig())
    assert [r for r, _ in items] == list(StudyConfig().readings)
    assert items[0][1] == StudyConfig()
    assert {(c.step_runs, c.spectrum_seeds) for _, c in items[1:]} == {(25, 8)}
