"""Compiled kernels of the add-ons: the adaptive RBF (5), (6), (8) and the leaky integrator.

The references are :class:`hdd_nn.rbf.RbfCompensator` and
:class:`hdd_nn.baselines.LeakyIntegrator` (the nodes use them) and their batched twins in
:mod:`hdd_nn.batch`; these are their updates for numba (:mod:`hdd_common.jit`), the same
operations in the same order, bit for bit (``tests/core/test_kernels.py``). The disturbance
observer has no kernel: a batch with one runs on the Python engine
(:func:`hdd_studies.kernels.batch_plan` says so).

An add-on is a kind (:data:`NONE`, :data:`RBF`, :data:`LEAKY`), a parameter row and a state
row (padded to the batch's largest node count ``M``):

* RBF: parameters ``[1 - sigma, sign of the law, l, c_y (M), c_dy (M), sig_y^2 (M),
  sig_dy^2 (M), Gamma (M)]``, state ``[w(k+1) (M), w(k) (M), y(k-1), primed]``;
* leaky integrator: parameters ``[1 - sigma, g, 1]``, state ``[f_hat(k+1), f_hat(k)]``.

Units: y, d, centres and widths in um; u, f_hat and weights in V.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_common.jit import njit
from hdd_nn.baselines import LeakyIntegrator
from hdd_nn.batch import BatchLeakyIntegrator, BatchRbf
from hdd_nn.rbf import RbfCompensator

__all__ = ['LEAKY', 'NONE', 'RBF', 'addon_reset', 'addon_rows', 'addon_update',
           'batch_addon_rows', 'n_addon_state']

NONE = 0
RBF = 1
LEAKY = 2


def n_addon_state(m: int) -> int:
    """State length of a row padded to ``m`` nodes."""
    return 2 * m + 2


def _rbf_row(decay, sign, cy, cdy, sy2, sdy2, gamma, m_pad: int) -> np.ndarray:
    m = len(cy)
    row = np.zeros(3 + 5 * m_pad)
    row[0], row[1], row[2] = decay, sign, m
    for j, arr in enumerate((cy, cdy, sy2, sdy2, gamma)):
        row[3 + j * m_pad:3 + j * m_pad + m] = arr
    return row


def addon_rows(nn) -> tuple[int, np.ndarray, int]:
    """(kind, parameter row, node count) of one scalar add-on (None: no add-on); TypeError
    for a kind without a kernel."""
    if nn is None:
        return NONE, np.zeros(3), 1
    if isinstance(nn, RbfCompensator):
        cy, cdy, sy2, sdy2, g = (list(c) for c in zip(*nn._nodes, strict=True))
        return RBF, _rbf_row(nn._decay, nn._sign, cy, cdy, sy2, sdy2, g, nn.n_nodes), \
            nn.n_nodes
    if isinstance(nn, LeakyIntegrator):
        return LEAKY, np.array([nn._decay, nn._g, 1.0]), 1
    raise TypeError(f'no compiled kernel for the add-on {type(nn).__name__}')


def batch_addon_rows(nn, n_runs: int) -> tuple[int, np.ndarray, int]:
    """(kind, parameter rows (n_runs, p), padded node count) of a batched add-on (None: no
    add-on), from the very arrays the Python batch computes with; TypeError for a kind
    without a kernel (the disturbance observer, a batch of several kinds)."""
    if nn is None:
        return NONE, np.zeros((n_runs, 3)), 1
    if type(nn) is BatchRbf:
        m_pad = nn.n_nodes
        rows = np.zeros((n_runs, 3 + 5 * m_pad))
        rows[:, 0] = 1.0  # runs without an add-on: w stays 0, f_hat = 0 (l = 0 nodes)
        for g in nn._groups:
            for r, i in enumerate(g.rows.tolist()):
                rows[i] = _rbf_row(g.decay_col[r, 0], g.sign[r], g.cy[r], g.cdy[r], g.sy2[r],
                                   g.sdy2[r], g.gamma[r], m_pad)
        return RBF, rows, m_pad
    if type(nn) is BatchLeakyIntegrator:
        rows = np.zeros((n_runs, 3))
        rows[:, 0] = nn._decay
        rows[:, 1] = nn._g
        rows[:, 2] = 1.0
        return LEAKY, rows, 1
    raise TypeError(f'no compiled kernel for the batched add-on {type(nn).__name__}')


@njit
def addon_reset(st):
    """w(0) = 0 (f_hat(0) = 0), y(-1) := y(0) at the next update."""
    st[:] = 0.0


@njit
def addon_update(kind, prm, st, m_pad, y, d):
    """(u_NL(k), f_hat(k), ok) of one run; the state row advances in place.

    ``ok`` is False where the scalar add-on would raise (:class:`hdd_nn.rbf.NonFiniteError`:
    a non-finite input, estimate or updated weight); the state is then left as it was only
    for the input check, so the caller stops the run there.
    """
    if kind == NONE:
        return 0.0, 0.0, True
    if kind == LEAKY:
        f = st[0]
        f_new = prm[0] * f + prm[1] * (y - d)
        st[1] = f
        st[0] = f_new
        return -f, f, math.isfinite(f_new)
    if not (math.isfinite(y) and math.isfinite(d)):
        return 0.0, 0.0, False
    e = y - d
    dy = y - st[2 * m_pad] if st[2 * m_pad + 1] != 0.0 else 0.0
    decay = prm[0]
    ge = prm[1] * e
    m = int(prm[2])
    f_hat = 0.0
    w_sum = 0.0
    for j in range(m):
        a = e - prm[3 + j]
        b = dy - prm[3 + m_pad + j]
        si = math.exp(-(a * a) / prm[3 + 2 * m_pad + j]) * \
            math.exp(-(b * b) / prm[3 + 3 * m_pad + j])
        wi = st[j]
        f_hat += wi * si
        w_new = decay * wi + (prm[3 + 4 * m_pad + j] * si) * ge
        st[m_pad + j] = wi
        st[j] = w_new
        w_sum += w_new
    st[2 * m_pad] = y
    st[2 * m_pad + 1] = 1.0
    return -f_hat, f_hat, math.isfinite(f_hat) and math.isfinite(w_sum)
