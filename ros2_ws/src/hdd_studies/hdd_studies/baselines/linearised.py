"""The linearised loop of the baseline comparison: small-signal error rejection of a loop with
an add-on, and the stability limits of the add-on's gain.

No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import brentq

from hdd_nn.baselines import (
    DobConfig,
    LeakyIntegratorConfig,
    dob_state_space,
    rbf_small_signal_gain,
)
from hdd_plant.flex import GR_SECTIONS
from hdd_plant.peng import GAIN_UM_S2_PER_V, peng_law
from hdd_plant.spinstand import (
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_SECTIONS,
    pivot_linearisation,
    zoh_frequency_response,
    zoh_model,
)
from hdd_studies.baselines.config import TARGET_HZ, Entry
from hdd_studies.design.certificate import linear_stability_gain_limit
from hdd_studies.design.loops import build_loop
from hdd_studies.spinstand.loops import LOOPS

__all__ = ['LINEAR_KINDS', 'LinearisedLoop', 'entry_sigma']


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
        g, sigma = self.low_frequency_gain(entry) / self.unit, entry_sigma(entry)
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


def entry_sigma(entry: Entry) -> float:
    return entry.config.sigma
