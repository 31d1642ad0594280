"""A model-based bias and friction compensator: the non-adaptive alternative to the RBF add-on.

Peng et al. (2005) compensate their PID with a model of the very disturbance the paper's RBF
learns: the flex-cable bias -0.02887 arctan(0.5886 y) (V) and the pivot's Coulomb friction
(eq. (10), 15000 x 4.255e-9 V opposing the motion). This add-on cancels that model:

* f_hat(k) = -a arctan(b y(k)) - c sat((y(k) - y(k-1)) / v_band),  u_NL(k) = -f_hat(k)

with a = ``bias_v``, b = ``bias_rate_per_um``, c = ``coulomb_v`` and v_band = ``band_um`` (the
increment per sample over which the friction estimate ramps from -c to c; y(-1) := y(0)). It
needs no adaptation, and it is only as good as its model: ``peng-model-half`` knows the bias
and the friction at half their true size.

It is a complete add-on of the hdd-servo-ros loop in one file: a frozen configuration with
units in its field names, a class with ``reset()``, ``update(y_um, d_um)`` and ``weights_v``
(``hdd_common.protocols.Compensator``), and the registry part :data:`PENG_MODEL` that the
package's ``setup.py`` names in the ``hdd_servo.compensators`` entry point group.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hdd_common.params import ParamSpec
from hdd_common.registry import CompensatorPart

__all__ = ['PENG_MODEL', 'PengModelCompensator', 'PengModelConfig']

PENG_BIAS_V = 0.02887
"""Bias-force amplitude of Peng's model (9)-(10), V."""
PENG_BIAS_RATE_PER_UM = 0.5886
"""Its arctan rate, 1/um."""
PENG_COULOMB_V = 15000.0 * 4.255e-9
"""The constant part of the sliding friction (10), in the controller's volts."""


@dataclass(frozen=True)
class PengModelConfig:
    """Parameters of :class:`PengModelCompensator`.

    Parameters
    ----------
    bias_v : float
        Modelled bias amplitude a, V (>= 0).
    bias_rate_per_um : float
        Modelled arctan rate b, 1/um (>= 0).
    coulomb_v : float
        Modelled Coulomb friction c, V (>= 0).
    band_um : float
        Increment per sample over which the friction estimate changes sign, um (> 0).
    name : str
        Configuration label.
    ts_s : float or None
        Sample period the configuration is meant for, s (None: any).
    """

    kind: ClassVar[str] = 'peng-model'

    bias_v: float = PENG_BIAS_V
    bias_rate_per_um: float = PENG_BIAS_RATE_PER_UM
    coulomb_v: float = PENG_COULOMB_V
    band_um: float = 0.001
    name: str = ''
    ts_s: float | None = None

    def __post_init__(self) -> None:
        for f in ('bias_v', 'bias_rate_per_um', 'coulomb_v', 'band_um'):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f'{f} must be a finite number, got {v!r}')
            if v < 0.0 or (f == 'band_um' and v == 0.0):
                raise ValueError(f"{f} must be {'positive' if f == 'band_um' else '>= 0'}, "
                                 f'got {v!r}')
            object.__setattr__(self, f, float(v))
        if self.ts_s is not None and not (isinstance(self.ts_s, (int, float))
                                          and math.isfinite(self.ts_s) and self.ts_s > 0.0):
            raise ValueError(f'ts_s must be positive and finite or None, got {self.ts_s!r}')


class PengModelCompensator:
    """u_NL(k) = a arctan(b y(k)) + c sat(dy(k) / v_band), see the module docstring.

    Parameters
    ----------
    config : PengModelConfig
    """

    def __init__(self, config: PengModelConfig) -> None:
        self.config = config
        self.n_nodes = 2
        self.reset()

    def reset(self) -> None:
        """Forget the previous sample (y(-1) := y(0) at the next update)."""
        self._y_prev = 0.0
        self._primed = False
        self._state = (0.0, 0.0)

    @property
    def weights_v(self) -> np.ndarray:
        """The two terms of f_hat(k) of the last update, [bias, friction], V, shape (2,)."""
        return np.array(self._state)

    def update(self, y_um: float, d_um: float) -> tuple[float, float]:
        """``(u_NL(k), f_hat(k))``, V, from y(k) and d(k), um.

        Raises
        ------
        FloatingPointError
            A non-finite input (the state is left as it was).
        """
        if not (math.isfinite(y_um) and math.isfinite(d_um)):
            raise FloatingPointError(f'peng-model: non-finite input y_um={y_um!r}, '
                                     f'd_um={d_um!r}')
        c = self.config
        dy = y_um - self._y_prev if self._primed else 0.0
        bias = -c.bias_v * math.atan(c.bias_rate_per_um * y_um)
        friction = -c.coulomb_v * max(-1.0, min(1.0, dy / c.band_um))
        f_hat = bias + friction
        self._y_prev, self._primed, self._state = y_um, True, (bias, friction)
        return -f_hat, f_hat


def _named(name: str) -> PengModelConfig:
    if name == 'peng-model-half':
        return PengModelConfig(bias_v=PENG_BIAS_V / 2, coulomb_v=PENG_COULOMB_V / 2,
                               name=name)
    raise ValueError(f'no configuration {name!r}')


PENG_MODEL = CompensatorPart(
    name='peng-model',
    description="a model of Peng's bias force and Coulomb friction, cancelled (no "
                'adaptation); an example plug-in',
    params=(
        ParamSpec('bias_v', PENG_BIAS_V, 'modelled bias amplitude a, V (>= 0)', unit='V'),
        ParamSpec('bias_rate_per_um', PENG_BIAS_RATE_PER_UM,
                  'modelled arctan rate b of the bias, 1/um (>= 0)', unit='1/um'),
        ParamSpec('coulomb_v', PENG_COULOMB_V, 'modelled Coulomb friction c, V (>= 0)',
                  unit='V'),
        ParamSpec('band_um', 0.001, 'increment per sample over which the friction estimate '
                                    'changes sign, um (> 0)', unit='um'),
    ),
    factory=PengModelCompensator, config_type=PengModelConfig, configs=('peng-model-half',),
    named=_named,
    summary=lambda c: f'Peng model, bias {c.bias_v:g} V, Coulomb {c.coulomb_v:g} V',
    title='Peng-model')
