"""The linear controllers of this package as registry parts (``hdd_servo.controllers`` entry
points of ``setup.py``; :mod:`hdd_common.registry`).

* ``pid``: the PID (13) of Section 5 (:class:`~hdd_controller.linear.PidController`), gains
  as parameters;
* ``section6``: the 10th-order controller of Section 6
  (:func:`~hdd_controller.linear.section6_controller`), fixed z-domain coefficients.

A factory takes the parameter values by name, ``ts_s`` among them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hdd_common.params import ParamSpec
from hdd_common.registry import ControllerPart
from hdd_controller.linear import (
    SECTION6_TS_S,
    PidController,
    PidParams,
    SosController,
    section6_controller,
)

__all__ = ['PID', 'SECTION6']

_PID = PidParams()


def _pid(v: Mapping[str, Any]) -> PidController:
    fields = ('kp_v_per_um', 'kd_v_s_per_um', 'ki_v_per_um_s', 'n_filter', 'ts_s')
    return PidController(PidParams(**{k: v[k] for k in fields if k in v}))


def _section6(v: Mapping[str, Any]) -> SosController:
    return section6_controller(v.get('ts_s', SECTION6_TS_S))


def _batch_pid(ctrl: PidController, n_runs: int):
    from hdd_controller.batch import BatchPid
    return BatchPid(ctrl, n_runs)


def _batch_sos(ctrl: SosController, n_runs: int):
    from hdd_controller.batch import BatchSos
    return BatchSos(ctrl, n_runs)


PID = ControllerPart(
    name='pid',
    description='the PID (13) of Section 5 (Peng et al., 2005), its three branches',
    params=(
        ParamSpec('kp_v_per_um', _PID.kp_v_per_um, 'PID proportional gain k_p, V/um',
                  unit='V/um'),
        ParamSpec('kd_v_s_per_um', _PID.kd_v_s_per_um, 'PID derivative gain k_d, V s/um',
                  unit='V s/um'),
        ParamSpec('ki_v_per_um_s', _PID.ki_v_per_um_s, 'PID integral gain k_i, V/(um s)',
                  unit='V/(um s)'),
        ParamSpec('n_filter', _PID.n_filter, 'PID derivative filter parameter N (> 0)'),
    ),
    factory=_pid, batch=_batch_pid)

SECTION6 = ControllerPart(
    name='section6',
    description='the 10th-order controller of Section 6, fixed z-domain coefficients',
    factory=_section6, batch=_batch_sos)
