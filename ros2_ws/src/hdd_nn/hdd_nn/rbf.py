"""Adaptive Gaussian RBF add-on compensator, eqs. (5), (6) and (8) of the paper.

Per sample k, with e(k) = y(k) - d and Phi_k = [y(k) - d, y(k) - y(k-1)]:

* basis (8): ``s_i = exp(-(e - c_y,i)^2 / sig_y,i^2) * exp(-(dy - c_dy,i)^2 / sig_dy,i^2)``
* estimate and control (5): ``f_hat(k) = w(k)' s(Phi_k)``, ``u_NL(k) = -f_hat(k)``
* weight law (6): ``w(k+1) = (1 - sigma) w(k) + Gamma s(Phi_k) e(k)`` (law ``'descent'``), or
  ``w(k+1) = (1 - sigma) w(k) - Gamma s(Phi_k) e(k)`` (law ``'printed'``, (6) as printed).

The default is ``'descent'``: with this project's loop (positive plant gain, u_L = -C(y - d),
u_NL = -f_hat) it is the gradient-descent direction on e^2 and drives f_hat towards the matched
disturbance f_V; the printed sign drives it away (see ``docs/nn.md``). Units: y, d, centres and
widths in um; u, f_hat and the weights in V; Gamma in V/um per sample; sigma per sample.
No ROS imports here (the node lives in ``nn_node``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hdd_common.registry import NO_ADDON

__all__ = [
    'CONFIG_NAMES',
    'DEFAULT_READING',
    'INPUT_UNITS',
    'LAWS',
    'NO_NN',
    'NonFiniteError',
    'PAPER_SIM_GAMMA',
    'PAPER_SIM_TS_S',
    'PER_NODE_FIELDS',
    'READINGS',
    'RbfCompensator',
    'RbfConfig',
    'S5_CONFIGS',
    'TABLE1_NODES',
    'TABLE1_SIGMA',
    'TABLE1_TS_S',
    'TABLE1_WIDTH_DY_UM',
    'TABLE1_WIDTH_Y_UM',
    'TABLE2_NODE_SETS',
    'WIDTH_READINGS',
    'named_config',
    'resolve_config',
    's5_config',
    'table1_config',
]

LAWS = ('descent', 'printed')
"""Weight-law directions: ``'descent'`` (+Gamma s e, default) and ``'printed'`` (eq. (6))."""

# Above this many nodes numpy beats the pure-Python loop (measured crossover about 40 nodes).
_VECTORISE_ABOVE = 40


class NonFiniteError(ArithmeticError):
    """A non-finite input, estimate or weight; raised instead of passing it on."""


def _float_tuple(name: str, values) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        raise ValueError(f'{name} must be a sequence of numbers, got {values!r}')
    out = []
    for i, v in enumerate(values):
        if type(v) is not float:  # the common case skips the (slow) abstract checks
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f'{name}[{i}] must be a real number, got {v!r}')
            v = float(v)
        if not math.isfinite(v):
            raise ValueError(f'{name}[{i}] must be finite, got {v!r}')
        out.append(v)
    return tuple(out)


PER_NODE_FIELDS = ('centers_y_um', 'centers_dy_um', 'widths_y_um', 'widths_dy_um', 'gamma')
"""The per-node fields of an :class:`RbfConfig`, one value per node each."""


@dataclass(frozen=True)
class RbfConfig:
    """Node set and adaptation parameters of the RBF compensator.

    All per-node fields are tuples of the same length l >= 1 (sequences are converted).

    Parameters
    ----------
    centers_y_um : tuple of float, shape (l,)
        Centres c_y,i of the position-error coordinate y - d, um.
    centers_dy_um : tuple of float, shape (l,)
        Centres c_dy,i of the increment y(k) - y(k-1), um.
    widths_y_um : tuple of float, shape (l,)
        Widths sig_y,i (> 0) in (8), um.
    widths_dy_um : tuple of float, shape (l,)
        Widths sig_dy,i (> 0) in (8), um.
    gamma : tuple of float, shape (l,)
        Diagonal of Gamma (> 0), V/um per sample.
    sigma : float
        Forgetting factor per sample, 0 < sigma < 1.
    law : str
        ``'descent'`` (default) or ``'printed'``, see :data:`LAWS`.
    name : str
        Label for logs and bags.
    ts_s : float or None
        Sample period the per-sample gamma and sigma were chosen for, s (informative; None if
        not tied to one). Callers should check it against their loop.
    width_reading : str
        Which reading of Table 1's printed widths produced ``widths_*_um``: one of
        :data:`WIDTH_READINGS`, or ``''`` (not a Table 1 reading, e.g. Section 5). A label for
        logs and bags; the numbers above are what the compensator uses.
    input_unit : str
        Unit the paper's unitless numbers (widths, Gamma) are read in, :data:`INPUT_UNITS`:
        ``'um'`` or ``'ldv-volt'`` (the LDV signal at 2 um/V; the um fields above are already
        converted). A label; the loop reads the controller's input unit from it.
    """

    kind: ClassVar[str] = 'rbf'
    """The add-on kind (registry name, :mod:`hdd_nn.parts`)."""

    centers_y_um: tuple[float, ...]
    centers_dy_um: tuple[float, ...]
    widths_y_um: tuple[float, ...]
    widths_dy_um: tuple[float, ...]
    gamma: tuple[float, ...]
    sigma: float
    law: str = 'descent'
    name: str = ''
    ts_s: float | None = None
    width_reading: str = ''
    input_unit: str = 'um'

    def __post_init__(self) -> None:
        per_node = PER_NODE_FIELDS
        for field in per_node:
            object.__setattr__(self, field, _float_tuple(field, getattr(self, field)))
        lengths = {field: len(getattr(self, field)) for field in per_node}
        if len(set(lengths.values())) != 1 or lengths['gamma'] < 1:
            # Name the odd one out first (the one the message is about): the fields whose
            # length differs from the most common one.
            counts = [list(lengths.values()).count(n) for n in lengths.values()]
            common = list(lengths.values())[counts.index(max(counts))]
            odd = sorted(lengths, key=lambda f: lengths[f] == common)
            listed = ', '.join(f'{k}={lengths[k]}' for k in odd)
            raise ValueError(f'per-node fields must have equal lengths >= 1, got {listed}')
        for field in ('widths_y_um', 'widths_dy_um', 'gamma'):
            for i, v in enumerate(getattr(self, field)):
                if v <= 0.0:
                    raise ValueError(f'{field}[{i}] must be positive, got {v!r}')
        sigma = self.sigma
        if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.floating)):
            raise ValueError(f'sigma must be a real number, got {sigma!r}')
        if not (math.isfinite(sigma) and 0.0 < sigma < 1.0):
            raise ValueError(f'sigma must lie in (0, 1), got {sigma!r}')
        object.__setattr__(self, 'sigma', float(sigma))
        if self.law not in LAWS:
            raise ValueError(f'law must be one of {", ".join(LAWS)}, got {self.law!r}')
        if not isinstance(self.name, str):
            raise ValueError(f'name must be a string, got {self.name!r}')
        if self.ts_s is not None:
            ts = self.ts_s
            if (isinstance(ts, bool) or not isinstance(ts, (int, float, np.floating))
                    or not math.isfinite(ts) or ts <= 0.0):
                raise ValueError(f'ts_s must be positive and finite or None, got {ts!r}')
            object.__setattr__(self, 'ts_s', float(ts))
        if self.width_reading != '' and self.width_reading not in WIDTH_READINGS:
            raise ValueError(f'width_reading must be empty or one of '
                             f'{", ".join(WIDTH_READINGS)}, got {self.width_reading!r}')
        if self.input_unit not in INPUT_UNITS:
            raise ValueError(f'input_unit must be one of {", ".join(INPUT_UNITS)}, '
                             f'got {self.input_unit!r}')

    @property
    def n_nodes(self) -> int:
        """Number of nodes l."""
        return len(self.gamma)


class RbfCompensator:
    """The adaptive compensator u_NL = -w' s(Phi_k) with weight law (6).

    Parameters
    ----------
    config : RbfConfig
        Nodes and adaptation parameters.
    vectorised : bool or None
        Use numpy for the per-node work. None (default) picks pure-Python floats for small node
        sets (faster at 3-9 nodes) and numpy above a few dozen nodes. Both give the same
        results up to rounding.

    Notes
    -----
    ``update`` validates before it commits: on :class:`NonFiniteError` the weights and the
    stored previous sample are left as they were.
    """

    def __init__(self, config: RbfConfig, vectorised: bool | None = None) -> None:
        if not isinstance(config, RbfConfig):
            raise TypeError(f'config must be an RbfConfig, got {type(config).__name__}')
        self.config = config
        self.n_nodes = config.n_nodes
        self._decay = 1.0 - config.sigma
        self._sign = 1.0 if config.law == 'descent' else -1.0
        self._vectorised = (self.n_nodes > _VECTORISE_ABOVE) if vectorised is None \
            else bool(vectorised)
        sy2 = [w * w for w in config.widths_y_um]
        sdy2 = [w * w for w in config.widths_dy_um]
        # Pure-Python node table: (c_y, c_dy, sig_y^2, sig_dy^2, gamma) per node.
        self._nodes = tuple(zip(config.centers_y_um, config.centers_dy_um, sy2, sdy2,
                                config.gamma, strict=True))
        self._cy = np.array(config.centers_y_um)
        self._cdy = np.array(config.centers_dy_um)
        self._sy2 = np.array(sy2)
        self._sdy2 = np.array(sdy2)
        self._gamma = np.array(config.gamma)
        self.update = self._update_np if self._vectorised else self._update_py
        self.reset()

    # -- state --------------------------------------------------------------------------------

    def reset(self, weights_v: Sequence[float] | None = None) -> None:
        """Restart: w(0) = 0 (or ``weights_v``), and y(-1) := y(0) at the next update.

        Parameters
        ----------
        weights_v : sequence of float, shape (n_nodes,), optional
            Initial weights in V (the paper starts from zero).
        """
        if weights_v is None:
            w = [0.0] * self.n_nodes
        else:
            w = list(_float_tuple('weights_v', weights_v))
            if len(w) != self.n_nodes:
                raise ValueError(f'weights_v must have {self.n_nodes} entries, got {len(w)}')
        self._w = np.array(w) if self._vectorised else w
        self._w_out = self._w
        self._s = [0.0] * self.n_nodes
        self._y_prev = 0.0
        self._primed = False
        self._k = 0

    @property
    def weights_v(self) -> np.ndarray:
        """w(k) that produced the last output, shape (n_nodes,), V (a copy; w(0) before any)."""
        return np.array(self._w_out, dtype=float)

    @property
    def basis(self) -> np.ndarray:
        """s(Phi_k) of the last update, shape (n_nodes,) (zeros before any update)."""
        return np.array(self._s, dtype=float)

    @property
    def k(self) -> int:
        """Number of updates since the last reset (the index of the next sample)."""
        return self._k

    # -- one sample ---------------------------------------------------------------------------

    def update(self, y_um: float, d_um: float) -> tuple[float, float]:  # replaced in __init__
        """Advance one sample.

        Parameters
        ----------
        y_um : float
            Measured position y(k), um.
        d_um : float
            Demand d(k), um.

        Returns
        -------
        u_nl_v : float
            u_NL(k) = -f_hat(k), V.
        f_hat_v : float
            f_hat(k) = w(k)' s(Phi_k), V.

        Raises
        ------
        NonFiniteError
            On a non-finite input, estimate or updated weight (state left unchanged).
        """
        raise NotImplementedError  # pragma: no cover

    def _non_finite_input(self, y_um: float, d_um: float) -> NonFiniteError:
        return NonFiniteError(
            f'RBF sample {self._k}: non-finite input y_um={y_um!r}, d_um={d_um!r}')

    def _non_finite(self, what: str, value) -> NonFiniteError:
        return NonFiniteError(
            f'RBF sample {self._k}: {what} is not finite: {value!r} '
            f'(weights w({self._k}) = {list(map(float, self._w))!r})')

    def _update_py(self, y_um: float, d_um: float) -> tuple[float, float]:
        if not (math.isfinite(y_um) and math.isfinite(d_um)):
            raise self._non_finite_input(y_um, d_um)
        e = y_um - d_um
        dy = y_um - self._y_prev if self._primed else 0.0  # y(-1) := y(0)
        ge = self._sign * e
        decay = self._decay
        exp = math.exp
        s = []
        w_new = []
        f_hat = 0.0
        for (cy, cdy, sy2, sdy2, g), wi in zip(self._nodes, self._w, strict=True):
            a = e - cy
            b = dy - cdy
            si = exp(-(a * a) / sy2) * exp(-(b * b) / sdy2)
            s.append(si)
            f_hat += wi * si
            w_new.append(decay * wi + (g * si) * ge)
        if not math.isfinite(f_hat):
            raise self._non_finite('f_hat', f_hat)
        # One check for all: a sum is non-finite iff a term is (or weights beyond 1e308).
        if not math.isfinite(sum(w_new)):
            raise self._non_finite(f'updated weights w({self._k + 1})', w_new)
        return self._commit(w_new, s, y_um, f_hat)

    def _commit(self, w_new, s, y_um: float, f_hat: float) -> tuple[float, float]:
        """Make sample k's results the state (only after every finiteness check passed)."""
        self._w_out = self._w
        self._w = w_new
        self._s = s
        self._y_prev = y_um
        self._primed = True
        self._k += 1
        return -f_hat, f_hat

    def _update_np(self, y_um: float, d_um: float) -> tuple[float, float]:
        if not (math.isfinite(y_um) and math.isfinite(d_um)):
            raise self._non_finite_input(y_um, d_um)
        e = y_um - d_um
        dy = y_um - self._y_prev if self._primed else 0.0
        a = e - self._cy
        b = dy - self._cdy
        s = np.exp(-(a * a) / self._sy2) * np.exp(-(b * b) / self._sdy2)
        f_hat = float(self._w @ s)
        if not math.isfinite(f_hat):
            raise self._non_finite('f_hat', f_hat)
        w_new = self._decay * self._w + (self._gamma * s) * (self._sign * e)
        if not np.all(np.isfinite(w_new)):
            raise self._non_finite(f'updated weights w({self._k + 1})', w_new.tolist())
        return self._commit(w_new, s, y_um, f_hat)


