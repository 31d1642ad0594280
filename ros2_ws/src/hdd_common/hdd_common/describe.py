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

from hdd_common.jsonable import to_jsonable
from hdd_common.registry import LEGACY_COMPENSATOR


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
        The registered plant model.
    scenario : dataclass
        ``StepScenario`` or ``SpinStandScenario`` (its ``ts_s`` and ``n_steps`` are used).
    plant_params : dataclass
        ``PlantParams`` or ``SpinStandParams``.
    use_nn, wait_for_recorder : bool
        Which peers the run requires.
    """
    return (model, float(scenario.ts_s), int(scenario.n_steps), bool(use_nn),
            bool(wait_for_recorder), config_to_json(scenario), config_to_json(plant_params))


PID_GAINS = ('kp_v_per_um', 'kd_v_s_per_um', 'ki_v_per_um_s', 'n_filter')
"""The PID gain fields of ``ControllerDescription`` (NaN for a controller without them)."""


def controller_description(kind: str, ctrl: Any, params: dict[str, Any]) -> tuple:
    """The ``ControllerDescription`` fields after ``run_id``.

    Parameters
    ----------
    kind : str
        The registered controller kind.
    ctrl : Controller
        The controller core; C(z) is announced as second-order sections (rows
        ``[b0 b1 b2 1 a1 a2]``): its ``sos``, else its ``transfer_function()`` of degree 2,
        else none (a controller that is not one linear filter).
    params : dict
        ``ts_s`` and the kind's own parameter values (all of them go into ``params_json``).
    """
    gains = [float(params[n]) if n in params else math.nan for n in PID_GAINS]
    if hasattr(ctrl, 'sos'):
        sos = np.asarray(ctrl.sos, dtype=float).ravel().tolist()
    elif hasattr(ctrl, 'transfer_function'):
        sos = np.concatenate(ctrl.transfer_function()).ravel().tolist()  # den[0] = 1
    else:
        sos = []
    body = {'kind': kind, 'ts_s': float(params['ts_s'])}
    body.update((k, to_jsonable(v)) for k, v in params.items() if k != 'ts_s')
    return (kind, float(params['ts_s']), *gains, sos, config_to_json(body))


def nn_arrays() -> tuple[str, ...]:
    """The per-node array fields of ``NnDescription``, as its ``.msg`` file declares them (the
    RBF's; empty for an add-on without them)."""
    from hdd_common import topics, wire
    return tuple(n for t, n in wire.codec(topics.NN_DESCRIPTION.type).fields if t == 'float64[]')


def nn_description(cfg: Any) -> tuple:
    """The ``NnDescription`` fields after ``run_id``, from an add-on configuration.

    ``config_json`` holds every field of the configuration and, but for an RBF configuration
    (:data:`hdd_common.registry.LEGACY_COMPENSATOR`, whose descriptions have always been
    read as such), its ``kind`` (the class attribute every registered configuration has); the
    typed fields are the RBF's and stay empty (NaN, ``''``) where a configuration has no such
    field.
    """
    body = to_jsonable(cfg)
    if type(cfg).kind != LEGACY_COMPENSATOR:
        body['kind'] = type(cfg).kind
    return (cfg.name, _nan_if_none(cfg.ts_s),
            *(list(map(float, getattr(cfg, f, ()))) for f in nn_arrays()),
            float(getattr(cfg, 'sigma', math.nan)), str(getattr(cfg, 'law', '')),
            config_to_json(body))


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
        Every field of the add-on's configuration (None: no NN in the run).
    run_token : str
        The run token the plant announced in its description's ``header.frame_id`` ('' : a
        run paired without one; ``hdd_lockstep.pairing``).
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
    run_token: str = ''


def run_description(plant: Any, controller: Any = None, nn: Any = None) -> RunDescription:
    """A :class:`RunDescription` from decoded description frames (``hdd_common.wire``)."""
    ctrl = None
    if controller is not None:
        ctrl = json.loads(controller.params_json)
        ctrl['sos'] = [list(controller.sos[i:i + 6]) for i in range(0, len(controller.sos), 6)]
    return RunDescription(
        run_id=plant.run_id, plant_model=plant.plant_model, ts_s=plant.ts_s,
        n_samples=plant.n_samples, use_nn=plant.use_nn,
        scenario=json.loads(plant.scenario_json),
        plant_params=json.loads(plant.plant_params_json),
        controller=ctrl, nn_config=json.loads(nn.config_json) if nn is not None else None,
        run_token=getattr(plant, 'frame_id', ''))
