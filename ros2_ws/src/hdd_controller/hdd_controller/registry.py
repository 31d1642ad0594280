"""The linear controllers by name: the one place that turns a ``kind`` and its parameter values
into a controller object (``docs/design.md``, "Where to add what")."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from hdd_common.protocols import Controller
from hdd_controller.linear import PidController, PidParams, section6_controller


def _pid(v: Mapping[str, Any]) -> PidController:
    fields = ('kp_v_per_um', 'kd_v_s_per_um', 'ki_v_per_um_s', 'n_filter', 'ts_s')
    return PidController(PidParams(**{k: v[k] for k in fields if k in v}))


def _section6(v: Mapping[str, Any]) -> Controller:
    return section6_controller(v['ts_s']) if 'ts_s' in v else section6_controller()


CONTROLLERS: dict[str, tuple[str, Callable[[Mapping[str, Any]], Controller]]] = {
    'pid': ("the PID (13) of Section 5 (gains kp_v_per_um, kd_v_s_per_um, ki_v_per_um_s, "
            'n_filter)', _pid),
    'section6': ('the 10th-order controller of Section 6, fixed coefficients', _section6),
}
"""kind -> (description, ``make(values) -> Controller``); the first is the default."""


def build_controller(kind: str, values: Mapping[str, Any] | None = None) -> Controller:
    """The controller of ``kind`` from parameter values by field name (missing ones take the
    defaults).

    Raises
    ------
    ValueError
        An unknown kind, or a value the controller's validation refuses (named).
    """
    try:
        _, make = CONTROLLERS[kind]
    except KeyError:
        raise ValueError(f'kind={kind!r}: must be one of {", ".join(CONTROLLERS)}') from None
    return make(values or {})
