"""Baseline add-ons beside the RBF network: a leaky integrator of the same gain and a
disturbance observer (DOB).

Both have the interface of :class:`hdd_nn.rbf.RbfCompensator`
(:class:`hdd_common.protocols.Compensator`): ``reset()``, ``update(y_um, d_um) ->
(u_nl_v, f_hat_v)`` with u_NL(k) = -f_hat(k), ``weights_v`` and ``n_nodes``. Like the RBF they
see only y(k) and d(k), are called after the linear controller in the loop order of
``docs/design.md``, validate before they commit and raise :class:`hdd_nn.rbf.NonFiniteError`
on a non-finite value. Units: y, d in um; u, f_hat in V; gains per sample.

* ``'leaky-integrator'`` (:class:`LeakyIntegratorConfig`, :class:`LeakyIntegrator`):
  ``f_hat(k+1) = (1 - sigma) f_hat(k) + g e(k)``, e = y - d, ``u_NL(k) = -f_hat(k)``: the
  small-signal form of the RBF law with forgetting (law 'descent') at the operating point
  x0 = (e, dy) = (0, 0), where ``g = sum_i Gamma_ii s_i(x0)^2`` (:func:`rbf_small_signal_gain`).
  :meth:`LeakyIntegratorConfig.matched` builds it from a named RBF configuration.
* ``'dob'`` (:class:`DobConfig`, :class:`DobCompensator`): a discrete disturbance observer of
  the matched input disturbance f (y = P (u + f)) with a nominal rigid-body plant and a
  binomial Q filter. It needs the applied input u = u_L + u_NL, which an add-on does not see;
  it runs its own copy of the loop's linear controller on the same y and d (the same code on
  the same inputs, so the copy's u_L is the loop's bit for bit) and knows its own u_NL.

No ROS imports (docs/baselines.md describes both and the comparison study).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hdd_common import registry
from hdd_common.protocols import Controller
from hdd_nn.rbf import NonFiniteError, RbfConfig, named_config

__all__ = [
    'BASELINE_KINDS',
    'DOB_SIGNALS',
    'DobCompensator',
    'DobConfig',
    'LeakyIntegrator',
    'LeakyIntegratorConfig',
    'build_baseline',
    'delay_taps',
    'dob_state_space',
    'rbf_small_signal_gain',
]

DOB_SIGNALS = ('y', 'e')
"""What the DOB inverts through the nominal plant: 'y' (the measured position: an observer of
f, which leaves the response to the demand d unchanged when the plant is the nominal one) or
'e' (the position error y - d, as a drive that measures only the PES does: the demand then
reads as run-out to reject)."""

_MAX_DELAY_SAMPLES = 16.0


def _real(name: str, value, *, low: float | None = None, low_open: bool = True,
          high: float | None = None) -> float:
    """A finite real number, optionally in (low, high) (``low_open=False``: [low, high))."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{name} must be a real number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f'{name} must be {">" if low_open else ">="} {low:g}, got {value!r}')
    if high is not None and v >= high:
        raise ValueError(f'{name} must be below {high:g}, got {value!r}')
    return v


def _check_name(name) -> None:
    if not isinstance(name, str):
        raise ValueError(f'name must be a string, got {name!r}')


def _check_ts(ts_s, required: bool) -> float | None:
    if ts_s is None:
        if required:
            raise ValueError('ts_s must be a positive sample period, got None')
        return None
    return _real('ts_s', ts_s, low=0.0)


def rbf_small_signal_gain(config: RbfConfig) -> float:
    """Small-signal gain of an RBF add-on at the operating point, V/um per sample.

    ``g = sum_i Gamma_ii s_i(x0)^2`` with x0 = (e, dy) = (0, 0) and
    ``s_i(x0) = exp(-c_y,i^2 / sig_y,i^2 - c_dy,i^2 / sig_dy,i^2)``: for small e and dy,
    ``f_hat = w' s`` obeys ``f_hat(k+1) = (1 - sigma) f_hat(k) + sign g e(k)`` (sign +1 for the
    law 'descent') up to terms of second order in (e, dy, w).

    Parameters
    ----------
    config : RbfConfig

    Returns
    -------
    float
    """
    s0 = np.exp(-np.square(config.centers_y_um) / np.square(config.widths_y_um)
                - np.square(config.centers_dy_um) / np.square(config.widths_dy_um))
    return float(np.sum(np.asarray(config.gamma) * s0 * s0))


