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
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import brentq

from hdd_common import registry
from hdd_common.metrics import step_metrics
from hdd_nn.baselines import (
    DobConfig,
    LeakyIntegratorConfig,
    dob_state_space,
    rbf_small_signal_gain,
)
from hdd_nn.rbf import (
    DEFAULT_READING,
    INPUT_UNITS,
    READINGS,
    S5_CONFIGS,
    TABLE2_NODE_SETS,
    RbfConfig,
    table1_config,
)
from hdd_plant.flex import GR_SECTIONS
from hdd_plant.model import GAIN_UM_S2_PER_V, peng_law
from hdd_plant.spinstand import (
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_SECTIONS,
    pivot_linearisation,
    zoh_frequency_response,
    zoh_model,
)
from hdd_studies.design.certificate import certify, linear_stability_gain_limit
from hdd_studies.design.loops import build_loop
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.measure import (
    bandwidth_3db,
    dsa_spectrum,
    error_rejection_db,
    first_harmonic,
    line_at,
    log_grid,
    peak,
    snap_frequency,
)
from hdd_studies.spinstand.plan import SHORT_WINDOW_S, resonance_band
from hdd_studies.spinstand.progress import Progress
from hdd_studies.spinstand.readings import loop_options

__all__ = ['BaselineStudyConfig', 'Entry', 'LinearisedLoop', 'PAPER_TARGETS_DB', 'entries',
           'row_key', 'run_baseline_study']

PAPER_TARGETS_DB = (15.0, 20.0)
"""Section 6's printed improvements of the error rejection at 10 Hz (Table 4: nodes 2,3,5
and the maximum), dB."""
TARGET_HZ = 10.0
"""Frequency of those figures, Hz."""


@dataclass(frozen=True)
class BaselineStudyConfig:
    """Knobs of the comparison (defaults: the full study of one loop).

    Parameters
    ----------
    loop : str
        'section5' or 'section6'.
    stand : StudyConfig
        The project's Section 6 study settings whose sweep plan (``f_min_hz``, ``f_max_hz``,
        ``n_freqs``, ``refine``), sine (``amplitude_um``, ``settle_s``, ``min_periods``),
        seed and disturbance options (pivot scaling, measurement, track bias, drift) are used.
    readings : tuple of str
        Section 6 readings of the RBF sets (the default reading first).
    targets_db : tuple of float
        Improvements at :data:`TARGET_HZ` whose needed gain is solved for, dB.
    gain_scan : tuple of float
        Factors on each solved gain run by describing function to confirm it (the simulated
        gain is interpolated between them).
    steps_um : tuple of float
        Section 5 step heights, um.
    step_duration_s, step_time_s : float
        Section 5 run length and step time, s (:class:`hdd_common.scenario.StepScenario`).
    dob_bandwidths_hz : tuple of float
        Section 5 DOB bandwidths (the PID integrates, so no DOB has a finite low-frequency
        gain to match there), Hz.
    lmi : bool or None
        Theorem 1 by its LMI (True) or its frequency test only (False); None: the LMI for
        Section 5 (as ``scripts/certify.py`` does by default) and the frequency test for
        Section 6, whose 24-state LMIs take minutes (docs/certificate.md shows they agree).
    spectrum_seeds : int
        Realisations of the d = 0 runs behind ``fft_30hz_db`` (the analyser's line nearest
        30 Hz at the study's first setting, ``stand.dsa[0]``).
    extra : tuple of str
        Further add-ons by registered name (:func:`hdd_common.registry.resolve_config`: a
        kind or a named configuration, ``scripts/parts.py`` lists them) measured beside the
        others; a kind the linearised loop does not know gets no prediction, limit or
        certificate.
    """

    loop: str = 'section6'
    stand: StudyConfig = field(default_factory=StudyConfig)
    readings: tuple[str, ...] = tuple(READINGS)
    targets_db: tuple[float, ...] = PAPER_TARGETS_DB
    gain_scan: tuple[float, ...] = (0.8, 0.9, 1.0, 1.12, 1.25)
    steps_um: tuple[float, ...] = (0.1, 0.5, 1.0)
    step_duration_s: float = 0.06
    step_time_s: float = 1e-3
    dob_bandwidths_hz: tuple[float, ...] = (100.0, 300.0)
    lmi: bool | None = None
    spectrum_seeds: int = 8
    extra: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.loop not in LOOPS:
            raise ValueError(f'loop must be one of {", ".join(LOOPS)}, got {self.loop!r}')
        if not isinstance(self.stand, StudyConfig):
            raise ValueError(f'stand must be a StudyConfig, got {self.stand!r}')
        r = tuple(self.readings)
        if not r or any(x not in READINGS for x in r) or len(set(r)) != len(r):
            raise ValueError(f'readings must be distinct names of {tuple(READINGS)}, got {r!r}')
        object.__setattr__(self, 'readings', r)
        for name in ('targets_db', 'gain_scan', 'steps_um', 'dob_bandwidths_hz'):
            v = tuple(getattr(self, name))
            if not v or any(isinstance(x, bool) or not isinstance(x, (int, float))
                            or not (math.isfinite(x) and x > 0.0) for x in v):
                raise ValueError(f'{name} must be positive numbers, got {v!r}')
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for name in ('step_duration_s', 'step_time_s'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v > 0.0):
                raise ValueError(f'{name} must be positive and finite, got {v!r}')
        if not self.step_time_s < self.step_duration_s:
            raise ValueError(f'step_time_s must lie before step_duration_s, got '
                             f'{self.step_time_s!r}')
        if self.lmi is not None and not isinstance(self.lmi, bool):
            raise ValueError(f'lmi must be a bool or None, got {self.lmi!r}')
        n = self.spectrum_seeds
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f'spectrum_seeds must be an integer >= 1, got {n!r}')
        ex = tuple(self.extra)
        if any(not isinstance(x, str) or not x for x in ex):
            raise ValueError(f'extra must be add-on names, got {ex!r}')
        object.__setattr__(self, 'extra', ex)


