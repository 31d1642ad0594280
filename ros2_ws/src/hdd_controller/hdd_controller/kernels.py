"""Compiled kernels of the linear controllers: the PID (13) and SOS cascades.

The reference is :mod:`hdd_controller.linear` (the nodes use it); these are its updates for
numba (:mod:`hdd_common.jit`), the same operations in the same order, bit for bit
(``tests/core/test_kernels.py``). A controller is a kind (:data:`PID` or :data:`SOS`), a
coefficient row and a state row, so a batch may give every run its own coefficients:

* PID: coefficients ``[k_p, k_d N / T_s, 1 / (N + 1), k_i T_s]``, state ``[e(k-1), x_D, x_I]``;
* SOS: coefficients ``[b0, b1, b2, a1, a2]`` per section (flattened), state two per section
  (direct form II transposed).

Units: y, d in um, u in V.
"""

from __future__ import annotations

import numpy as np

from hdd_common.jit import njit
from hdd_controller.linear import PidController, SosController

__all__ = ['PID', 'SOS', 'controller_rows', 'ctrl_reset', 'ctrl_update']

PID = 0
SOS = 1


def controller_rows(ctrl) -> tuple[int, np.ndarray, int]:
    """(kind, coefficient row, state length) of a :class:`PidController` or
    :class:`SosController`; TypeError for another controller (no kernel)."""
    if isinstance(ctrl, PidController):
        return PID, np.array([ctrl._kp, ctrl._kdn, ctrl._inv_n1, ctrl._kits]), 3
    if isinstance(ctrl, SosController):
        return SOS, np.array([c for row in ctrl._coef for c in row], dtype=float), \
            2 * len(ctrl._coef)
    raise TypeError(f'no compiled kernel for the controller {type(ctrl).__name__}')


@njit
def ctrl_reset(st):
    """Zero state (:meth:`PidController.reset`, :meth:`SosController.reset`)."""
    st[:] = 0.0


@njit
def ctrl_update(kind, coef, st, n_state, y, d):
    """u_L(k) = -C(z) (y - d), V; the state row ``st`` advances in place.

    ``n_state`` is the controller's state length (rows of a batch may be padded).
    """
    if kind == PID:
        e = y - d
        xd = (st[1] + coef[1] * (e - st[0])) * coef[2]
        xi = st[2] + coef[3] * e
        u = -(coef[0] * e + xd + xi)
        st[0] = e
        st[1] = xd
        st[2] = xi
        return u
    x = y - d
    j = 0
    c = 0
    while j < n_state:
        b0 = coef[c]
        b1 = coef[c + 1]
        b2 = coef[c + 2]
        a1 = coef[c + 3]
        a2 = coef[c + 4]
        out = b0 * x + st[j]
        st[j] = b1 * x - a1 * out + st[j + 1]
        st[j + 1] = b2 * x - a2 * out
        x = out
        j += 2
        c += 5
    return -x
