"""The runs of the Monte Carlo robustness study: its configuration, and the task that runs one
chunk of drives with every compensator in one call of the batched engine.

Section 5 loop: Peng's VCM (each drive's gain, modes, friction and bias) with the PID (13),
a step of ``step_amplitude_um`` at ``step_time_s``, ``n_steps`` samples, windage and
measurement noise of the drive's own realisation (no run-out: the Section 5 study has none,
and its 38 nm at 55 Hz would exceed the 2 % band of a 1 um step); the step metrics
(:func:`hdd_common.metrics.step_metrics`) of the head position.

Section 6 loop: the spin stand as the Section 6 study runs it by default (LDV, track bias,
drift, its pivot scaling and reading) with the drive's factors, the 10th-order controller; the
error rejection (the first harmonic of e = y - d over whole periods, as the study measures it)
at 10 Hz and 30 Hz and its maximum over :data:`PEAK_POINTS` frequencies about the drive's
own linear loop's resonant peak (:func:`peak_frequencies`: the modes move the peak, a narrow
one, from drive to drive).

Every drive meets every compensator (rows drive-major), so differences between compensators
are paired. A run whose input or output stops being finite, or whose input exceeds
:data:`DIVERGED_V`, is *unstable*: its input is held at 0 from then on (the other runs of the
batch are untouched) and its metrics are not counted. So are the runs of a drive whose
linear loop is unstable (:func:`linear_spectral_radius`). No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hdd_common import registry
from hdd_studies.montecarlo.drives import draw_drives
from hdd_studies.montecarlo.tolerance import Tolerance

__all__ = ['DEFAULT_COMPENSATORS', 'DIVERGED_V', 'LOOP_TS_S', 'METRICS', 'PEAK_POINTS',
           'MonteCarloConfig', 'check_compensators', 'linear_spectral_radius',
           'peak_frequencies', 'run_chunk']

LOOP_TS_S = {'section5': 1e-4, 'section6': 1.0 / 33000.0}

DEFAULT_COMPENSATORS = {
    'section5': ('linear', 'paper-sim', 's5-node5', 's5-nodes145', 's5-all9', 'li-paper-sim',
                 'dob-section5'),
    'section6': ('linear', 'table2-node5', 'table2-nodes235', 'table2-nodes145',
                 'table2-all9', 'li-table2-nodes235', 'dob-section6'),
}
"""The compensators of a loop by default: its RBF configurations and the registered baselines
matched to the paper's set ('linear' is the loop without add-on)."""

METRICS = {
    'section5': ('settling_time_s', 'overshoot', 'steady_state_error_um'),
    'section6': ('er_10hz_db', 'er_30hz_db', 'er_peak_db'),
}
"""The figures each loop's runs give, per run."""

DIVERGED_V = 1e3
"""|u| beyond this (V) marks a run unstable (the loops' inputs stay below about 10 V)."""

PEAK_POINTS = 7
"""Sine frequencies about each drive's own linear-loop resonant peak (log-spaced, +-1 %)."""


