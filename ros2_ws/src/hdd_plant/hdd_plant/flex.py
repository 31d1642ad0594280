"""Actuator flexibility G_r of eq. (12): a cascade of five second-order sections.

G_r maps the pivot position y_bar (um) to the measured head position y (um). Its modes lie at
5.9 to 14 kHz, above the 5 kHz Nyquist frequency of the 10 kHz loop, so it is never discretised
from sampled values: it is driven exactly by a piecewise cubic Hermite input built from y_bar and
its derivative at the pivot integrator's sub-step nodes.

The cascade is realised section by section (never by multiplying the polynomials: that
realisation has a condition number ~1e10 and its discretisation blows up). Each section uses
states scaled to unit DC gain, so every block of the 10x10 system matrix is of size ~omega.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from hdd_common.statespace import series


@dataclass(frozen=True)
class Section:
    """One section (b2 s^2 + b1 s + b0) / (s^2 + a1 s + a0) of a cascade, s in rad/s.

    Parameters
    ----------
    b2, b1, b0 : float
        Numerator coefficients (b2 = b1 = 0 for a strictly proper section).
    a1, a0 : float
        Monic denominator coefficients; a0 > 0 (the squared natural frequency, rad^2/s^2).
    """

    b2: float
    b1: float
    b0: float
    a1: float
    a0: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.a0) and self.a0 > 0.0):
            raise ValueError(f'a0 must be positive and finite, got {self.a0!r}')

    def response(self, s: np.ndarray) -> np.ndarray:
        """Value of the section at complex frequencies ``s`` (any shape, rad/s)."""
        return (self.b2 * s**2 + self.b1 * s + self.b0) / (s**2 + self.a1 * s + self.a0)


#: The five sections of eq. (12), in the order printed (the last is strictly proper).
GR_SECTIONS: tuple[Section, ...] = (
    Section(0.8709, 1726.0, 1.369e9, 1480.0, 1.369e9),
    Section(0.9332, -805.8, 1.739e9, 125.1, 1.739e9),
    Section(1.072, 925.1, 1.997e9, 536.2, 1.997e9),
    Section(0.9594, 98.22, 2.514e9, 1805.0, 2.514e9),
    Section(0.0, 0.0, 7.877e9, 6212.0, 7.877e9),
)


def scaled_sections(sections: tuple[Section, ...], frequency_scales=(),
                    damping_scales=()) -> tuple[Section, ...]:
    """``sections`` of a drive whose modes sit elsewhere: section i at ``frequency_scales[i]``
    times its frequency, its pole damping ratio ``damping_scales[i]`` times its own.

    A frequency scale f maps s to s / f (poles and zeros move together, the DC gain stays):
    b1 -> f b1, b0 -> f^2 b0, a1 -> f a1, a0 -> f^2 a0. A damping scale g multiplies a1 (the
    pole pair's 2 zeta omega) and leaves the zeros. Empty scales: the sections as given (the
    very objects, so a nominal drive is bit for bit the printed one).

    Parameters
    ----------
    sections : tuple of Section
    frequency_scales, damping_scales : sequence of float
        Empty, or one positive factor per section.

    Returns
    -------
    tuple of Section
    """
    fs, gs = tuple(frequency_scales), tuple(damping_scales)
    for name, v in (('frequency_scales', fs), ('damping_scales', gs)):
        if v and (len(v) != len(sections) or not all(math.isfinite(x) and x > 0.0 for x in v)):
            raise ValueError(f'{name} must be empty or {len(sections)} positive factors, '
                             f'got {v!r}')
    if not fs and not gs:
        return tuple(sections)
    fs = fs or (1.0,) * len(sections)
    gs = gs or (1.0,) * len(sections)
    return tuple(Section(sec.b2, sec.b1 * f, sec.b0 * f * f, sec.a1 * f * g, sec.a0 * f * f)
                 for sec, f, g in zip(sections, fs, gs, strict=True))


def section_state_space(sec: Section) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Scaled state-space realisation of one section.

    With w = sqrt(a0): z1' = w z2, z2' = -w z1 - a1 z2 + w u, so z1 = w^2/den u and
    z2 = w s/den u both have unit gain scale; out = D u + C z.

    Parameters
    ----------
    sec : Section
        The section.

    Returns
    -------
    a : ndarray, shape (2, 2)
    b : ndarray, shape (2,)
    c : ndarray, shape (2,)
    d : float
    """
    w = math.sqrt(sec.a0)
    a = np.array([[0.0, w], [-w, -sec.a1]])
    b = np.array([0.0, w])
    c = np.array([(sec.b0 - sec.b2 * sec.a0) / sec.a0, (sec.b1 - sec.b2 * sec.a1) / w])
    return a, b, c, float(sec.b2)