@dataclass(frozen=True)
class Entry:
    """One compensator of the comparison.

    Parameters
    ----------
    name : str
        Configuration label.
    kind : str
        'linear', 'rbf', 'leaky-integrator' or 'dob'.
    config : RbfConfig, LeakyIntegratorConfig, DobConfig or None
    unit : float
        um per unit of the controller input (2: the 'ldv' readings).
    reading : str or None
        The Section 6 reading of an RBF set (and of its matched integrator).
    role : str
        Why it is here ('paper configuration', 'matched to ...', '15 dB at 10 Hz', ...).
    """

    name: str
    kind: str
    config: Any
    unit: float = 1.0
    reading: str | None = None
    role: str = ''


# --------------------------------------------------------------------------------------------
# The linearised loop
# --------------------------------------------------------------------------------------------

class LinearisedLoop:
    """Small-signal model of a loop with an add-on: error rejection and stability.

    The plant is the loop's exact sampled linear model with the small-signal bias spring and
    viscous friction of the simulated plant (:func:`hdd_plant.spinstand.pivot_linearisation`;
    the Section 6 law under the study's pivot scaling); stability uses the project's closed
    loop (3) (:func:`hdd_studies.design.loops.build_loop`, without the spring: the limits lie
    at high frequency, where it does not matter).

    Parameters
    ----------
    loop : str
    pivot_scaling : str
        Scaling of Peng's law on the spin stand ('torque' or 'volt').
    unit : float
        um per unit of the controller input (Section 6; 2: the 'ldv' readings' loop, whose
        plant gain, and under 'volt' its spring, are doubled and its controller halved).
    """

    def __init__(self, loop: str, pivot_scaling: str, unit: float = 1.0) -> None:
        self.loop = loop
        self.unit = float(unit)
        self.pivot_scaling = pivot_scaling
        self.spec = LOOPS[loop]
        self.ts_s = self.spec.ts_s
        if loop == 'section6':
            self.gain = SPINSTAND_GAIN_UM_S2_PER_V
            self.delay_samples = SPINSTAND_DELAY_S / self.ts_s
            law = peng_law('full', self.gain * self.unit, pivot_scaling)
            sections = SPINSTAND_SECTIONS
            self.controller_kind = 'section6'
        else:
            self.gain = GAIN_UM_S2_PER_V
            self.delay_samples = 0.0
            law = peng_law('full')
            sections = GR_SECTIONS
            self.controller_kind = 'pid'
        self.stiffness_per_s2, self.damping_per_s = pivot_linearisation(law)
        self._model = zoh_model(self.gain * self.unit, sections,
                                self.delay_samples * self.ts_s, self.ts_s,
                                self.stiffness_per_s2, self.damping_per_s)
        self._ctrl = self.spec.controller(self.unit)
        self.closed = build_loop(loop)  # the um loop: stability of g * unit (as b_g scales)
        ac, bc, cc, dc = self.spec.controller().state_space()
        # C(1): infinite for a controller with a pole at z = 1 (the PID's integrator)
        integrating = bool(np.any(np.abs(np.linalg.eigvals(np.atleast_2d(ac)) - 1.0) < 1e-9))
        self.controller_dc_v_per_um = math.inf if integrating else float(
            abs(self.spec.controller().frequency_response(np.array([0.0]))[0]))
        # u_L = -(cc xc + dc y) as a row over the closed loop's states [plant, delay, ctrl].
        row = -dc * self.closed.c
        row[self.closed.n_plant:] -= np.asarray(cc, dtype=float).ravel()
        self._ul_row = row

    # -- frequency responses -------------------------------------------------------------------

    def plant(self, f_hz: np.ndarray) -> np.ndarray:
        """P(e^{j w Ts}) with the small-signal spring, um/V."""
        return zoh_frequency_response(self._model, f_hz, self.ts_s)

    def controller(self, f_hz: np.ndarray) -> np.ndarray:
        """C(e^{j w Ts}) (u_L = -C e), V/um."""
        return self._ctrl.frequency_response(np.atleast_1d(f_hz))

    def sensitivity(self, entry: Entry, f_hz: np.ndarray) -> np.ndarray | None:
        """e/d of the loop with the entry's add-on (linearised), complex, shape (k,); None
        for a kind without a linear model here (a registered add-on of another package)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        p, c = self.plant(f), self.controller(f)
        z = np.exp(2j * math.pi * f * self.ts_s)
        if entry.kind == 'linear':
            return 1.0 / (1.0 + p * c)
        if entry.kind == 'dob':
            a, b, cc, dd = dob_state_space(entry.config)
            eye = np.eye(a.shape[0])
            h = np.array([cc @ np.linalg.solve(zz * eye - a, b) + dd for zz in z])
            n_v, n_u = h[:, 0], h[:, 1]  # u_NL = N_v v + N_u u_L
            if entry.config.observed == 'y':
                return (1.0 - p * n_v) / (1.0 - p * n_v + p * c * (1.0 + n_u))
            return 1.0 / (1.0 + p * ((1.0 + n_u) * c - n_v))
        if entry.kind not in LINEAR_KINDS:
            return None
        # the entry's g per um of this loop's input (low_frequency_gain: of the um loop)
        g, sigma = self.low_frequency_gain(entry) / self.unit, _sigma(entry)
        return 1.0 / (1.0 + p * (c + g / (z - 1.0 + sigma)))

    def low_frequency_gain(self, entry: Entry) -> float | None:
        """The add-on's low-frequency integral gain in the um loop, V/um per sample.

        RBF: g of :func:`hdd_nn.baselines.rbf_small_signal_gain` times the reading's unit;
        integrator: its g times the unit; DOB: C(1) / T (None for an integrating C); linear 0.
        """
        if entry.kind == 'linear':
            return 0.0
        if entry.kind == 'rbf':
            return rbf_small_signal_gain(entry.config) * entry.unit
        if entry.kind == 'leaky-integrator':
            return entry.config.gain_v_per_um * entry.unit
        if entry.kind != 'dob':
            return None
        if not math.isfinite(self.controller_dc_v_per_um):
            return None  # the PID integrates: the observer adds a second integrator
        return entry.config.low_frequency_gain_v_per_um(self.controller_dc_v_per_um)

    # -- stability ------------------------------------------------------------------------------

    def dob_closed_loop(self, config: DobConfig) -> np.ndarray:
        """A of the closed loop (3) with the observer, d = 0 (its controller copy is the
        loop's u_L), states [x_g, observer]."""
        lp = self.closed
        a_o, b_o, c_o, d_o = dob_state_space(config)
        n, m = lp.n_states, a_o.shape[0]
        out = np.zeros((n + m, n + m))
        # u_NL = c_o s + d_o[0] y + d_o[1] u_L; y = C_g x_g, u_L = row x_g
        feed = d_o[0] * lp.c + d_o[1] * self._ul_row
        out[:n, :n] = lp.a + np.outer(lp.b, feed)
        out[:n, n:] = np.outer(lp.b, c_o)
        out[n:, :n] = np.outer(b_o[:, 0], lp.c) + np.outer(b_o[:, 1], self._ul_row)
        out[n:, n:] = a_o
        return out

    def dob_stability_limit_hz(self, config: DobConfig) -> float:
        """Largest bandwidth (other fields kept) with the linearised loop stable, Hz
        (log-grid bracket from 1 Hz, bisection to 1e-4 relative; Nyquist if none below)."""
        def rho(fb: float) -> float:
            cfg = dataclasses.replace(config, bandwidth_hz=fb)
            return float(np.max(np.abs(np.linalg.eigvals(self.dob_closed_loop(cfg)))))

        f_top = 0.4999 / self.ts_s
        lo = 0.0
        for fb in np.geomspace(1.0, f_top, 80):
            if rho(float(fb)) >= 1.0:
                hi = float(fb)
                break
            lo = float(fb)
        else:
            return f_top
        if lo == 0.0:
            return 0.0
        while hi - lo > 1e-4 * hi:
            mid = math.sqrt(lo * hi)
            lo, hi = (lo, mid) if rho(mid) >= 1.0 else (mid, hi)
        return lo

    def integrator_gain_limit(self, sigma: float) -> float:
        """Largest integrator gain g with the linearised loop stable, V/um per sample."""
        return linear_stability_gain_limit(self.closed, sigma, 1.0)

    def gain_for_improvement(self, target_db: float, sigma: float, f_hz: float = TARGET_HZ,
                             g_max: float | None = None) -> float:
        """Integrator gain g (V/um per sample) whose linearised improvement at ``f_hz`` is
        ``target_db``; NaN if none below the stability limit reaches it."""
        s0 = abs(self.sensitivity(Entry('linear', 'linear', None), np.array([f_hz]))[0])
        probe = LeakyIntegratorConfig(gain_v_per_um=1.0, sigma=sigma)

        def excess(lg: float) -> float:
            e = Entry('probe', 'leaky-integrator',
                      dataclasses.replace(probe, gain_v_per_um=math.exp(lg)))
            s = abs(self.sensitivity(e, np.array([f_hz]))[0])
            return 20.0 * math.log10(s0 / s) - target_db

        top = g_max if g_max is not None else self.integrator_gain_limit(sigma)
        hi = math.log(0.999 * top)
        lo = math.log(1e-9)
        if excess(hi) < 0.0:
            return float('nan')
        return math.exp(brentq(excess, lo, hi, xtol=1e-10))


LINEAR_KINDS = ('linear', 'rbf', 'leaky-integrator', 'dob')
"""Kinds with a small-signal model in :class:`LinearisedLoop`."""


def _sigma(entry: Entry) -> float:
    return entry.config.sigma


def _key(entry: Entry) -> tuple:
    """Key of an entry's curves: names repeat across readings."""
    return entry.name, entry.reading, entry.unit


def row_key(row: dict) -> tuple:
    """The curve key (:func:`_key`) of a JSON row."""
    return row['config'], row['reading'], row['unit_um_per_unit']


# --------------------------------------------------------------------------------------------
# The compensators of a loop
# --------------------------------------------------------------------------------------------

def _scaled_rbf(cfg: RbfConfig, gain_v_per_um: float, name: str) -> RbfConfig:
    """``cfg`` with every Gamma_ii scaled so that its small-signal gain is ``gain_v_per_um``."""
    k = gain_v_per_um / rbf_small_signal_gain(cfg)
    return dataclasses.replace(cfg, gamma=tuple(k * g for g in cfg.gamma), name=name)


def _rbf_sets(loop: str, readings: tuple[str, ...]) -> list[tuple[RbfConfig, str | None]]:
    """The loop's RBF configurations: by registered name where they have one (Section 5, the
    default reading of Section 6), from Table 1 under the other readings."""
    if loop == 'section6':
        return [(registry.resolve_config(name) if r == DEFAULT_READING
                 else table1_config(nodes, name=name, reading=r), r)
                for r in readings for name, nodes in TABLE2_NODE_SETS.items()]
    return [(registry.resolve_config(n), None) for n in ('paper-sim', *S5_CONFIGS)]


def _matched(rbf: RbfConfig, reading: str | None) -> LeakyIntegratorConfig:
    """The integrator matched to ``rbf``: the registered ``li-NAME`` where it exists."""
    name = f'li-{rbf.name}'
    if reading in (None, DEFAULT_READING) and registry.config_owner(name) == \
            LeakyIntegratorConfig.kind:
        return registry.resolve_config(name)
    return LeakyIntegratorConfig.matched(rbf)


def entries(cfg: BaselineStudyConfig, lin: LinearisedLoop) -> tuple[list[Entry], list[dict]]:
    """The compensators of ``cfg.loop`` and the gains the paper's figures need.

    Returns
    -------
    entries : list of Entry
        Linear loop(s) first, then the RBF sets with their matched integrators, the DOBs and
        the add-ons at the needed gains.
    needed : list of dict
        Per target: ``target_db``, ``sigma``, ``gain_v_per_um`` and the names of the
        entries run at that gain.
    """
    loop = cfg.loop
    ts = lin.ts_s
    out = [Entry('linear', 'linear', None, role='linear loop')]
    units = {r: INPUT_UNITS[READINGS[r][1]] for r in cfg.readings} if loop == 'section6' \
        else {}
    if any(u != 1.0 for u in units.values()):
        out.append(Entry('linear-ldv', 'linear', None, unit=2.0,
                         role='linear loop, controller input in LDV volts'))
    seen: dict[tuple, str] = {}
    for rbf, r in _rbf_sets(loop, cfg.readings):
        unit = units.get(r, 1.0)
        out.append(Entry(rbf.name, 'rbf', rbf, unit, r, 'paper configuration'))
        li = _matched(rbf, r)
        key = (li.gain_v_per_um, li.sigma, unit)
        if key in seen:  # the same integrator under another reading: run it once
            continue
        seen[key] = li.name
        out.append(Entry(li.name, li.kind, li, unit, r, f'matched to {rbf.name}'
                         + (f' ({r})' if r else '')))
    # the registered observer of the loop ('dob-section5', 'dob-section6'), varied
    dob0 = registry.resolve_config(f'dob-{loop}')
    dob_fields = {f.name: getattr(dob0, f.name) for f in dataclasses.fields(dob0)
                  if f.name not in ('bandwidth_hz', 'observed', 'name')}
    if loop == 'section6':
        rbf_ref = registry.resolve_config('table2-nodes235')
        for obs in ('y', 'e'):  # dob-section6 sits at the gain of (2,3,5)
            d = dataclasses.replace(dob0, observed=obs, name=f'dob-{obs}-matched')
            out.append(Entry(d.name, d.kind, d, role=f'gain matched to {rbf_ref.name} '
                             f'({DEFAULT_READING})'))
    else:
        for fb in cfg.dob_bandwidths_hz:
            for obs in ('y', 'e'):
                d = dataclasses.replace(dob0, bandwidth_hz=fb, observed=obs,
                                        name=f'dob-{obs}-{fb:g}hz')
                out.append(Entry(d.name, d.kind, d, role=f'bandwidth {fb:g} Hz'))
        rbf_ref = registry.resolve_config('paper-sim')
    sigma = rbf_ref.sigma
    for name in cfg.extra:
        c = registry.resolve_config(name)
        if c is None or (getattr(c, 'ts_s', None) is not None
                         and not math.isclose(c.ts_s, ts, rel_tol=1e-9)):
            raise ValueError(f'extra add-on {name!r}: '
                             + ('no add-on' if c is None else f'its ts_s {c.ts_s!r} is not the '
                                f'{loop} loop\'s {ts!r}'))
        kind = registry.compensator_for(c).name
        out.append(Entry(getattr(c, 'name', '') or name, kind, c, role='registered add-on'))
    needed = []
    for target in cfg.targets_db:
        g = lin.gain_for_improvement(target, sigma)
        item = {'target_db': target, 'frequency_hz': TARGET_HZ, 'sigma': sigma,
                'gain_v_per_um': g, 'entries': []}
        needed.append(item)
        if not math.isfinite(g):
            continue
        tag = f'{target:g}db'
        li = LeakyIntegratorConfig(gain_v_per_um=g, sigma=sigma, name=f'li-{tag}', ts_s=ts)
        rb = _scaled_rbf(rbf_ref, g, f'{rbf_ref.name}-{tag}')
        new = [Entry(li.name, li.kind, li, role=f'{target:g} dB at {TARGET_HZ:g} Hz'),
               Entry(rb.name, 'rbf', rb, 1.0, DEFAULT_READING if loop == 'section6' else None,
                     f'{target:g} dB at {TARGET_HZ:g} Hz (Gamma scaled)')]
        if loop == 'section6':
            for obs in ('y', 'e'):
                try:
                    d = DobConfig.at_gain(g, lin.controller_dc_v_per_um, observed=obs,
                                          name=f'dob-{obs}-{tag}', **dob_fields)
                except ValueError:
                    continue
                new.append(Entry(d.name, d.kind, d, role=f'gain for {target:g} dB at '
                                 f'{TARGET_HZ:g} Hz'))
        item['entries'] = [e.name for e in new]
        out.extend(new)
    return out, needed


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------

class _Runs:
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

    def run(self, loop: str, n_steps: int, opts: dict, prog: Progress, label: str) -> dict:
        """``{'y', 'd'}`` of every run (shape (n_runs, n_steps))."""
        ts = LOOPS[loop].ts_s
        dem = self.demand(n_steps, ts)
        units = [e.unit for e in self.entries]
        prog.start(f'{loop}: {label} ({len(self.seeds)} runs)')
        # add-ons of every kind through the registry (hdd_common.registry.batch_compensators)
        out = batched_runs(loop, [e.config for e in self.entries], self.seeds, dem,
                           record=('y',), progress=prog,
                           **({**opts, 'sensor_um_per_unit': units}
                              if loop == 'section6' else opts))
        return {'y': out['y'], 'd': dem}


def _phasor_mag(e: np.ndarray, f: float, ts: float, n_window: int) -> float:
    k0 = e.size - n_window
    return abs(complex(first_harmonic(e[k0:], f, ts, k0)))


def _er_plan(cfg: StudyConfig, ts: float, loop: str) -> dict:
    """Sweep frequencies (the project's study's grid and window lengths), Hz and samples."""
    nyq = 0.5 / ts
    f_hi = min(cfg.f_max_hz, 0.8 * nyq)
    grid = log_grid(cfg.f_min_hz, f_hi, cfg.n_freqs)
    n_window = math.ceil(cfg.min_periods / (cfg.f_min_hz * ts))
    return {'grid': grid, 'n_settle': round(cfg.settle_s / ts), 'n_window': n_window,
            'n_short': round(SHORT_WINDOW_S / ts),
            'long': [f for f in grid if cfg.min_periods / f > SHORT_WINDOW_S],
            'short': [f for f in grid if cfg.min_periods / f <= SHORT_WINDOW_S]}


def run_baseline_study(cfg: BaselineStudyConfig, progress: Progress | None = None) -> dict:
    """Measure every compensator of the loop; the rows, the needed gains and the curves.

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
    plan = _er_plan(stand, ts, loop)
    n_settle, n_window = plan['n_settle'], plan['n_window']
    amp = stand.amplitude_um
    lf = [TARGET_HZ, 30.0]
    long_f = lf if loop == 'section5' else sorted(set(plan['long']) | set(lf))
    # --- long runs: low sweep frequencies, 10 and 30 Hz, the gain scans ----------------------
    lr = _Runs()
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
    out = lr.run(loop, n_long, opts, prog, 'baselines: low frequencies + gain scans')
    er: dict[int, dict[float, float]] = {i: {} for i in range(len(ents))}
    scan_pts: dict[int, list] = {}
    pes: dict[int, list] = {i: [] for i in range(len(ents))}
    e_all = out['y'] - out['d']
    for row, (kind, i, fs, nw, x) in enumerate(lr.tags):
        if kind == 'pes':
            pes[i].append(e_all[row, n_settle:])
            continue
        mag = _phasor_mag(e_all[row], fs, ts, nw)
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
        _sweep(ents, er, lin, stand, plan, opts, prog)
    # --- Section 5 steps ---------------------------------------------------------------------
    step_rows: dict[int, list] = {}
    if loop == 'section5':
        sr = _Runs()
        k_step = round(cfg.step_time_s / ts)
        for i, e in enumerate(ents):
            for a in cfg.steps_um:
                sr.add(('step', i, a), e, stand.seed, amp=a, step_at=k_step)
        n_st = round(cfg.step_duration_s / ts)
        out = sr.run(loop, n_st, {'pivot_scaling': stand.pivot_scaling, 'rro': False,
                                  'windage': False, 'noise': False}, prog,
                     'baselines: steps (full f_V)')
        t = np.arange(n_st) * ts
        for row, (_, i, a) in enumerate(sr.tags):
            sm = step_metrics(t, out['y'][row], a, k_step * ts)
            step_rows.setdefault(i, []).append(
                {'amplitude_um': a, 'settling_ms': 1e3 * sm['settling_time_s'],
                 'overshoot': sm['overshoot'],
                 'steady_state_error_um': sm['steady_state_error_um']})
            curves['steps'][(*_key(ents[i]), a)] = (t - k_step * ts, out['y'][row])
        del out
    rows = _rows(cfg, ents, er, step_rows, lin, curves, amp, fft30)
    gain_needed = _gain_needed(cfg, needed, scans, scan_pts, rows, er, ents, lin, amp)
    meta = {'loop': loop, 'ts_s': ts, 'runtime_s': time.perf_counter() - t0,
            'pivot_scaling': stand.pivot_scaling, 'amplitude_um': amp,
            'readings': list(cfg.readings) if loop == 'section6' else [],
            'n_freqs': stand.n_freqs, 'refine': stand.refine, 'seed': stand.seed,
            'theorem1_test': _theorem1_test(cfg), 'options': opts,
            'controller_dc_v_per_um': lin.controller_dc_v_per_um,
            'spring_hz': math.sqrt(lin.stiffness_per_s2) / (2.0 * math.pi),
            'dob_fields': {'gain_um_s2_per_v': lin.gain, 'delay_samples': lin.delay_samples,
                           'controller_kind': lin.controller_kind}}
    return {'rows': rows, 'gain_needed': gain_needed, 'curves': curves, 'meta': meta}


def _sweep(ents: list[Entry], er: dict, lin: LinearisedLoop, stand: StudyConfig, plan: dict,
           opts: dict, prog: Progress) -> None:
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
        runs = _Runs()
        for i, f, j in points:
            fs, nw, _ = snap_frequency(f, ts, n_short)
            runs.add((i, fs, nw), ents[i], stand.seed + j, f=fs, amp=amp)
        out = runs.run(lin.loop, n_settle + n_short, opts, prog, label)
        e = out['y'] - out['d']
        for row, (i, fs, nw) in enumerate(runs.tags):
            er[i][fs] = _phasor_mag(e[row], fs, ts, nw)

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


def _theorem1_test(cfg: BaselineStudyConfig) -> str:
    lmi = cfg.lmi if cfg.lmi is not None else cfg.loop == 'section5'
    return 'lmi' if lmi else 'frequency'


def _theorem1(cfg: BaselineStudyConfig, lin: LinearisedLoop, e: Entry) -> dict:
    """Theorem 1 for an RBF entry (Gamma in the um loop) or an integrator (one node, s = 1)."""
    if e.kind == 'rbf':
        rc = dataclasses.replace(e.config, gamma=tuple(g * e.unit for g in e.config.gamma))
    elif e.kind == 'leaky-integrator' and e.config.sigma > 0.0:
        rc = RbfConfig(centers_y_um=(0.0,), centers_dy_um=(0.0,), widths_y_um=(1.0,),
                       widths_dy_um=(1.0,), gamma=(e.config.gain_v_per_um * e.unit,),
                       sigma=e.config.sigma, name=e.name)
    else:
        return {'theorem1_certified': None, 'theorem1_gamma_over_max_certified': None}
    res = certify(lin.closed, rc, lmi=_theorem1_test(cfg) == 'lmi')
    return {'theorem1_certified': bool(res['certified']),
            'theorem1_gamma_over_max_certified': res['gamma_over_max_certified']}


def _rows(cfg: BaselineStudyConfig, ents: list[Entry], er: dict, step_rows: dict,
          lin: LinearisedLoop, curves: dict, amp: float, fft30: dict) -> list[dict]:
    """The JSON rows (docs/baselines.md lists the keys)."""
    ts = lin.ts_s
    f_pred = np.geomspace(1.0, 0.49 / ts, 6000)
    lin_of = {e.unit: i for i, e in enumerate(ents) if e.kind == 'linear'}
    by_unit = {u: lin if u == lin.unit else LinearisedLoop(lin.loop, lin.pivot_scaling, u)
               for u in lin_of}
    s_pred = {}
    for i, e in enumerate(ents):
        sv = by_unit[e.unit].sensitivity(e, f_pred)
        s_pred[i] = None if sv is None else np.abs(sv)
    rows = []
    meas: dict[int, dict] = {}
    for i, e in enumerate(ents):
        f = np.array(sorted(er[i]))
        db = error_rejection_db(np.array([er[i][x] for x in f]), amp)
        curves['f_er'][_key(e)] = f
        curves['er_db'][_key(e)] = db
        m = {'er_10hz_db': float(db[np.argmin(np.abs(f - TARGET_HZ))]),
             'er_30hz_db': float(db[np.argmin(np.abs(f - 30.0))])}
        if cfg.loop == 'section6':
            m['er_peak_db'], m['er_peak_hz'] = peak(f, db)
            m['bandwidth_hz'] = bandwidth_3db(f, db)
        meas[i] = m
    for i, e in enumerate(ents):
        ref = lin_of[e.unit]
        m, m0 = meas[i], meas[ref]
        g = lin.low_frequency_gain(e)
        sp, sp0 = s_pred[i], s_pred[ref]
        row = {
            'loop': cfg.loop, 'ts_s': ts, 'compensator': e.kind, 'config': e.name,
            'role': e.role,
            'reading': e.reading, 'unit_um_per_unit': e.unit,
            'matched_to': getattr(e.config, 'matched_to', '') or None,
            'gain_ts': None if g is None else g / ts,
            'sigma': getattr(e.config, 'sigma', None),
            'n_nodes': getattr(e.config, 'n_nodes', None) if e.kind == 'rbf' else None,
            'dob_bandwidth_hz': e.config.bandwidth_hz if e.kind == 'dob' else None,
            'dob_q_order': e.config.q_order if e.kind == 'dob' else None,
            'dob_observed': e.config.observed if e.kind == 'dob' else None,
            'er_10hz_db': m['er_10hz_db'], 'er_30hz_db': m['er_30hz_db'],
            'er_10hz_improvement_db': m0['er_10hz_db'] - m['er_10hz_db'],
            'er_30hz_improvement_db': m0['er_30hz_db'] - m['er_30hz_db'],
            'er_10hz_improvement_pred_db': _improvement(f_pred, sp0, sp, TARGET_HZ),
            'er_30hz_improvement_pred_db': _improvement(f_pred, sp0, sp, 30.0),
            'linearised': sp is not None,
            'fft_30hz_db': fft30[i], 'fft_30hz_improvement_db': fft30[ref] - fft30[i],
        }
        if cfg.loop == 'section6':
            row.update({
                'er_peak_db': m['er_peak_db'], 'er_peak_hz': m['er_peak_hz'],
                'peak_change_db': m['er_peak_db'] - m0['er_peak_db'],
                'bandwidth_hz': m['bandwidth_hz'],
                'peak_change_pred_db': None if sp is None else 20.0 * math.log10(
                    float(np.max(sp)) / float(np.max(sp0))),
                'bandwidth_pred_hz': None if sp is None else bandwidth_3db(
                    f_pred, 20.0 * np.log10(sp)),
            })
        else:
            st = step_rows[i]
            row.update({'settling_ms': max(s['settling_ms'] for s in st),
                        'overshoot': max(s['overshoot'] for s in st), 'steps': st})
        row.update(_limits(lin, e))
        row.update(_theorem1(cfg, lin, e))
        rows.append(row)
    return rows


def _improvement(f: np.ndarray, s0: np.ndarray, s: np.ndarray | None,
                 f0: float) -> float | None:
    if s is None:
        return None
    i = int(np.argmin(np.abs(f - f0)))
    return float(20.0 * math.log10(s0[i] / s[i]))


def _limits(lin: LinearisedLoop, e: Entry) -> dict:
    """Linearised stability limit of the entry's gain (``stability_limit_gain_ts``) and the
    margin (limit over own gain); a DOB's limit is its largest stable bandwidth."""
    ts = lin.ts_s
    if e.kind not in LINEAR_KINDS[1:]:
        return {'stability_limit_gain_ts': None, 'stability_margin': None,
                'stability_limit_dob_bandwidth_hz': None}
    if e.kind == 'dob':
        fb = lin.dob_stability_limit_hz(e.config)
        g_lim = None
        if fb > 0.0:
            g_lim = lin.low_frequency_gain(Entry('limit', 'dob', dataclasses.replace(
                e.config, bandwidth_hz=min(fb, 0.4999 / ts))))
        return {'stability_limit_gain_ts': None if g_lim is None else g_lim / ts,
                'stability_margin': fb / e.config.bandwidth_hz,
                'stability_limit_dob_bandwidth_hz': fb}
    g = lin.low_frequency_gain(e)
    g_lim = lin.integrator_gain_limit(_sigma(e))
    return {'stability_limit_gain_ts': g_lim / ts, 'stability_margin': g_lim / g,
            'stability_limit_dob_bandwidth_hz': None}


def _gain_needed(cfg: BaselineStudyConfig, needed: list[dict], scans: list[dict],
                 scan_pts: dict, rows: list[dict], er: dict, ents: list[Entry],
                 lin: LinearisedLoop, amp: float) -> list[dict]:
    """Per paper figure: the linearised gain, the describing-function check at that gain, the
    gain the simulated loop needs (interpolated over the scan) and Table 1's gains."""
    ts = lin.ts_s
    by_name = {r['config']: r for r in rows}
    lin10 = by_name['linear']['er_10hz_db']
    table1 = {r['config']: r['gain_ts'] for r in rows
              if r['compensator'] == 'rbf' and r['role'] == 'paper configuration'
              and (r['reading'] in (None, DEFAULT_READING))}
    out = []
    for item in needed:
        g = item['gain_v_per_um']
        res = {'loop': cfg.loop, 'target_db': item['target_db'],
               'frequency_hz': item['frequency_hz'], 'sigma': item['sigma'],
               'gain_ts_linearised': g / ts if math.isfinite(g) else None,
               'stability_limit_gain_ts': lin.integrator_gain_limit(item['sigma']) / ts,
               'table1_gain_ts': table1,
               'measured_improvement_db': {n: by_name[n]['er_10hz_improvement_db']
                                           for n in item['entries']},
               'gain_ts_simulated': None, 'scan': []}
        if item in scans:
            pts = sorted(scan_pts.get(scans.index(item), []))
            imp = [(x / ts, lin10 - float(error_rejection_db(mag, amp))) for x, mag in pts]
            res['scan'] = [{'gain_ts': x, 'improvement_db': y} for x, y in imp]
            res['gain_ts_simulated'] = _crossing(imp, item['target_db'])
        out.append(res)
    return out


def _crossing(points: list[tuple[float, float]], target: float) -> float | None:
    """Gain (interpolated linearly in log gain) where the improvement reaches ``target``."""
    for (g0, y0), (g1, y1) in zip(points[:-1], points[1:], strict=True):
        if (y0 - target) * (y1 - target) <= 0.0 and y1 != y0:
            t = (target - y0) / (y1 - y0)
            return float(math.exp(math.log(g0) + t * (math.log(g1) - math.log(g0))))
    return None
