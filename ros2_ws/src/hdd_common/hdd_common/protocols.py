"""What a servo loop needs of its parts: the plant, the linear controller and the add-on.

The in-process loops (``hdd_studies``), the nodes and the design tools are written against
these protocols, so a new plant model or controller is a class that has these members plus its
registration (``docs/design.md``, "Where to add what"). Units as in every field name: um, V, s.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """A sampled plant: y(k) is read before u(k) is applied over [t_k, t_k+1).

    Attributes
    ----------
    params
        Its frozen parameter dataclass (``ts_s``, ``substeps``, ...).
    """

    params: Any

    @property
    def y_um(self) -> float:
        """Measured head position y(k), um."""

    @property
    def pivot_um(self) -> float:
        """Actuator (pivot) position, um."""

    @property
    def pivot_velocity_um_s(self) -> float:
        """Actuator velocity, um/s."""

    @property
    def f_true_v(self) -> float:
        """The matched disturbance f_V of the last sample, V."""

    def reset(self) -> None:
        """Back to rest at the origin (and the start of any disturbance realisation)."""

    def step(self, u_v: float) -> None:
        """Apply u(k) (V) over one sample period."""


@runtime_checkable
class Controller(Protocol):
    """A linear discrete controller u_L(k) = -C(z)(y(k) - d(k))."""

    def reset(self) -> None:
        """Zero state."""

    def update(self, y_um: float, d_um: float) -> float:
        """u_L(k) (V) from y(k) and d(k) (um); advances the state by one sample."""


@runtime_checkable
class Compensator(Protocol):
    """An adaptive add-on u_NL(k) beside the linear controller."""

    @property
    def weights_v(self) -> np.ndarray:
        """Weights w(k), V, shape (n_nodes,)."""

    def reset(self) -> None:
        """Weights back to their initial values."""

    def update(self, y_um: float, d_um: float) -> tuple[float, float]:
        """``(u_NL(k), f_hat(k))`` (V) from y(k) and d(k); commits the weight update."""


@runtime_checkable
class Scenario(Protocol):
    """One run of a plant model: its sample period, length and demand (a frozen dataclass with
    an ``nn`` field naming the add-on, validated in ``__post_init__``)."""

    ts_s: float
    nn: str

    @property
    def n_steps(self) -> int:
        """Number of samples k = 0 .. n_steps - 1."""

    def demand_um(self, k: int) -> float:
        """Demand d(k), um."""


def members(protocol: type) -> tuple[str, ...]:
    """The attribute and method names a protocol demands."""
    names = [n for n in vars(protocol) if not n.startswith('_')]
    names += [n for n in getattr(protocol, '__annotations__', {}) if n not in names]
    return tuple(names)


def missing(obj: Any, protocol: type) -> list[str]:
    """The members of ``protocol`` that ``obj`` lacks (empty: it satisfies the protocol)."""
    return [n for n in members(protocol) if not hasattr(obj, n)]
