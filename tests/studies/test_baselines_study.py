"""The baseline comparison: its linearised loop, its compensators, its runs and its script."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO

from hdd_common.scenario import StepScenario
from hdd_controller.registry import build_controller
from hdd_nn.baselines import DobCompensator, DobConfig, LeakyIntegrator, LeakyIntegratorConfig
from hdd_nn.rbf import RbfCompensator, named_config
from hdd_studies.baselines.study import (
    BaselineStudyConfig,
    Entry,
    LinearisedLoop,
    entries,
    run_baseline_study,
)
from hdd_studies.design.loops import spectral_radius
from hdd_studies.section5.loop import simulate, trace_metrics
from hdd_studies.spinstand.measure import first_harmonic, snap_frequency
from hdd_studies.spinstand.study import StudyConfig

SCRIPT = [sys.executable, str(REPO / 'scripts' / 'baselines.py')]


@pytest.fixture(scope='module', params=['section5', 'section6', 'section6-ldv'])
def lin(request):
    loop, _, ldv = request.param.partition('-')
    return LinearisedLoop(loop, 'volt', 2.0 if ldv else 1.0)


def _dob(lin: LinearisedLoop, observed: str, fb: float = 150.0) -> DobConfig:
    return DobConfig(bandwidth_hz=fb, gain_um_s2_per_v=lin.gain, ts_s=lin.ts_s,
                     delay_samples=lin.delay_samples, controller_kind=lin.controller_kind,
                     observed=observed)


def _entries(lin: LinearisedLoop) -> list[Entry]:
    li = LeakyIntegratorConfig(gain_v_per_um=400.0 * lin.ts_s, sigma=4.0 * lin.ts_s)
    if lin.unit != 1.0:  # the 'ldv' loop: the integrator in its units; no observer there
        return [Entry('linear', 'linear', None, unit=lin.unit),
                Entry('li', li.kind, li, unit=lin.unit)] * 2
    return [Entry('linear', 'linear', None), Entry('li', li.kind, li),
            Entry('dob-y', 'dob', _dob(lin, 'y')), Entry('dob-e', 'dob', _dob(lin, 'e'))]


def _linear_run(lin: LinearisedLoop, entry: Entry, f_hz: float, amp: float = 0.2) -> complex:
    """e/d of the linearised plant (its own sampled model, spring included) under the loop's
    controller and the entry's add-on object, from a simulated sine, first harmonic."""
    ts = lin.ts_s
    phi, g0, g1, c = lin._model
    ctrl = lin.spec.controller(lin.unit) if lin.unit != 1.0 else build_controller(
        lin.controller_kind, {'ts_s': ts})
    add = None if entry.config is None else (
        LeakyIntegrator(entry.config) if entry.kind == 'leaky-integrator'
        else DobCompensator(entry.config))
    n_settle = round(0.3 / ts)
    f, n_win, _ = snap_frequency(f_hz, ts, round(0.1 / ts))
    x, u_prev = np.zeros(phi.shape[0]), 0.0
    e = np.empty(n_settle + n_win)
    for k in range(e.size):
        y = float(c @ x)
        d = amp * math.sin(2 * math.pi * f * k * ts)
        u = ctrl.update(y, d) + (add.update(y, d)[0] if add is not None else 0.0)
        x = phi @ x + g0 * u + g1 * u_prev
        u_prev = u
        e[k] = y - d
    k0 = e.size - n_win
    return complex(first_harmonic(e[k0:], f, ts, k0)) / (-1j * amp), f


@pytest.mark.slow
@pytest.mark.parametrize('i', range(4))
def test_sensitivity_is_the_simulated_linear_loop(lin, i):
    """|S| of every kind (linear, integrator, DOB on y and on e) equals a time-domain run of
    the add-on object in the same linear loop."""
    entry = _entries(lin)[i]
    for f_hz in (10.0, 700.0):
        s_run, f = _linear_run(lin, entry, f_hz)
        s_lin = lin.sensitivity(entry, np.array([f]))[0]
        assert abs(s_run) == pytest.approx(abs(s_lin), rel=1e-5)


@pytest.mark.parametrize('loop', ['section5', 'section6'])
def test_dob_closed_loop_and_its_limit(loop):
    """The observer's closed loop: stable at 150 Hz, its limit above that, and just above a
    finite limit unstable (the observers run in the um loops only)."""
    lin = LinearisedLoop(loop, 'volt')
    cfg = _dob(lin, 'y', 150.0)
    a = lin.dob_closed_loop(cfg)
    rho = float(np.max(np.abs(np.linalg.eigvals(a))))
    assert rho < 1.0
    lim = lin.dob_stability_limit_hz(cfg)
    assert lim > cfg.bandwidth_hz
    if lim < 0.49 / lin.ts_s:  # a finite limit: just above it the loop is unstable
        above = dataclasses.replace(cfg, bandwidth_hz=1.01 * lim)
        assert np.max(np.abs(np.linalg.eigvals(lin.dob_closed_loop(above)))) >= 1.0


