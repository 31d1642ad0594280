"""Batching of the study's runs: runs of one length, gathered from every reading of a loop and
advanced in one call of the batched engine (:func:`hdd_studies.spinstand.loops.batched_runs`).

No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.progress import Progress

__all__ = ['RunBatch', 'engine_call', 'run_batches', 'sine_demand']


def sine_demand(f_hz: np.ndarray, amplitude_um: float, n_steps: int, ts_s: float) -> np.ndarray:
    k = np.arange(n_steps)
    return amplitude_um * np.sin(2.0 * math.pi * f_hz[:, None] * (k * ts_s))


class RunBatch:
    """Runs of one length gathered from every reading of a loop, advanced in one engine call.

    Each run carries a tag (its owner's bookkeeping), its add-on, seed, input unit and demand:
    a sine ``amp sin(2 pi f t)`` (f = 0, amp = 0: d = 0) or a step of ``amp`` at sample
    ``step_at``. A run of n samples placed in a longer batch is the same run followed by more
    samples (the loop is causal), so runs of different lengths share a batch.
    """

    def __init__(self) -> None:
        self.tags: list = []
        self.rows: list[int] = []  # tag i -> engine row (identical runs share one)
        self._keys: dict[tuple, int] = {}
        self.rbf: list = []
        self.seeds: list[int] = []
        self.units: list[float] = []
        self.f: list[float] = []
        self.amp: list[float] = []
        self.step_at: list[int] = []
        self.groups: list[int] = []

    def add(self, tag, rbf, seed: int, unit: float, *, f: float = 0.0, amp: float = 0.0,
            step_at: int = -1, group: int = -1) -> None:
        self.tags.append(tag)
        key = (rbf, int(seed), float(unit), float(f), float(amp), int(step_at), int(group))
        if group < 0 and key in self._keys:  # the same run for another reading: run it once
            self.rows.append(self._keys[key])
            return
        self._keys[key] = len(self.seeds)
        self.rows.append(len(self.seeds))
        self.rbf.append(rbf)
        self.seeds.append(int(seed))
        self.units.append(float(unit))
        self.f.append(float(f))
        self.amp.append(float(amp))
        self.step_at.append(int(step_at))
        self.groups.append(int(group))

    def call(self, loop: str, n_steps: int, opts: dict, record: tuple[str, ...]) -> tuple:
        """The arguments of :func:`engine_call` that advance every run over ``n_steps``."""
        groups = self.groups if any(g >= 0 for g in self.groups) else None
        units = self.units if len(set(self.units)) > 1 else self.units[0]
        if loop != 'section6':
            units = 1.0
        return (loop, list(self.rbf), list(self.seeds), list(self.f), list(self.amp),
                list(self.step_at), n_steps, dict(opts), tuple(record), units, groups)

    def run(self, loop: str, n_steps: int, opts: dict, prog: Progress, label: str,
            record: tuple[str, ...]) -> dict:
        """Advance every run over ``n_steps`` samples here; ``out`` of :func:`batched_runs`."""
        prog.start(f'{loop}: {label} ({len(self.seeds)} runs)')
        return engine_call(*self.call(loop, n_steps, opts, record), progress=prog)


def engine_call(loop: str, rbf: list, seeds: list[int], f: list[float], amp: list[float],
                step_at: list[int], n_steps: int, opts: dict, record: tuple[str, ...],
                units, groups, progress=None) -> dict:
    """One call of the batched engine, a pure function of its arguments (a task of a study).

    Run i has the add-on ``rbf[i]``, seed ``seeds[i]`` and a sine demand
    ``amp[i] sin(2 pi f[i] t)`` (f = 0, amp = 0: d = 0), or a step of ``amp[i]`` at sample
    ``step_at[i]`` (>= 0); ``units``, ``groups`` and ``opts`` go to :func:`batched_runs`.

    Returns
    -------
    dict of str -> ndarray
        ``out`` of :func:`batched_runs` (shape (n_runs, n_steps) each).
    """
    ts = LOOPS[loop].ts_s
    step = np.array(step_at) >= 0
    dem = np.array(amp)[:, None] * sine_demand(np.array(f), 1.0, n_steps, ts)
    if step.any():
        k = np.arange(n_steps)
        dem[step] = np.where(k[None, :] >= np.array(step_at)[step][:, None],
                             np.array(amp)[step][:, None], 0.0)
    return batched_runs(loop, rbf, seeds, dem, record=record, progress=progress,
                        sensor_um_per_unit=units, weight_groups=groups, **opts)


def run_batches(calls: list[tuple[RunBatch, str, int, dict, str, tuple[str, ...]]],
                prog: Progress, runner=None) -> list[dict]:
    """Several independent batches [(batch, loop, n_steps, opts, label, record)]: one after the
    other here (``runner`` None), or as one task each of ``runner``
    (:mod:`hdd_studies.cluster`), all at once. One batch is one engine call either way, so the
    results are the same bits (a batch split into chunks would not be: the shared G_r of the
    Section 6 plant is one BLAS product of all its rows)."""
    if runner is None:
        return [b.run(loop, n, opts, prog, label, record)
                for b, loop, n, opts, label, record in calls]
    loops = sorted({c[1] for c in calls})
    prog.start(f'{"+".join(loops)}: ' + ' | '.join(c[4] for c in calls)[:60]
               + f' ({sum(len(c[0].seeds) for c in calls)} runs, {len(calls)} tasks)')
    return runner.map(engine_call, [b.call(loop, n, opts, record)
                                    for b, loop, n, opts, _, record in calls],
                      label='-'.join(loops), progress=prog)
