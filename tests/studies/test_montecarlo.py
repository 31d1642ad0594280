"""The Monte Carlo study's pieces without a cluster: tolerance specs, drives drawn by index,
per-drive plants, and results that do not depend on the chunking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hdd_controller.batch import BatchPid
from hdd_controller.linear import PidController, PidParams
from hdd_plant.batch import BatchVcmPlant
from hdd_plant.model import PlantParams, VcmPlant
from hdd_studies.cluster import SerialRunner
from hdd_studies.montecarlo.drives import draw_drive
from hdd_studies.montecarlo.runs import MonteCarloConfig, check_compensators, run_chunk
from hdd_studies.montecarlo.study import run_montecarlo
from hdd_studies.montecarlo.tolerance import Tolerance, parse_tolerance
from hdd_studies.spinstand.engine import run_batch


def test_tolerance_spec_round_trip_and_one_line_errors():
    t = parse_tolerance('gain=7.5,bias=20%')
    assert t.gain_pct == 7.5 and t.bias_pct == 20.0 and t.friction_pct == Tolerance().friction_pct
    assert parse_tolerance(t.spec()) == t
    assert parse_tolerance('none') == Tolerance(0, 0, 0, 0, 0)
    for bad, word in (('gain', 'KEY=PERCENT'), ('mass=3', 'KEY=PERCENT'), ('gain=x', "'x'"),
                      ('gain=150', 'gain_pct'), ('gain=1,gain=2', 'twice')):
        with pytest.raises(ValueError, match=word) as exc:
            parse_tolerance(bad)
        assert '\n' not in str(exc.value)


def test_a_drive_depends_on_the_seed_and_its_index_only():
    tol = Tolerance()
    d = draw_drive('section5', tol, 3, 17)
    assert d == draw_drive('section5', tol, 3, 17)
    assert d != draw_drive('section5', tol, 3, 18) and d != draw_drive('section5', tol, 4, 17)
    # the stream of SeedSequence(seed).spawn(n)[index]
    child = np.random.SeedSequence(3).spawn(18)[17]
    assert float(1.0 + 0.1 * np.random.default_rng(child).uniform(-1, 1)) == d.gain
    for f in (d.gain, d.friction, d.bias, *d.mode_frequency, *d.mode_damping):
        assert 0.5 <= f <= 1.5
    assert abs(d.gain - 1.0) <= 0.1 and all(abs(x - 1.0) <= 0.05 for x in d.mode_frequency)
    nominal = draw_drive('section5', Tolerance(0, 0, 0, 0, 0), 3, 17)
    assert nominal.gain == 1.0 and set(nominal.mode_frequency) == {1.0}
    assert nominal.disturbance_seed == d.disturbance_seed


def _loop(params, n_steps=300):
    n = len(params) if isinstance(params, list) else 1
    plant = BatchVcmPlant(params)
    dem = np.zeros((n, n_steps))
    dem[:, 10:] = 1.0
    return run_batch(plant, BatchPid(PidController(PidParams()), n), None, dem,
                     record=('y',))['y']


def test_batch_of_drives_matches_the_scalar_plant_of_each_drive():
    drive = draw_drive('section5', Tolerance(), 0, 5)
    p = drive.plant_params('section5', PlantParams())
    y = _loop([p, PlantParams()])
    for row, params in zip(y, (p, PlantParams()), strict=True):
        plant, ctrl = VcmPlant(params), PidController(PidParams())
        ref = []
        for k in range(row.size):
            ref.append(plant.y_um)
            plant.step(ctrl.update(plant.y_um, 1.0 if k >= 10 else 0.0))
        np.testing.assert_allclose(row, ref, rtol=0, atol=1e-9)
    assert np.max(np.abs(y[0] - y[1])) > 1e-3  # the drive's factors act


def test_one_shared_params_path_is_unchanged_by_the_drive_fields():
    # the defaults are the printed drive: VcmPlant of PlantParams() vs the explicit values
    explicit = PlantParams(gain_um_s2_per_v=2.35e8, bias_scale=1.0, friction_scale=1.0,
                           mode_frequency_scales=(1.0,) * 5, mode_damping_scales=(1.0,) * 5)
    np.testing.assert_array_equal(_loop(explicit), _loop(PlantParams()))
    with pytest.raises(ValueError, match='frequency_scales'):
        PlantParams(mode_frequency_scales=(1.0, 2.0))
    with pytest.raises(ValueError, match='friction_scale'):
        PlantParams(friction_scale=-1.0)


def test_results_do_not_depend_on_the_chunking():
    comps = ('linear', 'paper-sim', 'li-paper-sim', 'dob-section5')
    whole = run_montecarlo(MonteCarloConfig(compensators=comps, runs=4, chunk_drives=4))
    split = run_montecarlo(MonteCarloConfig(compensators=comps, runs=4, chunk_drives=3),
                           SerialRunner())
    assert whole['values'] == split['values'] and whole['unstable'] == split['unstable']
    assert whole['summary'] == split['summary']
    lin = whole['summary']['linear']
    assert lin['unstable_fraction'] == 0.0 and 'paired_difference' not in lin
    first = next(iter(lin['metrics'].values()))
    assert first['p5'] <= first['p50'] <= first['p95']
    assert 'paired_difference' in whole['summary']['paper-sim']


@pytest.mark.slow
def test_section6_runs_give_the_error_rejection_of_each_drive():
    cfg = MonteCarloConfig(loop='section6', compensators=('linear', 'table2-node5'), runs=1,
                           settle_s=0.02)
    out = run_chunk(cfg, (0,))
    for name in cfg.compensators:
        assert not out['unstable'][name].any()
        er = {m: float(out['values'][name][m][0]) for m in cfg.metrics}
        # a loop rejects low frequencies (ER < 0 dB) and amplifies about its peak (> 0 dB)
        assert max(er['er_10hz_db'], er['er_30hz_db']) < -20.0 and er['er_peak_db'] > 3.0, er
    # the NN add-on rejects more at 10 Hz on the same drive (the paper's Table 3 direction)
    assert out['values']['table2-node5']['er_10hz_db'][0] < \
        out['values']['linear']['er_10hz_db'][0]


def test_an_unstable_drive_is_counted_not_fatal(monkeypatch):
    import dataclasses

    from hdd_common import registry

    cfg = MonteCarloConfig(runs=2, compensators=('linear', 'paper-sim'))
    out = run_chunk(cfg, (0, 1))
    assert not out['unstable']['linear'].any() and not out['unstable']['paper-sim'].any()
    # Gamma 1e8 times the paper's: the add-on diverges on every drive, the batch goes on
    base = registry.resolve_config('paper-sim')
    wild = dataclasses.replace(base, gamma=tuple(1e8 * g for g in base.gamma), name='wild')
    orig = registry.resolve_config
    monkeypatch.setattr(registry, 'resolve_config',
                        lambda n: wild if n == 'paper-sim' else orig(n))
    out2 = run_chunk(cfg, (0, 1))
    assert out2['unstable']['paper-sim'].all()
    assert all(math.isnan(v) for v in out2['values']['paper-sim']['settling_time_s'])
    np.testing.assert_array_equal(out2['values']['linear']['overshoot'],
                                  out['values']['linear']['overshoot'])


def test_compensator_checks_name_the_offender():
    assert check_compensators('section5', ('linear', 'paper-sim', 'dob-section5')) == []
    bad = check_compensators('section5', ('table2-node5', 'nosuch'))
    assert len(bad) == 2 and 'table2-node5' in bad[0] and 'nosuch' in bad[1]
    assert check_compensators('section6', ('dob-section6', 'li-table2-node5')) == []


def test_a_drive_with_an_unstable_linear_loop_is_unstable_with_every_compensator():
    from hdd_controller.linear import PidController, PidParams
    from hdd_studies.montecarlo.runs import linear_spectral_radius

    # drive 220 of seed 2026: its modes put a closed-loop pole just outside the unit circle
    # (radius 1.001), a divergence too slow to show in 600 samples
    cfg = MonteCarloConfig(compensators=('linear', 'paper-sim'), runs=221, seed=2026)
    drive = draw_drive('section5', cfg.tolerance, cfg.seed, 220)
    ts = 1e-4
    assert linear_spectral_radius(drive.plant_params('section5', PlantParams(ts_s=ts)),
                                  PidController(PidParams(ts_s=ts)), ts) >= 1.0
    assert linear_spectral_radius(PlantParams(ts_s=ts), PidController(PidParams(ts_s=ts)),
                                  ts) < 1.0
    out = run_chunk(cfg, (219, 220))
    for name in cfg.compensators:
        assert out['unstable'][name].tolist() == [False, True]
        assert math.isnan(out['values'][name]['overshoot'][1])
