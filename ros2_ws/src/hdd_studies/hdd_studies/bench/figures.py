"""The figures of the benchmark: the graph's and the in-process loop's time per sample, the
spin-stand study's wall time, and the design tools' (a Section 5 map, the batched Peng plant);
the ping-pong floor is :func:`hdd_bringup.pingpong.pingpong`.
"""

from __future__ import annotations

import time

from hdd_bringup.scenario_run import run_scenario
from hdd_common.scenario import StepScenario
from hdd_studies.section5.loop import simulate

__all__ = ['COMPOSED_RATIO_TARGET', 'INPROCESS_SPS_TARGET', 'MAP_SECTION5_TARGET_S',
           'MONTECARLO_DRIVES', 'RATIO_TARGET', 'SPINSTAND_TARGET_S', 'SPS_TARGET',
           'batched_peng', 'graph_step', 'inprocess_step', 'map_section5', 'montecarlo_runs',
           'recorded_graph_step', 'spinstand_study']

RATIO_TARGET = 1.25
COMPOSED_RATIO_TARGET = 0.5
SPS_TARGET = 3000.0
INPROCESS_SPS_TARGET = 50000.0
SPINSTAND_TARGET_S = 120.0
MAP_SECTION5_TARGET_S = 30.0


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


def inprocess_step(scenario: StepScenario) -> float:
    """Wall time per sample of the in-process loop, us."""
    t0 = time.perf_counter()
    simulate(scenario)
    return (time.perf_counter() - t0) / scenario.n_steps * 1e6


def spinstand_study() -> float:
    """Wall time of the default spin-stand study (no figures) on an embedded Dask cluster of
    this machine, as ``scripts/spinstand.py`` runs it (the cluster's start and stop left out), s.
    """
    from hdd_studies.cluster import study_cluster
    from hdd_studies.spinstand.study import StudyConfig, run_study

    with study_cluster(quiet=True) as runner:
        t0 = time.perf_counter()
        run_study(StudyConfig(), None, runner)
        return time.perf_counter() - t0


def map_section5(grid: int = 40) -> float:
    """Wall time of the Section 5 cells of a grid x grid design map (1 um steps of 60 ms), s."""
    from hdd_nn.rbf import named_config
    from hdd_studies.design.maps import grid_axes, section5_performance

    cfg = named_config('paper-sim')
    gammas, sigmas = grid_axes(cfg, grid)
    t0 = time.perf_counter()
    section5_performance(cfg, gammas, sigmas)
    return time.perf_counter() - t0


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
