"""The plant models by name, as the plant node, the in-process loops and the studies build them.

The models themselves are registry parts (:mod:`hdd_plant.parts`, entry points
``hdd_servo.plants``; :mod:`hdd_common.registry`), so a plant of another package is built the
same way. The plant node maps its ROS parameters onto :func:`build_plant` and nothing more, as
the controller node does with :func:`hdd_controller.registry.build_controller`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hdd_common import registry
from hdd_common.protocols import Plant
from hdd_common.registry import PartsView, PlantPart

__all__ = ['PLANT_MODELS', 'PlantPart', 'build_plant', 'plant_model']

PLANT_MODELS: Mapping[str, PlantPart] = PartsView('plant')
"""Every registered plant model, by name (:data:`hdd_common.registry.DEFAULTS` names the
default)."""


def plant_model(name: str) -> PlantPart:
    """The model called ``name``; ValueError naming the parameter and the known ones
    otherwise."""
    try:
        return registry.plant(name)
    except registry.RegistryError as exc:
        raise registry.RegistryError(f'plant_model={name!r}: {exc}') from None


def build_plant(name: str, values: Mapping[str, Any], *, nn: str = 'off'
                ) -> tuple[Any, Plant]:
    """The scenario and plant of one run.

    Parameters
    ----------
    name : str
        A registered plant model (:data:`PLANT_MODELS`).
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
        From the dataclasses' validation, naming the bad value, or an unknown model.
    """
    return plant_model(name).build(values, nn=nn)