@pytest.mark.parametrize('observed', ['y', 'e'])
@pytest.mark.parametrize('loop', ['section5', 'section6'])
def test_dob_closed_loop_is_the_loop_with_the_objects(loop, observed):
    """y after a matched input impulse: the closed-loop matrix with the observer against the
    loop's linear plant run with the controller and DobCompensator objects."""
    lin = LinearisedLoop(loop, 'volt')
    cfg = _dob(lin, observed, 150.0)
    a = lin.dob_closed_loop(cfg)
    n = lin.closed.n_states
    x = np.zeros(a.shape[0])
    x[:n] = lin.closed.b  # f(0) = 1 V entered where u does
    y_ss = [0.0]
    for _ in range(399):
        y_ss.append(float(lin.closed.c @ x[:n]))
        x = a @ x
    phi, g0, g1, c = lin.spec.plant_model()
    ctrl, obs = lin.spec.controller(), DobCompensator(cfg)
    xp, u_prev, y_run = np.zeros(phi.shape[0]), 0.0, []
    for k in range(400):
        y = float(c @ xp)
        u = ctrl.update(y, 0.0) + obs.update(y, 0.0)[0] + (1.0 if k == 0 else 0.0)
        xp = phi @ xp + g0 * u + g1 * u_prev
        u_prev = u
        y_run.append(y)
    np.testing.assert_allclose(y_ss, y_run, rtol=0, atol=1e-9 * np.max(np.abs(y_run)))


@pytest.mark.parametrize('target', [6.0, 15.0])
def test_gain_for_improvement_and_the_limit(lin, target):
    sigma = 4.0 * lin.ts_s
    g = lin.gain_for_improvement(target, sigma)
    if not math.isfinite(g):  # beyond the stability limit: the limit itself falls short
        g_lim = lin.integrator_gain_limit(sigma)
        e = Entry('li', 'leaky-integrator',
                  LeakyIntegratorConfig(gain_v_per_um=0.999 * g_lim, sigma=sigma))
        s0 = abs(lin.sensitivity(Entry('linear', 'linear', None), np.array([10.0]))[0])
        s = abs(lin.sensitivity(e, np.array([10.0]))[0])
        assert 20 * math.log10(s0 / s) < target
        return
    e = Entry('li', 'leaky-integrator', LeakyIntegratorConfig(gain_v_per_um=g, sigma=sigma))
    s0 = abs(lin.sensitivity(Entry('linear', 'linear', None), np.array([10.0]))[0])
    s = abs(lin.sensitivity(e, np.array([10.0]))[0])
    assert 20 * math.log10(s0 / s) == pytest.approx(target, abs=1e-6)
    g_lim = lin.integrator_gain_limit(sigma)
    assert spectral_radius(lin.closed, 0.999 * g_lim, sigma) < 1.0
    assert spectral_radius(lin.closed, 1.001 * g_lim, sigma) >= 1.0


def test_entries_pair_every_rbf_with_its_integrator(lin):
    cfg = BaselineStudyConfig(loop=lin.loop)
    ents, needed = entries(cfg, lin)
    keys = [(e.name, e.reading, e.unit) for e in ents]
    assert len(keys) == len(set(keys))
    lis = {(e.config.gain_v_per_um, e.config.sigma, e.unit) for e in ents
           if e.kind == 'leaky-integrator'}
    for e in ents:
        if e.kind == 'rbf' and e.role == 'paper configuration':
            g = lin.low_frequency_gain(e) / e.unit
            assert any(math.isclose(g, g_li, rel_tol=1e-12) and (s, u) == (e.config.sigma,
                                                                           e.unit)
                       for g_li, s, u in lis), e.name
    for item in needed:
        for name in item['entries']:
            e = next(x for x in ents if x.name == name)
            assert lin.low_frequency_gain(e) == pytest.approx(item['gain_v_per_um'],
                                                              rel=1e-9)


@pytest.fixture(scope='module')
def section5_result():
    cfg = BaselineStudyConfig(loop='section5', steps_um=(0.5,), targets_db=(15.0,),
                              gain_scan=(0.9, 1.1), dob_bandwidths_hz=(300.0,), lmi=False,
                              stand=StudyConfig(), extra=('dob-section5',))
    return run_baseline_study(cfg)


