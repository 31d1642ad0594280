"""The readings of the Section 6 study: a loop under one reading of the paper (its options,
add-on resolver and run counts), the runs it adds to a batch and the results handed back to it.

No ROS imports.
"""

from __future__ import annotations

import dataclasses

from hdd_common import registry
from hdd_nn.rbf import DEFAULT_READING, INPUT_UNITS, READINGS, TABLE2_NODE_SETS, table1_config
from hdd_studies.spinstand.batching import RunBatch
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import error_rejection_db, first_harmonic, snap_frequency

__all__ = ['Reading', 'distribute_runs', 'loop_options', 'reading_configs']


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


class Reading:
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

    def add_sines(self, batch: RunBatch, plan, n_window: int, store: str = 'sweep') -> None:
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

    def add_df(self, batch: RunBatch, df_plan, n_window: int) -> None:
        """Describing-function runs [(config, f, seed index, amplitude)]."""
        ts = LOOPS[self.loop].ts_s
        for c, f, i, amp in df_plan:
            fs, nw, _ = snap_frequency(f, ts, n_window)
            batch.add((self, 'df', c, fs, nw, (f, amp)), self.resolve(c),
                      self.cfg.seed + 300_000 + i, self.unit, f=fs, amp=amp)

    def add_spectra(self, batch: RunBatch, n_settle: int) -> None:
        """The d = 0 runs of the spectra, measured after ``n_settle`` samples."""
        for c in self.names:
            for j in range(self.cfg.spectrum_seeds):
                batch.add((self, 'pes', c, 0.0, n_settle, None), self.resolve(c),
                          self.cfg.seed + 100_000 + j, self.unit)

    def add_steps(self, batch: RunBatch, n_pre: int, group0: int) -> int:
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


def distribute_runs(batch: RunBatch, out: dict, n_steps: int, n_c: int = 0) -> None:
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
