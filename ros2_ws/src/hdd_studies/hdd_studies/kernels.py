"""The compiled engine: the closed loop of plant, controller and add-on as numba kernels.

Two loops, both in the order of the Python engine (docs/design.md): y(k) from the plant (plus
``y_add``), u_L(k) from the controller, (u_NL(k), f_hat(k)) from the add-on, then the plant
integrates u_L + u_NL (+ ``u_add``) over the sample.

* :func:`simulate_compiled`: one run, the engine of :func:`hdd_studies.section5.loop.simulate`;
  bit for bit the Python engine (every kernel is, and the G_r product calls the same BLAS).
* :func:`run_batch_compiled`: many runs, the engine of
  :func:`hdd_studies.spinstand.engine.run_batch`; runs in parallel over the cores
  (``numba.prange`` over runs, each run through a block of samples). Every run is the scalar
  objects' run bit for bit (by default: the G_r product calls BLAS as they do). With
  ``blas=False`` the product is a loop, twice as fast, that adds in another order: within
  1e-15 of the reference in a stable loop, but a loop near instability (the high-gain corner
  of a design map) amplifies that last bit into visibly other figures, as it does the numpy
  batch's (whose ``arctan``/``exp`` differ from ``math``'s in the last bit).

Which parts have kernels: the Peng plant (:mod:`hdd_plant.kernels`), the spin stand, the PID
and SOS controllers (:mod:`hdd_controller.kernels`), the RBF and the leaky integrator
(:mod:`hdd_nn.kernels`). Anything else (the disturbance observer, a batch of several add-on
kinds, a plant, controller or add-on of another package) has none: :func:`batch_plan` and
:func:`single_plan` say why, and the callers run the Python engine for it. A kernel that meets
a non-finite input stops; the callers then rerun the Python engine, which raises the very
error the Python objects raise. Units: um, s, V.
"""

from __future__ import annotations

import numpy as np

from hdd_common.jit import njit, prange
from hdd_controller.kernels import controller_rows, ctrl_reset, ctrl_update
from hdd_nn.batch import BatchRbf
from hdd_nn.kernels import addon_reset, addon_rows, addon_update, batch_addon_rows, n_addon_state
from hdd_plant.kernels import (
    N_STATE,
    law_row,
    peng_step,
    plant_reset,
    spin_step,
)

__all__ = ['BatchPlan', 'SinglePlan', 'batch_plan', 'run_batch_compiled', 'simulate_compiled',
           'single_plan']

PENG = 0
SPIN = 1
_Y, _V, _HEAD, _FTRUE = 0, 1, 5, 6

#: Signals of :func:`run_batch_compiled`'s record array, in its row order.
SIGNALS = ('y', 'd', 'u_linear', 'u_nn', 'f_hat', 'f_true', 'pivot', 'head')


class _Plant:
    """A plant's kernel arguments: kind, integration, G_r matrices, law rows, disk sequences."""

    def __init__(self, kind, n, h, ts, n1, h1, n2, h2, delay, nx, mats, mat_idx, laws, bias,
                 friction, rro, wind, noise):
        self.kind, self.n, self.h, self.ts = kind, int(n), float(h), float(ts)
        self.n1, self.h1, self.n2, self.h2 = int(n1), float(h1), int(n2), float(h2)
        self.delay, self.nx = float(delay), int(nx)
        self.mats = np.ascontiguousarray(mats, dtype=float)
        self.mats_t = np.ascontiguousarray(self.mats.transpose(0, 2, 1))
        self.mat_idx = np.ascontiguousarray(mat_idx, dtype=np.int64)
        self.laws = np.ascontiguousarray(laws, dtype=float)
        self.bias, self.friction = bool(bias), bool(friction)
        self.rro, self.wind, self.noise = rro, wind, noise

    @property
    def n_cols(self) -> int:
        return self.mats.shape[2]

    def args(self):
        return (self.kind, self.n, self.h, self.ts, self.n1, self.h1, self.n2, self.h2,
                self.delay, self.nx, self.mats, self.mats_t, self.mat_idx, self.laws, self.bias,
                self.friction, self.rro, self.wind, self.noise)


_NO_SEQ = np.zeros((1, 1))