# --------------------------------------------------------------------------------------------
# Named configurations
# --------------------------------------------------------------------------------------------

PAPER_SIM_TS_S = 1e-4
"""Sample period of the Section 5 simulation study, s."""

# Tuned by scripts/tune_gamma.py (the paper gives no Section 5 Gamma): the centre of the region
# where every neighbouring grid cell meets the Section 5 claims for 0.1, 0.5 and 1 um steps;
# the sweep and the choice are in docs/reproduction.md.
PAPER_SIM_GAMMA: tuple[float, float, float] = (
    150.0 * PAPER_SIM_TS_S, 150.0 * PAPER_SIM_TS_S, 100.0 * PAPER_SIM_TS_S)
"""Gamma diagonal for 'paper-sim', nodes (1, 2, 3) of (14), V/um per sample."""

TABLE1_TS_S = 1.0 / 33000.0
"""Sample period of the Section 6 experiment, s."""

# Table 1 prints sigma_y = 20/sqrt(17), sigma_dy = 20/sqrt(5.17) without a unit. The readings
# (docs/nn.md gives the argument for and against each):
WIDTH_READINGS: dict[str, tuple[float, float]] = {
    'literal': (20.0 / math.sqrt(17.0), 20.0 / math.sqrt(5.17)),
    'reciprocal': (math.sqrt(17.0) / 20.0, math.sqrt(5.17) / 20.0),
    'product': (20.0 / math.sqrt(17.0), 20.0 / math.sqrt(5.0 * 17.0)),
}
"""Table 1 width readings: name -> (sig_y, sig_dy) in the input unit. 'literal': the printed
numbers (4.85, 8.80); 'reciprocal': 1/sigma (0.206, 0.114, this module's reading before issue
10); 'product': '5.17' read as 5 x 17 (4.85, 2.17; Section 5's ratio sig_dy/sig_y = 1/sqrt(5))."""

