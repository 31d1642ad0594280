"""What a run is, as its nodes announce it: the description messages and their JSON form.

Each node of a run publishes a description (``hdd_interfaces/msg/*Description``, transient
local) once it has joined the run; the recorder writes the bag's metadata from them, never
from its own parameters (``docs/recording.md``). This module maps the cores' frozen
dataclasses onto the description fields and back, with no rclpy import.
"""

from __future__ import annotations

import dataclasses
import json
import math
import uuid
from typing import Any

import numpy as np


def to_jsonable(v: Any) -> Any:
    """Dataclasses, tuples and numpy values as plain JSON-able dicts, lists and scalars."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: to_jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): to_jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def config_to_json(obj: Any) -> str:
    """JSON text of a dataclass/dict configuration (floats round-trip exactly)."""
    return json.dumps(to_jsonable(obj), sort_keys=True, allow_nan=True)


def new_run_id() -> str:
    """A fresh run id (a random UUID)."""
    return str(uuid.uuid4())


def scenario_line(sc: Any) -> str:
    """One line on a scenario: the step (Section 5) or the spin stand's demand, disturbances
    and disk (``SpinStandScenario`` has a ``demand``)."""
    if not hasattr(sc, 'demand'):
        return (f'step {sc.amplitude_um:g} um at {sc.step_time_s * 1e3:g} ms, disturbance '
                f'{sc.disturbance}')
    demand = {'sine': f'sine {sc.amplitude_um:g} um at {sc.frequency_hz:g} Hz',
              'step': f'step {sc.amplitude_um:g} um at {sc.step_time_s * 1e3:g} ms',
              'none': 'd = 0'}[sc.demand]
    disk = ', '.join(n for n in ('rro', 'windage', 'noise') if getattr(sc, n)) or 'none'
    return (f'{demand}, disturbance {sc.disturbance} ({sc.pivot_scaling}), disk {disk}, '
            f'seed {sc.seed}')


def _nan_if_none(v: float | None) -> float:
    return math.nan if v is None else float(v)


def plant_description(model: str, scenario: Any, plant_params: Any, *, use_nn: bool,
                      wait_for_recorder: bool) -> tuple:
    """The ``PlantDescription`` fields after ``run_id``.

    Parameters
    ----------
    model : str
        ``'peng'`` or ``'spinstand'``.
    scenario : dataclass
        ``StepScenario`` or ``SpinStandScenario`` (its ``ts_s`` and ``n_steps`` are used).
    plant_params : dataclass
        ``PlantParams`` or ``SpinStandParams``.
    use_nn, wait_for_recorder : bool
        Which peers the run requires.
    """
    return (model, float(scenario.ts_s), int(scenario.n_steps), bool(use_nn),
            bool(wait_for_recorder), config_to_json(scenario), config_to_json(plant_params))


def controller_description(kind: str, ctrl: Any, params: dict[str, Any]) -> tuple:
    """The ``ControllerDescription`` fields after ``run_id``.

    Parameters
    ----------
    kind : str
        ``'pid'`` or ``'section6'``.
    ctrl : PidController or SosController
        The controller core; C(z) is announced as second-order sections (rows
        ``[b0 b1 b2 1 a1 a2]``): the SOS controller's own, the PID's one section.
    params : dict
        The node's controller parameters (``ts_s`` and the PID gains).
    """
    pid = kind == 'pid'
    gains = [float(params[n]) if pid else math.nan
             for n in ('kp_v_per_um', 'kd_v_s_per_um', 'ki_v_per_um_s', 'n_filter')]
    sos = (np.asarray(ctrl.sos, dtype=float) if hasattr(ctrl, 'sos')
           else np.concatenate(ctrl.transfer_function()))  # degree 2 over 2, den[0] = 1
    sos = sos.ravel().tolist()
    body = {'kind': kind, 'ts_s': float(params['ts_s'])}
    if pid:
        body.update(zip(('kp_v_per_um', 'kd_v_s_per_um', 'ki_v_per_um_s', 'n_filter'), gains,
                        strict=True))
    return (kind, float(params['ts_s']), *gains, sos, config_to_json(body))


NN_ARRAYS = ('centers_y_um', 'centers_dy_um', 'widths_y_um', 'widths_dy_um', 'gamma')


def nn_description(cfg: Any) -> tuple:
    """The ``NnDescription`` fields after ``run_id``, from an ``RbfConfig``."""
    return (cfg.name, _nan_if_none(cfg.ts_s), *(list(map(float, getattr(cfg, f)))
                                                 for f in NN_ARRAYS),
            float(cfg.sigma), cfg.law, config_to_json(cfg))


@dataclasses.dataclass(frozen=True)
class RunDescription:
    """A run as its nodes described it (the bag's ``hdd_servo.*`` metadata).

    Attributes
    ----------
    run_id : str
    plant_model : str
    ts_s : float
    n_samples : int
    use_nn : bool
    scenario : dict
        The scenario dataclass's fields.
    plant_params : dict
    controller : dict or None
        ``kind``, ``ts_s``, the PID gains (kind ``pid``) and ``sos``.
    nn_config : dict or None
        Every ``RbfConfig`` field (None: no NN in the run).
    """

    run_id: str
    plant_model: str
    ts_s: float
    n_samples: int
    use_nn: bool
    scenario: dict
    plant_params: dict
    controller: dict | None = None
    nn_config: dict | None = None


def run_description(plant: Any, controller: Any = None, nn: Any = None) -> RunDescription:
    """A :class:`RunDescription` from decoded description frames (``hdd_common.wire``)."""
    ctrl = None
    if controller is not None:
        ctrl = json.loads(controller.params_json)
        ctrl['sos'] = [list(controller.sos[i:i + 6]) for i in range(0, len(controller.sos), 6)]
    return RunDescription(
        run_id=plant.run_id, plant_model=plant.plant_model, ts_s=plant.ts_s,
        n_samples=plant.n_samples, use_nn=plant.use_nn,
        scenario=json.loads(plant.scenario_json), plant_params=json.loads(plant.plant_params_json),
        controller=ctrl, nn_config=json.loads(nn.config_json) if nn is not None else None)
