"""The runs of the baseline comparison: entries of one length advanced in one engine call, the
sweep plan of the project's Section 6 study, and the Section 6 sweep itself.

No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_studies.baselines.config import Entry
from hdd_studies.baselines.linearised import LinearisedLoop
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.measure import (
    error_rejection_db,
    first_harmonic,
    log_grid,
    snap_frequency,
)
from hdd_studies.spinstand.plan import SHORT_WINDOW_S, resonance_band
from hdd_studies.spinstand.progress import Progress

__all__ = ['EntryRuns', 'engine_task', 'er_plan', 'phasor_mag', 'sweep_section6']


class EntryRuns:
    """Runs of one length: (tag, entry, seed, demand) gathered, advanced in one engine call."""

    def __init__(self) -> None:
        self.tags: list = []
        self.entries: list[Entry] = []
        self.seeds: list[int] = []
        self.f: list[float] = []
        self.amp: list[float] = []
        self.step_at: list[int] = []

    def add(self, tag, entry: Entry, seed: int, *, f: float = 0.0, amp: float = 0.0,
            step_at: int = -1) -> None:
        self.tags.append(tag)
        self.entries.append(entry)
        self.seeds.append(int(seed))
        self.f.append(float(f))
        self.amp.append(float(amp))
        self.step_at.append(int(step_at))

    def demand(self, n_steps: int, ts: float) -> np.ndarray:
        k = np.arange(n_steps)
        amp = np.array(self.amp)[:, None]
        dem = amp * np.sin(2.0 * math.pi * np.array(self.f)[:, None] * (k * ts))
        step = np.array(self.step_at)
        if np.any(step >= 0):
            rows = step >= 0
            dem[rows] = np.where(k[None, :] >= step[rows][:, None], amp[rows], 0.0)
        return dem

    def run(self, loop: str, n_steps: int, opts: dict, prog: Progress, label: str,
            runner=None) -> dict:
        """``{'y', 'd'}`` of every run (shape (n_runs, n_steps)): one engine call, here
        (``runner`` None) or as one task of ``runner`` (:mod:`hdd_studies.cluster`), the same
        bits either way."""
        ts = LOOPS[loop].ts_s
        dem = self.demand(n_steps, ts)
        units = [e.unit for e in self.entries]
        kw = {**opts, 'sensor_um_per_unit': units} if loop == 'section6' else dict(opts)
        # add-ons of every kind through the registry (hdd_common.registry.batch_compensators)
        args = (loop, [e.config for e in self.entries], list(self.seeds), dem, kw)
        prog.start(f'{loop}: {label} ({len(self.seeds)} runs)')
        if runner is None:
            y = engine_task(*args, progress=prog)
        else:
            y = runner.map(engine_task, [args], label=loop, progress=prog)[0]
        return {'y': y, 'd': dem}


def engine_task(loop: str, configs: list, seeds: list[int], demand: np.ndarray, opts: dict,
                progress=None) -> np.ndarray:
    """y (shape (n_runs, n_steps)) of one batched engine call: a pure function of its
    arguments, so a task of a study's runner."""
    return batched_runs(loop, configs, seeds, demand, record=('y',), progress=progress,
                        **opts)['y']


def phasor_mag(e: np.ndarray, f: float, ts: float, n_window: int) -> float:
    k0 = e.size - n_window
    return abs(complex(first_harmonic(e[k0:], f, ts, k0)))


def er_plan(cfg: StudyConfig, ts: float, loop: str) -> dict:
    """Sweep frequencies (the project's study's grid and window lengths), Hz and samples."""
    nyq = 0.5 / ts
    f_hi = min(cfg.f_max_hz, 0.8 * nyq)
    grid = log_grid(cfg.f_min_hz, f_hi, cfg.n_freqs)
    n_window = math.ceil(cfg.min_periods / (cfg.f_min_hz * ts))
    return {'grid': grid, 'n_settle': round(cfg.settle_s / ts), 'n_window': n_window,
            'n_short': round(SHORT_WINDOW_S / ts),
            'long': [f for f in grid if cfg.min_periods / f > SHORT_WINDOW_S],
            'short': [f for f in grid if cfg.min_periods / f <= SHORT_WINDOW_S]}


def sweep_section6(ents: list[Entry], er: dict, lin: LinearisedLoop, stand: StudyConfig,
                   plan: dict, opts: dict, prog: Progress, runner=None) -> None:
    """Short sine runs of the Section 6 sweep into ``er`` (entry -> {f: |E|}): the grid above
    the long window, the dense bands at the linear loop's two largest resonant maxima, then
    the refinement around each entry's own maximum (the project's study's plan)."""
    ts = lin.ts_s
    n_settle, n_short, amp = plan['n_settle'], plan['n_short'], stand.amplitude_um
    spec = lin.spec
    f_lin = np.geomspace(stand.f_min_hz, plan['grid'][-1], 4000)
    s_lin = np.abs(1.0 / (1.0 + spec.loop_response(f_lin)))
    loc = [i for i in range(1, len(f_lin) - 1)
           if s_lin[i] >= s_lin[i - 1] and s_lin[i] >= s_lin[i + 1] and s_lin[i] > 1.0]
    band = []
    for i in (sorted(loc, key=lambda i: -s_lin[i])[:2] if stand.refine > 0 else ()):
        band.extend(resonance_band(spec, f_lin[i], stand.refine))

    def run(points, label):
        runs = EntryRuns()
        for i, f, j in points:
            fs, nw, _ = snap_frequency(f, ts, n_short)
            runs.add((i, fs, nw), ents[i], stand.seed + j, f=fs, amp=amp)
        out = runs.run(lin.loop, n_settle + n_short, opts, prog, label, runner)
        e = out['y'] - out['d']
        for row, (i, fs, nw) in enumerate(runs.tags):
            er[i][fs] = phasor_mag(e[row], fs, ts, nw)

    freqs = list(plan['short']) + band
    run([(i, f, 1000 + j) for i in range(len(ents)) for j, f in enumerate(freqs)],
        'baselines: sweep + bands at the maxima')
    if stand.refine > 0:
        pts = []
        for i in range(len(ents)):
            f = np.array(sorted(er[i]))
            db = error_rejection_db(np.array([er[i][x] for x in f]), amp)
            k = int(np.argmax(db))
            lo, hi = f[max(k - 1, 0)], f[min(k + 1, len(f) - 1)]
            pts.extend((i, x, 3000 + j) for j, x in
                       enumerate(np.geomspace(lo, hi, stand.refine + 2)[1:-1]))
        run(pts, 'baselines: refinement at each maximum')
