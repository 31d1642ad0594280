"""Gamma x sigma design maps of the add-on: performance, linear stability, Theorem 1.

The grid scales the configuration's whole Gamma diagonal (its ratios kept); the Gamma axis is
lambda_max(Gamma) in V/um per sample, the sigma axis the forgetting factor per sample, both
log-spaced. Per cell:

* ``spectral_radius``: of the linearised loop with the add-on
  (:func:`hdd_studies.design.loops.with_addon`);
* ``certified``: Theorem 1's frequency-domain condition (:mod:`hdd_studies.design.certificate`);
* Section 5: ``settling_time_s`` and ``overshoot`` of a simulated 1 um step (60 ms, full f_V,
  the batched engine with :class:`hdd_plant.batch.BatchVcmPlant`), the nonlinear loop;
* Section 6: ``error_rejection_10hz_db`` and ``bandwidth_3db_hz`` of the *linearised* loop
  with the add-on, |1 / (1 + P (C + s g / (z - 1 + sigma)))| (the describing-function
  measurement of the study would need a sine sweep per cell; see docs/certificate.md).
"""

from __future__ import annotations

import math

import numpy as np

from hdd_common.metrics import step_metrics_rows
from hdd_nn.rbf import RbfConfig
from hdd_studies.design.certificate import frequency_grid, linear_stability_gain_limit
from hdd_studies.design.loops import ClosedLoop, addon_gain, law_sign, with_addon

__all__ = ['compute_maps', 'grid_axes', 'map_task', 'section5_performance', 'section6_performance',
           'stability_maps']


