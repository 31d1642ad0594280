"""The linear controllers by kind, as the controller node and the in-process loops build them.

The kinds themselves are registry parts (:mod:`hdd_controller.parts`, entry points
``hdd_servo.controllers``; :mod:`hdd_common.registry`), so a controller of another package is
built the same way (``docs/extending.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hdd_common import registry
from hdd_common.protocols import Controller
from hdd_common.registry import ControllerPart, PartsView

__all__ = ['CONTROLLERS', 'build_controller']

CONTROLLERS: Mapping[str, ControllerPart] = PartsView('controller')
"""Every registered controller kind, by name (:data:`hdd_common.registry.DEFAULTS` names the
default)."""


def build_controller(kind: str, values: Mapping[str, Any] | None = None) -> Controller:
    """The controller of ``kind`` from parameter values by field name (missing ones take the
    defaults).

    Raises
    ------
    ValueError
        An unknown kind, or a value the controller's validation refuses (named).
    """
    try:
        part = registry.controller(kind)
    except registry.RegistryError as exc:
        raise registry.RegistryError(f'kind={kind!r}: {exc}') from None
    return part.build(values)
