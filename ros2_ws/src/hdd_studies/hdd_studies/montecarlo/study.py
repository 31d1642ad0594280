"""The Monte Carlo robustness study: a population of drives, every compensator on every drive,
in chunks of drives on a runner (:mod:`hdd_studies.cluster`), and the statistics of the result.

Per compensator and metric: the 5th, 50th and 95th percentiles over the stable runs, and of the
paired difference to the linear loop (the same drive, the same disturbance realisation);
the fraction of unstable runs and (Section 5) of runs that never settle within the record.
No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from hdd_studies.montecarlo.runs import MonteCarloConfig, run_chunk

__all__ = ['PERCENTILES', 'run_montecarlo', 'summarise']

PERCENTILES = (5, 50, 95)


def _percentiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {f'p{q}': None for q in PERCENTILES}
    return {f'p{q}': float(v) for q, v in zip(PERCENTILES, np.percentile(x, PERCENTILES),
                                              strict=True)}


def _jsonable(x: np.ndarray) -> list:
    return [None if not math.isfinite(v) else float(v) for v in x]


def summarise(cfg: MonteCarloConfig, values: dict, unstable: dict) -> dict:
    """Per compensator: percentiles of every metric, of its paired difference to 'linear'
    (when run), and the unstable / unsettled fractions."""
    out = {}
    lin = values.get('linear')
    for name in cfg.compensators:
        v, bad = values[name], unstable[name]
        row = {'unstable_fraction': float(np.mean(bad)),
               'metrics': {m: _percentiles(v[m]) for m in cfg.metrics}}
        if 'settling_time_s' in v:
            row['unsettled_fraction'] = float(np.mean(~bad & ~np.isfinite(v['settling_time_s'])))
        if lin is not None and name != 'linear':
            row['paired_difference'] = {m: _percentiles(v[m] - lin[m]) for m in cfg.metrics}
        out[name] = row
    return out


def run_montecarlo(cfg: MonteCarloConfig, runner=None, progress=None) -> dict:
    """Run the study: every chunk of drives (:meth:`MonteCarloConfig.chunks`) one task.

    Parameters
    ----------
    cfg : MonteCarloConfig
    runner : optional
        :class:`hdd_studies.cluster.DaskRunner` (or any runner); default here, in order.
    progress : callable, optional
        ``progress(done, total)`` in tasks.

    Returns
    -------
    dict
        JSON-ready: ``config``, ``summary`` (:func:`summarise`), ``values`` (per compensator
        and metric the value of every drive, None where unstable), ``unstable``, ``runtime_s``,
        ``runs_per_s`` (drive x compensator runs per second of wall time).
    """
    from hdd_studies.cluster import SerialRunner

    runner = runner if runner is not None else SerialRunner()
    t0 = time.perf_counter()
    parts = runner.map(run_chunk, [(cfg, c) for c in cfg.chunks()],
                       label=f'montecarlo-{cfg.loop}', progress=progress)
    elapsed = time.perf_counter() - t0
    values = {c: {m: np.concatenate([p['values'][c][m] for p in parts]) for m in cfg.metrics}
              for c in cfg.compensators}
    unstable = {c: np.concatenate([p['unstable'][c] for p in parts]) for c in cfg.compensators}
    conf = dataclasses.asdict(cfg)
    conf['tolerance_spec'] = cfg.tolerance.spec()
    return {
        'config': conf,
        'summary': summarise(cfg, values, unstable),
        'values': {c: {m: _jsonable(v) for m, v in d.items()} for c, d in values.items()},
        'unstable': {c: [bool(b) for b in u] for c, u in unstable.items()},
        'runtime_s': elapsed,
        'runs_per_s': cfg.runs * len(cfg.compensators) / elapsed if elapsed > 0 else None,
        'workers': runner.workers,
    }
