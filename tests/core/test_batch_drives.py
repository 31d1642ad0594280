"""Batches of different drives: a run's bits depend on its own drive only, not on the batch it
is in (the Monte Carlo study's chunks), and a drive's factors act."""

from __future__ import annotations

import dataclasses

import numpy as np

from hdd_plant.batch import BatchSpinStand, BatchVcmPlant, rowwise_product
from hdd_plant.model import PlantParams
from hdd_plant.spinstand import SPINSTAND_SECTIONS, SpinStandParams


def _advance(plant, u: np.ndarray) -> np.ndarray:
    ys = []
    for k in range(u.shape[1]):
        ys.append(plant.y_um.copy())
        plant.step(u[:, k])
    return np.array(ys).T


def _inputs(n: int, n_steps: int) -> np.ndarray:
    return 0.05 * np.random.default_rng(4).standard_normal((n, n_steps))


def test_rowwise_product_is_the_matrix_product_row_by_row():
    rng = np.random.default_rng(0)
    z, m = rng.standard_normal((3, 5)), rng.standard_normal((3, 5, 4))
    np.testing.assert_allclose(rowwise_product(z, m), np.einsum('ij,ijk->ik', z, m),
                               rtol=1e-13)


def test_a_spin_stand_run_is_the_same_bits_alone_or_in_a_batch_of_other_drives():
    m = len(SPINSTAND_SECTIONS)
    base = SpinStandParams(seed=3)
    drives = [dataclasses.replace(base, gain_um_s2_per_v=base.gain_um_s2_per_v * g,
                                  bias_scale=b, friction_scale=f, seed=s,
                                  mode_frequency_scales=(fr,) * m,
                                  mode_damping_scales=(dm,) * m)
              for g, b, f, fr, dm, s in ((1.0, 1.0, 1.0, 1.0, 1.0, 3),
                                         (1.08, 0.6, 1.4, 0.97, 1.2, 4),
                                         (0.93, 1.3, 0.7, 1.03, 0.8, 5))]
    n_steps = 200
    u = _inputs(3, n_steps)
    together = _advance(BatchSpinStand(drives, n_steps, rowwise=True), u)
    for i, p in enumerate(drives):
        alone = _advance(BatchSpinStand([p], n_steps, rowwise=True), u[i:i + 1])
        np.testing.assert_array_equal(together[i], alone[0])
    assert np.max(np.abs(together[1] - together[0])) > 0.0


def test_a_vcm_run_is_the_same_bits_alone_or_in_a_batch_of_other_drives():
    drives = [PlantParams(), PlantParams(gain_um_s2_per_v=2.5e8, bias_scale=0.5,
                                         friction_scale=1.5, mode_frequency_scales=(1.04,) * 5,
                                         mode_damping_scales=(0.7,) * 5)]
    u = _inputs(2, 150)
    together = _advance(BatchVcmPlant(drives), u)
    for i, p in enumerate(drives):
        np.testing.assert_array_equal(together[i], _advance(BatchVcmPlant([p]), u[i:i + 1])[0])
    assert np.max(np.abs(together[1] - together[0])) > 1e-3