# --------------------------------------------------------------------------------------------
# Leaky integrator
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LeakyIntegratorConfig:
    """Parameters of :class:`LeakyIntegrator`.

    Parameters
    ----------
    gain_v_per_um : float
        g (> 0), V/um per sample: f_hat(k+1) = (1 - sigma) f_hat(k) + g e(k).
    sigma : float
        Leak per sample, 0 <= sigma < 1 (0: a pure integrator).
    name : str
        Label.
    ts_s : float or None
        Sample period the per-sample numbers were chosen for, s (informative).
    matched_to : str
        Name of the RBF configuration whose small-signal gain and sigma this copies
        (:meth:`matched`; '' if set by hand).
    """

    kind: ClassVar[str] = 'leaky-integrator'

    gain_v_per_um: float
    sigma: float
    name: str = ''
    ts_s: float | None = None
    matched_to: str = ''

    def __post_init__(self) -> None:
        object.__setattr__(self, 'gain_v_per_um',
                           _real('gain_v_per_um', self.gain_v_per_um, low=0.0))
        object.__setattr__(self, 'sigma',
                           _real('sigma', self.sigma, low=0.0, low_open=False, high=1.0))
        _check_name(self.name)
        object.__setattr__(self, 'ts_s', _check_ts(self.ts_s, required=False))
        if not isinstance(self.matched_to, str):
            raise ValueError(f'matched_to must be a string, got {self.matched_to!r}')

    @classmethod
    def matched(cls, source: RbfConfig | str, *, name: str | None = None,
                gain_scale: float = 1.0) -> LeakyIntegratorConfig:
        """The integrator of the same small-signal gain as an RBF configuration.

        ``g = gain_scale * sum_i Gamma_ii s_i(x0)^2`` (:func:`rbf_small_signal_gain`), sigma
        and ts_s those of the source.

        Parameters
        ----------
        source : RbfConfig or str
            The configuration, or a name of :data:`hdd_nn.rbf.CONFIG_NAMES`.
        name : str, optional
            Label (default ``'li-'`` plus the source's name).
        gain_scale : float
            Factor on g (> 0; 1: matched).

        Raises
        ------
        ValueError
            An unknown name, or a source with law 'printed' (the integrator has the 'descent'
            sign).
        """
        cfg = named_config(source) if isinstance(source, str) else source
        if not isinstance(cfg, RbfConfig):
            raise ValueError(f'source must be an RbfConfig or a configuration name, got '
                             f'{source!r}')
        if cfg.law != 'descent':
            raise ValueError(f"law={cfg.law!r}: the integrator copies the 'descent' sign only")
        scale = _real('gain_scale', gain_scale, low=0.0)
        return cls(gain_v_per_um=scale * rbf_small_signal_gain(cfg), sigma=cfg.sigma,
                   name=name if name is not None else f'li-{cfg.name}', ts_s=cfg.ts_s,
                   matched_to=cfg.name)


class _Baseline:
    """What both baselines share: the sample counter and the input check of ``update``."""

    _label = ''

    @property
    def k(self) -> int:
        """Number of updates since the last reset."""
        return self._k

    def update(self, y_um: float, d_um: float) -> tuple[float, float]:
        """Advance one sample.

        Parameters
        ----------
        y_um, d_um : float
            y(k) and d(k), um.

        Returns
        -------
        u_nl_v, f_hat_v : float
            -f_hat(k) and f_hat(k), V.

        Raises
        ------
        NonFiniteError
            A non-finite input, estimate or updated state (the state is left unchanged).
        """
        if not (math.isfinite(y_um) and math.isfinite(d_um)):
            raise NonFiniteError(f'{self._label} sample {self._k}: non-finite input '
                                 f'y_um={y_um!r}, d_um={d_um!r}')
        return self._update(y_um, d_um)