@pytest.mark.slow
def test_section5_steps_are_the_in_process_loop(section5_result):
    rows = {r['config']: r for r in section5_result['rows']}
    sc = StepScenario(amplitude_um=0.5, disturbance='full', nn='paper-sim')
    for name, obj in (('paper-sim', RbfCompensator(named_config('paper-sim'))),
                      ('li-paper-sim', LeakyIntegrator(
                          LeakyIntegratorConfig.matched('paper-sim')))):
        m = trace_metrics(simulate(sc, compensator=obj), sc)
        (st,) = rows[name]['steps']
        assert st['settling_ms'] == pytest.approx(1e3 * m['settling_time_s'], abs=1e-9)
        assert st['overshoot'] == pytest.approx(m['overshoot'], abs=1e-12)


@pytest.mark.slow
def test_section5_rows_and_gain_needed(section5_result):
    rows = section5_result['rows']
    lin_row = rows[0]
    assert lin_row['compensator'] == 'linear' and lin_row['er_10hz_improvement_db'] == 0.0
    need = {'loop', 'compensator', 'config', 'gain_ts', 'er_10hz_improvement_db',
            'er_30hz_improvement_db', 'settling_ms', 'overshoot', 'stability_limit_gain_ts',
            'er_10hz_improvement_pred_db'}
    for r in rows:
        assert need <= set(r)
        if r['compensator'] in ('rbf', 'leaky-integrator'):
            # a small-signal add-on: the describing function follows the linearised loop
            assert r['er_10hz_improvement_db'] == pytest.approx(
                r['er_10hz_improvement_pred_db'], abs=0.5)
            assert r['theorem1_certified'] is not None
    # the registered observer by name runs as the study's own of the same parameters
    by = {r['config']: r for r in rows}
    assert by['dob-section5']['role'] == 'registered add-on'
    for k in ('er_10hz_db', 'er_30hz_db', 'fft_30hz_db', 'settling_ms'):
        assert by['dob-section5'][k] == by['dob-y-300hz'][k]
    (g,) = section5_result['gain_needed']
    assert g['target_db'] == 15.0 and len(g['scan']) == 2
    lo, hi = (s['improvement_db'] for s in g['scan'])
    assert lo < hi  # more gain, more improvement
    if g['gain_ts_simulated'] is not None:
        assert g['scan'][0]['gain_ts'] <= g['gain_ts_simulated'] <= g['scan'][1]['gain_ts']


@pytest.mark.parametrize('argv, needle', [
    (['--loop', 'tenth'], "argument --loop: invalid choice: 'tenth'"),
    (['--loop', 'section5', '--json', '@TMP@'], 'is a directory'),
    (['--loop', 'section5', '--json', '@TMP@/x.txt'], 'must end in .json'),
    (['--loop', 'section5', '--out', '@FILE@'], 'is a file, not a directory'),
    ([], 'the following arguments are required: --loop'),
    (['--loop', 'section5', '--nn', 'nine'], "--nn: unknown add-on 'nine': must be one of"),
    (['--loop', 'section5', '--nn', 'li-table2-node5'],
     "--nn 'li-table2-node5': tuned for ts_s=3.0303030303030302e-05, the section5 loop runs"),
    (['--loop', 'section6', '--nn', 'off'], "--nn 'off': means no add-on"),
])
@pytest.mark.graph
def test_script_refuses_bad_input_in_one_line(argv, needle, tmp_path):
    plain = tmp_path / 'plain.txt'
    plain.write_text('x')
    argv = [a.replace('@TMP@', str(tmp_path)).replace('@FILE@', str(plain)) for a in argv]
    r = subprocess.run(SCRIPT + argv, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and 'Traceback' not in r.stderr


@pytest.mark.graph
def test_script_writes_json_report_and_figures(tmp_path):
    out = tmp_path / 'res'
    js = out / 'section5.json'
    r = subprocess.run(SCRIPT + ['--loop', 'section5', '--out', str(out), '--json', str(js),
                                 '--quiet'], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    data = json.loads(js.read_text())
    assert set(data) == {'rows', 'gain_needed'}
    kinds = {row['compensator'] for row in data['rows']}
    assert kinds == {'linear', 'rbf', 'leaky-integrator', 'dob'}
    assert [g['target_db'] for g in data['gain_needed']] == [15.0, 20.0]
    for name in ('baselines_section5.md', 'baselines_steps_section5.png',
                 'baselines_prediction_section5.png'):
        assert (out / name).is_file()
    assert (out / 'baselines_steps_section5.png').read_bytes()[:4] == b'\x89PNG'