INPUT_UNITS: dict[str, float] = {'um': 1.0, 'ldv-volt': 2.0}
"""Units of the loop's position signal, name -> um per unit ('ldv-volt': the LDV's 2 um/V of
Figs. 8-10). Widths and Gamma of Table 1 are read in it; Table 1's centres are printed in um."""

READINGS: dict[str, tuple[str, str]] = {
    'literal': ('literal', 'um'),
    'reciprocal': ('reciprocal', 'um'),
    'product': ('product', 'um'),
    'ldv': ('literal', 'ldv-volt'),
    'ldv-reciprocal': ('reciprocal', 'ldv-volt'),
}
"""Named readings of Section 6: name -> (width reading, input unit)."""

DEFAULT_READING = 'literal'
"""The default reading of the Section 6 study. Rule: the literal text unless it demonstrably
fails (diverges, or contradicts another printed fact), never by closeness to the paper's
results. The printed widths in um neither diverge nor contradict a printed number
(docs/nn.md), so the literal text stands; the controller input is taken in um because Table 1
prints its centres in um."""

# named_config's Table 2 sets follow DEFAULT_READING (the graph, its parameter files and the
# study agree); a bag carries its own numbers and labels. Other readings: table1_config.
TABLE1_WIDTH_Y_UM = WIDTH_READINGS[READINGS[DEFAULT_READING][0]][0]
"""Width sig_y of every Table 1 node in :func:`named_config`, um (4.85, the default
reading)."""
TABLE1_WIDTH_DY_UM = WIDTH_READINGS[READINGS[DEFAULT_READING][0]][1]
"""Width sig_dy of every Table 1 node in :func:`named_config`, um (8.80, the default
reading)."""