class LeakyIntegrator(_Baseline):
    """u_NL(k) = -f_hat(k), f_hat(k+1) = (1 - sigma) f_hat(k) + g (y(k) - d(k)).

    The RBF add-on's small-signal form (one 'node' of constant basis 1 and gain g), in the
    sign of its law 'descent'. f_hat(k) is the value that produced u_NL(k), as w(k) is for
    the RBF; it starts at 0.

    Parameters
    ----------
    config : LeakyIntegratorConfig
    """

    n_nodes = 1
    _label = 'leaky integrator'

    def __init__(self, config: LeakyIntegratorConfig) -> None:
        if not isinstance(config, LeakyIntegratorConfig):
            raise TypeError(f'config must be a LeakyIntegratorConfig, got '
                            f'{type(config).__name__}')
        self.config = config
        self._g = config.gain_v_per_um
        self._decay = 1.0 - config.sigma
        self.reset()

    def reset(self) -> None:
        """f_hat(0) = 0."""
        self._f = 0.0
        self._f_out = 0.0
        self._k = 0

    @property
    def weights_v(self) -> np.ndarray:
        """[f_hat(k)] that produced the last output, shape (1,), V (a copy)."""
        return np.array([self._f_out])

    def _update(self, y_um: float, d_um: float) -> tuple[float, float]:
        f = self._f
        f_new = self._decay * f + self._g * (y_um - d_um)
        if not math.isfinite(f_new):
            raise NonFiniteError(f'leaky integrator sample {self._k}: f_hat({self._k + 1}) '
                                 f'is not finite: {f_new!r} (f_hat({self._k}) = {f!r})')
        self._f_out = f
        self._f = f_new
        self._k += 1
        return -f, f


# --------------------------------------------------------------------------------------------
# Disturbance observer
# --------------------------------------------------------------------------------------------

def delay_taps(delay_samples: float) -> np.ndarray:
    """Taps D_j, j = 1, 2, ..., of the nominal plant's input path, shape (m + 3,) or less.

    The ZOH double integrator with an input delay of ``delay_samples`` = m + delta samples
    (0 <= delta < 1) is, exactly, ``P_n(z) = K Ts^2 D(z) / (1 - z^-1)^2`` with
    ``D(z) = z^-m [(1 - delta)^2 z^-1 + (1 + 2 delta - 2 delta^2) z^-2 + delta^2 z^-3] / 2``
    (the modified z-transform; delta = 0 gives z^-1 (1 + z^-1) / 2, the hold's zero at
    z = -1). D(1) = 1.

    Returns
    -------
    ndarray
        ``taps[j - 1]`` = D_j, the weight of u(k - j); trailing zeros dropped.
    """
    m = int(math.floor(delay_samples))
    dl = float(delay_samples) - m
    taps = np.zeros(m + 3)
    taps[m:] = ((1.0 - dl) ** 2 / 2.0, (1.0 + 2.0 * dl - 2.0 * dl * dl) / 2.0, dl * dl / 2.0)
    return np.trim_zeros(taps, 'b')