def _peng_plant(run_params, drive_laws, mats: np.ndarray, mat_idx: np.ndarray) -> _Plant:
    """Kernel arguments of Peng plants that share ts_s, substeps and the disturbance switch
    (``run_params``: one PlantParams per run, each with its own gain, bias and friction
    levels; ``mats[mat_idx[i]]`` and ``drive_laws[mat_idx[i]]``: run i's G_r matrix and its
    drive's :class:`~hdd_plant.peng.PivotLaw`, the ones the scalar plants computed)."""
    p0 = run_params[0]
    for p in run_params[1:]:
        for name in ('ts_s', 'substeps', 'disturbance'):
            if getattr(p, name) != getattr(p0, name):
                raise TypeError(f'runs of several {name} in one batch have no kernel')
    drives = mat_idx.tolist()
    rows: dict[int, np.ndarray] = {}  # one law row per drive
    for p, d in zip(run_params, drives, strict=True):
        if d not in rows:
            rows[d] = law_row(drive_laws[d], p.gain_um_s2_per_v)
    laws = np.stack([rows[d] for d in drives])
    law = drive_laws[drives[0]]
    n = int(p0.substeps)
    ts = float(p0.ts_s)
    return _Plant(PENG, n, ts / n, ts, 0, 0.0, 0, 0.0, 0.0, mats.shape[1] - 1, mats, mat_idx,
                  laws, law.bias, law.friction, _NO_SEQ, _NO_SEQ, _NO_SEQ)


def _plant_of_scalar(plant, n_steps: int) -> _Plant:
    from hdd_plant.model import VcmPlant
    from hdd_plant.spinstand import SpinStandPlant

    if type(plant) is VcmPlant:
        return _peng_plant([plant.params], [plant._law], plant._mat[None],
                           np.zeros(1, dtype=np.int64))
    if type(plant) is SpinStandPlant:
        from hdd_plant.spinstand import SpinDisk

        p = plant.params
        law = plant._law
        r, w, nz = SpinDisk(p).sequences(n_steps + 1)
        return _Plant(SPIN, 0, 0.0, p.ts_s, plant._n1, plant._h1, plant._n2, plant._h2,
                      p.delay_s, plant._nx, plant._mat[None], np.zeros(1, dtype=np.int64),
                      law_row(law, plant._k_gain)[None], law.bias, law.friction,
                      r[:, None].copy(), w[:, None].copy(), nz[:, None].copy())
    raise TypeError(f'no compiled kernel for the plant {type(plant).__name__}')


def _plant_of_batch(plant) -> _Plant:
    from hdd_plant.batch import BatchSpinStand, BatchVcmPlant
    from hdd_plant.kernels import LAW_FIELDS

    if isinstance(plant, BatchVcmPlant) and type(plant).step is BatchVcmPlant.step:
        # One G_r matrix and pivot law per distinct drive: its scratch scalar plant's (the
        # batch's own; PlantParams.law() validates, 0.3 ms a drive, so it is not redone here).
        mats = np.stack([sc._mat for sc in plant._scalars])
        return _peng_plant(plant.run_params, [sc._law for sc in plant._scalars], mats,
                           np.asarray(plant._drive, dtype=np.int64))
    if type(plant) is BatchSpinStand:
        law = plant._law
        n = plant.n_runs
        kg = np.zeros(n) + plant._kg
        cols = [kg] + [np.zeros(n) + getattr(law, f) for f in LAW_FIELDS[1:]]
        if getattr(plant, '_mats_t', None) is not None:  # one G_r per run (rowwise)
            mats = np.ascontiguousarray(plant._mats_t.transpose(0, 2, 1))
            idx = np.arange(n, dtype=np.int64)
        else:
            mats = np.ascontiguousarray(plant._mat_t.T)[None]
            idx = np.zeros(n, dtype=np.int64)
        return _Plant(SPIN, 0, 0.0, plant.ts_s, plant._n1, plant._h1, plant._n2, plant._h2,
                      plant._delay, plant._nx, mats, idx,
                      np.stack(cols, axis=1), law.bias, law.friction,
                      plant._rro, plant._wind, plant._noise)
    raise TypeError(f'no compiled kernel for the batched plant {type(plant).__name__}')


# --------------------------------------------------------------------------------------------
# The kernels
# --------------------------------------------------------------------------------------------

@njit
def _plant_y(kind, st, rro, noise, k, i):
    """The plant's measured y(k) of run i (the spin stand's adds run-out and noise)."""
    if kind == PENG:
        return st[_HEAD]
    return st[_HEAD] + rro[k, i] + noise[k, i]


@njit
def _plant_step(kind, st, z, u, k, i, n, h, ts, n1, h1, n2, h2, delay, nx, mat, mat_t, work,
                blas, bias, friction, lw, wind):
    if kind == PENG:
        return peng_step(st, z, u, n, h, ts, nx, mat, mat_t, work, blas, bias, friction, lw)
    return spin_step(st, z, u, wind[k, i], n1, h1, n2, h2, delay, ts, nx, mat, mat_t, work, blas,
                     bias, friction, lw)