TABLE1_SIGMA = 4.0 * TABLE1_TS_S
"""Forgetting factor of Section 6 (4 Ts, per sample)."""

TABLE1_NODES: dict[int, tuple[float, float, float]] = {
    1: (-1.0, -0.2, 35.0),
    2: (-0.333, -0.0666, 60.0),
    3: (0.333, 0.0666, 60.0),
    4: (1.0, 0.2, 35.0),
    5: (0.0, 0.0, 200.0),
    6: (-1.0, 0.2, 35.0),
    7: (-0.333, 0.0666, 60.0),
    8: (0.333, -0.0666, 60.0),
    9: (1.0, -0.2, 35.0),
}
"""Table 1 as printed: node number -> (c_y um, c_dy um, Gamma_ii / Ts)."""

TABLE2_NODE_SETS: dict[str, tuple[int, ...]] = {
    'table2-node5': (5,),
    'table2-nodes235': (2, 3, 5),
    'table2-nodes145': (1, 4, 5),
    'table2-all9': (1, 2, 3, 4, 5, 6, 7, 8, 9),
}
"""The node combinations of Table 2, by configuration name."""

S5_SCALE = 0.5
"""Centre scale Table 1 -> Section 5: nodes 2, 3 land on the (14) centres +-0.167, +-0.033 um."""
S5_WIDTHS_UM = (0.158, 0.0707)
"""Section 5.1 widths sig_y, sig_dy, um."""
S5_SIGMA = 0.01 * PAPER_SIM_TS_S
"""Section 5.1 forgetting factor (0.01 Ts)."""