@dataclass(frozen=True)
class DobConfig:
    """Parameters of :class:`DobCompensator`.

    Parameters
    ----------
    bandwidth_hz : float
        Corner frequency f_b of each of the Q filter's first-order stages, Hz (0 < f_b <
        Nyquist): pole a = exp(-2 pi f_b Ts). Q's own -3 dB frequency is lower,
        about f_b sqrt(2^(1/n) - 1) (0.64 f_b for n = 2).
    gain_um_s2_per_v : float
        K of the nominal plant K/s^2 (the loop's rigid-body gain), um/s^2 per V.
    ts_s : float or None
        Sample period, s (required: the filters are discrete).
    q_order : int
        Order n >= 1 of the binomial Q(z) = ((1 - a) / (1 - a z^-1))^n (unit DC gain).
    delay_samples : float
        Nominal input delay of the plant, samples (0 <= delay < 16; the spin stand's
        4.93 us at 33 kHz is 0.163).
    controller_kind : str
        The loop's linear controller, a registered controller kind
        ('pid': Section 5's PID (13); 'section6': the 10th-order controller), built with this
        ``ts_s``: the observer's copy of u_L.
    observed : str
        :data:`DOB_SIGNALS`: 'y' (default) or 'e'.
    name : str
        Label.
    """

    kind: ClassVar[str] = 'dob'

    bandwidth_hz: float
    gain_um_s2_per_v: float
    ts_s: float | None
    q_order: int = 2
    delay_samples: float = 0.0
    controller_kind: str = 'pid'
    observed: str = 'y'
    name: str = ''

    def __post_init__(self) -> None:
        ts = _check_ts(self.ts_s, required=True)
        object.__setattr__(self, 'ts_s', ts)
        object.__setattr__(self, 'bandwidth_hz', _real('bandwidth_hz', self.bandwidth_hz,
                                                       low=0.0, high=0.5 / ts))
        object.__setattr__(self, 'gain_um_s2_per_v',
                           _real('gain_um_s2_per_v', self.gain_um_s2_per_v, low=0.0))
        n = self.q_order
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 8:
            raise ValueError(f'q_order must be an integer in 1..8, got {n!r}')
        object.__setattr__(self, 'q_order', int(n))
        object.__setattr__(self, 'delay_samples', _real(
            'delay_samples', self.delay_samples, low=0.0, low_open=False,
            high=_MAX_DELAY_SAMPLES))
        kinds = registry.controllers()
        if self.controller_kind not in kinds:
            raise ValueError(f'controller_kind must be one of {", ".join(kinds)}, '
                             f'got {self.controller_kind!r}')
        if self.observed not in DOB_SIGNALS:
            raise ValueError(f'observed must be one of {", ".join(DOB_SIGNALS)}, '
                             f'got {self.observed!r}')
        _check_name(self.name)

    @property
    def pole(self) -> float:
        """a = exp(-2 pi f_b Ts), the pole of every Q stage."""
        return math.exp(-2.0 * math.pi * self.bandwidth_hz * self.ts_s)

    @property
    def lag_samples(self) -> float:
        """T = n a / (1 - a) + sum_j j D_j: 1 - Q(z) D(z) = T (z - 1) + O((z - 1)^2), samples.

        Against a controller of DC gain C(1) the observer adds integral action of gain
        C(1) / T per sample at low frequency (:meth:`low_frequency_gain_v_per_um`).
        """
        a = self.pole
        taps = delay_taps(self.delay_samples)
        return self.q_order * a / (1.0 - a) + float(np.dot(np.arange(1, taps.size + 1), taps))

    def low_frequency_gain_v_per_um(self, controller_dc_v_per_um: float) -> float:
        """Low-frequency integral gain lim (z - 1) N(z) = C(1) / T, V/um per sample.

        N(z) is the add-on's equivalent controller at d = 0 (u_NL = -N(z) y): for a loop
        controller of finite DC gain C(1) the DOB acts there as an integrator of this gain,
        the quantity the leaky integrator's g is (``inf`` for an integrating C).
        """
        return float(controller_dc_v_per_um) / self.lag_samples

    @classmethod
    def at_gain(cls, gain_v_per_um: float, controller_dc_v_per_um: float,
                **fields) -> DobConfig:
        """The DOB whose :meth:`low_frequency_gain_v_per_um` is ``gain_v_per_um``.

        Solves C(1) / T = g for the bandwidth (``fields`` gives every other field).

        Raises
        ------
        ValueError
            If no bandwidth below Nyquist gives that gain (the delay alone lags too much).
        """
        g = _real('gain_v_per_um', gain_v_per_um, low=0.0)
        c_dc = _real('controller_dc_v_per_um', controller_dc_v_per_um, low=0.0)
        probe = cls(bandwidth_hz=1.0, **fields)
        n = probe.q_order
        taps = delay_taps(probe.delay_samples)
        rest = c_dc / g - float(np.dot(np.arange(1, taps.size + 1), taps))
        if rest <= 0.0:
            raise ValueError(f'gain_v_per_um={g!r}: above C(1) / sum_j j D_j = '
                             f'{c_dc / (c_dc / g - rest):.4g}, the most the nominal delay '
                             f'allows')
        ratio = rest / n  # a / (1 - a)
        a = ratio / (1.0 + ratio)
        return cls(bandwidth_hz=-math.log(a) / (2.0 * math.pi * probe.ts_s), **fields)


