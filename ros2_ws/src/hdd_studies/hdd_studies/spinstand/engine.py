"""Batched engine: many independent closed-loop runs advanced as one numpy state.

Each batched class is the vectorised twin of a step-by-step core object, written operation by
operation in the same order, so that run i of a batch reproduces the step-by-step loop sample
for sample (to rounding: numpy's ``arctan``/``exp`` may differ from ``math``'s in the last bit;
``tests/core/test_spinstand_engine.py`` bounds the difference):

===============================================  ===========================================
batched (beside its scalar original)             step-by-step
===============================================  ===========================================
:class:`hdd_plant.batch.BatchSpinStand`          :class:`hdd_plant.spinstand.SpinStandPlant`
:class:`BatchPeng` (:class:`hdd_plant.batch.BatchVcmPlant`)  :class:`hdd_plant.model.VcmPlant`
:class:`hdd_controller.batch.BatchSos`           :class:`hdd_controller.linear.SosController`
:class:`hdd_controller.batch.BatchPid`           :class:`hdd_controller.linear.PidController`
:class:`hdd_nn.batch.BatchRbf`                   :class:`hdd_nn.rbf.RbfCompensator`
===============================================  ===========================================

This module keeps the loop that runs them together, :func:`run_batch`.

State arrays have shape (n_runs,) (or (n_runs, m)). The spin stand's stick-slip friction is
vectorised per run: masks select the runs that stick, break away or cross zero velocity, and
its parabolic sub-steps locate velocity zeros in closed form. :class:`BatchPeng` is
:class:`hdd_plant.batch.BatchVcmPlant`, which vectorises the Peng plant and hands the rare
switching sub-steps to the scalar plant's event code. Units: um, s, V, um/s^2.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from hdd_nn.batch import BatchRbf
from hdd_plant.batch import BatchVcmPlant
from hdd_plant.model import PlantParams

__all__ = ['BatchPeng', 'run_batch']


class BatchPeng(BatchVcmPlant):
    """Runs of :class:`hdd_plant.model.VcmPlant` behind the batched plant interface.

    This is :class:`hdd_plant.batch.BatchVcmPlant` (one numpy state for all runs; the rare
    sub-steps that cross a switch of the sliding law go to the scalar plant's own event code),
    under the name and signature ``(params, n_runs)`` the study uses.

    Parameters
    ----------
    params : PlantParams
        Shared by all runs.
    n_runs : int
        Number of runs.
    """

    def __init__(self, params: PlantParams, n_runs: int) -> None:
        super().__init__(params, n_runs)


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------

RECORDABLE = ('y', 'd', 'u_linear', 'u_nn', 'f_hat', 'f_true', 'pivot', 'head', 'weights')


def run_batch(plant, controller, nn: BatchRbf | None, demand_um: np.ndarray, *,
              record: Sequence[str] = ('y', 'd'), y_add_um: np.ndarray | None = None,
              u_add_v: np.ndarray | None = None,
              weight_groups: Sequence[int] | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict[str, np.ndarray]:
    """Advance every run of a batch through ``demand_um.shape[1]`` samples, in the loop order.

    Per sample k (docs/design.md): y = plant.y_um (+ y_add), u_L = controller(y, d),
    (u_NL, f_hat) = nn(y, d), plant.step(u_L + u_NL (+ u_add)).

    Parameters
    ----------
    plant : BatchSpinStand or BatchPeng
    controller : BatchSos or BatchPid
    nn : BatchRbf or None
    demand_um : ndarray, shape (n_runs, n_steps)
        d(k) of every run, um.
    record : sequence of str
        Signals to return, from :data:`RECORDABLE` ('y' is the measured y the loop used).
    y_add_um, u_add_v : ndarray, shape (n_runs, n_steps), optional
        Added to the measured y (um) and to the applied input (V) outside the plant (the
        Section 5 loop's run-out, noise and windage; the spin stand has them inside).
    weight_groups : sequence of int, length n_runs, optional
        Group index (0, 1, ...; -1: none) of every run: 'weights_mean' is then returned, the
        mean over each group's runs of w(k) (shape (n_groups, n_steps, n_nodes)), without
        holding every run's weights (averaged step responses of many runs).
    progress : callable, optional
        Called as ``progress(k, n_steps)`` every few hundred samples.

    Returns
    -------
    dict of str -> ndarray, shape (n_runs, n_steps)
        ('weights': shape (n_runs, n_steps, n_nodes), w(k) that produced u_NL(k), padded.)
    """
    bad = [r for r in record if r not in RECORDABLE]
    if bad:
        raise ValueError(f'cannot record {bad}; choose from {RECORDABLE}')
    n_runs, n_steps = demand_um.shape
    if plant.n_runs != n_runs:
        raise ValueError(f'plant has {plant.n_runs} runs, demand {n_runs}')
    if ('weights' in record or weight_groups is not None) and nn is None:
        raise ValueError('cannot record weights without an add-on')
    out = {r: np.empty((n_runs, n_steps)) for r in record if r != 'weights'}
    if 'weights' in record:
        out['weights'] = np.empty((n_runs, n_steps, nn.n_nodes))
    if weight_groups is not None:
        gid = np.asarray(weight_groups, dtype=int)
        if gid.shape != (n_runs,) or gid.min(initial=0) < -1:
            raise ValueError(f'weight_groups must give a group >= -1 for each of {n_runs} runs')
        n_groups = int(gid.max(initial=-1)) + 1
        order = np.argsort(gid, kind='stable')
        gs = gid[order]
        keep = order[gs >= 0]
        starts = np.searchsorted(gs[gs >= 0], np.arange(n_groups))
        counts = np.bincount(gid[gid >= 0], minlength=n_groups).astype(float)
        if np.any(counts == 0.0):
            raise ValueError('weight_groups: every group 0 .. max must have a run')
        w_mean = np.empty((n_groups, n_steps, nn.n_nodes))
        out['weights_mean'] = w_mean
        contiguous = bool(np.array_equal(keep, np.arange(keep.size)))
    zero = np.zeros(n_runs)
    rec = {r: out[r] for r in record}
    every = max(1, n_steps // 200)
    for k in range(n_steps):
        y = plant.y_um
        if y_add_um is not None:
            y = y + y_add_um[:, k]
        d = demand_um[:, k]
        u_l = controller.update(y, d)
        if nn is not None:
            u_nl, f_hat = nn.update(y, d)
            u = u_l + u_nl
        else:
            u_nl = f_hat = zero
            u = u_l + 0.0
        if u_add_v is not None:
            u = u + u_add_v[:, k]
        if 'y' in rec:
            rec['y'][:, k] = y
        if 'd' in rec:
            rec['d'][:, k] = d
        if 'u_linear' in rec:
            rec['u_linear'][:, k] = u_l
        if 'u_nn' in rec:
            rec['u_nn'][:, k] = u_nl
        if 'f_hat' in rec:
            rec['f_hat'][:, k] = f_hat
        if 'pivot' in rec:
            rec['pivot'][:, k] = plant.y_pivot
        if 'weights' in rec:
            rec['weights'][:, k, :] = nn.w_out
        if weight_groups is not None:
            wk = nn.w_out[:keep.size] if contiguous else nn.w_out[keep]
            w_mean[:, k, :] = np.add.reduceat(wk, starts, axis=0) / counts[:, None]
        if 'head' in rec:
            rec['head'][:, k] = getattr(plant, 'head', plant.y_um)
        plant.step(u)
        if 'f_true' in rec:
            rec['f_true'][:, k] = plant.f_true
        if progress is not None and (k % every == 0 or k == n_steps - 1):
            progress(k + 1, n_steps)
    return out
