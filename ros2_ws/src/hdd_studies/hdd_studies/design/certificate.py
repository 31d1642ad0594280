"""Theorem 1's sufficient conditions for a loop and an add-on, checked two ways.

The derivation is in ``docs/certificate.md``. With gamma = lambda_max(Gamma) (V/um per sample),
l nodes, forgetting factor sigma and the law's sign s (+1 'descent', -1 (6) as printed), the
appendix's conditions (26) are, after one Schur complement, the matrix inequality in P > 0

    [[(1+d1) A'PA - (1-d3) P + gamma l/(1-sigma) C'C,   sqrt(l) (A'Pb - s C')],
     [*,                     (1+d2) l b'Pb - (sigma-d3)/gamma]]  < 0,          (LMI)

for some slack d1, d2 > 0, 0 < d3 < sigma (the paper's (23)-(26) with s's <= l; the paper's
printed law gives s = -1). (A, b, C) = (A_g, b_g, C_g tilde) of
:mod:`hdd_studies.design.loops`. With
H(z) = gamma l C (zI - A)^-1 b, the discrete KYP lemma turns the slack-free inequality into

    |H(e^jw)|^2 / (1 - sigma) - 2 s Re H(e^jw) - sigma < 0   for all w in [0, pi],   (FDI)

a circle condition on the matched transfer from u_NL + f to y. :func:`lmi_certified` solves
(LMI) with cvxpy + Clarabel for given slacks; :func:`fdi_certified` checks (FDI) on a dense
grid. (FDI) is the limit of (LMI) for vanishing slack, so (LMI) certifies a subset of (FDI);
the two agree away from the boundary (``tests/studies/test_certificate.py``).

Closed forms from (FDI): for each w the inequality is a quadratic in gamma (and in sigma), so
the largest certified gamma and the smallest certified sigma are extrema over w of its roots.

Ultimate bound (21): with c = sigma w*' Gamma^-1 w* + (d1 d2 + d1 + d2)/(d1 d2) b'Pb eps^2,
V(k) -> V_inf <= c / d3, |y| <= sqrt(V_inf C P^-1 C'), |w_tilde| <= sqrt(gamma V_inf); w* and
eps come from a least-squares fit of f on s(Phi) over a recorded run (:func:`fit_ideal_weights`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from hdd_nn.rbf import RbfConfig
from hdd_studies.design.loops import ClosedLoop, law_sign, with_addon

__all__ = ['FitResult', 'LmiResult', 'balanced', 'certify', 'fdi_certified', 'fdi_margin',
           'fit_ideal_weights', 'frequency_grid', 'linear_stability_gain_limit',
           'lmi_certified', 'max_certified_gamma', 'min_certified_sigma', 'rbf_basis',
           'reference_run', 'ultimate_bound']

#: Strictness margin of the SDP: the scaled LMI must be <= -LMI_MARGIN I.
LMI_MARGIN = 1e-7


def _check(gamma: float, sigma: float, n_nodes: int) -> None:
    if not (math.isfinite(gamma) and gamma > 0.0):
        raise ValueError(f'gamma must be positive and finite, got {gamma!r}')
    if not (math.isfinite(sigma) and 0.0 < sigma < 1.0):
        raise ValueError(f'sigma must lie in (0, 1), got {sigma!r}')
    if int(n_nodes) != n_nodes or n_nodes < 1:
        raise ValueError(f'n_nodes must be an integer >= 1, got {n_nodes!r}')


def frequency_grid(loop: ClosedLoop, n: int = 16384) -> np.ndarray:
    """Normalised frequencies w in [0, pi] (rad/sample): a uniform grid plus, around every pole
    angle of A_g, a fine local grid (lightly damped modes have narrow peaks), sorted."""
    lam = np.linalg.eigvals(loop.a)
    base = np.linspace(0.0, math.pi, int(n))
    extra = []
    for z in lam:
        th = abs(float(np.angle(z)))
        width = max(1e-6, 4.0 * (1.0 - min(abs(z), 1.0)))
        extra.append(np.clip(th + width * np.linspace(-1.0, 1.0, 81), 0.0, math.pi))
    return np.unique(np.concatenate([base, *extra]))


def fdi_margin(loop: ClosedLoop, gamma: float, sigma: float, n_nodes: int, sign: float,
               omega: np.ndarray | None = None) -> float:
    """max over w of |H|^2/(1-sigma) - 2 s Re H - sigma (< 0 certifies), dimensionless."""
    _check(gamma, sigma, n_nodes)
    w = frequency_grid(loop) if omega is None else omega
    h = gamma * n_nodes * loop.matched_response(w)
    return float(np.max(np.abs(h) ** 2 / (1.0 - sigma) - 2.0 * sign * h.real - sigma))


def fdi_certified(loop: ClosedLoop, gamma: float, sigma: float, n_nodes: int,
                  sign: float) -> bool:
    """(FDI) holds and A_g is Schur stable (the theorem needs A_g'PA_g - P < 0)."""
    return loop.spectral_radius() < 1.0 and fdi_margin(loop, gamma, sigma, n_nodes,
                                                       sign) < 0.0


def max_certified_gamma(loop: ClosedLoop, sigma: float, n_nodes: int, sign: float,
                        omega: np.ndarray | None = None) -> float:
    """Largest lambda_max(Gamma) that (FDI) certifies for this sigma and l, V/um per sample.

    Per w, a gamma^2 - 2 s l Re G gamma - sigma < 0 with a = l^2 |G|^2 / (1 - sigma) holds
    exactly for gamma below its positive root; the answer is the smallest root over w.
    """
    _check(1.0, sigma, n_nodes)
    if loop.spectral_radius() >= 1.0:
        return 0.0
    w = frequency_grid(loop) if omega is None else omega
    g = loop.matched_response(w)
    a = n_nodes ** 2 * np.abs(g) ** 2 / (1.0 - sigma)
    bb = -2.0 * sign * n_nodes * g.real
    with np.errstate(divide='ignore', invalid='ignore'):
        root = np.where(a > 0.0, (-bb + np.sqrt(bb * bb + 4.0 * a * sigma)) / (2.0 * a),
                        np.where(bb > 0.0, sigma / bb, np.inf))
    return float(np.min(root))


def min_certified_sigma(loop: ClosedLoop, gamma: float, n_nodes: int, sign: float,
                        omega: np.ndarray | None = None) -> float | None:
    """Smallest sigma in (0, 1) that (FDI) certifies for this gamma and l (None if none).

    Per w, (sigma + B)(1 - sigma) > A (A = |H|^2, B = 2 s Re H) is sigma^2 - (1 - B) sigma +
    (A - B) < 0: sigma between two roots. The certified set is the intersection over w.
    """
    _check(gamma, 0.5, n_nodes)
    if loop.spectral_radius() >= 1.0:
        return None
    w = frequency_grid(loop) if omega is None else omega
    h = gamma * n_nodes * loop.matched_response(w)
    a_ = np.abs(h) ** 2
    b_ = 2.0 * sign * h.real
    disc = (1.0 - b_) ** 2 - 4.0 * (a_ - b_)
    if np.any(disc <= 0.0):
        return None
    sq = np.sqrt(disc)
    lo = float(np.max((1.0 - b_ - sq) / 2.0))
    hi = float(np.min((1.0 - b_ + sq) / 2.0))
    lo = max(lo, 0.0)
    hi = min(hi, 1.0)
    if lo >= hi:
        return None
    # The open interval's lower end: the smallest sigma with margin is just above it.
    return lo if lo > 0.0 else float(np.nextafter(0.0, 1.0))


def linear_stability_gain_limit(loop: ClosedLoop, sigma: float, sign: float,
                                g_max: float = 1e6) -> float:
    """Largest small-signal add-on gain g (V/um per sample) with the linearised loop stable.

    The first g at which a pole of :func:`~hdd_studies.design.loops.with_addon` leaves the unit
    circle
    (bracketed on a log grid from 1e-12 up, then bisected to 1e-6 relative); ``inf`` if none
    below ``g_max``, 0 if the loop is unstable already.
    """
    def rho(g: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(with_addon(loop, g, sigma, sign)))))

    if loop.spectral_radius() >= 1.0:
        return 0.0
    grid = np.geomspace(1e-12, g_max, 200)
    lo = 0.0
    for g in grid:
        if rho(float(g)) >= 1.0:
            hi = float(g)
            break
        lo = float(g)
    else:
        return math.inf
    while hi - lo > 1e-6 * hi:
        mid = 0.5 * (lo + hi)
        if rho(mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return lo


# --------------------------------------------------------------------------------------------
# The matrix inequality
# --------------------------------------------------------------------------------------------

def balanced(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
    """Balanced realisation (T^-1 A T, T^-1 b, c T, T) of a Schur-stable (A, b, c).

    The raw realisation mixes um and um/s states and a plant gain of 2.35e8 um/s^2/V; the SDP
    solver needs states of comparable size. Gramian directions below 1e-14 of the largest are
    floored (they leave x' P x unchanged to that order).
    """
    wc = linalg.solve_discrete_lyapunov(a, np.outer(b, b))
    wo = linalg.solve_discrete_lyapunov(a.T, np.outer(c, c))
    sc, uc = np.linalg.eigh(0.5 * (wc + wc.T))
    sc = np.maximum(sc, 1e-14 * sc.max())
    r = uc * np.sqrt(sc)
    m = r.T @ wo @ r
    so, uo = np.linalg.eigh(0.5 * (m + m.T))
    so = np.maximum(so, 1e-14 * so.max())
    t = r @ uo / so ** 0.25
    ti = np.linalg.inv(t)
    return ti @ a @ t, ti @ b, c @ t, t


@dataclass(frozen=True)
class LmiResult:
    """Outcome of one SDP.

    Parameters
    ----------
    feasible : bool
        The solver found P with the LMI <= -LMI_MARGIN I.
    status : str
        cvxpy status.
    p : ndarray or None, shape (n, n)
        P in balanced coordinates (see ``coords``), None when infeasible.
    coords : tuple
        (A, b, C) in the coordinates of ``p``.
    deltas : tuple of float
        (d1, d2, d3).
    """

    feasible: bool
    status: str
    p: np.ndarray | None
    coords: tuple
    deltas: tuple[float, float, float]


def lmi_certified(loop: ClosedLoop, gamma: float, sigma: float, n_nodes: int, sign: float,
                  deltas: tuple[float, float, float] | None = None,
                  objective: tuple[float, float] | None = None) -> LmiResult:
    """Solve (LMI) for P with cvxpy and Clarabel.

    Parameters
    ----------
    loop : ClosedLoop
    gamma, sigma : float
        lambda_max(Gamma) (V/um per sample) and the forgetting factor.
    n_nodes : int
        l.
    sign : float
        Law sign s.
    deltas : tuple, optional
        (d1, d2, d3); default (1e-6, 1e-6, 1e-6 sigma), close to (FDI).
    objective : tuple, optional
        (weight of b'Pb, weight of C P^-1 C'), both in the normalised variable Q = gamma l P;
        default: feasibility only.

    Returns
    -------
    LmiResult
    """
    import cvxpy as cp

    _check(gamma, sigma, n_nodes)
    d1, d2, d3 = deltas if deltas is not None else (1e-6, 1e-6, 1e-6 * sigma)
    if not (d1 > 0.0 and d2 > 0.0 and 0.0 < d3 < sigma):
        raise ValueError(f'need d1, d2 > 0 and 0 < d3 < sigma, got {(d1, d2, d3)!r}')
    if loop.spectral_radius() >= 1.0:
        return LmiResult(False, 'A_g not Schur stable', None, (), (d1, d2, d3))
    ct = gamma * n_nodes * loop.c
    a, b, c, _ = balanced(loop.a, loop.b, ct)
    n = a.shape[0]
    q = cp.Variable((n, n), symmetric=True)
    bc = b[:, None]
    cc = c[None, :]
    m11 = (1.0 + d1) * a.T @ q @ a - (1.0 - d3) * q + (cc.T @ cc) / (1.0 - sigma)
    m12 = a.T @ q @ bc - sign * cc.T
    m22 = (1.0 + d2) * (bc.T @ q @ bc) - (sigma - d3)
    m = cp.bmat([[m11, m12], [m12.T, m22]]) / sigma
    ms = 0.5 * (m + m.T)
    cons = [ms << -LMI_MARGIN * np.eye(n + 1), q >> LMI_MARGIN * np.eye(n)]
    if objective is None:
        obj = cp.Minimize(0)
    else:
        wb, wc = objective
        t = cp.Variable()
        cons.append(cp.bmat([[q, cc.T], [cc, cp.reshape(t, (1, 1), order='C')]]) >> 0)
        obj = cp.Minimize(wb * (bc.T @ q @ bc)[0, 0] + wc * t)
    prob = cp.Problem(obj, cons)
    try:
        with warnings.catch_warnings():
            # 'Solution may be inaccurate': the eigenvalue check below decides.
            warnings.simplefilter('ignore', UserWarning)
            prob.solve(solver=cp.CLARABEL)
    except cp.SolverError as exc:
        return LmiResult(False, f'solver error: {exc}', None, (a, b, c), (d1, d2, d3))
    ok = prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and q.value is not None
    p = None
    if ok:
        qv = 0.5 * (q.value + q.value.T)
        mv = _lmi_value(a, b, c, qv, sigma, sign, d1, d2, d3)
        # Check the solver's answer independently (eigenvalues, not the solver's tolerance).
        ok = bool(np.max(np.linalg.eigvalsh(mv)) < 0.0
                  and np.min(np.linalg.eigvalsh(qv)) > 0.0)
        p = qv / (gamma * n_nodes) if ok else None
    cl = gamma * n_nodes
    return LmiResult(ok, str(prob.status), p, (a, b, c / cl), (d1, d2, d3))


def _lmi_value(a, b, c, q, sigma, sign, d1, d2, d3) -> np.ndarray:
    m11 = (1.0 + d1) * a.T @ q @ a - (1.0 - d3) * q + np.outer(c, c) / (1.0 - sigma)
    m12 = a.T @ q @ b - sign * c
    m22 = (1.0 + d2) * b @ q @ b - (sigma - d3)
    return np.block([[m11, m12[:, None]], [m12[None, :], np.array([[m22]])]]) / sigma


# --------------------------------------------------------------------------------------------
# Ideal weights and the ultimate bound
# --------------------------------------------------------------------------------------------

def rbf_basis(config: RbfConfig, e_um: np.ndarray, dy_um: np.ndarray) -> np.ndarray:
    """s(Phi_k) of (8) for every sample, shape (k, l)."""
    a = np.asarray(e_um, dtype=float)[:, None] - np.asarray(config.centers_y_um)
    b = np.asarray(dy_um, dtype=float)[:, None] - np.asarray(config.centers_dy_um)
    return (np.exp(-(a * a) / np.square(config.widths_y_um))
            * np.exp(-(b * b) / np.square(config.widths_dy_um)))


@dataclass(frozen=True)
class FitResult:
    """Least-squares ideal weights w* of (4) over a recorded run.

    Parameters
    ----------
    w_star_v : tuple of float, shape (l,)
        w*, V.
    eps_bound_v : float
        max |f - w*' s| over the run, V (the approximation error bound eps of (4)).
    eps_rms_v : float
        RMS of the residual, V.
    region_e_um : float
        max |y - d| over the run: the approximation is trusted for |y - d| up to this, um.
    region_dy_um : float
        max |y(k) - y(k-1)| over the run, um.
    n_samples : int
        Samples used.
    """

    w_star_v: tuple[float, ...]
    eps_bound_v: float
    eps_rms_v: float
    region_e_um: float
    region_dy_um: float
    n_samples: int

    def __post_init__(self) -> None:
        for name in ('eps_bound_v', 'eps_rms_v', 'region_e_um', 'region_dy_um'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {v!r}')
        if self.n_samples < len(self.w_star_v):
            raise ValueError(f'need at least {len(self.w_star_v)} samples, got '
                             f'{self.n_samples}')


def fit_ideal_weights(config: RbfConfig, y_um: np.ndarray, d_um: np.ndarray,
                      f_v: np.ndarray, skip: int = 0) -> FitResult:
    """w* = argmin sum (f(k) - w' s(Phi_k))^2 over a run (y, d, true f of each interval).

    Parameters
    ----------
    config : RbfConfig
        The node set.
    y_um, d_um : ndarray, shape (k,)
        Measured output and demand, um.
    f_v : ndarray, shape (k,)
        The matched disturbance of each interval, V (the trace's ``f_true``).
    skip : int
        Leading samples to drop.

    Returns
    -------
    FitResult
    """
    y = np.asarray(y_um, dtype=float)
    d = np.asarray(d_um, dtype=float)
    f = np.asarray(f_v, dtype=float)
    if not (y.shape == d.shape == f.shape and y.ndim == 1):
        raise ValueError(f'y, d and f must be equal 1-D arrays, got {y.shape}, {d.shape}, '
                         f'{f.shape}')
    dy = np.concatenate([[0.0], np.diff(y)])
    e = y - d
    sl = slice(int(skip), None)
    s = rbf_basis(config, e[sl], dy[sl])
    w, *_ = np.linalg.lstsq(s, f[sl], rcond=None)
    r = f[sl] - s @ w
    return FitResult(tuple(float(x) for x in w), float(np.max(np.abs(r))),
                     float(np.sqrt(np.mean(r * r))), float(np.max(np.abs(e[sl]))),
                     float(np.max(np.abs(dy[sl]))), int(s.shape[0]))


def ultimate_bound(loop: ClosedLoop, config: RbfConfig, fit: FitResult,
                   gamma_scale: float = 1.0, sigma: float | None = None) -> dict | None:
    """The ultimate bounds of (21) on |y| and |w_tilde|, best over a small slack grid.

    Returns None when (LMI) is infeasible for every slack tried. Otherwise a dict with
    ``y_um``, ``w_tilde_v``, ``v_inf``, ``deltas``, and ``inside_region`` (the |y| bound and
    twice it for |y(k) - y(k-1)| lie inside the fitted run's region, where (4) was checked).
    """
    sig = config.sigma if sigma is None else float(sigma)
    gam = np.asarray(config.gamma) * gamma_scale
    gmax = float(gam.max())
    l_ = config.n_nodes
    sign = law_sign(config)
    ws = np.asarray(fit.w_star_v)
    best = None
    # (1 + d1) A'PA - (1 - d3) P < 0 needs (1 + d1) rho(A)^2 < 1: d1 is a fraction of that room.
    d1 = 0.5 * (1.0 / loop.spectral_radius() ** 2 - 1.0)
    for d2 in (0.1, 1.0):
        for f3 in (0.1,):
            for wb in (1.0,):
                d3 = f3 * sig
                res = lmi_certified(loop, gmax, sig, l_, sign, (d1, d2, d3), (wb, 1.0))
                if not res.feasible:
                    continue
                a, b, c = res.coords
                p = res.p
                kappa = (d1 * d2 + d1 + d2) / (d1 * d2)
                cst = sig * float(np.sum(ws * ws / gam)) + kappa * float(b @ p @ b) \
                    * fit.eps_bound_v ** 2
                v_inf = cst / d3
                y_b = math.sqrt(v_inf * float(c @ np.linalg.solve(p, c)))
                if best is None or y_b < best['y_um']:
                    best = {'y_um': y_b, 'w_tilde_v': math.sqrt(gmax * v_inf),
                            'v_inf': v_inf, 'deltas': [d1, d2, d3]}
    if best is not None:
        best['inside_region'] = bool(best['y_um'] <= fit.region_e_um
                                     and 2.0 * best['y_um'] <= fit.region_dy_um)
    return best



# --------------------------------------------------------------------------------------------
# One verdict
# --------------------------------------------------------------------------------------------

def reference_run(loop_name: str, config: RbfConfig) -> tuple[np.ndarray, ...]:
    """An in-process run of the loop with the add-on, for the ideal-weight fit.

    Section 5: :func:`~hdd_studies.section5.loop.simulate` of a 1 um step (60 ms, full f_V).
    Section 6:
    :func:`hdd_studies.spinstand.loops.stepwise_run` of a 0.5 um step (50 ms, every disturbance on;
    f_true excludes windage).

    Returns
    -------
    y_um, d_um, f_v : ndarray, shape (k,)
    """
    if loop_name == 'section5':
        from hdd_common.scenario import StepScenario
        from hdd_studies.section5.loop import simulate
        tr = simulate(StepScenario(amplitude_um=1.0, duration_s=0.06), nn_config=config)
    else:
        from hdd_plant.spinstand import SPINSTAND_TS_S, SpinStandScenario
        from hdd_studies.spinstand.loops import stepwise_run
        sc = SpinStandScenario(demand='step', amplitude_um=0.5, duration_s=0.05,
                               ts_s=SPINSTAND_TS_S, step_time_s=0.001)
        tr = stepwise_run('section6', sc, nn=config)
    return tr.y, tr.d, tr.f_true


def certify(loop: ClosedLoop, config: RbfConfig, sigma: float | None = None,
            fit: FitResult | None = None, lmi: bool = True) -> dict:
    """Theorem 1's verdict for one loop and add-on, with the design limits around it.

    Parameters
    ----------
    loop : ClosedLoop
    config : RbfConfig
        Node set, Gamma (its largest entry is lambda_max), sigma and law.
    sigma : float, optional
        Overrides ``config.sigma``.
    fit : FitResult, optional
        Ideal weights and eps for the ultimate bound (no bound without it).
    lmi : bool
        Solve the SDPs (False: the frequency-domain test only).

    Returns
    -------
    dict
        JSON-ready; keys documented in docs/certificate.md.
    """
    sig = config.sigma if sigma is None else float(sigma)
    gamma = float(max(config.gamma))
    l_ = config.n_nodes
    sign = law_sign(config)
    from hdd_studies.design.loops import addon_gain
    g_small = addon_gain(config)
    fdi = fdi_certified(loop, gamma, sig, l_, sign)
    gmax = max_certified_gamma(loop, sig, l_, sign)
    out = {
        'loop': loop.name, 'nn': config.name, 'law': config.law, 'n_nodes': l_,
        'gamma_max_v_per_um': gamma, 'sigma': sig, 'ts_s': loop.ts_s,
        'closed_loop_spectral_radius': loop.spectral_radius(),
        'fdi_margin': fdi_margin(loop, gamma, sig, l_, sign),
        'certified_fdi': fdi,
        'max_certified_gamma': gmax,
        'gamma_over_max_certified': gamma / gmax if gmax > 0.0 else math.inf,
        'min_certified_sigma': min_certified_sigma(loop, gamma, l_, sign),
        'addon_small_signal_gain': g_small,
        'linear_stability_gain_limit': linear_stability_gain_limit(loop, sig, sign),
        'spectral_radius_with_addon': float(np.max(np.abs(np.linalg.eigvals(
            with_addon(loop, g_small, sig, sign))))),
    }
    if lmi:
        res = lmi_certified(loop, gamma, sig, l_, sign)
        out['certified_lmi'] = res.feasible
        out['lmi_status'] = res.status
        out['certified'] = res.feasible
        out['lmi_agrees_with_fdi'] = res.feasible == fdi
        if gmax > 0.0:
            out['lmi_at_0.9_max_certified_gamma'] = lmi_certified(
                loop, 0.9 * gmax, sig, l_, sign).feasible
            out['lmi_at_1.1_max_certified_gamma'] = lmi_certified(
                loop, 1.1 * gmax, sig, l_, sign).feasible
    else:
        out['certified'] = fdi
    out['ultimate_bound_y_um'] = None
    out['ultimate_bound_w_tilde_v'] = None
    out['bound_inside_region'] = None
    if fit is not None:
        out['fit'] = {'w_star_v': list(fit.w_star_v), 'eps_bound_v': fit.eps_bound_v,
                      'eps_rms_v': fit.eps_rms_v, 'region_e_um': fit.region_e_um,
                      'region_dy_um': fit.region_dy_um, 'n_samples': fit.n_samples}
        if out['certified'] and lmi:
            b = ultimate_bound(loop, config, fit, sigma=sig)
            if b is not None:
                out['ultimate_bound_y_um'] = b['y_um']
                out['ultimate_bound_w_tilde_v'] = b['w_tilde_v']
                out['bound_inside_region'] = b['inside_region']
                out['bound_deltas'] = b['deltas']
        if lmi and gmax > 0.0:
            # What the theorem gives where it does apply: Gamma scaled to half the limit.
            scale = 0.5 * gmax / gamma
            b = ultimate_bound(loop, config, fit, gamma_scale=scale, sigma=sig)
            out['at_half_max_certified_gamma'] = None if b is None else {
                'gamma_scale': scale, 'ultimate_bound_y_um': b['y_um'],
                'ultimate_bound_w_tilde_v': b['w_tilde_v'],
                'bound_inside_region': b['inside_region']}
    return out
