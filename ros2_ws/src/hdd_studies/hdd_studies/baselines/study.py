"""The RBF add-on beside baselines of the same low-frequency gain, on either loop.

For a loop (``'section5'`` or ``'section6'``) the study puts side by side:

* the linear loop and the RBF configurations of the loop (Section 6: the four Table 2 sets
  under every reading of :data:`hdd_nn.rbf.READINGS`; Section 5: 'paper-sim' and the ``s5-*``
  sets);
* for each, the leaky integrator of the same small-signal gain g = sum_i Gamma_ii s_i(x0)^2
  and sigma (:meth:`hdd_nn.baselines.LeakyIntegratorConfig.matched`);
* disturbance observers (:class:`hdd_nn.baselines.DobCompensator`), observing y and e;
* the add-on gains that reach the paper's printed 15 and 20 dB at 10 Hz (solved on the
  linearised loop, confirmed by describing-function runs), for the integrator, the scaled
  RBF and the DOB.

Measurements are those of the project's Section 6 study (:mod:`hdd_studies.spinstand.study`,
whose disturbance options and sweep plan are reused): 200 nm sine runs on the batched
engine, the first harmonic of e over whole periods after the transient, the -3 dB bandwidth
and the peak of the swept error rejection (Section 6). Section 5 adds the steps of 0.1, 0.5
and 1 um with the full f_V (no disk disturbances, as Section 5.2). Beside each measured figure
stands the linearised prediction |S| = |1 / (1 + P (C + N))| (the plant with its
small-signal bias spring and viscous friction, :func:`hdd_plant.spinstand.pivot_linearisation`),
the linearised stability limit of the add-on's gain and, for the RBF and the integrator (an
RBF of one node with s = 1), Theorem 1's verdict (:mod:`hdd_studies.design.certificate`).

Units: um, s, V; gains in V/um per sample, reported as ``gain_ts`` = g / Ts (Table 1's
multipliers: node 5 alone is 200), in the um loop's units (an 'ldv' reading's g per um times
its 2 um per unit, the same torque per um of error).

This module is the runner (:func:`run_baseline_study`); its pieces are modules of their own,
whose public names are re-exported here: :mod:`~hdd_studies.baselines.config`
(:class:`BaselineStudyConfig`, :class:`Entry`), :mod:`~hdd_studies.baselines.linearised`
(:class:`LinearisedLoop`), :mod:`~hdd_studies.baselines.entries` (:func:`entries`,
:func:`row_key`), :mod:`~hdd_studies.baselines.runs` (the runs and the Section 6 sweep) and
:mod:`~hdd_studies.baselines.rows` (the JSON rows, the needed gains).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from hdd_common.metrics import step_metrics
from hdd_nn.baselines import LeakyIntegratorConfig
from hdd_nn.rbf import DEFAULT_READING
from hdd_studies.baselines.config import PAPER_TARGETS_DB, TARGET_HZ, BaselineStudyConfig, Entry
from hdd_studies.baselines.entries import curve_key, entries, row_key
from hdd_studies.baselines.linearised import LINEAR_KINDS, LinearisedLoop
from hdd_studies.baselines.rows import gain_needed_rows, result_rows, theorem1_test
from hdd_studies.baselines.runs import EntryRuns, er_plan, phasor_mag, sweep_section6
from hdd_studies.spinstand.measure import dsa_spectrum, line_at, snap_frequency
from hdd_studies.spinstand.progress import Progress
from hdd_studies.spinstand.readings import loop_options

__all__ = ['LINEAR_KINDS', 'PAPER_TARGETS_DB', 'TARGET_HZ', 'BaselineStudyConfig', 'Entry',
           'LinearisedLoop', 'entries', 'row_key', 'run_baseline_study']


def run_baseline_study(cfg: BaselineStudyConfig, progress: Progress | None = None,
                       runner=None) -> dict:
    """Measure every compensator of the loop; the rows, the needed gains and the curves.

    Each batch of runs is one engine call, here (``runner`` None) or a task of ``runner``
    (:mod:`hdd_studies.cluster`); the results are the same bits either way.

    Returns
    -------
    dict
        ``rows`` (list of dict, one per compensator; keys in docs/baselines.md),
        ``gain_needed`` (list of dict, one per paper figure), ``curves`` (for the figures)
        and ``meta`` (settings, runtime).
    """
    t0 = time.perf_counter()
    prog = progress if progress is not None else Progress(False)
    loop = cfg.loop
    stand = dataclasses.replace(cfg.stand, loops=(loop,))
    lin = LinearisedLoop(loop, stand.pivot_scaling)
    ents, needed = entries(cfg, lin)
    ts = lin.ts_s
    opts, _ = loop_options(loop, stand, DEFAULT_READING)
    opts.pop('sensor_um_per_unit', None)
    plan = er_plan(stand, ts, loop)
    n_settle, n_window = plan['n_settle'], plan['n_window']
    amp = stand.amplitude_um
    lf = [TARGET_HZ, 30.0]
    long_f = lf if loop == 'section5' else sorted(set(plan['long']) | set(lf))
    # --- long runs: low sweep frequencies, 10 and 30 Hz, the gain scans ----------------------
    lr = EntryRuns()
    for i, e in enumerate(ents):
        for j, f in enumerate(long_f):
            fs, nw, _ = snap_frequency(f, ts, n_window)
            lr.add(('er', i, fs, nw, f), e, stand.seed + j, f=fs, amp=amp)
    for i, e in enumerate(ents):  # d = 0: the position error's spectrum
        for j in range(cfg.spectrum_seeds):
            lr.add(('pes', i, 0.0, 0, j), e, stand.seed + 100_000 + j)
    scans = []
    for item in needed:
        g = item['gain_v_per_um']
        if not math.isfinite(g):
            continue
        for s in cfg.gain_scan:
            li = LeakyIntegratorConfig(gain_v_per_um=s * g, sigma=item['sigma'], ts_s=ts)
            fs, nw, _ = snap_frequency(TARGET_HZ, ts, n_window)
            lr.add(('scan', len(scans), fs, nw, s * g), Entry('scan', li.kind, li),
                   stand.seed, f=fs, amp=amp)
        scans.append(item)
    n_long = n_settle + n_window
    out = lr.run(loop, n_long, opts, prog, 'baselines: low frequencies + gain scans',
                 runner)
    er: dict[int, dict[float, float]] = {i: {} for i in range(len(ents))}
    scan_pts: dict[int, list] = {}
    pes: dict[int, list] = {i: [] for i in range(len(ents))}
    e_all = out['y'] - out['d']
    for row, (kind, i, fs, nw, x) in enumerate(lr.tags):
        if kind == 'pes':
            pes[i].append(e_all[row, n_settle:])
            continue
        mag = phasor_mag(e_all[row], fs, ts, nw)
        if kind == 'er':
            er[i][fs] = mag
        else:
            scan_pts.setdefault(i, []).append((x, mag))
    del out, e_all
    span, lines = stand.dsa[0]
    fft30 = {}
    for i, x in pes.items():  # the analyser's line nearest 30 Hz (the study's 'fft_30hz_db')
        f_d, a_d = dsa_spectrum(np.array(x), ts, span, lines)
        fft30[i] = 20.0 * math.log10(line_at(f_d, a_d, 30.0)[1])
    curves: dict = {'f_er': {}, 'er_db': {}, 'steps': {}}
    if loop == 'section6':
        sweep_section6(ents, er, lin, stand, plan, opts, prog, runner)
    # --- Section 5 steps ---------------------------------------------------------------------
    step_rows: dict[int, list] = {}
    if loop == 'section5':
        sr = EntryRuns()
        k_step = round(cfg.step_time_s / ts)
        for i, e in enumerate(ents):
            for a in cfg.steps_um:
                sr.add(('step', i, a), e, stand.seed, amp=a, step_at=k_step)
        n_st = round(cfg.step_duration_s / ts)
        out = sr.run(loop, n_st, {'pivot_scaling': stand.pivot_scaling, 'rro': False,
                                  'windage': False, 'noise': False}, prog,
                     'baselines: steps (full f_V)', runner)
        t = np.arange(n_st) * ts
        for row, (_, i, a) in enumerate(sr.tags):
            sm = step_metrics(t, out['y'][row], a, k_step * ts)
            step_rows.setdefault(i, []).append(
                {'amplitude_um': a, 'settling_ms': 1e3 * sm['settling_time_s'],
                 'overshoot': sm['overshoot'],
                 'steady_state_error_um': sm['steady_state_error_um']})
            curves['steps'][(*curve_key(ents[i]), a)] = (t - k_step * ts, out['y'][row])
        del out
    rows = result_rows(cfg, ents, er, step_rows, lin, curves, amp, fft30)
    gain_needed = gain_needed_rows(cfg, needed, scans, scan_pts, rows, er, ents, lin, amp)
    meta = {'loop': loop, 'ts_s': ts, 'runtime_s': time.perf_counter() - t0,
            'pivot_scaling': stand.pivot_scaling, 'amplitude_um': amp,
            'readings': list(cfg.readings) if loop == 'section6' else [],
            'n_freqs': stand.n_freqs, 'refine': stand.refine, 'seed': stand.seed,
            'theorem1_test': theorem1_test(cfg), 'options': opts,
            'controller_dc_v_per_um': lin.controller_dc_v_per_um,
            'spring_hz': math.sqrt(lin.stiffness_per_s2) / (2.0 * math.pi),
            'dob_fields': {'gain_um_s2_per_v': lin.gain, 'delay_samples': lin.delay_samples,
                           'controller_kind': lin.controller_kind}}
    return {'rows': rows, 'gain_needed': gain_needed, 'curves': curves, 'meta': meta}
