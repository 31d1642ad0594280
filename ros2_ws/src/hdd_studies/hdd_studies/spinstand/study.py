"""The Section 6 study in simulation: sweep, spectra and step averages for every configuration.

For each loop (:data:`hdd_studies.spinstand.loops.LOOPS`) three batches run on the batched engine:

1. sweep + spectra: every configuration x every sweep frequency (x seeds) with a sine demand of
   ``amplitude_um``, and every configuration x ``spectrum_seeds`` with d = 0, all of one length
   (settling time + the window of ``min_periods`` at the lowest frequency);
2. peak refinement: ``refine`` extra frequencies around each configuration's sweep maximum;
3. steps: every configuration x ``step_runs`` seeds, ``step_pre_s`` of track following at
   d = 0 (the add-on adapts, disturbances reach steady state), then a step of
   ``step_amplitude_um``.

Seeds depend on the frequency/realisation index only, not on the configuration, so every
configuration meets the same disturbance realisations (paired comparison).

This module is the study runner (:func:`run_study`, :func:`run_readings`, :func:`run_loop`); the
pieces it runs are modules of their own, and their public names are re-exported here:
:mod:`~hdd_studies.spinstand.config` (:class:`StudyConfig`, :data:`PAPER`),
:mod:`~hdd_studies.spinstand.progress` (:class:`Progress`), :mod:`~hdd_studies.spinstand.plan`
(batch lengths, the dense bands), :mod:`~hdd_studies.spinstand.batching` (runs of one length in
one engine call), :mod:`~hdd_studies.spinstand.readings` (a loop under one reading),
:mod:`~hdd_studies.spinstand.merit` (the figures of merit) and
:mod:`~hdd_studies.spinstand.sensitivity` (:func:`run_sensitivity`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import time
from dataclasses import asdict

import numpy as np

from hdd_studies.spinstand.batching import RunBatch, run_batches
from hdd_studies.spinstand.config import PAPER, StudyConfig
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import closed_loop_poles, error_rejection_db, log_grid, margins
from hdd_studies.spinstand.merit import SPECTRUM_POINTS_HZ, figures_of_merit
from hdd_studies.spinstand.plan import (
    BAND_TOLERANCE_DB,
    SHORT_WINDOW_S,
    geometry,
    resonance_band,
)
from hdd_studies.spinstand.progress import Progress
from hdd_studies.spinstand.readings import Reading, distribute_runs, loop_options, reading_configs
from hdd_studies.spinstand.sensitivity import (
    SENSITIVITY_CONFIGS,
    SENSITIVITY_VARIANTS,
    run_sensitivity,
)

__all__ = ['BAND_TOLERANCE_DB', 'PAPER', 'SENSITIVITY_CONFIGS', 'SENSITIVITY_VARIANTS',
           'SHORT_WINDOW_S', 'SPECTRUM_POINTS_HZ', 'Progress', 'StudyConfig', 'loop_options',
           'reading_configs', 'run_loop', 'run_readings', 'run_sensitivity', 'run_study']


def run_loop(loop: str, cfg: StudyConfig, progress: Progress | None = None,
             reading: str | None = None, runner=None) -> dict:
    """All measurements of one loop (Section 6: under ``reading``, default the default one);
    its engine calls here, or as tasks of ``runner`` (:mod:`hdd_studies.cluster`).

    Returns
    -------
    dict
        ``summary`` (JSON-ready numbers: margins and, per configuration, the error rejection,
        spectrum and step figures) and ``curves`` (arrays for the figures).
    """
    return run_readings(loop, [(reading, cfg)], progress, runner)[0]


def run_readings(loop: str, items: list[tuple[str | None, StudyConfig]],
                 progress: Progress | None = None, runner=None) -> list[dict]:
    """:func:`run_loop` under several readings at once: their runs share the engine calls.

    The first two engine calls (the long and the short batch) are independent: with a
    ``runner`` they run as two tasks at once; the peak refinement follows them.

    Parameters
    ----------
    loop : str
        'section6' or 'section5' (one item, reading None).
    items : list of (reading, StudyConfig)
        The configurations may differ in run counts (``step_runs``, ``spectrum_seeds``,
        ``sweep_seeds``) only.

    Returns
    -------
    list of dict
        One :func:`run_loop` result per item, same order.
    """
    spec = LOOPS[loop]
    prog = progress if progress is not None else Progress(False)
    cfg0 = items[0][1]
    geo = geometry(loop, cfg0)
    counts = ('step_runs', 'spectrum_seeds', 'sweep_seeds')
    for _, c in items[1:]:
        if dataclasses.replace(c, **{k: getattr(cfg0, k) for k in counts}) != cfg0:
            raise ValueError('readings of one batch may differ in run counts only')
    ctxs = [Reading(loop, c, r) for r, c in items]
    opts = ctxs[0].opts
    names = spec.configs
    nyq, f_hi, n_settle = geo['nyq'], geo['f_hi'], geo['n_settle']
    n_window, n_short = geo['n_window'], geo['n_short']
    n_pre, n_post = geo['n_pre'], geo['n_post']
    n_c = n_pre + n_post

    # --- linear loop: margins, stability, analytic sensitivity -------------------------------
    mg = margins(spec.loop_response, max(1.0, 0.1 * cfg0.f_min_hz), 0.999 * nyq)
    poles = closed_loop_poles(spec.plant_model(), spec.controller())
    grid = log_grid(cfg0.f_min_hz, f_hi, cfg0.n_freqs)
    long_f = [f for f in grid if cfg0.min_periods / f > SHORT_WINDOW_S]
    short_f = [f for f in grid if cfg0.min_periods / f <= SHORT_WINDOW_S]
    # describing-function test: the lowest frequency and the linear loop's resonant peak
    f_an = np.geomspace(cfg0.f_min_hz, 0.999 * nyq, 3000)
    l_an = spec.loop_response(f_an)
    s_an0 = np.abs(1.0 / (1.0 + l_an))
    df_freqs = (cfg0.f_min_hz, float(f_an[int(np.argmax(s_an0))]))
    df_plan = [(c, f, 10 * i + j, a) for c in names for i, f in enumerate(df_freqs)
               for j, a in enumerate(cfg0.df_amplitudes_um)]
    # dense bands around the linear loop's resonant maxima (known before any run)
    f_lin = np.geomspace(cfg0.f_min_hz, f_hi, 4000)
    s_lin = np.abs(1.0 / (1.0 + spec.loop_response(f_lin)))
    loc = [i for i in range(1, len(f_lin) - 1)
           if s_lin[i] >= s_lin[i - 1] and s_lin[i] >= s_lin[i + 1] and s_lin[i] > 1.0]
    centres = sorted(loc, key=lambda i: -s_lin[i])[:2]
    band = []
    for i in centres if cfg0.refine > 0 else ():
        band.extend(resonance_band(spec, f_lin[i], cfg0.refine))

    # --- batch 1 (long): low sweep frequencies, the d = 0 spectra, the DF test -----------------
    long_b = RunBatch()
    for ctx in ctxs:
        ctx.add_sines(long_b, [(c, f, i) for c in names for i, f in enumerate(long_f)],
                      n_window)
        ctx.add_df(long_b, df_plan, n_window)
        ctx.add_spectra(long_b, n_settle)
    n_long = n_settle + n_window
    lbl = 'readings x ' if len(ctxs) > 1 else ''

    # --- batch 2 (short): high frequencies, the bands at the maxima, the averaged steps -------
    short_b = RunBatch()
    group = 0
    for ctx in ctxs:
        ctx.add_sines(short_b, [(c, f, 1000 + i) for c in names for i, f in enumerate(short_f)],
                      n_short)
        ctx.add_sines(short_b, [(c, f, 2000 + j) for c in names for j, f in enumerate(band)],
                      n_short, 'band')
        group = ctx.add_steps(short_b, n_pre, group)
    n_sh = max(n_settle + n_short, n_c)
    f_split = f'{cfg0.min_periods / SHORT_WINDOW_S:g} Hz'
    outs = run_batches(
        [(long_b, loop, n_long, opts, f'{lbl}sweep < {f_split} + spectra + DF', ('y', 'd')),
         (short_b, loop, n_sh, opts, f'{lbl}sweep > {f_split} + steps', ('y', 'd'))],
        prog, runner)
    distribute_runs(long_b, outs[0], n_long)
    distribute_runs(short_b, outs[1], n_sh, n_c)
    del outs

    def collect(ctx, band: bool) -> None:
        for c in names:
            pts = sorted(ctx.sweep[c]) + (sorted(ctx.band[c]) if band else [])
            pts = sorted(pts, key=lambda q: q[0])
            f_c = np.array([q[0] for q in pts])
            mag = np.array([math.sqrt(float(np.mean(np.square(q[1])))) for q in pts])
            ctx.curves['f_er'][c] = f_c
            ctx.curves['er_db'][c] = error_rejection_db(mag, ctx.cfg.amplitude_um)

    # --- batch 3 (short): refinement around each configuration's own maximum -----------------
    for ctx in ctxs:  # the maxima of the sweep itself (the bands are placed independently)
        collect(ctx, False)
    if cfg0.refine > 0:
        ref_b = RunBatch()
        for ctx in ctxs:
            plan = []
            for c in names:
                f_c, d_c = ctx.curves['f_er'][c], ctx.curves['er_db'][c]
                i = int(np.argmax(d_c))
                lo, hi = f_c[max(i - 1, 0)], f_c[min(i + 1, len(f_c) - 1)]
                own = np.geomspace(lo, hi, cfg0.refine + 2)[1:-1]
                plan.extend((c, f, 2000 + len(band) + j) for j, f in enumerate(own))
            ctx.add_sines(ref_b, plan, n_short)
        out, = run_batches([(ref_b, loop, n_settle + n_short, opts, 'sweep, peak refinement',
                             ('y', 'd'))], prog, runner)
        distribute_runs(ref_b, out, n_settle + n_short)
        del out
        for ctx in ctxs:
            collect(ctx, True)
    # the linear loop's analytic curves (the same under every reading)
    s_an = 20.0 * np.log10(np.abs(1.0 / (1.0 + l_an)))
    i_pk = int(np.argmax(s_an))  # the resonant peak is narrower than the grid: zoom in
    f_zoom = np.linspace(f_an[max(i_pk - 1, 0)], f_an[min(i_pk + 1, len(f_an) - 1)], 2001)
    s_zoom = 20.0 * np.log10(np.abs(1.0 / (1.0 + spec.loop_response(f_zoom))))
    analytic = (f_an, s_an, f_zoom, s_zoom, l_an)
    return [figures_of_merit(ctx, geo, mg, poles, df_freqs, analytic) for ctx in ctxs]


def _timed_loop(loop: str, cfg: StudyConfig, prog: Progress, runner) -> tuple[dict, float]:
    t1 = time.perf_counter()
    res = run_loop(loop, cfg, prog, None, runner)
    return res, time.perf_counter() - t1


def run_study(cfg: StudyConfig, progress: Progress | None = None, runner=None) -> dict:
    """Run every loop of ``cfg``; the Section 6 loop under every reading of ``cfg.readings``.

    The Section 6 readings share their engine calls (:func:`run_readings`). Without a
    ``runner`` every engine call runs here, one after the other. With one
    (:mod:`hdd_studies.cluster`) each engine call is a task; with both loops and
    ``cfg.processes`` 2 the Section 5 loop's tasks are submitted from a second thread while
    the Section 6 loop's run (the results are the same bits either way).

    Returns
    -------
    dict
        ``summary`` ({'config', 'loops': {loop: summary}, 'readings': {reading: section6
        summary}, 'runtime_s', ...}) and ``curves`` ({loop: curves}, {'readings': ...}).
        ``loops['section6']`` is the summary under the first (default) reading.
    """
    t0 = time.perf_counter()
    loops, curves, times, readings, rcurves = {}, {}, {}, {}, {}
    prog = progress if progress is not None else Progress(False)
    s5 = None
    side = None
    if (runner is not None and 'section5' in cfg.loops and 'section6' in cfg.loops
            and cfg.processes > 1):
        side = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix='section5')
        prog5 = Progress(prog.enabled, prog.stream)
        prog.tty = prog5.tty = False  # whole lines: the two loops share the terminal
        s5 = side.submit(_timed_loop, 'section5', cfg, prog5, runner)
    try:
        for loop in cfg.loops:
            if loop == 'section6':
                t1 = time.perf_counter()
                items = reading_configs(cfg)
                for (reading, _), res in zip(items, run_readings(loop, items, prog, runner),
                                             strict=True):
                    readings[reading], rcurves[reading] = res['summary'], res['curves']
                times['section6'] = time.perf_counter() - t1
                loops[loop], curves[loop] = readings[items[0][0]], rcurves[items[0][0]]
            elif s5 is None:
                res, times[loop] = _timed_loop(loop, cfg, prog, runner)
                loops[loop], curves[loop] = res['summary'], res['curves']
        if s5 is not None:
            res, times['section5'] = s5.result()
            loops['section5'], curves['section5'] = res['summary'], res['curves']
            loops = {k: loops[k] for k in cfg.loops}
    finally:
        if side is not None:
            side.shutdown(cancel_futures=True)
    if cfg.sensitivity and 'section6' in cfg.loops:
        t1 = time.perf_counter()
        sens = run_sensitivity(cfg, progress)
        times['sensitivity'] = time.perf_counter() - t1
    else:
        sens = None
    curves['readings'] = rcurves
    summary = {'config': asdict(cfg), 'loops': loops, 'readings': readings,
               'runtime_s': time.perf_counter() - t0, 'runtime_per_loop_s': times,
               'sensitivity': sens}
    return {'summary': summary, 'curves': curves}
