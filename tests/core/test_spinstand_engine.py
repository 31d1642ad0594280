"""The batched engine gives the samples of the step-by-step core objects."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hdd_controller.batch import BatchPid, BatchSos
from hdd_controller.linear import PidController, PidParams, section6_controller
from hdd_nn.batch import BatchRbf
from hdd_nn.rbf import RbfCompensator, named_config, resolve_config
from hdd_plant.batch import BatchSpinStand
from hdd_plant.model import PlantParams, VcmPlant
from hdd_plant.spinstand import SpinStandParams, SpinStandPlant, SpinStandScenario
from hdd_studies.spinstand.engine import BatchPeng, run_batch
from hdd_studies.spinstand.loops import batched_runs, stepwise_run

TS6 = 1.0 / 33000.0
# numpy's arctan/exp may differ from math's in the last bit; the loops stay within this.
TOL = 1e-12


def _demand(scenarios):
    return np.array([[s.demand_um(k) for k in range(s.n_steps)] for s in scenarios])


@pytest.mark.slow
@pytest.mark.parametrize('nn', ['off', 'table2-nodes235', 'table2-all9'])
def test_section6_batch_equals_step_by_step(nn):
    """Sine runs of the spin stand with every disturbance on, add-on on and off."""
    sc = [SpinStandScenario(demand='sine', frequency_hz=f, duration_s=0.03, nn=nn, seed=s)
          for f, s in ((55.0, 1), (713.0, 2), (3100.0, 3))]
    out = batched_runs('section6', [s.nn for s in sc], [s.seed for s in sc], _demand(sc),
                       record=('y', 'u_linear', 'u_nn', 'f_hat', 'f_true', 'pivot'))
    for i, s in enumerate(sc):
        tr = stepwise_run('section6', s)
        for key, ref in (('y', tr.y), ('u_linear', tr.u_linear), ('u_nn', tr.u_nn),
                         ('f_hat', tr.f_hat), ('f_true', tr.f_true), ('pivot', tr.pivot)):
            np.testing.assert_allclose(out[key][i], ref, rtol=0, atol=TOL, err_msg=key)


def test_section6_batch_equals_step_by_step_through_stick_slip():
    """d = 0 and no windage: the pivot sticks, breaks away and reverses; masks must follow."""
    sc = [SpinStandScenario(demand=d, amplitude_um=a, duration_s=0.02, windage=False, seed=s,
                            nn='table2-node5', frequency_hz=30.0)
          for d, a, s in (('none', 0.0, 1), ('sine', 0.02, 2), ('step', 0.05, 3))]
    plant = BatchSpinStand([s.plant_params() for s in sc], sc[0].n_steps)
    out = run_batch(plant, BatchSos(section6_controller(), 3),
                    BatchRbf([resolve_config('table2-node5')] * 3), _demand(sc),
                    record=('y', 'pivot'))
    assert plant.zeros > 10
    for i, s in enumerate(sc):
        tr = stepwise_run('section6', s)
        np.testing.assert_allclose(out['y'][i], tr.y, rtol=0, atol=TOL)
        np.testing.assert_allclose(out['pivot'][i], tr.pivot, rtol=0, atol=TOL)


@pytest.mark.slow
@pytest.mark.parametrize('dist', ['none', 'bias', 'friction'])
@pytest.mark.parametrize('scaling', ['torque', 'volt'])
def test_batch_spinstand_plant_equals_plant(dist, scaling):
    """Open loop with random inputs, per-run seeds and switches."""
    params = [SpinStandParams(disturbance=dist, pivot_scaling=scaling, seed=s, rro=r,
                              windage=w)
              for s, r, w in ((0, True, True), (1, False, True), (2, True, False))]
    n = 400
    rng = np.random.default_rng(5)
    u = 0.02 * rng.standard_normal((3, n))
    batch = BatchSpinStand(params, n)
    singles = [SpinStandPlant(p) for p in params]
    for k in range(n):
        np.testing.assert_allclose(batch.y_um, [p.y_um for p in singles], rtol=0, atol=TOL)
        np.testing.assert_array_equal(batch.stuck, [p.stuck for p in singles])
        batch.step(u[:, k])
        for p, uk in zip(singles, u[:, k], strict=True):
            p.step(float(uk))
    np.testing.assert_allclose(batch.f_true, [p.f_true_v for p in singles], rtol=0, atol=TOL)


def test_batch_spinstand_rejects_mixed_structure():
    with pytest.raises(ValueError, match='share'):
        BatchSpinStand([SpinStandParams(), SpinStandParams(substeps=8)], 10)


def test_section5_batch_equals_step_by_step():
    sc = [SpinStandScenario(demand='sine', frequency_hz=f, duration_s=0.05, nn=nn, seed=s,
                            ts_s=1e-4)
          for f, s, nn in ((20.0, 1, 'paper-sim'), (900.0, 2, 's5-all9'), (300.0, 3, 'off'))]
    out = batched_runs('section5', [s.nn for s in sc], [s.seed for s in sc], _demand(sc),
                       record=('y', 'u_nn', 'f_true'))
    for i, s in enumerate(sc):
        tr = stepwise_run('section5', s)
        np.testing.assert_allclose(out['y'][i], tr.y, rtol=0, atol=TOL)
        np.testing.assert_allclose(out['u_nn'][i], tr.u_nn, rtol=0, atol=TOL)
        np.testing.assert_allclose(out['f_true'][i], tr.f_true, rtol=0, atol=TOL)


def test_batch_peng_is_vcm_plant():
    p = PlantParams(disturbance='full')
    u = 0.01 * np.random.default_rng(1).standard_normal((2, 300))
    batch = BatchPeng(p, 2)
    singles = [VcmPlant(p), VcmPlant(p)]
    for k in range(300):
        # Vectorised since hdd_plant.batch: the G_r product sums in another order.
        np.testing.assert_allclose(batch.y_um, [q.y_um for q in singles], rtol=0, atol=TOL)
        batch.step(u[:, k])
        for q, uk in zip(singles, u[:, k], strict=True):
            q.step(float(uk))


def test_batch_controllers_equal_core_controllers():
    rng = np.random.default_rng(2)
    y = rng.standard_normal((4, 200))
    d = rng.standard_normal((4, 200))
    for core, batch in ((section6_controller(), BatchSos(section6_controller(), 4)),
                        (PidController(PidParams()), BatchPid(PidController(PidParams()), 4))):
        ref = np.empty((4, 200))
        for i in range(4):
            core.reset()
            ref[i] = [core.update(float(a), float(b)) for a, b in zip(y[i], d[i], strict=True)]
        got = np.array([batch.update(y[:, k], d[:, k]) for k in range(200)]).T
        np.testing.assert_allclose(got, ref, rtol=1e-15, atol=0)


def test_batch_rbf_mixes_configurations():
    cfgs = [named_config('table2-all9'), None, named_config('paper-sim'),
            dataclasses.replace(named_config('table2-node5'), law='printed')]
    rng = np.random.default_rng(3)
    y = 0.3 * rng.standard_normal((4, 150))
    d = 0.1 * rng.standard_normal((4, 150))
    batch = BatchRbf(cfgs)
    got_u = np.empty((4, 150))
    got_w = []
    for k in range(150):
        got_u[:, k], _ = batch.update(y[:, k], d[:, k])
        got_w.append(batch.w_out.copy())
    for i, c in enumerate(cfgs):
        if c is None:
            assert not np.any(got_u[i])
            continue
        nn = RbfCompensator(c)
        for k in range(150):
            u_nl, _ = nn.update(float(y[i, k]), float(d[i, k]))
            assert got_u[i, k] == pytest.approx(u_nl, abs=1e-15)
            np.testing.assert_allclose(got_w[k][i, :c.n_nodes], nn.weights_v, atol=1e-15)


def test_run_batch_validates_its_arguments():
    plant = BatchSpinStand([SpinStandParams()], 5)
    with pytest.raises(ValueError, match='record'):
        run_batch(plant, BatchSos(section6_controller(), 1), None, np.zeros((1, 5)),
                  record=('y', 'torque'))
    with pytest.raises(ValueError, match='runs'):
        run_batch(plant, BatchSos(section6_controller(), 2), None, np.zeros((2, 5)))
    run_batch(plant, BatchSos(section6_controller(), 1), None, np.zeros((1, 5)))
    with pytest.raises(IndexError):
        plant.step(np.zeros(1))
