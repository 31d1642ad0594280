"""The figures of the benchmark: the graph's and the in-process loop's time per sample, the
spin-stand study's wall time, and the design tools' (a Section 5 map, the batched Peng plant);
the ping-pong floor is :func:`hdd_bringup.pingpong.pingpong`. The loop figures take an engine
(:mod:`hdd_studies.engine`; None: the process default), so that one run measures the compiled
kernels beside the Python engine; :func:`compile_times` is the kernels' compile cost.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import time

from hdd_bringup.scenario_run import run_scenario
from hdd_common.scenario import StepScenario
from hdd_studies import engine as engines
from hdd_studies.section5.loop import simulate

__all__ = ['BATCHED_RSPS_TARGET', 'COMPILED_INPROCESS_SPS_TARGET',
           'COMPILED_MAP_SECTION5_TARGET_S', 'COMPILED_SPINSTAND_TARGET_S',
           'COMPOSED_RATIO_TARGET', 'INPROCESS_SPS_TARGET', 'MAP_SECTION5_TARGET_S',
           'MONTECARLO_DRIVES', 'RATIO_TARGET', 'SPINSTAND_TARGET_S', 'SPS_TARGET',
           'batched_closed_loop', 'batched_peng', 'compile_times', 'graph_step',
           'inprocess_step', 'map_section5', 'montecarlo_runs',
           'recorded_graph_step', 'spinstand_study']

RATIO_TARGET = 1.25
COMPOSED_RATIO_TARGET = 0.5
SPS_TARGET = 3000.0
INPROCESS_SPS_TARGET = 50000.0
SPINSTAND_TARGET_S = 120.0
MAP_SECTION5_TARGET_S = 30.0
# The compiled engine's (issue 21).
COMPILED_INPROCESS_SPS_TARGET = 1e6
BATCHED_RSPS_TARGET = 1e7
COMPILED_MAP_SECTION5_TARGET_S = 0.5
COMPILED_SPINSTAND_TARGET_S = 15.0


@contextlib.contextmanager
def _default_engine(engine: str | None):
    """``engine`` as the process default for the studies' loops inside the block."""
    old = os.environ.get(engines.ENV)
    if engine is not None:
        engines.set_default(engine)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(engines.ENV, None)
        else:
            os.environ[engines.ENV] = old


def graph_step(scenario: StepScenario, placement=None, **graph_kw) -> dict:
    """The plant's summary of one graph run (``step_us`` etc.); ``graph_kw`` go to
    :func:`~hdd_bringup.scenario_run.run_scenario` (``compose=True``: the composed graph)."""
    return run_scenario(scenario, placement=placement, **graph_kw).summary


def recorded_graph_step(scenario: StepScenario, **graph_kw) -> dict:
    """The plant's summary of one graph run with the recorder in the lockstep (each step
    waits for its acknowledgement of the previous sample), into a temporary bag."""
    import tempfile
    from pathlib import Path

    from hdd_studies.section5.graph_study import run_recorded

    with tempfile.TemporaryDirectory(prefix='hdd_bench_bag_') as d:
        return run_recorded(scenario, Path(d) / 'bag', **graph_kw).summary


def inprocess_step(scenario: StepScenario, engine: str | None = None) -> float:
    """Wall time per sample of the in-process loop, us (the engine warmed up first)."""
    simulate(StepScenario(nn=scenario.nn, duration_s=0.01, ts_s=scenario.ts_s), engine=engine)
    t0 = time.perf_counter()
    simulate(scenario, engine=engine)
    return (time.perf_counter() - t0) / scenario.n_steps * 1e6


def spinstand_study(engine: str | None = None) -> float:
    """Wall time of the default spin-stand study (no figures) on an embedded Dask cluster of
    this machine, as ``scripts/spinstand.py`` runs it (the cluster's start and stop left out), s
    (``engine``: that of the cluster's workers too, who inherit the environment).
    """
    from hdd_studies.cluster import study_cluster
    from hdd_studies.spinstand.study import StudyConfig, run_study

    with _default_engine(engine), study_cluster(quiet=True) as runner:
        t0 = time.perf_counter()
        run_study(StudyConfig(), None, runner)
        return time.perf_counter() - t0


def map_section5(grid: int = 40, engine: str | None = None) -> float:
    """Wall time of the Section 5 cells of a grid x grid design map (1 um steps of 60 ms), s
    (after a warm-up map of 2 x 2 cells: the compiled engine's load is :func:`compile_times`)."""
    from hdd_nn.rbf import named_config
    from hdd_studies.design.maps import grid_axes, section5_performance

    cfg = named_config('paper-sim')
    with _default_engine(engine):
        section5_performance(cfg, *grid_axes(cfg, 2))
        gammas, sigmas = grid_axes(cfg, grid)
        t0 = time.perf_counter()
        section5_performance(cfg, gammas, sigmas)
        return time.perf_counter() - t0


