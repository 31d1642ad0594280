"""ROS 2 parameter values as YAML: ``-p name:=VALUE`` overrides and parameter files.

The one place that quotes a parameter: strings single-quoted (so ``off``, ``none`` or JSON text
stay strings), floats by their shortest round-tripping ``repr`` (every bit survives), NaN and
infinities as YAML's ``.nan`` / ``.inf``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def yaml_value(v: Any) -> str:
    """One parameter value as a YAML scalar or flow sequence (``-p`` or a parameter file)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return '.nan'
        if math.isinf(v):
            return '.inf' if v > 0 else '-.inf'
        return repr(v)  # shortest repr round-trips every bit
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(yaml_value(x) for x in v) + ']'
    raise TypeError(f'cannot write {v!r} as a parameter')


def ros_overrides(params: Mapping[str, Any]) -> list[str]:
    """``['-p', 'name:=value', ...]`` of ``params`` (put after ``--ros-args``)."""
    out: list[str] = []
    for k, v in params.items():
        out += ['-p', f'{k}:={yaml_value(v)}']
    return out


def write_params_file(path: str | Path, params: Mapping[str, Mapping[str, Any]], *,
                      any_namespace: bool = False) -> Path:
    """Write ``{node: {name: value}}`` as a ROS 2 parameter file (``node: ros__parameters:``;
    with ``any_namespace`` the sections are ``/**/node``, which reach the node in every
    namespace)."""
    lines = []
    for node, values in params.items():
        lines += [f"{'/**/' if any_namespace else ''}{node}:", '  ros__parameters:']
        lines += [f'    {k}: {yaml_value(v)}' for k, v in values.items()]
    path = Path(path)
    path.write_text('\n'.join(lines) + '\n')
    return path