def grid_axes(config: RbfConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(gamma_max axis V/um per sample, sigma axis), each shape (n,), log-spaced.

    Gamma from 1e-4 to 10 times the configuration's, sigma from 1e-7 to 0.1 per sample.
    """
    if int(n) != n or n < 2:
        raise ValueError(f'grid must be an integer >= 2, got {n!r}')
    g0 = max(config.gamma)
    return np.geomspace(1e-4 * g0, 10.0 * g0, int(n)), np.geomspace(1e-7, 0.1, int(n))


def stability_maps(loop: ClosedLoop, config: RbfConfig, gammas: np.ndarray,
                   sigmas: np.ndarray) -> dict[str, np.ndarray]:
    """Spectral radius and Theorem 1 verdict per cell, shape (n_sigma, n_gamma).

    Also the per-sigma limits: ``max_certified_gamma`` and ``linear_limit_gamma`` (the Gamma
    at which the linearised loop loses stability), shape (n_sigma,).
    """
    sign = law_sign(config)
    g0 = max(config.gamma)
    gain0 = addon_gain(config)
    l_ = config.n_nodes
    w = frequency_grid(loop)
    gw = loop.matched_response(w)
    rho = np.empty((sigmas.size, gammas.size))
    cert = np.zeros_like(rho, dtype=bool)
    gcert = np.empty(sigmas.size)
    glin = np.empty(sigmas.size)
    for i, sig in enumerate(sigmas):
        h = l_ * gw
        a = np.abs(h) ** 2 / (1.0 - sig)
        bb = -2.0 * sign * h.real
        root = (-bb + np.sqrt(bb * bb + 4.0 * a * sig)) / (2.0 * a)
        gcert[i] = float(np.min(root))
        cert[i] = gammas < gcert[i]
        glin[i] = linear_stability_gain_limit(loop, float(sig), sign) / gain0 * g0
        for j, gam in enumerate(gammas):
            m = with_addon(loop, gain0 * gam / g0, float(sig), sign)
            rho[i, j] = float(np.max(np.abs(np.linalg.eigvals(m))))
    return {'spectral_radius': rho, 'certified': cert, 'max_certified_gamma': gcert,
            'linear_limit_gamma': glin}


def section5_performance(config: RbfConfig, gammas: np.ndarray, sigmas: np.ndarray,
                         amplitude_um: float = 1.0, duration_s: float = 0.06,
                         step_time_s: float = 1e-3) -> dict[str, np.ndarray]:
    """Settling time (s) and overshoot of a step per cell, shape (n_sigma, n_gamma).

    All cells run as one batch of the Section 5 loop (PID (13), Peng plant, full f_V).
    """
    import dataclasses

    from hdd_controller.batch import BatchPid
    from hdd_controller.linear import PidController, PidParams
    from hdd_nn.batch import BatchRbf
    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams
    from hdd_studies.spinstand.engine import run_batch

    ts = 1e-4
    g0 = max(config.gamma)
    cfgs = [dataclasses.replace(config, gamma=tuple(g * gam / g0 for g in config.gamma),
                                sigma=float(sig))
            for sig in sigmas for gam in gammas]
    n_runs = len(cfgs)
    n_steps = round(duration_s / ts)
    k0 = round(step_time_s / ts)
    demand = np.zeros((n_runs, n_steps))
    demand[:, k0:] = amplitude_um
    plant = BatchVcmPlant(PlantParams(ts_s=ts), n_runs)
    out = run_batch(plant, BatchPid(PidController(PidParams(ts_s=ts)), n_runs),
                    BatchRbf(cfgs), demand, record=('y',))
    t = np.arange(n_steps) * ts
    m = step_metrics_rows(t, out['y'], amplitude_um, k0 * ts)
    lost = ~np.all(np.isfinite(out['y']), axis=1)
    settle = np.where(lost, math.inf, m['settling_time_s'])
    over = np.where(lost, math.nan, m['overshoot'])
    shape = (sigmas.size, gammas.size)
    return {'settling_time_s': settle.reshape(shape), 'overshoot': over.reshape(shape)}


def section6_performance(loop_name: str, config: RbfConfig, gammas: np.ndarray,
                         sigmas: np.ndarray) -> dict[str, np.ndarray]:
    """Linearised error rejection at 10 Hz (dB) and -3 dB bandwidth (Hz) per cell."""
    from hdd_plant.spinstand import zoh_frequency_response
    from hdd_studies.spinstand.loops import LOOPS
    from hdd_studies.spinstand.measure import bandwidth_3db

    spec = LOOPS[loop_name]
    f = np.concatenate([[10.0], np.geomspace(10.0, 0.45 / spec.ts_s, 300)])
    z = np.exp(2j * math.pi * f * spec.ts_s)
    p = zoh_frequency_response(spec.plant_model(), f, spec.ts_s)
    c = spec.controller().frequency_response(f)
    sign = law_sign(config)
    gain0 = addon_gain(config)
    g0 = max(config.gamma)
    er = np.empty((sigmas.size, gammas.size))
    bw = np.empty_like(er)
    for i, sig in enumerate(sigmas):
        for j, gam in enumerate(gammas):
            g = gain0 * gam / g0
            s = 1.0 / (1.0 + p * (c + sign * g / (z - 1.0 + sig)))
            db = 20.0 * np.log10(np.abs(s))
            er[i, j] = db[0]
            bw[i, j] = bandwidth_3db(f[1:], db[1:])
    return {'error_rejection_10hz_db': er, 'bandwidth_3db_hz': bw}


STABILITY_ROWS_PER_TASK = 5
"""Sigma rows of the stability maps per task (:func:`compute_maps` on a cluster)."""


def map_task(kind: str, loop_name: str, config: RbfConfig, gammas: np.ndarray,
             sigmas: np.ndarray) -> dict[str, np.ndarray]:
    """One task of :func:`compute_maps`, a pure function of its arguments.

    ``kind`` 'stability': :func:`stability_maps` of the rows ``sigmas`` (each row depends on
    its own sigma only, so rows computed apart are the same bits); 'performance': the loop's
    performance maps (:func:`section5_performance`, one engine call for every cell, or
    :func:`section6_performance`).
    """
    from hdd_studies.design.loops import build_loop

    if kind == 'stability':
        return stability_maps(build_loop(loop_name), config, gammas, sigmas)
    if loop_name == 'section5':
        return section5_performance(config, gammas, sigmas)
    return section6_performance(loop_name, config, gammas, sigmas)


def compute_maps(loop_name: str, config: RbfConfig, gammas: np.ndarray, sigmas: np.ndarray,
                 runner=None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(stability maps, performance maps) of a grid: here, or as tasks of ``runner``
    (:mod:`hdd_studies.cluster`): the performance maps as one task, the stability maps in
    chunks of :data:`STABILITY_ROWS_PER_TASK` sigma rows; the same bits either way."""
    if runner is None:
        return (map_task('stability', loop_name, config, gammas, sigmas),
                map_task('performance', loop_name, config, gammas, sigmas))
    step = STABILITY_ROWS_PER_TASK
    tasks = [('performance', loop_name, config, gammas, sigmas)]
    tasks += [('stability', loop_name, config, gammas, sigmas[i:i + step])
              for i in range(0, sigmas.size, step)]
    perf, *rows = runner.map(map_task, tasks, label=f'map-{loop_name}')
    stab = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    return stab, perf