@dataclass(frozen=True)
class MonteCarloConfig:
    """What the study runs (defaults: the documented study, docs/robustness.md).

    Parameters
    ----------
    loop : str
        'section5' or 'section6'.
    compensators : tuple of str
        Registered add-on names ('linear': none), run on every drive.
    runs : int
        Drives in the population.
    tolerance : Tolerance
        Spreads of the drive parameters.
    seed : int
        Seed of the population (drive i's stream depends on it and i only).
    chunk_drives : int
        Drives per task (x compensators x frequencies rows in one engine call).
    step_amplitude_um, step_time_s : float
        Section 5: step height, um, and time, s.
    n_steps : int
        Section 5: samples per run.
    amplitude_um : float
        Section 6: sine amplitude, um.
    settle_s : float
        Section 6: transient dropped before the measurement window, s.
    """

    loop: str = 'section5'
    compensators: tuple[str, ...] = ()
    runs: int = 200
    tolerance: Tolerance = field(default_factory=Tolerance)
    seed: int = 0
    chunk_drives: int = 8
    step_amplitude_um: float = 1.0
    step_time_s: float = 1e-3
    n_steps: int = 600
    amplitude_um: float = 0.2
    settle_s: float = 0.06

    def __post_init__(self) -> None:
        if self.loop not in LOOP_TS_S:
            raise ValueError(f"loop must be 'section5' or 'section6', got {self.loop!r}")
        comps = tuple(self.compensators) or DEFAULT_COMPENSATORS[self.loop]
        object.__setattr__(self, 'compensators', comps)
        if len(set(comps)) != len(comps):
            raise ValueError(f'compensators must be distinct, got {",".join(comps)}')
        for name in ('runs', 'chunk_drives', 'n_steps', 'seed'):
            v = getattr(self, name)
            low = 0 if name == 'seed' else (10 if name == 'n_steps' else 1)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f'{name} must be an integer >= {low}, got {v!r}')
        for name in ('step_amplitude_um', 'step_time_s', 'amplitude_um', 'settle_s'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0.0):
                raise ValueError(f'{name} must be positive and finite, got {v!r}')
        if not isinstance(self.tolerance, Tolerance):
            raise ValueError(f'tolerance must be a Tolerance, got {self.tolerance!r}')
        if round(self.step_time_s / LOOP_TS_S['section5']) >= self.n_steps - 1:
            raise ValueError(f'step_time_s {self.step_time_s!r} leaves no samples of the '
                             f'{self.n_steps}-sample run after the step')

    @property
    def metrics(self) -> tuple[str, ...]:
        return METRICS[self.loop]

    def chunks(self) -> list[tuple[int, ...]]:
        """Drive indices of every task, in order."""
        n, c = self.runs, self.chunk_drives
        return [tuple(range(i, min(i + c, n))) for i in range(0, n, c)]


def check_compensators(loop: str, names) -> list[str]:
    """One line per name the study cannot run on ``loop`` (unknown, another sample period,
    no batched twin); empty if every one can."""
    bad = []
    ts = LOOP_TS_S[loop]
    for name in names:
        try:
            cfg = registry.resolve_config(name)
        except (registry.RegistryError, ValueError) as exc:
            bad.append(str(exc))
            continue
        if cfg is None:
            continue
        part = registry.compensator_for(cfg)
        if part.batch is None:
            bad.append(f'{name}: {part.who} has no batched twin; the Monte Carlo study runs '
                       'the batched engine only')
        elif getattr(cfg, 'ts_s', None) is not None and not math.isclose(cfg.ts_s, ts,
                                                                         rel_tol=1e-9):
            bad.append(f'{name}: its ts_s {cfg.ts_s:g} s is not the {loop} loop\'s {ts:g} s')
    return bad


class _Guard:
    """A batched plant whose diverging runs are held at u = 0 (marked in :attr:`diverged`), so
    that one unstable drive does not stop its batch; the other runs see the very same
    arithmetic."""

    def __init__(self, plant) -> None:
        self._plant = plant
        self.diverged = np.zeros(plant.n_runs, dtype=bool)

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def step(self, u: np.ndarray) -> None:
        bad = ~np.isfinite(u) | (np.abs(u) > DIVERGED_V) | ~np.isfinite(self._plant.y_um)
        if bad.any():
            self.diverged |= bad
        if self.diverged.any():
            u = np.where(self.diverged, 0.0, u)
        self._plant.step(u)


def _configs(names, resolve) -> list:
    return [None if n == 'linear' else resolve(n) for n in names]


def run_chunk(cfg: MonteCarloConfig, indices: tuple[int, ...]) -> dict:
    """Drives ``indices`` of the population, each with every compensator of ``cfg``: a task,
    a pure function of its arguments.

    Returns
    -------
    dict
        ``values``: {compensator: {metric: ndarray, shape (len(indices),)}} (NaN where
        unstable), ``unstable``: {compensator: bool ndarray}, ``indices``.
    """
    if cfg.loop == 'section5':
        vals, unstable = _section5(cfg, indices)
    else:
        vals, unstable = _section6(cfg, indices)
    n_c = len(cfg.compensators)
    out_v, out_u = {}, {}
    for j, name in enumerate(cfg.compensators):
        out_v[name] = {m: vals[m][j::n_c].copy() for m in cfg.metrics}
        out_u[name] = unstable[j::n_c].copy()
    return {'indices': list(indices), 'values': out_v, 'unstable': out_u}


