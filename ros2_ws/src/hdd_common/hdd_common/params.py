"""Parameters of the parts and nodes: their specification, checking and error lines (no rclpy).

A :class:`ParamSpec` names one parameter with its default, unit, description and validation.
The registry's parts (:mod:`hdd_common.registry`) list theirs; the nodes declare them as ROS
parameters from these specs (:func:`hdd_ros.params.declare_parameters`), and the same specs
describe the parts in bags and in ``scripts/parts.py``. Every refusal is one
:class:`ParameterError` line, ``parameter NAME=VALUE: ...``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ['KINDS', 'ParamSpec', 'ParameterError', 'coerce', 'core_error', 'require',
           'require_positive_finite']


class ParameterError(ValueError):
    """An invalid parameter; the message names the parameter and its value."""


KINDS = ('double', 'integer', 'bool', 'string', 'double_array', 'string_array')
"""The ROS parameter kinds a spec can have."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Parameters
    ----------
    name : str
        Parameter name (the same as the core's dataclass field where there is one, so the
        core's validation messages name the parameter).
    default : object
        Default value; its Python type fixes the kind unless ``kind`` is given.
    description : str
        One line for ``ParameterDescriptor.description`` (with the unit in words).
    kind : str
        One of :data:`KINDS`; inferred from ``default`` when empty.
    unit : str
        The unit, e.g. ``'um'``, ``'V/um per sample'``, ``'Hz'`` (empty: dimensionless or a
        label).
    check : callable, optional
        ``check(value) -> bool`` on the coerced value; ``False`` is refused with ``condition``.
    condition : str
        What ``check`` demands, completing "must be ...".
    choices : tuple
        The only values allowed (empty: any).
    """

    name: str
    default: Any
    description: str
    kind: str = ''
    unit: str = ''
    check: Callable[[Any], bool] | None = None
    condition: str = ''
    choices: tuple = ()

    def resolved_kind(self) -> str:
        """The kind, inferred from the default if not given."""
        if self.kind:
            if self.kind not in KINDS:
                raise ValueError(f'unknown parameter kind {self.kind!r}')
            return self.kind
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'integer'
        if isinstance(d, float):
            return 'double'
        if isinstance(d, str):
            return 'string'
        if isinstance(d, (list, tuple)) and d and all(isinstance(v, str) for v in d):
            return 'string_array'
        return 'double_array'

    def validate(self, value: Any) -> Any:
        """The value coerced to the spec's kind and checked; :class:`ParameterError`
        otherwise."""
        v = coerce(self, self.resolved_kind(), value)
        if self.choices and v not in self.choices:
            raise ParameterError(f'parameter {self.name}={value!r}: must be one of '
                                 f"{', '.join(map(repr, self.choices))}")
        if self.check is not None and not self.check(v):
            raise ParameterError(f'parameter {self.name}={value!r}: must be '
                                 f'{self.condition or "valid"}')
        return v

    def as_dict(self) -> dict:
        """Name, kind, default, unit and description, JSON-able (for listings and bags)."""
        d = self.default
        return {'name': self.name, 'kind': self.resolved_kind(),
                'default': list(d) if isinstance(d, tuple) else d, 'unit': self.unit,
                'description': self.description}


def coerce(spec: ParamSpec, kind: str, value: Any) -> Any:
    """Check one value against its kind; ints are accepted where doubles are expected."""
    def bad(expect: str) -> ParameterError:
        return ParameterError(f'parameter {spec.name}={value!r}: expected {expect}')

    def is_num(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if kind == 'double':
        if not is_num(value):
            raise bad('a number')
        return float(value)
    if kind == 'integer':
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise bad('an integer')
        return value
    if kind == 'bool':
        if not isinstance(value, bool):
            raise bad('true or false')
        return value
    if kind == 'string':
        if not isinstance(value, str):
            # YAML 1.1 reads off/on/yes/no as booleans.
            raise bad("a string (quote it: 'off')" if isinstance(value, bool) else 'a string')
        return value
    if value is None:  # ``name:=[]`` arrives as an unset parameter
        return ()
    seq = list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist') else None
    if seq is None:
        raise bad('an array')
    if kind == 'double_array':
        if not all(is_num(v) for v in seq):
            raise bad('an array of numbers')
        return tuple(float(v) for v in seq)
    if not all(isinstance(v, str) for v in seq):
        raise bad('an array of strings')
    return tuple(seq)


def require(ok: bool, name: str, value: Any, condition: str) -> None:
    """Raise :class:`ParameterError` naming ``name`` and ``value`` unless ``ok``."""
    if not ok:
        raise ParameterError(f'parameter {name}={value!r}: must be {condition}')


def require_positive_finite(values: Mapping[str, Any], *names: str) -> None:
    """Every named double must be positive and finite."""
    for n in names:
        v = values[n]
        require(math.isfinite(v) and v > 0.0, n, v, 'positive and finite')


def core_error(exc: ValueError, values: Mapping[str, Any]) -> ParameterError:
    """Turn a core dataclass's ValueError into a :class:`ParameterError`.

    The cores name the offending field; where the field is also a parameter its value is
    repeated so the line reads ``parameter NAME=VALUE: <core message>``.
    """
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    hits = []
    for name in values:
        m = re.search(rf'(?<![\w.]){re.escape(name)}(?![\w])', text)
        if m:
            hits.append((m.start(), -len(name), name))
    if hits:
        name = min(hits)[2]  # the first parameter the message names
        return ParameterError(f'parameter {name}={values[name]!r}: {text}')
    return ParameterError(text)
