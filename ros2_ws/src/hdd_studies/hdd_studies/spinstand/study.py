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
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import multiprocessing
import sys
import time
from dataclasses import asdict, dataclass, fields

import numpy as np

from hdd_common import registry
from hdd_common.metrics import step_metrics
from hdd_nn.rbf import (
    DEFAULT_READING,
    INPUT_UNITS,
    READINGS,
    TABLE2_NODE_SETS,
    table1_config,
)
from hdd_plant.spinstand import MEASUREMENTS, PIVOT_SCALINGS, STUDY_PIVOT_SCALING
from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.measure import (
    DSA_LINES,
    amplitude_spectrum,
    bandwidth_3db,
    closed_loop_poles,
    dsa_spectrum,
    error_rejection_db,
    first_harmonic,
    line_at,
    log_grid,
    margins,
    peak,
    settle_time,
    sigma3,
    snap_frequency,
    step_average,
    value_at,
    welch_psd,
)

__all__ = ['PAPER', 'SENSITIVITY_VARIANTS', 'Progress', 'StudyConfig', 'run_loop',
           'run_sensitivity', 'run_study']

#: Window of the short sweep batches (frequencies with min_periods inside it), s.
SHORT_WINDOW_S = 0.02
#: Spectrum frequencies reported (Table 3: 830 and 1850 Hz; Table 4: 30 Hz).
SPECTRUM_POINTS_HZ = (30.0, 830.0, 1850.0)

PAPER = {
    'margins': {'crossover_hz': 1460.0, 'phase_margin_deg': 33.0, 'gain_margin_db': 4.7},
    'table3': {  # config -> (ER peak dB, bandwidth Hz, FFT 830 Hz dB, FFT 1850 Hz dB)
        'linear': (13.6, 713.6, -39.8, -29.6),
        'table2-node5': (12.8, 702.6, -37.3, -32.5),
        'table2-nodes235': (12.5, 703.2, -36.9, -29.1),
        'table2-nodes145': (14.1, 700.1, -37.3, -28.7),
        'table2-all9': (15.2, 674.0, -36.3, -30.5),
    },
    'table4': {'nodes235': (15.0, 20.0), 'maximal': (20.0, 20.0)},  # (ER 10 Hz, FFT 30 Hz) dB
}
"""The paper's Section 6 numbers (Tables 3, 4 and the margins of the linear loop)."""