def _section5(cfg: MonteCarloConfig, indices) -> tuple[dict, np.ndarray]:
    from hdd_common.metrics import step_metrics
    from hdd_controller.batch import BatchPid
    from hdd_controller.linear import PidController, PidParams
    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import GAIN_UM_S2_PER_V, PlantParams
    from hdd_plant.spinstand import SpinDisk
    from hdd_studies.spinstand.engine import run_batch
    from hdd_studies.spinstand.loops import LOOPS

    spec = LOOPS['section5']
    ts = spec.ts_s
    drives = draw_drives('section5', cfg.tolerance, cfg.seed, indices)
    names = cfg.compensators
    rows = [(d, c) for d in drives for c in names]
    n, n_steps = len(rows), cfg.n_steps
    plant = _Guard(BatchVcmPlant([d.plant_params('section5', PlantParams(ts_s=ts))
                                  for d, _ in rows]))
    ctrl = BatchPid(PidController(PidParams(ts_s=ts)), n)
    nn = registry.batch_compensators(_configs([c for _, c in rows], registry.resolve_config))
    k0 = round(cfg.step_time_s / ts)
    dem = np.zeros((n, n_steps))
    dem[:, k0:] = cfg.step_amplitude_um
    y_add = np.empty((n, n_steps))
    u_add = np.empty((n, n_steps))
    seqs = {}
    for i, (d, _) in enumerate(rows):
        if d.index not in seqs:  # windage and noise of the drive's realisation, no run-out
            disk = SpinDisk(spec.disk_params(d.disturbance_seed, rro=False))
            r, w, nz = disk.sequences(n_steps)
            seqs[d.index] = (r + nz, w / GAIN_UM_S2_PER_V)
        y_add[i], u_add[i] = seqs[d.index]
    with np.errstate(all='ignore'):
        out = run_batch(plant, ctrl, nn, dem, record=('head',), y_add_um=y_add,
                        u_add_v=u_add)
    t = np.arange(n_steps) * ts
    vals = {m: np.full(n, math.nan) for m in METRICS['section5']}
    unstable = plant.diverged | ~np.all(np.isfinite(out['head']), axis=1) | _linearly_unstable(
        [d.plant_params('section5', PlantParams(ts_s=ts)) for d in drives],
        PidController(PidParams(ts_s=ts)), ts, len(names))
    for i in range(n):
        if unstable[i]:
            continue
        m = step_metrics(t, out['head'][i], cfg.step_amplitude_um, k0 * ts)
        for key in vals:
            vals[key][i] = m[key]
    return vals, unstable


def peak_frequencies(params, controller, ts_s: float) -> np.ndarray:
    """:data:`PEAK_POINTS` frequencies within +-1 % of the largest |S| = |1 / (1 + P C)| of a
    drive's linear loop (its own gain, delay and modes: ``params``, a SpinStandParams), Hz."""
    from hdd_plant.spinstand import zoh_frequency_response, zoh_model

    model = zoh_model(params.gain_um_s2_per_v, params.sections(), params.delay_s, ts_s)

    def s_mag(f):
        return np.abs(1.0 / (1.0 + zoh_frequency_response(model, f, ts_s)
                             * controller.frequency_response(f)))

    f = np.geomspace(10.0, 0.999 * 0.5 / ts_s, 4000)
    i = int(np.argmax(s_mag(f)))
    fz = np.linspace(f[max(i - 1, 0)], f[min(i + 1, f.size - 1)], 401)
    f0 = float(fz[int(np.argmax(s_mag(fz)))])
    return np.geomspace(f0 / 1.01, f0 * 1.01, PEAK_POINTS)


def linear_spectral_radius(params, controller, ts_s: float) -> float:
    """Largest |pole| of a drive's sampled linear loop (its own gain, delay and modes:
    ``params``, a PlantParams or SpinStandParams; friction and bias off, d = 0): 1 or more,
    the loop is unstable."""
    from hdd_plant.spinstand import zoh_model
    from hdd_studies.spinstand.measure import closed_loop_poles

    model = zoh_model(params.gain_um_s2_per_v, params.sections(),
                      getattr(params, 'delay_s', 0.0), ts_s)
    return float(np.max(np.abs(closed_loop_poles(model, controller))))