@njit
def _single(pkind, n, h, ts, n1, h1, n2, h2, delay, nx, mats, mats_t, mat_idx, laws, bias,
            friction, rro, wind, noise, ckind, ccoef, cn, akind, aprm, m_pad, demand, out,
            weights):
    """One closed-loop run from reset; returns the number of samples done (n_steps, or the
    sample at which a non-finite value stopped it)."""
    lw = laws[0]
    mat = mats[mat_idx[0]]
    mat_t = mats_t[mat_idx[0]]
    st = np.empty(N_STATE)
    z = np.empty(mat.shape[1])
    work = np.empty(nx + 1)
    cst = np.zeros(max(cn, 1))
    ast = np.zeros(2 * m_pad + 2)
    plant_reset(st, z, friction, lw)
    ctrl_reset(cst)
    addon_reset(ast)
    for k in range(demand.size):
        y = _plant_y(pkind, st, rro, noise, k, 0)
        d = demand[k]
        out[6, k] = st[_Y]
        out[7, k] = st[_V]
        u_l = ctrl_update(ckind, ccoef, cst, cn, y, d)
        if not np.isfinite(u_l):
            return k
        u_nl, f_hat, ok = addon_update(akind, aprm, ast, m_pad, y, d)
        if not ok:
            return k
        for j in range(weights.shape[1]):
            weights[k, j] = ast[m_pad + j] if akind == 1 else ast[1]
        if not _plant_step(pkind, st, z, u_l + u_nl, k, 0, n, h, ts, n1, h1, n2, h2, delay,
                           nx, mat, mat_t, work, True, bias, friction, lw, wind):
            return k
        out[0, k] = y
        out[1, k] = d
        out[2, k] = u_l
        out[3, k] = u_nl
        out[4, k] = st[_FTRUE]
        out[5, k] = f_hat
    return demand.size


@njit(parallel=True)
def _batch(k0, k1, pkind, n, h, ts, n1, h1, n2, h2, delay, nx, mats, mats_t, mat_idx, laws,
           bias, friction, rro, wind, noise, pst, pz, ckind, ccoef, cst, cn, akind, aprm, ast,
           m_pad, demand, has_y, y_add, has_u, u_add, rec, ri, wrec, w_on, wk0, blas, failed):
    """Samples k0 .. k1 - 1 of every run (state rows carried between calls); a run whose
    plant meets a non-finite input is marked in ``failed`` and stops. ``ri[j]`` is the row of
    ``rec`` that records signal j of :data:`SIGNALS` (-1: not recorded)."""
    n_runs = pst.shape[0]
    for i in prange(n_runs):
        if failed[i]:
            continue
        lw = laws[i]
        mat = mats[mat_idx[i]]
        mat_t = mats_t[mat_idx[i]]
        st = pst[i]
        z = pz[i]
        cs = cst[i]
        ac = ast[i]
        cc = ccoef[i]
        ap = aprm[i]
        work = np.empty(nx + 1)
        for k in range(k0, k1):
            y = _plant_y(pkind, st, rro, noise, k, i)
            if has_y:
                y = y + y_add[i, k]
            d = demand[i, k]
            u_l = ctrl_update(ckind, cc, cs, cn, y, d)
            u_nl, f_hat, _ok = addon_update(akind, ap, ac, m_pad, y, d)
            u = u_l + u_nl
            if has_u:
                u = u + u_add[i, k]
            if ri[0] >= 0:
                rec[ri[0], i, k] = y
            if ri[1] >= 0:
                rec[ri[1], i, k] = d
            if ri[2] >= 0:
                rec[ri[2], i, k] = u_l
            if ri[3] >= 0:
                rec[ri[3], i, k] = u_nl
            if ri[4] >= 0:
                rec[ri[4], i, k] = f_hat
            if ri[6] >= 0:
                rec[ri[6], i, k] = st[_Y]
            if ri[7] >= 0:
                rec[ri[7], i, k] = st[_HEAD]
            if w_on:
                for j in range(wrec.shape[2]):
                    wrec[i, k - wk0, j] = ac[m_pad + j] if akind == 1 else ac[1]
            if not _plant_step(pkind, st, z, u, k, i, n, h, ts, n1, h1, n2, h2, delay, nx, mat,
                               mat_t, work, blas, bias, friction, lw, wind):
                failed[i] = True
                break
            if ri[5] >= 0:
                rec[ri[5], i, k] = st[_FTRUE]


@njit(parallel=True)
def _batch_reset(pkind, pst, pz, cst, ast, laws, friction):
    for i in prange(pst.shape[0]):
        plant_reset(pst[i], pz[i], friction, laws[i])
        ctrl_reset(cst[i])
        addon_reset(ast[i])