S5_CONFIGS: dict[str, tuple[int, ...]] = {
    's5-node5': (5,),
    's5-nodes145': (1, 4, 5),
    's5-all9': (1, 2, 3, 4, 5, 6, 7, 8, 9),
}
"""Section 5 analogues of the Table 2 sets (nodes 2,3,5 is 'paper-sim' itself)."""


def s5_config(nodes: Sequence[int], name: str) -> RbfConfig:
    """A Table 1 node subset laid out over the Section 5 loop's operating range.

    Centres are Table 1's times :data:`S5_SCALE`, widths and sigma those of Section 5.1, and
    Gamma_ii the Table 1 multiplier times Ts = 1e-4 s (as :data:`PAPER_SIM_GAMMA`).

    Parameters
    ----------
    nodes : sequence of int
        Table 1 node numbers.
    name : str
        Configuration label.

    Returns
    -------
    RbfConfig
    """
    rows = [TABLE1_NODES[n] for n in nodes]
    n = len(rows)
    return RbfConfig(
        centers_y_um=tuple(S5_SCALE * r[0] for r in rows),
        centers_dy_um=tuple(S5_SCALE * r[1] for r in rows),
        widths_y_um=(S5_WIDTHS_UM[0],) * n, widths_dy_um=(S5_WIDTHS_UM[1],) * n,
        gamma=tuple(r[2] * PAPER_SIM_TS_S for r in rows), sigma=S5_SIGMA, name=name,
        ts_s=PAPER_SIM_TS_S)


CONFIG_NAMES: tuple[str, ...] = ('paper-sim', *TABLE2_NODE_SETS, *S5_CONFIGS)
"""Names accepted by :func:`named_config`: the one registry of NN configurations that every
node, script, study and the recorder resolve names in."""

NO_NN = NO_ADDON
"""Names that mean "no add-on" (a scenario's ``nn='off'``, the studies' 'linear' loop)."""