def dob_state_space(config: DobConfig) -> tuple[np.ndarray, ...]:
    """Linear state space of the observer with inputs (v, u_L) and output u_NL.

    v is the observed signal (y, or e for ``observed='e'``); the controller copy is replaced
    by its output u_L (the loop's own, in a closed-loop model). States
    ``[v(k-1), v(k-2), u(k-1), ..., u(k-L), x_1, ..., x_n]`` (L = number of delay taps, x_i
    the Q stages), ``s(k+1) = A s + B [v; u_L]``, ``u_NL = c s + dd [v; u_L]``.

    Returns
    -------
    a : ndarray, shape (ns, ns)
    b : ndarray, shape (ns, 2)
    c : ndarray, shape (ns,)
    dd : ndarray, shape (2,)
    """
    taps = delay_taps(config.delay_samples)
    n_u = taps.size
    n = config.q_order
    ns = 2 + n_u + n
    i_v = ns          # columns of the inputs in an extended row [s, v, u_L]
    i_ul = ns + 1
    kappa = 1.0 / (config.gain_um_s2_per_v * config.ts_s ** 2)
    a = config.pole
    bq = 1.0 - a

    def unit(i: int) -> np.ndarray:
        r = np.zeros(ns + 2)
        r[i] = 1.0
        return r

    # r(k) = kappa (v - 2 v1 + v2) - sum_j D_j u(k - j), as a row over [s, v, u_L]
    r = kappa * (unit(i_v) - 2.0 * unit(0) + unit(1))
    for j in range(n_u):
        r = r - taps[j] * unit(2 + j)
    stages = []
    prev = r
    for i in range(n):
        xi = a * unit(2 + n_u + i) + bq * prev
        stages.append(xi)
        prev = xi
    f_hat = stages[-1]
    u = unit(i_ul) - f_hat
    nxt = [unit(i_v), unit(0)] + [u] + [unit(2 + j) for j in range(n_u - 1)] + stages
    m = np.vstack(nxt)
    return m[:, :ns], m[:, ns:], -f_hat[:ns], -f_hat[ns:]


