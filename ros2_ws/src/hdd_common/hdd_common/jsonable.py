"""Plain JSON-able values from dataclasses, tuples and numpy values (no rclpy).

Its own module because the registry and the descriptions both need it and the descriptions
import the registry."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ['to_jsonable']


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