@dataclass(frozen=True)
class StudyConfig:
    """Knobs of the study (defaults: the full study).

    Parameters
    ----------
    loops : tuple of str
        Loops to run ('section6', 'section5').
    f_min_hz : float
        Lowest sweep frequency, Hz.
    f_max_hz : float
        Highest sweep frequency of the 33 kHz loop, Hz (the 10 kHz loop uses at most
        0.8 x its Nyquist frequency).
    n_freqs : int
        Log-spaced sweep points.
    refine : int
        Extra points around each configuration's maximum (0: none).
    amplitude_um : float
        Sine amplitude of the demand, um (Section 6.2.2: 200 nm).
    settle_s : float
        Transient dropped before any window, s.
    min_periods : int
        Whole periods at the lowest frequency (sets the window, hence the batch length).
    sweep_seeds : int
        Disturbance realisations per sweep point (|E| RMS-averaged over them).
    spectrum_seeds : int
        Realisations of the d = 0 runs (spectra averaged over them).
    spectrum_resolution_hz : float
        Frequency resolution of the spectra (segment length 1 / (res ts)), Hz.
    step_runs : int
        Step responses averaged per configuration.
    step_amplitude_um : float
        Step height, um.
    step_pre_s, step_post_s : float
        Track following before the step and record after it, s.
    seed : int
        Base seed (every run's seed is derived from it).
    pivot_scaling : str
        Bias/friction scaling of the spin stand, 'torque' or 'volt'
        (:func:`hdd_plant.spinstand.peng_law`); default
        :data:`hdd_plant.spinstand.STUDY_PIVOT_SCALING` ('volt': with 'torque' Peng's bias
        spring sits at 318 Hz and undoes the stand's calibration, docs/spinstand.md).
    sensitivity : bool
        Also run :func:`run_sensitivity` (the earlier, shorter look at the readings; off by
        default, the readings below replace it).
    readings : tuple of str
        Readings of Table 1 and of the controller input (:data:`hdd_nn.rbf.READINGS`) the
        Section 6 loop is run under, the default :data:`hdd_nn.rbf.DEFAULT_READING` first.
    measurement : str
        Section 6 position measurement, 'ldv' (default: the paper's stand) or 'pes'.
    track_bias, drift : bool
        Section 6 quasi-static track bias and low-frequency torque drift (default on).
    dsa : tuple of (float, int)
        Analyser settings (span Hz, lines) of the spectra; the first gives the ``fft_*`` keys,
        every one gives a ``dsa_30hz`` entry.
    df_amplitudes_um : tuple of float
        Excitation amplitudes of the describing-function test (10 Hz and the peak), um.
    adapt_band : float
        Fraction of the total change of the mean weights (and of the linear loop's steady
        error) that ends adaptation.
    processes : int
        1: the loops one after the other; 2 (default): the Section 5 loop in a second process
        while the Section 6 loop runs (the results are the same).
    """

    loops: tuple[str, ...] = ('section6', 'section5')
    f_min_hz: float = 10.0
    f_max_hz: float = 8000.0
    n_freqs: int = 48
    refine: int = 6
    amplitude_um: float = 0.2
    settle_s: float = 0.06
    min_periods: int = 2
    sweep_seeds: int = 1
    spectrum_seeds: int = 16
    spectrum_resolution_hz: float = 10.0
    step_runs: int = 100
    step_amplitude_um: float = 1.0
    step_pre_s: float = 0.03
    step_post_s: float = 0.04
    seed: int = 0
    pivot_scaling: str = STUDY_PIVOT_SCALING
    sensitivity: bool = False
    readings: tuple[str, ...] = (DEFAULT_READING, 'reciprocal', 'product', 'ldv')
    measurement: str = 'ldv'
    track_bias: bool = True
    drift: bool = True
    dsa: tuple[tuple[float, int], ...] = ((3200.0, 400), (12800.0, 400), (6400.0, 400))
    df_amplitudes_um: tuple[float, ...] = (0.1, 0.2, 0.5)
    adapt_band: float = 0.1
    processes: int = 2

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == 'loops':
                v = tuple(v)
                if not v or any(x not in LOOPS for x in v):
                    raise ValueError(f'loops must be a non-empty subset of {tuple(LOOPS)}, '
                                     f'got {v!r}')
                object.__setattr__(self, 'loops', v)
            elif f.name in ('sensitivity', 'track_bias', 'drift'):
                if not isinstance(v, bool):
                    raise ValueError(f'{f.name} must be a bool, got {v!r}')
            elif f.name == 'readings':
                v = tuple(v)
                if not v or any(x not in READINGS for x in v) or len(set(v)) != len(v):
                    raise ValueError(f'readings must be distinct names of {tuple(READINGS)}, '
                                     f'got {v!r}')
                object.__setattr__(self, 'readings', v)
            elif f.name == 'measurement':
                if v not in MEASUREMENTS:
                    raise ValueError(f'measurement must be one of {MEASUREMENTS}, got {v!r}')
            elif f.name == 'dsa':
                try:
                    v = tuple((float(a), int(b)) for a, b in v)
                except (TypeError, ValueError):
                    raise ValueError(f'dsa must be (span Hz, lines) pairs, got {v!r}') from None
                if not v or any(not 0.0 < a < 16500.0 or b not in DSA_LINES for a, b in v):
                    raise ValueError(f'dsa must be (span < 16.5 kHz, lines in {DSA_LINES}) '
                                     f'pairs, got {v!r}')
                object.__setattr__(self, 'dsa', v)
            elif f.name == 'df_amplitudes_um':
                v = tuple(v)
                if not v or any(isinstance(a, bool) or not isinstance(a, (int, float))
                                or not (math.isfinite(a) and a > 0.0) for a in v):
                    raise ValueError(f'df_amplitudes_um must be positive numbers, got {v!r}')
                object.__setattr__(self, 'df_amplitudes_um', tuple(float(a) for a in v))
            elif f.name == 'adapt_band':
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v < 1.0:
                    raise ValueError(f'adapt_band must lie in (0, 1), got {v!r}')
            elif f.name == 'pivot_scaling':
                if v not in PIVOT_SCALINGS:
                    raise ValueError(f'pivot_scaling must be one of {PIVOT_SCALINGS}, '
                                     f'got {v!r}')
            elif f.type == 'int':
                low = 0 if f.name in ('refine', 'seed') else 1
                if f.name == 'n_freqs':
                    low = 2
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                    raise ValueError(f'{f.name} must be an integer >= {low}, got {v!r}')
            else:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                        math.isfinite(v) and v > 0.0):
                    raise ValueError(f'{f.name} must be positive and finite, got {v!r}')
        if not self.f_min_hz < self.f_max_hz:
            raise ValueError(f'f_min_hz must be below f_max_hz, got {self.f_min_hz!r}, '
                             f'{self.f_max_hz!r}')


