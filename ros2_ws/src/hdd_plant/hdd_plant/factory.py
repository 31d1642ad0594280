"""The plant models by name: the one place that turns a run's parameter values into its
scenario and its plant object (``docs/plant.md``).

The plant node maps its ROS parameters onto :func:`build_plant` and nothing more, as the
controller node does with :func:`hdd_controller.registry.build_controller`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from hdd_common.protocols import Plant
from hdd_common.scenario import StepScenario
from hdd_plant.model import PlantParams, VcmPlant
from hdd_plant.spinstand import SpinStandParams, SpinStandPlant, SpinStandScenario


@dataclass(frozen=True)
class PlantModel:
    """One plant model.

    Parameters
    ----------
    name : str
        The ``plant_model`` parameter value.
    label : str
        For log lines.
    scenario_type, params_type : type
        Its scenario and plant parameter dataclasses (their fields are the node's parameters).
    make : callable
        ``make(scenario, substeps) -> Plant``.
    """

    name: str
    label: str
    scenario_type: type
    params_type: type
    make: Callable[[Any, int], Plant]


def _peng(sc: StepScenario, substeps: int) -> VcmPlant:
    return VcmPlant(PlantParams(ts_s=sc.ts_s, substeps=substeps, disturbance=sc.disturbance))


def _spinstand(sc: SpinStandScenario, substeps: int) -> SpinStandPlant:
    return SpinStandPlant(sc.plant_params(substeps=substeps))


PLANT_MODELS: dict[str, PlantModel] = {
    'peng': PlantModel('peng', 'Peng VCM', StepScenario, PlantParams, _peng),
    'spinstand': PlantModel('spinstand', 'spin stand', SpinStandScenario, SpinStandParams,
                            _spinstand),
}
"""Every plant model; the first is the default."""


def plant_model(name: str) -> PlantModel:
    """The model called ``name``; ValueError naming the known ones otherwise."""
    try:
        return PLANT_MODELS[name]
    except KeyError:
        raise ValueError(f'plant_model={name!r}: must be one of '
                         f"{', '.join(PLANT_MODELS)}") from None


def build_plant(name: str, values: Mapping[str, Any], *, nn: str = 'off'
                ) -> tuple[Any, Plant]:
    """The scenario and plant of one run.

    Parameters
    ----------
    name : str
        A key of :data:`PLANT_MODELS`.
    values : mapping
        Parameter values by field name: the scenario's fields (missing ones take their
        defaults) and ``substeps``.
    nn : str
        The scenario's ``nn`` label (``'on'``/``'off'`` from a node, a configuration name
        in-process).

    Returns
    -------
    (scenario, Plant)

    Raises
    ------
    ValueError
        From the dataclasses' validation, naming the bad value.
    """
    model = plant_model(name)
    fields = {f.name for f in dataclasses.fields(model.scenario_type)} - {'nn'}
    scenario = model.scenario_type(**{k: values[k] for k in fields if k in values}, nn=nn)
    substeps = values.get('substeps', model.params_type().substeps)
    return scenario, model.make(scenario, substeps)
