"""The batched Peng plant (hdd_plant.batch) reproduces VcmPlant run by run."""

from __future__ import annotations

import numpy as np
import pytest

from hdd_controller.linear import PidController, PidParams
from hdd_plant.batch import BatchVcmPlant
from hdd_plant.model import PlantParams, VcmPlant

TOL_UM = 1e-9


def _closed_loop(params: PlantParams, steps_um, n_steps: int, gains):
    """Each run under the PID (13) with an extra proportional gain and a step demand.

    Returns batched and step-by-step (y, pivot velocity, stuck) of every run, shape (n, k).
    """
    n = len(steps_um)
    batch = BatchVcmPlant(params, n)
    singles = [VcmPlant(params) for _ in range(n)]
    ctrls = [PidController(PidParams(ts_s=params.ts_s)) for _ in range(n)]
    out = {key: np.empty((2, n, n_steps)) for key in ('y', 'v', 'stuck')}
    for k in range(n_steps):
        out['y'][0, :, k] = batch.y_um
        out['v'][0, :, k] = batch.v_pivot
        out['stuck'][0, :, k] = batch.stuck
        u = np.empty(n)
        for i, (p, c) in enumerate(zip(singles, ctrls, strict=True)):
            out['y'][1, i, k] = p.y_um
            out['v'][1, i, k] = p.pivot_velocity_um_s
            out['stuck'][1, i, k] = p.stuck
            # The same u drives both (the batched y is within rounding of the scalar one).
            e = p.y_um - steps_um[i]
            u[i] = c.update(p.y_um, steps_um[i]) - gains[i] * e
            p.step(float(u[i]))
        batch.step(u)
    return batch, singles, out


@pytest.mark.parametrize('disturbance', ['full', 'friction', 'bias', 'none'])
@pytest.mark.parametrize('substeps', [1, 3])
def test_batch_equals_vcm_plant_through_stick_slip(disturbance, substeps):
    """Steps small (stick, break away) and large, with gains that make runs reverse."""
    params = PlantParams(disturbance=disturbance, substeps=substeps)
    steps = [0.02, 0.1, 1.0, -0.5, 0.3]
    gains = [0.0, 0.05, 0.0, 0.1, 0.2]
    batch, singles, out = _closed_loop(params, steps, 150, gains)
    np.testing.assert_allclose(out['y'][0], out['y'][1], rtol=0, atol=TOL_UM)
    np.testing.assert_allclose(out['v'][0], out['v'][1], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(out['stuck'][0], out['stuck'][1])
    np.testing.assert_allclose(batch.f_true, [p.f_true_v for p in singles], rtol=0,
                               atol=1e-12)
    assert batch.velocity_zero_count == sum(p.velocity_zero_count for p in singles)
    if disturbance in ('full', 'friction'):
        # The runs did what the test is about: stick, break away and reverse.
        st = out['stuck'][1].astype(bool)
        assert np.count_nonzero(st[:, :-1] & ~st[:, 1:]) >= 5  # break-aways
        assert np.count_nonzero(~st[:, :-1] & st[:, 1:]) >= 5  # sticks
        v = out['v'][1]
        assert np.count_nonzero(v[:, :-1] * v[:, 1:] < 0.0) >= 1  # reversals
        assert batch.handed_over > 0


def test_batch_open_loop_random_inputs_and_reset():
    params = PlantParams()
    u = 0.01 * np.random.default_rng(4).standard_normal((4, 300))
    batch = BatchVcmPlant(params, 4)
    for _ in range(2):  # the second pass checks reset()
        batch.reset()
        singles = [VcmPlant(params) for _ in range(4)]
        for k in range(300):
            np.testing.assert_allclose(batch.y_um, [p.y_um for p in singles], rtol=0,
                                       atol=TOL_UM)
            batch.step(u[:, k])
            for p, uk in zip(singles, u[:, k], strict=True):
                p.step(float(uk))


@pytest.mark.parametrize('u, match', [(np.zeros(3), 'shape'),
                                      (np.array([0.0, np.nan]), 'finite')])
def test_batch_rejects_bad_inputs(u, match):
    with pytest.raises(ValueError, match=match):
        BatchVcmPlant(PlantParams(), 2).step(u)


@pytest.mark.parametrize('n', [0, 1.5, True])
def test_batch_rejects_bad_run_count(n):
    with pytest.raises(ValueError, match='n_runs'):
        BatchVcmPlant(PlantParams(), n)
