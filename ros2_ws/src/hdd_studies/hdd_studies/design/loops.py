"""The nominal discrete closed loop (A_g, b_g, C_g) of the paper's eq. (3), for both loops.

Built from the project's own objects (no re-derivation): the exact sampled linear plant of
:meth:`hdd_studies.spinstand.loops.LoopSpec.plant_model` (ZOH on u, K/s^2 G_r(s), and for
Section 6 the spin stand's input delay as the extra state u(k-1)) and the controller's state
space from :func:`hdd_studies.spinstand.measure.controller_state_space`.

* plant (1): ``xp(k+1) = Ap xp + bp (u + f)``, ``y = cp xp`` with xp = [x, u(k-1)],
  Ap = [[phi, g1], [0, 0]], bp = [g0; 1] (f is matched: it enters where u does);
* controller (2) with d = 0: ``xc(k+1) = ac xc + bc y``, ``u_L = -(cc xc + dc y)``;
* closed loop (3): ``xg(k+1) = Ag xg + bg (u_NL + f)``, ``y = Cg xg``.

Units: y um, u V, states in the units of the realisation; the matched transfer
G(z) = Cg (zI - Ag)^-1 bg is in um/V.

Small-signal add-on: at Phi = 0, w = 0 the RBF add-on linearises to u_NL = -q with
``q(k+1) = (1 - sigma) q + sign g y``, g = sum_i Gamma_ii s_i(0, 0)^2 (V/um per sample), a
leaky integrator; :func:`with_addon` appends it to Ag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hdd_nn.baselines import rbf_small_signal_gain
from hdd_nn.rbf import RbfConfig
from hdd_studies.spinstand.loops import LOOPS
from hdd_studies.spinstand.measure import controller_state_space

__all__ = ['LOOP_NAMES', 'ClosedLoop', 'addon_gain', 'build_loop', 'law_sign',
           'spectral_radius', 'with_addon']

LOOP_NAMES = ('section5', 'section6')


@dataclass(frozen=True)
class ClosedLoop:
    """Nominal closed loop (3) with d = 0.

    Parameters
    ----------
    name : str
        'section5' or 'section6'.
    ts_s : float
        Sample period, s.
    a : ndarray, shape (n, n)
        A_g.
    b : ndarray, shape (n,)
        b_g (matched input, per V).
    c : ndarray, shape (n,)
        C_g tilde (y in um).
    n_plant : int
        Leading states that belong to the plant (the rest are the controller's).
    """

    name: str
    ts_s: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    n_plant: int

    def __post_init__(self) -> None:
        a = np.asarray(self.a, dtype=float)
        n = a.shape[0]
        if a.shape != (n, n) or n < 1:
            raise ValueError(f'a must be square, got shape {a.shape}')
        for name in ('b', 'c'):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (n,):
                raise ValueError(f'{name} must have shape ({n},), got {v.shape}')
            object.__setattr__(self, name, v)
        object.__setattr__(self, 'a', a)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(self.b))
                and np.all(np.isfinite(self.c))):
            raise ValueError('a, b and c must be finite')
        if not (math.isfinite(self.ts_s) and self.ts_s > 0.0):
            raise ValueError(f'ts_s must be positive, got {self.ts_s!r}')
        if not 0 < self.n_plant <= n:
            raise ValueError(f'n_plant must lie in 1..{n}, got {self.n_plant!r}')

    @property
    def n_states(self) -> int:
        """Order n of A_g."""
        return self.a.shape[0]

    def matched_response(self, omega_rad: np.ndarray) -> np.ndarray:
        """G(e^{j omega}) = Cg (e^{j omega} I - Ag)^-1 bg at normalised frequencies, um/V.

        Parameters
        ----------
        omega_rad : ndarray, shape (k,)
            omega = 2 pi f Ts in rad per sample.

        Returns
        -------
        ndarray of complex, shape (k,)
        """
        w = np.atleast_1d(np.asarray(omega_rad, dtype=float))
        lam, v = np.linalg.eig(self.a)
        # Modal form: G(z) = sum_i (c v_i)(v^-1 b)_i / (z - lam_i); checked against a solve.
        cv = self.c @ v
        vb = np.linalg.solve(v, self.b.astype(complex))
        z = np.exp(1j * w)
        return (cv * vb / (z[:, None] - lam[None, :])).sum(axis=1)

    def spectral_radius(self) -> float:
        """max |eig(A_g)|."""
        return float(np.max(np.abs(np.linalg.eigvals(self.a))))


def build_loop(name: str) -> ClosedLoop:
    """(A_g, b_g, C_g) of the Section 5 (PID (13), Peng's linear part) or Section 6 loop.

    Parameters
    ----------
    name : str
        One of :data:`LOOP_NAMES`.

    Returns
    -------
    ClosedLoop
    """
    if name not in LOOP_NAMES:
        raise ValueError(f'loop must be one of {", ".join(LOOP_NAMES)}, got {name!r}')
    spec = LOOPS[name]
    phi, g0, g1, cp0 = spec.plant_model()
    n0 = phi.shape[0]
    # Plant with the delay state u(k-1) (zero column for the undelayed Section 5 plant).
    ap = np.zeros((n0 + 1, n0 + 1))
    ap[:n0, :n0] = phi
    ap[:n0, n0] = g1
    bp = np.concatenate([g0, [1.0]])
    cp = np.concatenate([cp0, [0.0]])
    ac, bc, cc, dc = controller_state_space(spec.controller())
    m = ac.shape[0]
    n = n0 + 1 + m
    a = np.zeros((n, n))
    a[:n0 + 1, :n0 + 1] = ap - dc * np.outer(bp, cp)
    a[:n0 + 1, n0 + 1:] = -np.outer(bp, cc)
    a[n0 + 1:, :n0 + 1] = np.outer(bc, cp)
    a[n0 + 1:, n0 + 1:] = ac
    b = np.concatenate([bp, np.zeros(m)])
    c = np.concatenate([cp, np.zeros(m)])
    return ClosedLoop(name=name, ts_s=spec.ts_s, a=a, b=b, c=c, n_plant=n0 + 1)


def law_sign(config: RbfConfig) -> float:
    """+1 for the weight law 'descent' (+Gamma s e), -1 for (6) as printed."""
    return 1.0 if config.law == 'descent' else -1.0


def addon_gain(config: RbfConfig, gamma_scale: float = 1.0) -> float:
    """Small-signal gain g = sum_i Gamma_ii s_i(0, 0)^2 of the add-on, V/um per sample
    (:func:`hdd_nn.baselines.rbf_small_signal_gain`, times ``gamma_scale``).

    Parameters
    ----------
    config : RbfConfig
        Node set and Gamma.
    gamma_scale : float
        Factor applied to every Gamma_ii.
    """
    return float(gamma_scale * rbf_small_signal_gain(config))


def with_addon(loop: ClosedLoop, gain: float, sigma: float, sign: float = 1.0) -> np.ndarray:
    """A_g with the linearised add-on appended: states [x_g, q], shape (n + 1, n + 1).

    ``x_g(k+1) = A_g x_g - b_g q``, ``q(k+1) = (1 - sigma) q + sign gain C_g x_g``.
    """
    n = loop.n_states
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = loop.a
    a[:n, n] = -loop.b
    a[n, :n] = sign * gain * loop.c
    a[n, n] = 1.0 - sigma
    return a


def spectral_radius(loop: ClosedLoop, gain: float, sigma: float, sign: float = 1.0) -> float:
    """Spectral radius of :func:`with_addon`."""
    return float(np.max(np.abs(np.linalg.eigvals(with_addon(loop, gain, sigma, sign)))))