def cascade_state_space(
    sections: tuple[Section, ...] = GR_SECTIONS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Series connection of ``sections`` (first section sees the input).

    Parameters
    ----------
    sections : tuple of Section
        Sections in signal order.

    Returns
    -------
    a : ndarray, shape (2m, 2m)
        Block lower-triangular system matrix (m = number of sections).
    b : ndarray, shape (2m,)
    c : ndarray, shape (2m,)
    d : float
        Direct feedthrough (0 when any section is strictly proper).
    """
    return series(section_state_space(sec) for sec in sections)


def frequency_response(f_hz, sections: tuple[Section, ...] = GR_SECTIONS) -> np.ndarray:
    """G_r(j 2 pi f) as the product of the sections evaluated directly.

    Parameters
    ----------
    f_hz : array_like
        Frequencies in Hz (any shape).
    sections : tuple of Section
        Sections in signal order.

    Returns
    -------
    ndarray of complex, same shape as ``f_hz``
    """
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    out = np.ones_like(s)
    for sec in sections:
        out = out * sec.response(s)
    return out


def state_space_frequency_response(
    f_hz, a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float
) -> np.ndarray:
    """c (sI - a)^-1 b + d at s = j 2 pi f.

    Parameters
    ----------
    f_hz : array_like
        Frequencies in Hz, shape (k,) or scalar.
    a, b, c, d
        Realisation as returned by :func:`cascade_state_space`.

    Returns
    -------
    ndarray of complex, shape (k,)
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    eye = np.eye(a.shape[0])
    return np.array(
        [c @ np.linalg.solve(2j * math.pi * fi * eye - a, b) + d for fi in f], dtype=complex)


def hermite_discretisation(
    a: np.ndarray, b: np.ndarray, h_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact step of x' = a x + b p(t) over [0, h] for a cubic Hermite input p.

    p is the cubic with p(0) = y0, p'(0) = v0, p(h) = y1, p'(h) = v1. The integrals of e^{a(h-t)}
    b t^j come from one augmented matrix exponential (a chain of four integrators generating the
    monomials), so the result is exact up to rounding for any h, including modes above Nyquist.

    Parameters
    ----------
    a : ndarray, shape (n, n)
    b : ndarray, shape (n,)
    h_s : float
        Step length in seconds.

    Returns
    -------
    phi : ndarray, shape (n, n)
        e^{a h}.
    g : ndarray, shape (n, 4)
        x(h) = phi x(0) + g @ [y0, v0, y1, v1] (units: state per um, and per um/s).
    """
    n = a.shape[0]
    # Normalised time sigma = t/h in [0, 1]; r0(sigma) = c0 + c1 sigma + c2 sigma^2/2 + ...
    m = np.zeros((n + 4, n + 4))
    m[:n, :n] = a * h_s
    m[:n, n] = b * h_s
    m[n, n + 1] = m[n + 1, n + 2] = m[n + 2, n + 3] = 1.0
    e = expm(m)
    phi = e[:n, :n]
    # Response to sigma^j is j! times the j-th augmented column.
    gam = e[:n, n:n + 4] * np.array([1.0, 1.0, 2.0, 6.0])
    # Hermite basis in sigma: H00 = 1-3s^2+2s^3, H10 = s-2s^2+s^3, H01 = 3s^2-2s^3, H11 = s^3-s^2.
    basis = np.array([
        [1.0, 0.0, -3.0, 2.0],
        [0.0, 1.0, -2.0, 1.0],
        [0.0, 0.0, 3.0, -2.0],
        [0.0, 0.0, -1.0, 1.0],
    ])
    g = gam @ basis.T
    g[:, 1] *= h_s
    g[:, 3] *= h_s
    return phi, g


def flex_matrix(sections: tuple[Section, ...], pieces_s) -> np.ndarray:
    """Matrix of one sample of G_r driven by cubic Hermite pieces of the given lengths.

    Parameters
    ----------
    sections : tuple of Section
        Strictly proper cascade (last section without s^2 and s terms).
    pieces_s : sequence of float, shape (m,)
        Lengths of the consecutive pieces, s (their sum is the sample period).

    Returns
    -------
    ndarray, shape (n + 1, n + 2 (m + 1))
        Maps ``[x(k), y_bar nodes (m+1), yd_bar nodes (m+1)]`` to ``[x(k+1), y(k+1)]``,
        the layout of :class:`FlexDiscretisation`; a copy of the one computed for these
        sections and pieces (a run builds its plant once per call of ``simulate``, and the
        matrix exponentials cost more than a short run's samples).
    """
    return _flex_matrix(tuple(sections), tuple(float(h) for h in pieces_s)).copy()


@functools.lru_cache(maxsize=256)
def _flex_matrix(sections: tuple[Section, ...], pieces_s: tuple[float, ...]) -> np.ndarray:
    a, b, c, d = cascade_state_space(sections)
    if d != 0.0:
        raise ValueError(f'the cascade must be strictly proper, got feedthrough {d!r}')
    n, m = a.shape[0], len(pieces_s)
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for h in pieces_s:
        if h not in cache:
            cache[h] = hermite_discretisation(a, b, float(h))
    gy = np.zeros((n, m + 1))
    gv = np.zeros((n, m + 1))
    # Piece i spans nodes i, i+1 and is propagated by the later pieces to the sample end.
    prop = np.eye(n)
    for i in range(m - 1, -1, -1):
        phi_h, g = cache[pieces_s[i]]
        pg = prop @ g
        gy[:, i] += pg[:, 0]
        gv[:, i] += pg[:, 1]
        gy[:, i + 1] += pg[:, 2]
        gv[:, i + 1] += pg[:, 3]
        prop = prop @ phi_h
    top = np.hstack([prop, gy, gv])
    out = np.vstack([top, c @ top])
    out.setflags(write=False)
    return out


class FlexDiscretisation:
    """G_r advanced by one sample of ``substeps`` equal Hermite pieces in one matrix product.

    Parameters
    ----------
    ts_s : float
        Sample period in seconds.
    substeps : int
        Number of equal sub-steps (Hermite pieces) per sample.
    sections : tuple of Section
        Sections in signal order (default: eq. (12)).

    Attributes
    ----------
    matrix : ndarray, shape (n + 1, n + 2 (substeps + 1))
        Maps ``[x(k), y_bar nodes, yd_bar nodes]`` to ``[x(k+1), y(k+1)]``; n = 2 * sections.
    c : ndarray, shape (n,)
        Output row, y = c x (+ d y_bar, d = 0 for eq. (12)).
    """

    def __init__(
        self, ts_s: float, substeps: int, sections: tuple[Section, ...] = GR_SECTIONS
    ) -> None:
        self.matrix = flex_matrix(sections, [ts_s / substeps] * substeps)
        self.n_states = self.matrix.shape[0] - 1
        self.substeps = substeps
        self.c = cascade_state_space(sections)[2]

    def advance(self, x: np.ndarray, y_nodes, v_nodes) -> tuple[np.ndarray, float]:
        """Advance the flexibility states by one sample.

        Parameters
        ----------
        x : ndarray, shape (n,)
            States at t_k.
        y_nodes, v_nodes : array_like, shape (substeps + 1,)
            Pivot position (um) and velocity (um/s) at the sub-step nodes t_k + i h.

        Returns
        -------
        x_next : ndarray, shape (n,)
            States at t_{k+1}.
        y_um : float
            Output y(k+1) in micrometres.
        """
        out = self.matrix @ np.concatenate([x, np.asarray(y_nodes, float),
                                            np.asarray(v_nodes, float)])
        return out[:-1], float(out[-1])