def batched_closed_loop(engine: str | None = None, n_runs: int = 400,
                        n_steps: int = 2000) -> float:
    """Run-samples per second of the batched closed loop: Section 5 (Peng's plant with bias
    and friction, the PID, the RBF 'paper-sim'), 1 um steps, every run recording y."""
    import numpy as np

    from hdd_controller.batch import BatchPid
    from hdd_controller.linear import PidController, PidParams
    from hdd_nn.batch import BatchRbf
    from hdd_nn.rbf import named_config
    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams
    from hdd_studies.spinstand.engine import run_batch

    def once(runs: int, steps: int) -> float:
        demand = np.zeros((runs, steps))
        demand[:, 10:] = 1.0
        parts = (BatchVcmPlant(PlantParams(), runs),
                 BatchPid(PidController(PidParams()), runs),
                 BatchRbf([named_config('paper-sim')] * runs))
        t0 = time.perf_counter()
        run_batch(*parts, demand, record=('y',), engine=engine)
        return runs * steps / (time.perf_counter() - t0)

    once(4, 20)  # warm-up
    return once(n_runs, n_steps)


_COMPILE_PROBE = (
    'import time; t0 = time.perf_counter(); import numpy as np; '
    'from hdd_common.scenario import StepScenario; '
    'from hdd_studies.section5.loop import simulate; '
    'from hdd_studies.bench.figures import batched_closed_loop; '
    "simulate(StepScenario(nn='paper-sim', duration_s=0.01), engine='compiled'); "
    "batched_closed_loop('compiled', 4, 20); "
    'print(time.perf_counter() - t0)')


def compile_times() -> dict:
    """Seconds to the first compiled in-process run and batch in a new process: with an empty
    kernel cache (compile, ``compile_first_s``) and again with the cache it wrote
    (``compile_cached_s``), the imports included; and the same run on the Python engine
    (``compile_python_s``: what the imports and the runs cost without compiling)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix='hdd-bench-numba-') as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key in ('compile_first_s', 'compile_cached_s'):
            out[key] = float(subprocess.run([sys.executable, '-c', _COMPILE_PROBE], env=env,
                                            check=True, capture_output=True,
                                            text=True).stdout.split()[-1])
        probe = _COMPILE_PROBE.replace("'compiled'", "'python'")
        out['compile_python_s'] = float(subprocess.run(
            [sys.executable, '-c', probe], env=env, check=True, capture_output=True,
            text=True).stdout.split()[-1])
    return out


def batched_peng(n_runs: int = 1600, n_steps: int = 600) -> dict:
    """Run-samples per second of the Peng plant, batched and one VcmPlant per run (old).

    Open loop, u a 20 mV random sequence (the pivot sticks, breaks away and reverses).
    """
    import numpy as np

    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams, VcmPlant

    u = 0.02 * np.random.default_rng(0).standard_normal((n_steps, n_runs))
    plant = BatchVcmPlant(PlantParams(), n_runs)
    t0 = time.perf_counter()
    for k in range(n_steps):
        plant.step(u[k])
    batched = n_runs * n_steps / (time.perf_counter() - t0)
    few = 50
    singles = [VcmPlant(PlantParams()) for _ in range(few)]
    t0 = time.perf_counter()
    for k in range(n_steps):
        for p, uk in zip(singles, u[k, :few].tolist(), strict=True):
            p.step(uk)
    scalar = few * n_steps / (time.perf_counter() - t0)
    return {'batched_peng_run_samples_per_s': batched,
            'scalar_peng_run_samples_per_s': scalar}


MONTECARLO_DRIVES = 64
"""Drives of the benchmark's Monte Carlo study (x 7 default compensators: 448 runs)."""


def montecarlo_runs(workers: tuple[int, ...] = (1, 2), drives: int = MONTECARLO_DRIVES) -> dict:
    """Runs per second of the Monte Carlo study (Section 5, 600-sample steps, the default
    compensators, 8 drives a task) on an embedded Dask cluster of each size in ``workers``.

    Each cluster first runs one task (the workers' imports), untimed; the figure is drive x
    compensator runs over the wall time of the study, from submission to the last result.

    Returns
    -------
    dict
        ``montecarlo_runs_per_s``: {str(workers): runs/s}; ``montecarlo_speedup``: the
        largest cluster's figure over the smallest's; ``montecarlo_runs``: runs per study.
    """
    from hdd_studies.cluster import study_cluster
    from hdd_studies.montecarlo.runs import MonteCarloConfig
    from hdd_studies.montecarlo.study import run_montecarlo

    cfg = MonteCarloConfig(loop='section5', runs=drives, n_steps=600)
    warm = MonteCarloConfig(loop='section5', runs=1, n_steps=600)
    per_s = {}
    for n in workers:
        with study_cluster(workers=n, quiet=True) as runner:
            run_montecarlo(warm, runner)
            per_s[str(n)] = run_montecarlo(cfg, runner)['runs_per_s']
    lo, hi = per_s[str(min(workers))], per_s[str(max(workers))]
    return {'montecarlo_runs_per_s': per_s, 'montecarlo_speedup': hi / lo,
            'montecarlo_runs': drives * len(cfg.compensators)}