class DobCompensator(_Baseline):
    """Discrete disturbance observer of the matched input disturbance, u_NL(k) = -f_hat(k).

    With the nominal plant split as ``P_n(z) = P_m(z) D(z)``, ``P_m = K Ts^2 / (1 - z^-1)^2``
    (inverted: a second difference, causal) and D the input path of :func:`delay_taps` (the
    hold's zero at z = -1 and the nominal delay, not inverted: no pole at z = -1), per
    sample k::

        r(k)     = (v(k) - 2 v(k-1) + v(k-2)) / (K Ts^2) - sum_j D_j u(k-j)
        f_hat(k) = Q(z) r(k),  Q(z) = ((1 - a) / (1 - a z^-1))^n,  a = exp(-2 pi f_b Ts)
        u_NL(k)  = -f_hat(k),  u(k) = u_L(k) + u_NL(k)

    where v = y (``observed='y'``) or e = y - d ('e'). If the plant is the nominal one,
    y = P_n (u + f) gives r = D f: f_hat is f delayed by D and low-pass filtered by Q, so
    the disturbance left is (1 - Q D) f, and Q P_m^-1 is causal for every order n (Q has
    relative degree 0, the second difference needs no future sample). u_L(k) comes from the
    observer's own copy of the loop's controller, updated with the same y(k) and d(k) (the
    same class and parameters, so the same floating-point operations on the same inputs:
    bit-equal to the loop's u_L). At the first sample v(-1) = v(-2) := v(0) (no artificial
    acceleration) and u(k < 0) = 0.

    Parameters
    ----------
    config : DobConfig
    controller : Controller, optional
        A fresh controller equal to the loop's (default:
        the registered ``config.controller_kind`` with ``ts_s``). It must not be
        the loop's own object, which is updated separately.

    Notes
    -----
    ``weights_v`` are the Q stages [x_1(k), ..., x_n(k)] of the last call, V (x_n(k) =
    f_hat(k), the value that produced u_NL(k)); ``n_nodes`` = n. Checks come before
    commits: on a non-finite input, estimate or u_L the observer's state and its controller
    copy (which validates its own output before it commits) stay as they were; only an
    overflow of u_L + u_NL with both finite would leave the copy one sample ahead.
    """

    _label = 'DOB'

    def __init__(self, config: DobConfig, controller: Controller | None = None) -> None:
        if not isinstance(config, DobConfig):
            raise TypeError(f'config must be a DobConfig, got {type(config).__name__}')
        self.config = config
        self.n_nodes = config.q_order
        self._ctrl = (controller if controller is not None
                      else registry.controller(config.controller_kind).build(
                          {'ts_s': config.ts_s}))
        self._taps = tuple(float(t) for t in delay_taps(config.delay_samples))
        self._kappa = 1.0 / (config.gain_um_s2_per_v * config.ts_s ** 2)
        self._a = config.pole
        self._b = 1.0 - self._a
        self._use_e = config.observed == 'e'
        self.reset()

    def reset(self) -> None:
        """Zero state; the controller copy reset; v(-1) = v(-2) := v(0) at the next update."""
        self._ctrl.reset()
        self._x = [0.0] * self.n_nodes
        self._u = [0.0] * len(self._taps)
        self._v1 = 0.0
        self._v2 = 0.0
        self._primed = False
        self._k = 0

    @property
    def weights_v(self) -> np.ndarray:
        """Q stages [x_1(k), ..., x_n(k)] of the last call, shape (n_nodes,), V (a copy)."""
        return np.array(self._x, dtype=float)

    def _update(self, y_um: float, d_um: float) -> tuple[float, float]:
        v = y_um - d_um if self._use_e else y_um
        v1, v2 = (self._v1, self._v2) if self._primed else (v, v)
        r = ((v - v1) - (v1 - v2)) * self._kappa
        for tap, u in zip(self._taps, self._u, strict=True):
            r = r - tap * u
        a, b = self._a, self._b
        x = []
        prev = r
        for xi in self._x:
            prev = a * xi + b * prev
            x.append(prev)
        f_hat = prev
        if not math.isfinite(f_hat):
            raise NonFiniteError(f'DOB sample {self._k}: f_hat is not finite: {f_hat!r} '
                                 f'(Q stages {self._x!r})')
        try:
            u_l = self._ctrl.update(y_um, d_um)
        except FloatingPointError as exc:  # the copy leaves its state unchanged
            raise NonFiniteError(f'DOB sample {self._k}: controller copy: {exc}') from None
        u = u_l - f_hat
        if not math.isfinite(u):
            raise NonFiniteError(f'DOB sample {self._k}: u = u_L + u_NL is not finite: '
                                 f'{u!r}')
        self._x = x
        self._u = [u, *self._u[:-1]]
        self._v2, self._v1 = v1, v
        self._primed = True
        self._k += 1
        return -f_hat, f_hat


def build_baseline(config: LeakyIntegratorConfig | DobConfig):
    """The compensator object of a baseline configuration."""
    if isinstance(config, LeakyIntegratorConfig):
        return LeakyIntegrator(config)
    if isinstance(config, DobConfig):
        return DobCompensator(config)
    raise TypeError(f'not a baseline configuration: {type(config).__name__}')


BASELINE_KINDS: dict[str, type] = {c.kind: c for c in (LeakyIntegratorConfig, DobConfig)}
"""kind -> configuration class."""