# --------------------------------------------------------------------------------------------
# Plans: what a loop's objects are for the kernels, or why they have none
# --------------------------------------------------------------------------------------------

class SinglePlan:
    """The kernel arguments of one in-process run (:func:`single_plan`)."""

    def __init__(self, plant: _Plant, ctrl, addon) -> None:
        self.plant = plant
        self.ckind, self.ccoef, self.cn = ctrl
        self.akind, self.aprm, self.m = addon


def single_plan(plant, ctrl, nn, n_steps: int) -> SinglePlan | str:
    """The kernels' view of ``simulate``'s objects, or the reason (one line) there is none."""
    try:
        return SinglePlan(_plant_of_scalar(plant, n_steps), controller_rows(ctrl),
                          addon_rows(nn))
    except TypeError as exc:
        return str(exc)


def simulate_compiled(plan: SinglePlan, demand: np.ndarray, n_nodes: int):
    """Run one plan through ``demand`` (shape (n_steps,), um).

    Returns
    -------
    out : ndarray, shape (8, n_steps)
        y, d, u_linear, u_nn, f_true, f_hat, pivot, pivot_velocity (after ``done`` samples:
        undefined).
    weights : ndarray, shape (n_steps, n_nodes)
    done : int
        Samples completed; less than n_steps where a non-finite value stopped the run (the
        caller reruns the Python engine to raise its error).
    """
    n = demand.size
    out = np.empty((8, n))  # every sample written (a stopped run's rest is not used)
    weights = np.empty((n, n_nodes))
    p = plan.plant
    done = _single(*p.args(), plan.ckind, plan.ccoef, plan.cn, plan.akind, plan.aprm,
                   max(plan.m, 1), np.ascontiguousarray(demand, dtype=float), out, weights)
    return out, weights, int(done)


class BatchPlan:
    """The kernel arguments of a batch (:func:`batch_plan`)."""

    def __init__(self, plant: _Plant, ckind, ccoef, cn, akind, aprm, m) -> None:
        self.plant = plant
        self.ckind, self.ccoef, self.cn = ckind, ccoef, cn
        self.akind, self.aprm, self.m = akind, aprm, m


def _batch_controller(controller, n_runs: int):
    from hdd_controller.batch import BatchPid, BatchSos
    from hdd_controller.kernels import PID, SOS

    if type(controller) is BatchPid:
        row = np.array([controller._kp, controller._kdn, controller._inv_n1, controller._kits])
        return PID, np.tile(row, (n_runs, 1)), 3
    if type(controller) is BatchSos:
        cols = [np.zeros(n_runs) + c for sec in controller._coef for c in sec]
        return SOS, np.stack(cols, axis=1), 2 * len(controller._coef)
    raise TypeError(f'no compiled kernel for the batched controller {type(controller).__name__}')


def _not_at_reset(plant, controller, nn, n_steps: int) -> str:
    """Why the kernels (which start every run from reset) cannot stand in for the objects'
    own state, or '' if they can: the Python engine continues from wherever the objects are."""
    from hdd_controller.batch import BatchPid, BatchSos
    from hdd_nn.batch import BatchLeakyIntegrator

    if getattr(plant, 'k', 0) != 0:
        return f'the plant has advanced {plant.k} samples'
    if n_steps > getattr(plant, 'n_steps', n_steps):
        return f'the plant has {plant.n_steps} drawn samples, the run {n_steps}'
    if type(controller) is BatchPid:
        state = (controller._e1, controller._xd, controller._xi)
    elif type(controller) is BatchSos:
        state = tuple(controller._s)
    else:
        state = ()
    if any(np.any(x) for x in state):
        return 'the controller is not at rest'
    if (type(nn) is BatchRbf and nn._primed) or \
            (type(nn) is BatchLeakyIntegrator and np.any(nn._f)):
        return 'the add-on is not at reset'
    return ''


def batch_plan(plant, controller, nn, n_steps: int) -> BatchPlan | str:
    """The kernels' view of ``run_batch``'s objects for ``n_steps`` samples from reset, or
    the reason (one line) there is none."""
    why = _not_at_reset(plant, controller, nn, n_steps)
    if why:
        return why
    try:
        p = _plant_of_batch(plant)
        n_runs = plant.n_runs
        ckind, ccoef, cn = _batch_controller(controller, n_runs)
        akind, aprm, m = batch_addon_rows(nn, n_runs)
    except TypeError as exc:
        return str(exc)
    return BatchPlan(p, ckind, np.ascontiguousarray(ccoef), cn, akind,
                     np.ascontiguousarray(aprm), m)