class Progress:
    """A plain-text progress bar on stderr (redrawn in place on a terminal).

    Parameters
    ----------
    enabled : bool
        False: silent.
    stream : file, optional
        Default ``sys.stderr``.
    """

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.t0 = time.perf_counter()
        self._label = ''
        self._last = -1

    def start(self, label: str) -> None:
        """Begin a new phase."""
        self._label = label
        self._last = -1

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * k / n)
        step = 1 if self.tty else 25
        if pct // step == self._last and k != n:
            return
        self._last = pct // step
        bar = '#' * (pct // 5) + '.' * (20 - pct // 5)
        line = (f'[spinstand] {self._label:<34} [{bar}] {pct:3d}%  '
                f'{time.perf_counter() - self.t0:6.1f} s')
        if self.tty:
            self.stream.write('\r' + line + ('\n' if k == n else ''))
        else:
            self.stream.write(line + '\n')
        self.stream.flush()


def _sine(f_hz: np.ndarray, amplitude_um: float, n_steps: int, ts_s: float) -> np.ndarray:
    k = np.arange(n_steps)
    return amplitude_um * np.sin(2.0 * math.pi * f_hz[:, None] * (k * ts_s))


def _adaptation(t_s: np.ndarray, w_mean: np.ndarray, band: float) -> float:
    """Adaptation time of mean weights ``w_mean`` (shape (N, m)) after ``t_s[0]``, ms.

    The time after which the mean weight vector stays within ``band`` of its total excursion
    from its final value (mean of the last 2 ms): the last time ||w(k) - w_end|| exceeds
    band * max_k ||w(k) - w_end||. NaN if the weights do not move.
    """
    n_end = max(1, round(0.002 / float(t_s[1] - t_s[0])))
    w_end = w_mean[-n_end:].mean(axis=0)
    dev = w_mean - w_end
    mx = float(np.max(np.linalg.norm(dev, axis=1)))
    if not mx > 0.0:
        return float('nan')
    return 1e3 * (settle_time(t_s, dev, band * mx) - float(t_s[0]))


def loop_options(loop: str, cfg: StudyConfig, reading: str | None) -> tuple[dict, object]:
    """(:func:`batched_runs` options, name -> RbfConfig resolver) of a loop under a reading."""
    if loop != 'section6':
        return {'pivot_scaling': cfg.pivot_scaling}, registry.resolve_config
    reading = reading if reading is not None else DEFAULT_READING
    unit = INPUT_UNITS[READINGS[reading][1]]
    cache = {}

    def resolve(name):
        if name not in cache:
            cache[name] = table1_config(TABLE2_NODE_SETS[name], name=name, reading=reading) \
                if name in TABLE2_NODE_SETS else registry.resolve_config(name)
        return cache[name]

    return ({'pivot_scaling': cfg.pivot_scaling, 'sensor_um_per_unit': unit,
             'measurement': cfg.measurement, 'track_bias': cfg.track_bias,
             'drift': cfg.drift}, resolve)


class _Batch:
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

    def run(self, loop: str, n_steps: int, opts: dict, prog: Progress, label: str,
            record: tuple[str, ...]) -> dict:
        """Advance every run over ``n_steps`` samples; ``out`` of :func:`batched_runs`."""
        ts = LOOPS[loop].ts_s
        step = np.array(self.step_at) >= 0
        dem = np.array(self.amp)[:, None] * _sine(np.array(self.f), 1.0, n_steps, ts)
        if step.any():
            k = np.arange(n_steps)
            dem[step] = np.where(k[None, :] >= np.array(self.step_at)[step][:, None],
                                 np.array(self.amp)[step][:, None], 0.0)
        groups = self.groups if any(g >= 0 for g in self.groups) else None
        units = self.units if len(set(self.units)) > 1 else self.units[0]
        if loop != 'section6':
            units = 1.0
        prog.start(f'{loop}: {label} ({len(self.seeds)} runs)')
        return batched_runs(loop, self.rbf, self.seeds, dem, record=record, progress=prog,
                            sensor_um_per_unit=units, weight_groups=groups, **opts)


class _Reading:
    """One reading of a loop: its configuration, resolver and the results gathered for it."""

    def __init__(self, loop: str, cfg: StudyConfig, reading: str | None) -> None:
        self.loop, self.cfg, self.reading = loop, cfg, reading
        opts, self.resolve = loop_options(loop, cfg, reading)
        self.unit = float(opts.pop('sensor_um_per_unit', 1.0))
        self.opts = opts
        self.names = LOOPS[loop].configs
        self.sweep: dict[str, list] = {c: [] for c in self.names}  # (f, |E| per seed)
        self.band: dict[str, list] = {c: [] for c in self.names}  # the same, dense bands
        self.pes: dict[str, list] = {c: [] for c in self.names}
        self.df: dict = {}
        self.curves: dict = {'f_er': {}, 'er_db': {}}

    def add_sines(self, batch: _Batch, plan, n_window: int, store: str = 'sweep') -> None:
        """Sine points ``plan`` [(config, f, seed index)], each snapped to whole cycles in at
        most ``n_window`` samples and measured over its last window; |E| of every seed goes
        to ``self.<store>`` ('sweep' or 'band')."""
        ts = LOOPS[self.loop].ts_s
        for c, f, i in plan:
            fs, nw, _ = snap_frequency(f, ts, n_window)
            for r in range(self.cfg.sweep_seeds):
                batch.add((self, 'er', c, fs, nw, store), self.resolve(c),
                          self.cfg.seed + 10_000 * r + i, self.unit, f=fs,
                          amp=self.cfg.amplitude_um)

    def add_df(self, batch: _Batch, df_plan, n_window: int) -> None:
        """Describing-function runs [(config, f, seed index, amplitude)]."""
        ts = LOOPS[self.loop].ts_s
        for c, f, i, amp in df_plan:
            fs, nw, _ = snap_frequency(f, ts, n_window)
            batch.add((self, 'df', c, fs, nw, (f, amp)), self.resolve(c),
                      self.cfg.seed + 300_000 + i, self.unit, f=fs, amp=amp)

    def add_spectra(self, batch: _Batch, n_settle: int) -> None:
        """The d = 0 runs of the spectra, measured after ``n_settle`` samples."""
        for c in self.names:
            for j in range(self.cfg.spectrum_seeds):
                batch.add((self, 'pes', c, 0.0, n_settle, None), self.resolve(c),
                          self.cfg.seed + 100_000 + j, self.unit)

    def add_steps(self, batch: _Batch, n_pre: int, group0: int) -> int:
        """``step_runs`` steps per configuration at sample ``n_pre``; weight groups from
        ``group0`` (one per configuration with an add-on). Returns the next free group."""
        g = group0
        self.step_groups: dict[str, int] = {}
        for c in self.names:
            rbf = self.resolve(c)
            if rbf is not None:
                self.step_groups[c] = g
                g += 1
            for j in range(self.cfg.step_runs):
                batch.add((self, 'step', c, 0.0, 0, None), rbf, self.cfg.seed + 200_000 + j,
                          self.unit, amp=self.cfg.step_amplitude_um, step_at=n_pre,
                          group=self.step_groups.get(c, -1))
        return g


def _collect(batch: _Batch, out: dict, n_steps: int, n_c: int = 0) -> None:
    """Hand every run's result of ``batch`` to its reading (sweep, DF, spectra, steps)."""
    e = out['y'] - out['d']
    per_point: dict[tuple, list] = {}
    steps: dict[tuple, list] = {}
    for row, (ctx, kind, c, fs, nw, extra) in zip(batch.rows, batch.tags, strict=True):
        ts = LOOPS[ctx.loop].ts_s
        if kind == 'er':
            k0 = n_steps - nw
            per_point.setdefault((id(ctx), extra, c, fs), [ctx]).append(
                abs(complex(first_harmonic(e[row, k0:], fs, ts, k0))))
        elif kind == 'df':
            k0 = n_steps - nw
            f_nom, amp = extra
            ctx.df[(c, f_nom, amp)] = float(error_rejection_db(
                abs(complex(first_harmonic(e[row, k0:], fs, ts, k0))), amp))
        elif kind == 'pes':
            ctx.pes[c].append(e[row, nw:])
        else:
            steps.setdefault((id(ctx), c), [ctx]).append(row)
    for (_, store, c, fs), (ctx, *mags) in per_point.items():
        getattr(ctx, store)[c].append((fs, mags))
    for (_, c), (ctx, *rows) in steps.items():
        ctx.y_steps = getattr(ctx, 'y_steps', {})
        ctx.y_steps[c] = out['y'][rows, :n_c]
        if c in ctx.step_groups:
            ctx.w_steps = getattr(ctx, 'w_steps', {})
            rbf = ctx.resolve(c)
            ctx.w_steps[c] = out['weights_mean'][ctx.step_groups[c], :n_c, :rbf.n_nodes]


#: How far below the densest band's the analytic maximum on a coarser band may lie, dB.
BAND_TOLERANCE_DB = 0.005


def _band(spec, f0: float, refine: int) -> np.ndarray:
    """Sweep points within +-2 % of a resonant maximum ``f0`` of the linear loop.

    The coarsest of 2, 4 and 8 x ``refine`` + 1 log-spaced points whose analytic |S| maximum
    lies within :data:`BAND_TOLERANCE_DB` of the densest band's: a narrow peak gets the dense
    band, a broad one (where the points would repeat the same value) a coarse one.
    """
    def grid(m: int) -> np.ndarray:
        return np.geomspace(0.98 * f0, 1.02 * f0, m * refine + 1)

    def top(f: np.ndarray) -> float:
        return float(np.max(np.abs(1.0 / (1.0 + spec.loop_response(f)))))

    best = 20.0 * math.log10(top(grid(8)))
    for m in (2, 4):
        if best - 20.0 * math.log10(top(grid(m))) <= BAND_TOLERANCE_DB:
            return grid(m)
    return grid(8)


def _geometry(loop: str, cfg: StudyConfig) -> dict:
    """Batch lengths and spectrum settings of a loop (equal for every reading of a study)."""
    ts = LOOPS[loop].ts_s
    nyq = 0.5 / ts
    nperseg = round(1.0 / (cfg.spectrum_resolution_hz * ts))
    dsa = [(a, b) for a, b in cfg.dsa if a < nyq]
    n_dsa = max([round(b / a / ts) for a, b in dsa], default=0)
    return {
        'nyq': nyq, 'f_hi': min(cfg.f_max_hz, 0.8 * nyq), 'n_settle': round(cfg.settle_s / ts),
        'nperseg': nperseg, 'dsa': dsa,
        'n_window': max(math.ceil(cfg.min_periods / (cfg.f_min_hz * ts)), 2 * nperseg, n_dsa),
        'n_short': round(SHORT_WINDOW_S / ts), 'n_pre': round(cfg.step_pre_s / ts),
        'n_post': round(cfg.step_post_s / ts)}


def run_loop(loop: str, cfg: StudyConfig, progress: Progress | None = None,
             reading: str | None = None) -> dict:
    """All measurements of one loop (Section 6: under ``reading``, default the default one).

    Returns
    -------
    dict
        ``summary`` (JSON-ready numbers: margins and, per configuration, the error rejection,
        spectrum and step figures) and ``curves`` (arrays for the figures).
    """
    return run_readings(loop, [(reading, cfg)], progress)[0]


def run_readings(loop: str, items: list[tuple[str | None, StudyConfig]],
                 progress: Progress | None = None) -> list[dict]:
    """:func:`run_loop` under several readings at once: their runs share the engine calls.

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
    geo = _geometry(loop, cfg0)
    counts = ('step_runs', 'spectrum_seeds', 'sweep_seeds')
    for _, c in items[1:]:
        if dataclasses.replace(c, **{k: getattr(cfg0, k) for k in counts}) != cfg0:
            raise ValueError('readings of one batch may differ in run counts only')
    ctxs = [_Reading(loop, c, r) for r, c in items]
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
        band.extend(_band(spec, f_lin[i], cfg0.refine))

    # --- batch 1 (long): low sweep frequencies, the d = 0 spectra, the DF test -----------------
    long_b = _Batch()
    for ctx in ctxs:
        ctx.add_sines(long_b, [(c, f, i) for c in names for i, f in enumerate(long_f)],
                      n_window)
        ctx.add_df(long_b, df_plan, n_window)
        ctx.add_spectra(long_b, n_settle)
    n_long = n_settle + n_window
    lbl = 'readings x ' if len(ctxs) > 1 else ''
    out = long_b.run(loop, n_long, opts, prog, f'{lbl}sweep < '
                     f'{cfg0.min_periods / SHORT_WINDOW_S:g} Hz + spectra + DF',
                     ('y', 'd'))
    _collect(long_b, out, n_long)
    del out

    # --- batch 2 (short): high frequencies, the bands at the maxima, the averaged steps -------
    short_b = _Batch()
    group = 0
    for ctx in ctxs:
        ctx.add_sines(short_b, [(c, f, 1000 + i) for c in names for i, f in enumerate(short_f)],
                      n_short)
        ctx.add_sines(short_b, [(c, f, 2000 + j) for c in names for j, f in enumerate(band)],
                      n_short, 'band')
        group = ctx.add_steps(short_b, n_pre, group)
    n_sh = max(n_settle + n_short, n_c)
    out = short_b.run(loop, n_sh, opts, prog, f'{lbl}sweep > '
                      f'{cfg0.min_periods / SHORT_WINDOW_S:g} Hz + steps', ('y', 'd'))
    _collect(short_b, out, n_sh, n_c)
    del out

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
        ref_b = _Batch()
        for ctx in ctxs:
            plan = []
            for c in names:
                f_c, d_c = ctx.curves['f_er'][c], ctx.curves['er_db'][c]
                i = int(np.argmax(d_c))
                lo, hi = f_c[max(i - 1, 0)], f_c[min(i + 1, len(f_c) - 1)]
                own = np.geomspace(lo, hi, cfg0.refine + 2)[1:-1]
                plan.extend((c, f, 2000 + len(band) + j) for j, f in enumerate(own))
            ctx.add_sines(ref_b, plan, n_short)
        out = ref_b.run(loop, n_settle + n_short, opts, prog, 'sweep, peak refinement',
                        ('y', 'd'))
        _collect(ref_b, out, n_settle + n_short)
        del out
        for ctx in ctxs:
            collect(ctx, True)
    # the linear loop's analytic curves (the same under every reading)
    s_an = 20.0 * np.log10(np.abs(1.0 / (1.0 + l_an)))
    i_pk = int(np.argmax(s_an))  # the resonant peak is narrower than the grid: zoom in
    f_zoom = np.linspace(f_an[max(i_pk - 1, 0)], f_an[min(i_pk + 1, len(f_an) - 1)], 2001)
    s_zoom = 20.0 * np.log10(np.abs(1.0 / (1.0 + spec.loop_response(f_zoom))))
    analytic = (f_an, s_an, f_zoom, s_zoom, l_an)
    return [_figures_of_merit(ctx, geo, mg, poles, df_freqs, analytic) for ctx in ctxs]


def _figures_of_merit(ctx: _Reading, geo: dict, mg: dict, poles, df_freqs,
                      analytic: tuple) -> dict:
    """Summary and curves of one reading from the runs gathered in ``ctx``; ``analytic``:
    (f, |S| dB, zoomed f, zoomed |S| dB, L) of the linear loop."""
    loop, cfg, reading, names, resolve = ctx.loop, ctx.cfg, ctx.reading, ctx.names, ctx.resolve
    spec = LOOPS[loop]
    ts = spec.ts_s
    nyq, nperseg, dsa = geo['nyq'], geo['nperseg'], geo['dsa']
    n_settle, n_window = geo['n_settle'], geo['n_window']
    n_pre, n_post = geo['n_pre'], geo['n_post']
    n_c = n_pre + n_post
    curves, pes, df = ctx.curves, ctx.pes, ctx.df
    opts = {**ctx.opts, 'sensor_um_per_unit': ctx.unit} if loop == 'section6' else ctx.opts
    st_cfg = [c for c in names for _ in range(cfg.step_runs)]

    # --- figures of merit ---------------------------------------------------------------------
    f_an, s_an, f_zoom, s_zoom, l_an = analytic
    curves.update({'f_analytic': f_an, 's_analytic_db': s_an, 'f_spec': None, 'amp': {},
                   'psd': {}, 'steps': {}, 't_step_s': (np.arange(n_c) - n_pre) * ts,
                   'loop_f': f_an, 'loop_l': l_an})
    summary_cfg = {}
    for c, label in zip(names, spec.labels, strict=True):
        f_er, db = curves['f_er'][c], curves['er_db'][c]
        pk, fpk = peak(f_er, db)
        below = f_er < 4000.0
        hump = peak(f_er[below], db[below]) if below.any() else (pk, fpk)
        x = np.array(pes[c])
        fs, a = amplitude_spectrum(x, ts, nperseg)
        _, p = welch_psd(x, ts, nperseg)
        curves['f_spec'] = fs
        curves['amp'][c] = a
        curves['psd'][c] = p
        dsa_rows = {}
        for span, lines in dsa:
            f_d, a_d = dsa_spectrum(x, ts, span, lines)
            key = f'{span:g}Hz/{lines}'
            curves.setdefault('dsa', {}).setdefault(key, {})[c] = (f_d, a_d)
            lf, lv = line_at(f_d, a_d, 30.0)
            dsa_rows[key] = {'resolution_hz': span / lines, 'line_hz': lf,
                             'db': 20.0 * math.log10(lv)}
        ys = ctx.y_steps[c]
        av = step_average(ys)
        curves['steps'][c] = av
        t = np.arange(n_c) * ts
        sm = step_metrics(t, av['mean'], cfg.step_amplitude_um, n_pre * ts)
        active = resolve(c)
        if active is not None:
            wm = ctx.w_steps[c]
            curves.setdefault('weights', {})[c] = wm
            t_ad = _adaptation(t[n_pre:], wm[n_pre:], cfg.adapt_band)
            t_ad0 = _adaptation(t[:n_pre], wm[:n_pre], cfg.adapt_band)
        else:
            t_ad = t_ad0 = float('nan')
        row = {
            'label': label,
            'er_peak_db': pk, 'er_peak_hz': fpk,
            'er_peak_below_4khz_db': hump[0], 'er_peak_below_4khz_hz': hump[1],
            'er_bandwidth_hz': bandwidth_3db(f_er, db),
            'er_10hz_db': float(np.interp(math.log(10.0), np.log(f_er), db))
            if cfg.f_min_hz <= 10.0 else float('nan'),
            'er_fmin_db': float(db[0]),
            'pes_3sigma_um': sigma3(x),
            'step_steady_state_error_um': sm['steady_state_error_um'],
            'step_overshoot': sm['overshoot'],
            'step_settling_time_s': sm['settling_time_s'],
            'step_envelope_width_um': float(np.mean(av['hi'][n_pre:] - av['lo'][n_pre:])),
            'adaptation_time_ms': t_ad,
            'adaptation_time_from_rest_ms': t_ad0,
            'dsa_30hz': dsa_rows,
            'df_er_db': {f'{f:.1f}Hz': {f'{amp:g}um': df[(c, f, amp)]
                                         for amp in cfg.df_amplitudes_um} for f in df_freqs},
        }
        for fp in SPECTRUM_POINTS_HZ:
            if fp < nyq:
                if dsa:  # the analyser's line nearest fp, first setting
                    f_d, a_d = curves['dsa'][f'{dsa[0][0]:g}Hz/{dsa[0][1]}'][c]
                    row[f'fft_{fp:g}hz_db'] = 20.0 * math.log10(line_at(f_d, a_d, fp)[1])
                else:
                    row[f'fft_{fp:g}hz_db'] = 20.0 * math.log10(value_at(fs, a, fp))
                row[f'psd_{fp:g}hz_db'] = 10.0 * math.log10(value_at(fs, p, fp))
        summary_cfg[c] = row
    # error-based adaptation: the mean error within band x the linear loop's steady error
    e_end = {c: curves['steps'][c]['mean'][-max(1, round(0.002 / ts)):].mean()
             - cfg.step_amplitude_um for c in names}
    lin_ss = abs(e_end[names[0]])
    t_post = (np.arange(n_c) - n_pre)[n_pre:] * ts
    for c in names:
        dev = curves['steps'][c]['mean'][n_pre:] - cfg.step_amplitude_um - e_end[c]
        summary_cfg[c]['adaptation_time_error_ms'] = (
            1e3 * settle_time(t_post, dev, cfg.adapt_band * lin_ss)
            if c != names[0] and lin_ss > 0.0 else float('nan'))
    lin = summary_cfg[names[0]]
    for c in names:
        row = summary_cfg[c]
        row['er_improvement_10hz_db'] = lin['er_10hz_db'] - row['er_10hz_db']
        row['fft_improvement_30hz_db'] = lin['fft_30hz_db'] - row['fft_30hz_db']
        row['psd_improvement_30hz_db'] = lin['psd_30hz_db'] - row['psd_30hz_db']
        row['er_peak_change_db'] = row['er_peak_db'] - lin['er_peak_db']
    summary = {
        'ts_s': ts,
        'crossover_hz': mg['crossover_hz'],
        'phase_margin_deg': mg['phase_margin_deg'],
        'gain_margin_db': mg['gain_margin_db'],
        'phase_crossover_hz': mg['phase_crossover_hz'],
        'min_gain_margin_db': mg['min_gain_margin_db'],
        'gain_crossings_hz': [g[0] for g in mg['gain_crossings']],
        'closed_loop_max_pole': float(np.max(np.abs(poles))),
        'analytic_er_peak_db': float(np.max(s_zoom)),
        'analytic_er_peak_hz': float(f_zoom[int(np.argmax(s_zoom))]),
        'analytic_er_10hz_db': float(np.interp(math.log(10.0), np.log(f_an), s_an)),
        'configs': summary_cfg,
        'sweep_points': {c: len(curves['f_er'][c]) for c in names},
        'samples_per_long_run': n_settle + n_window,
        'step_runs': len(st_cfg), 'samples_per_step_run': n_c,
        'reading': (reading if reading is not None else DEFAULT_READING)
        if loop == 'section6' else None,
        'options': {k: v for k, v in opts.items()},
        'df_frequencies_hz': list(df_freqs),
        'dsa_settings': [list(x) for x in dsa],
    }
    return {'summary': summary, 'curves': curves}


SENSITIVITY_VARIANTS: dict[str, tuple[str, dict, bool]] = {
    'documented': ('as documented (torque scaling, controller input in um, widths of '
                   'docs/nn.md)', {}, False),
    'volt': ("bias and friction scaled at equal volts ('volt')", {'pivot_scaling': 'volt'},
             False),
    'ldv': ('controller input in LDV volts (2 um/V)', {'sensor_um_per_unit': 2.0}, False),
    'widths': ('Table 1 widths read as printed (20/sqrt(17), 20/sqrt(5.17) um)', {}, True),
    'ldv+widths': ('both of the last two', {'sensor_um_per_unit': 2.0}, True),
}
"""Alternative readings of the paper tried by :func:`run_sensitivity`: label, plant/loop
options, widths as printed."""
SENSITIVITY_CONFIGS = ('linear', 'table2-node5', 'table2-nodes235', 'table2-all9')


def run_sensitivity(cfg: StudyConfig, progress: Progress | None = None,
                    seeds: int = 4) -> dict:
    """Section 6 low-frequency figures under the alternative readings of the paper.

    For every variant of :data:`SENSITIVITY_VARIANTS` and configuration of
    :data:`SENSITIVITY_CONFIGS`: error rejection at 10 Hz (one run) and the FFT/PSD at 30 Hz
    (``seeds`` realisations), and their improvement over the linear loop. Nothing here feeds
    the main tables; it shows what the size of the low-frequency improvement hangs on.

    Returns
    -------
    dict
        variant -> {'label', 'configs': {config: {er_10hz_db, fft_30hz_db, psd_30hz_db,
        er_improvement_10hz_db, fft_improvement_30hz_db}}}
    """
    loop = 'section6'
    ts = LOOPS[loop].ts_s
    prog = progress if progress is not None else Progress(False)
    n_settle = round(cfg.settle_s / ts)
    nperseg = round(1.0 / (cfg.spectrum_resolution_hz * ts))
    n_window = max(round(0.2 / ts), 2 * nperseg)
    n = n_settle + n_window
    out = {}
    for key, (label, opts, printed) in SENSITIVITY_VARIANTS.items():
        cfgs = []
        for c in SENSITIVITY_CONFIGS:
            rc = registry.resolve_config(c)
            if printed and rc is not None:
                m = rc.n_nodes
                rc = dataclasses.replace(rc, widths_y_um=(20.0 / math.sqrt(17.0),) * m,
                                         widths_dy_um=(20.0 / math.sqrt(5.17),) * m)
            cfgs.append(rc)
        run_c = [c for c in cfgs for _ in range(1 + seeds)]
        run_s = [cfg.seed + (0 if j == 0 else 100_000 + j) for _ in cfgs
                 for j in range(1 + seeds)]
        f = np.array([10.0 if j == 0 else 0.0 for _ in cfgs for j in range(1 + seeds)])
        dem = np.where(f > 0.0, cfg.amplitude_um, 0.0)[:, None] * _sine(f, 1.0, n, ts)
        prog.start(f'{loop}: sensitivity, {key} ({len(run_c)} runs)')
        res = batched_runs(loop, run_c, run_s, dem, record=('y', 'd'), progress=prog,
                           **opts)
        e = res['y'] - res['d']
        rows = {}
        for i, c in enumerate(SENSITIVITY_CONFIGS):
            r0 = i * (1 + seeds)
            k0 = n - 3300
            er = float(error_rejection_db(first_harmonic(e[r0, k0:], 10.0, ts, k0),
                                          cfg.amplitude_um))
            fs, a = amplitude_spectrum(e[r0 + 1:r0 + 1 + seeds, n_settle:], ts, nperseg)
            _, p = welch_psd(e[r0 + 1:r0 + 1 + seeds, n_settle:], ts, nperseg)
            rows[c] = {'er_10hz_db': er,
                       'fft_30hz_db': 20.0 * math.log10(value_at(fs, a, 30.0)),
                       'psd_30hz_db': 10.0 * math.log10(value_at(fs, p, 30.0))}
        lin = rows['linear']
        for r in rows.values():
            r['er_improvement_10hz_db'] = lin['er_10hz_db'] - r['er_10hz_db']
            r['fft_improvement_30hz_db'] = lin['fft_30hz_db'] - r['fft_30hz_db']
        out[key] = {'label': label, 'configs': rows}
    return out


def reading_configs(cfg: StudyConfig) -> list[tuple[str, StudyConfig]]:
    """(reading, configuration) of every Section 6 reading of ``cfg``, the default first.

    The default reading runs ``cfg`` as given. The others keep its sweep (every frequency and
    the peak refinement: Table 3 and the 10 Hz figure come out of the same grid) and the
    describing-function runs, with a quarter of the step runs (at least 25 where ``cfg`` has
    100: the step average and the mean weights behind the adaptation time stay far above
    their scatter, see docs/spinstand.md) and half the spectrum realisations (at least 8:
    each is 0.2 s long, so the 8 Hz lines average 8 x 3 segment-spectra).
    """
    out = []
    for j, reading in enumerate(cfg.readings):
        rcfg = cfg if j == 0 else dataclasses.replace(
            cfg, step_runs=max(1, cfg.step_runs // 4),
            spectrum_seeds=max(1, cfg.spectrum_seeds // 2))
        out.append((reading, rcfg))
    return out


def _section5_worker(cfg: StudyConfig, enabled: bool) -> tuple[dict, float]:
    prog = Progress(enabled)
    prog.tty = False  # whole lines: the other loop's bar shares the terminal
    t1 = time.perf_counter()
    res = run_loop('section5', cfg, prog, None)
    return res, time.perf_counter() - t1


def run_study(cfg: StudyConfig, progress: Progress | None = None) -> dict:
    """Run every loop of ``cfg``; the Section 6 loop under every reading of ``cfg.readings``.

    The Section 6 readings share their engine calls (:func:`run_readings`); with both loops,
    the Section 5 loop runs at the same time in a second process when ``cfg.processes`` is 2
    (its Peng plant is stepped run by run, the spin stand is vectorised).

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
    pool = None
    if 'section5' in cfg.loops and 'section6' in cfg.loops and cfg.processes > 1:
        ctx = multiprocessing.get_context('fork' if 'fork' in
                                          multiprocessing.get_all_start_methods() else None)
        pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=ctx)
        s5 = pool.submit(_section5_worker, cfg, prog.enabled)
    try:
        for loop in cfg.loops:
            if loop == 'section6':
                t1 = time.perf_counter()
                items = reading_configs(cfg)
                for (reading, _), res in zip(items, run_readings(loop, items, prog),
                                             strict=True):
                    readings[reading], rcurves[reading] = res['summary'], res['curves']
                times['section6'] = time.perf_counter() - t1
                loops[loop], curves[loop] = readings[items[0][0]], rcurves[items[0][0]]
            elif s5 is None:
                t1 = time.perf_counter()
                res = run_loop(loop, cfg, prog, None)
                times[loop] = time.perf_counter() - t1
                loops[loop], curves[loop] = res['summary'], res['curves']
        if s5 is not None:
            res, times['section5'] = s5.result()
            loops['section5'], curves['section5'] = res['summary'], res['curves']
            loops = {k: loops[k] for k in cfg.loops}
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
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