def _linearly_unstable(params: list, controller, ts_s: float, n_names: int) -> np.ndarray:
    """Rows (drive-major, ``n_names`` per drive) of the drives whose linear loop is unstable:
    unstable with every compensator. Such a drive may diverge too slowly to show within the
    record, and at a resonance, where the add-ons leave the loop as it is."""
    return np.repeat([linear_spectral_radius(p, controller, ts_s) >= 1.0 for p in params],
                     n_names)


def _section6(cfg: MonteCarloConfig, indices) -> tuple[dict, np.ndarray]:
    from hdd_controller.batch import BatchSos
    from hdd_plant.batch import BatchSpinStand
    from hdd_studies.spinstand.batching import sine_demand
    from hdd_studies.spinstand.config import StudyConfig
    from hdd_studies.spinstand.engine import run_batch
    from hdd_studies.spinstand.loops import LOOPS
    from hdd_studies.spinstand.measure import error_rejection_db, first_harmonic, snap_frequency
    from hdd_studies.spinstand.plan import SHORT_WINDOW_S
    from hdd_studies.spinstand.readings import loop_options

    spec = LOOPS['section6']
    ts = spec.ts_s
    study = StudyConfig()
    opts, resolve = loop_options('section6', study, None)
    unit = float(opts['sensor_um_per_unit'])
    drives = draw_drives('section6', cfg.tolerance, cfg.seed, indices)
    names = cfg.compensators
    n_settle = round(cfg.settle_s / ts)
    amp = cfg.amplitude_um
    n_long = math.ceil(study.min_periods / (10.0 * ts))
    n_short = round(SHORT_WINDOW_S / ts)

    def base(d):
        return d.plant_params('section6', spec.disk_params(
            d.disturbance_seed, pivot_scaling=study.pivot_scaling, sensor_um_per_unit=unit,
            measurement=study.measurement, track_bias=study.track_bias, drift=study.drift))

    ctrl0 = spec.controller(unit)

    def batch(freqs_of, n_window):
        rows = [(d, c, *snap_frequency(f, ts, n_window)[:2]) for d in drives for c in names
                for f in freqs_of(d)]
        n_steps = n_settle + n_window
        params = {d.index: base(d) for d in drives}
        plant = _Guard(BatchSpinStand([params[d.index] for d, *_ in rows], n_steps,
                                      rowwise=True))
        ctrl = BatchSos(ctrl0, len(rows))
        nn = registry.batch_compensators(_configs([c for _, c, _, _ in rows], resolve))
        dem = amp * sine_demand(np.array([r[2] for r in rows]), 1.0, n_steps, ts)
        with np.errstate(all='ignore'):
            out = run_batch(plant, ctrl, nn, dem, record=('y', 'd'))
        e = out['y'] - out['d']
        er = np.full(len(rows), math.nan)
        bad = plant.diverged | ~np.all(np.isfinite(e), axis=1)
        for i, (_, _, fs, nw) in enumerate(rows):
            if not bad[i]:
                k0 = n_steps - nw
                er[i] = float(error_rejection_db(
                    abs(complex(first_harmonic(e[i, k0:], fs, ts, k0))), amp))
        m = len(freqs_of(drives[0]))
        return er.reshape(-1, m), bad.reshape(-1, m).any(axis=1)

    peaks = {d.index: peak_frequencies(base(d), ctrl0, ts) for d in drives}
    lin_bad = _linearly_unstable([base(d) for d in drives], ctrl0, ts, len(names))
    low, bad_low = batch(lambda d: (10.0, 30.0), n_long)
    pk, bad_pk = batch(lambda d: peaks[d.index], n_short)
    bad = bad_low | bad_pk | lin_bad
    vals = {'er_10hz_db': low[:, 0], 'er_30hz_db': low[:, 1],
            'er_peak_db': np.max(pk, axis=1)}
    for v in vals.values():
        v[bad] = math.nan
    return vals, bad