def _chunks(n_steps: int, progress: bool, weights: bool) -> list[int]:
    """Chunk ends: where the Python engine calls ``progress`` (after samples 0, every,
    2 every, ..., n_steps - 1), else blocks of at most 256 samples for the group-mean weights,
    else the whole run."""
    if progress:
        every = max(1, n_steps // 200)
        ends = list(range(1, n_steps + 1, every))
        if ends[-1] != n_steps:
            ends.append(n_steps)
        return ends
    if weights:
        return list(range(256, n_steps, 256)) + [n_steps]
    return [n_steps]


def run_batch_compiled(plan: BatchPlan, demand_um: np.ndarray, record, y_add_um, u_add_v,
                       weight_groups, progress, blas: bool = True) -> dict | None:
    """:func:`hdd_studies.spinstand.engine.run_batch` on the kernels (arguments checked
    there); None if a run met a non-finite input (the caller reruns the Python engine)."""
    n_runs, n_steps = demand_um.shape
    p = plan.plant
    pst = np.zeros((n_runs, N_STATE))
    pz = np.zeros((n_runs, p.n_cols))
    cst = np.zeros((n_runs, max(plan.cn, 1)))
    m_pad = max(plan.m, 1)
    ast = np.zeros((n_runs, n_addon_state(m_pad)))
    _batch_reset(p.kind, pst, pz, cst, ast, p.laws, p.friction)
    on = [s for s in SIGNALS if s in record]
    ri = np.array([on.index(s) if s in on else -1 for s in SIGNALS], dtype=np.int64)
    rec = np.empty((len(on), n_runs, n_steps)) if on else np.empty((1, 1, 1))
    all_w = 'weights' in record
    ends = _chunks(n_steps, progress is not None, weight_groups is not None)
    if all_w:
        wrec = np.empty((n_runs, n_steps, plan.m))
    elif weight_groups is not None:
        longest = max(e - s for s, e in zip([0] + ends[:-1], ends, strict=True))
        wrec = np.empty((n_runs, longest, plan.m))
    else:
        wrec = np.empty((1, 1, 1))
    w_on = all_w or weight_groups is not None
    groups = _GroupMeans(weight_groups, n_steps, plan.m) if weight_groups is not None else None
    failed = np.zeros(n_runs, dtype=np.bool_)
    demand = np.ascontiguousarray(demand_um, dtype=float)
    y_add = _NO_SEQ if y_add_um is None else np.ascontiguousarray(y_add_um, dtype=float)
    u_add = _NO_SEQ if u_add_v is None else np.ascontiguousarray(u_add_v, dtype=float)
    k0 = 0
    for k1 in ends:
        wk0 = 0 if all_w else k0
        _batch(k0, k1, *p.args()[:16], p.rro, p.wind, p.noise, pst, pz, plan.ckind,
               plan.ccoef, cst, plan.cn, plan.akind, plan.aprm, ast, m_pad, demand,
               y_add_um is not None, y_add, u_add_v is not None, u_add, rec, ri, wrec, w_on,
               wk0, blas, failed)
        if failed.any():
            return None
        if groups is not None:
            groups.add(wrec if all_w else wrec[:, :k1 - k0], k0, k1, all_w)
        if progress is not None:
            progress(k1, n_steps)
        k0 = k1
    out = {s: rec[j] for j, s in enumerate(on)}
    if all_w:
        out['weights'] = wrec
    if groups is not None:
        out['weights_mean'] = groups.mean
    return {r: out[r] for r in (*record, *(['weights_mean'] if groups else []))}


class _GroupMeans:
    """The group means of w(k) as the Python engine forms them (``numpy.add.reduceat`` over
    each group's runs, divided by its count)."""

    def __init__(self, weight_groups, n_steps: int, m: int) -> None:
        gid = np.asarray(weight_groups, dtype=int)
        n_groups = int(gid.max(initial=-1)) + 1
        order = np.argsort(gid, kind='stable')
        gs = gid[order]
        self.keep = order[gs >= 0]
        self.starts = np.searchsorted(gs[gs >= 0], np.arange(n_groups))
        self.counts = np.bincount(gid[gid >= 0], minlength=n_groups).astype(float)
        self.mean = np.empty((n_groups, n_steps, m))

    def add(self, w, k0: int, k1: int, absolute: bool) -> None:
        for k in range(k0, k1):
            wk = w[self.keep, k if absolute else k - k0, :]
            self.mean[:, k, :] = np.add.reduceat(wk, self.starts, axis=0) / self.counts[:, None]
