"""Single-input single-output state spaces: the series connection the plant's flexible modes
and the controllers' second-order sections both need."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

StateSpace = tuple[np.ndarray, np.ndarray, np.ndarray, float]
"""``(a, b, c, d)``: a shape (n, n), b and c shape (n,), d a float."""


def series(blocks: Iterable[StateSpace]) -> StateSpace:
    """The series connection of SISO blocks, the first one seeing the input.

    Parameters
    ----------
    blocks : iterable of (a, b, c, d)
        In signal order; each a of shape (n_i, n_i), b and c of shape (n_i,).

    Returns
    -------
    a : ndarray, shape (n, n)
        Block lower-triangular (n = sum of n_i); the states in block order.
    b, c : ndarray, shape (n,)
    d : float
        The product of the feedthroughs (1.0 for no blocks).
    """
    a = np.zeros((0, 0))
    b = np.zeros(0)
    c = np.zeros(0)
    d = 1.0
    for ai, bi, ci, di in blocks:
        n, m = a.shape[0], np.shape(ai)[0]
        a_new = np.zeros((n + m, n + m))
        a_new[:n, :n] = a
        a_new[n:, :n] = np.outer(bi, c)
        a_new[n:, n:] = ai
        a, b = a_new, np.concatenate([b, np.asarray(bi, dtype=float) * d])
        c, d = np.concatenate([di * c, np.asarray(ci, dtype=float)]), di * d
    return a, b, c, float(d)