def table1_config(nodes: Sequence[int], *, law: str = 'descent',
                  name: str | None = None, reading: str | None = None) -> RbfConfig:
    """A Section 6 configuration from a subset of the Table 1 nodes.

    Parameters
    ----------
    nodes : sequence of int
        Node numbers 1..9 of Table 1, each at most once; the order is kept.
    law : str
        Weight-law direction, see :data:`LAWS`.
    name : str, optional
        Configuration label (default ``'table1-nodes'`` plus the node numbers).
    reading : str, optional
        One of :data:`READINGS`, recorded in ``width_reading`` and ``input_unit``. None (the
        default) gives the numbers of ``'reciprocal'`` with empty labels: the configurations
        :func:`named_config` has always returned, equal field for field (the study's default
        reading is :data:`DEFAULT_READING`).

    Returns
    -------
    RbfConfig
        Centres as printed (um), widths of the reading times the unit's um per unit,
        Gamma_ii = (Table 1 multiplier) * Ts / (um per unit), sigma = 4 Ts, Ts = 1/33000 s.
    """
    nodes = tuple(nodes)
    unknown = [n for n in nodes if n not in TABLE1_NODES]
    if unknown or len(set(nodes)) != len(nodes) or not nodes:
        raise ValueError(f'nodes must be distinct Table 1 node numbers 1..9, got {nodes!r}')
    if reading is not None and reading not in READINGS:
        raise ValueError(f'reading must be one of {", ".join(READINGS)}, got {reading!r}')
    width_reading, unit = READINGS[reading if reading is not None else 'reciprocal']
    scale = INPUT_UNITS[unit]
    sy, sdy = WIDTH_READINGS[width_reading]
    rows = [TABLE1_NODES[n] for n in nodes]
    n = len(rows)
    if scale == 1.0:  # exactly the historical arithmetic
        wy, wdy, gam = sy, sdy, tuple(r[2] * TABLE1_TS_S for r in rows)
    else:
        wy, wdy, gam = sy * scale, sdy * scale, tuple(r[2] * TABLE1_TS_S / scale for r in rows)
    return RbfConfig(
        centers_y_um=tuple(r[0] for r in rows),
        centers_dy_um=tuple(r[1] for r in rows),
        widths_y_um=(wy,) * n,
        widths_dy_um=(wdy,) * n,
        gamma=gam,
        sigma=TABLE1_SIGMA,
        law=law,
        name=name if name is not None else 'table1-nodes' + ''.join(map(str, nodes)),
        ts_s=TABLE1_TS_S,
        width_reading=width_reading if reading is not None else '',
        input_unit=unit,
    )


def named_config(name: str) -> RbfConfig:
    """One of the paper's configurations by name.

    Parameters
    ----------
    name : str
        One of :data:`CONFIG_NAMES`: ``'paper-sim'`` (Section 5.1, three nodes of (14),
        Ts = 1e-4 s, Gamma :data:`PAPER_SIM_GAMMA`) or a Table 2 set ``'table2-node5'``,
        ``'table2-nodes235'``, ``'table2-nodes145'``, ``'table2-all9'`` (Ts = 1/33000 s).

    Returns
    -------
    RbfConfig
        With law ``'descent'``; use ``dataclasses.replace(cfg, law='printed')`` for (6) as
        printed.
    """
    if name == 'paper-sim':
        return RbfConfig(
            centers_y_um=(-0.167, 0.167, 0.0),
            centers_dy_um=(-0.033, 0.033, 0.0),
            widths_y_um=(0.158,) * 3,
            widths_dy_um=(0.0707,) * 3,
            gamma=PAPER_SIM_GAMMA,
            sigma=0.01 * PAPER_SIM_TS_S,
            name=name,
            ts_s=PAPER_SIM_TS_S,
        )
    if name in TABLE2_NODE_SETS:
        return table1_config(TABLE2_NODE_SETS[name], name=name, reading=DEFAULT_READING)
    if name in S5_CONFIGS:
        return s5_config(S5_CONFIGS[name], name)
    raise ValueError(f'unknown RBF configuration {name!r}; known: {", ".join(CONFIG_NAMES)}')


def resolve_config(name: str) -> RbfConfig | None:
    """:func:`named_config`, or None for a name of :data:`NO_NN` (no add-on)."""
    return None if name in NO_NN else named_config(name)
