"""ROS parameters of the nodes: declared from :class:`hdd_common.params.ParamSpec` (with their
descriptions, read-only, checked), parameter files checked against the node they must reach.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from hdd_common import registry, topics
from hdd_common.params import ParameterError, ParamSpec

__all__ = ['ROS_STANDARD_PARAMETERS', 'check_params_files', 'declare_parameters',
           'declare_part', 'params_files', 'ros_remap', 'section_reaches']

ROS_STANDARD_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
"""Parameters rclpy itself declares; a parameter file may set them without an error."""


def declare_parameters(node: Node, specs: Iterable[ParamSpec],
                       check_unknown: bool = True) -> dict[str, Any]:
    """Declare every parameter (read-only, with its description) and return checked values.

    Parameters are dynamically typed at the ROS level so that ``timeout_s: 5`` in a YAML file
    is accepted for a double; the kind is then checked here. A parameter already declared (by
    an earlier call) is only read.

    Parameters
    ----------
    node : rclpy.node.Node
        The node.
    specs : iterable of ParamSpec
        The parameters.
    check_unknown : bool
        Also refuse overrides that name no parameter in ``specs`` (give the complete list).

    Raises
    ------
    ParameterError
        A value of the wrong kind, or a parameter in the overrides (parameter file or ``-p``)
        that the node does not declare (a typo would otherwise be ignored silently).
    """
    specs = list(specs)
    values: dict[str, Any] = {}
    for spec in specs:
        kind = spec.resolved_kind()
        default = list(spec.default) if kind.endswith('_array') else spec.default
        descriptor = ParameterDescriptor(description=spec.description, read_only=True,
                                         dynamic_typing=True)
        try:
            if node.has_parameter(spec.name):
                param = node.get_parameter(spec.name)
            else:
                param = node.declare_parameter(spec.name, default, descriptor)
        except Exception as exc:  # rclpy raises several types for bad overrides
            raise ParameterError(f'parameter {spec.name}: {exc}') from None
        values[spec.name] = spec.validate(param.value)
    if not check_unknown:
        return values
    # rclpy keeps the parsed overrides here; there is no public accessor.
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    declared = {s.name for s in specs} | ROS_STANDARD_PARAMETERS
    unknown = sorted(n for n in overrides if n not in declared and not n.startswith('qos_'))
    if unknown:
        value = overrides[unknown[0]].value
        raise ParameterError(f'parameter {unknown[0]}={value!r}: not a parameter of '
                             f'{node.get_name()} (known: {", ".join(s.name for s in specs)})')
    return values


def declare_part(node: Node, spec: ParamSpec, kind: str) -> Any:
    """Declare the parameter ``spec`` that picks a registered part of ``kind`` (a node's
    ``kind``, the plant's ``plant_model``) and return that part, before the part's own
    parameters are declared.

    Raises
    ------
    ParameterError
        ``parameter NAME=VALUE: must be one of ...`` (or the broken part's problem line).
    """
    name = declare_parameters(node, (spec,), check_unknown=False)[spec.name]
    try:
        return registry.parts(kind)[name]
    except KeyError:
        raise ParameterError(f'parameter {spec.name}={name!r}: '
                             f'{registry.refusal(kind, name)}') from None


def params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the ``--ros-args`` of ``args``."""
    out, in_ros = [], False
    it = iter(args)
    for a in it:
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file':
            out.append(next(it, ''))
    return out


def ros_remap(args: Sequence[str], key: str) -> str | None:
    """The value of a ``-r KEY:=VALUE`` remap among the ``--ros-args`` of ``args`` (e.g.
    ``__ns``), the last one winning; None without one."""
    out, in_ros = None, False
    it = iter(args)
    for a in it:
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a in ('-r', '--remap'):
            rule = next(it, '')
            if rule.startswith(f'{key}:='):
                out = rule[len(key) + 2:]
    return out


def section_reaches(key: str, fqn: str) -> bool:
    """Whether a parameter file section ``key`` reaches the node of fully qualified name
    ``fqn``, as rcl matches them (``plant`` is ``/plant``; ``*`` one name, ``**`` any)."""
    parts = [p for p in str(key).strip('/').split('/') if p]
    rx = ''
    for part in parts:
        rx += '(/[^/]+)*' if part == '**' else '/[^/]+' if part == '*' else '/' + re.escape(part)
    return re.fullmatch(rx or '/', fqn) is not None


def check_params_files(node_name: str, args: Sequence[str]) -> None:
    """Refuse parameter files whose sections reach no node, or none of which reaches this one.

    rclpy silently ignores a section named after no node (``plnt:``), or one for the node in
    another namespace (``plant:`` is ``/plant``, not ``/drive1/plant``), and the node would
    run on its defaults.

    Raises
    ------
    ParameterError
        ``parameter file 'F': ...`` naming the file and the section.
    """
    import yaml
    files = params_files(args)
    if not files:
        return
    ns = '/' + (ros_remap(args, '__ns') or '/').strip('/')
    name_here = ros_remap(args, '__node') or node_name
    fqn = ns.rstrip('/') + '/' + name_here
    mine = False
    elsewhere = None  # a section for this node's name in another namespace
    for path in files:
        try:
            with open(path) as fh:
                data = yaml.safe_load(fh)
        except (OSError, yaml.YAMLError) as exc:
            raise ParameterError(f'parameter file {path!r}: '
                                 f'{getattr(exc, "strerror", None) or "not valid YAML"}') from None
        if not isinstance(data, dict) or not data:
            raise ParameterError(f'parameter file {path!r}: must map node names to '
                                 '{ros__parameters: ...}')
        for key, body in data.items():
            name = str(key).rstrip('/').rsplit('/', 1)[-1]
            if str(key).strip('/') not in ('**', '*') and name not in topics.NODE_NAMES:
                raise ParameterError(f'parameter file {path!r}: section {key!r} reaches no '
                                     f"node (nodes: {', '.join(topics.NODE_NAMES)}, /**)")
            if not isinstance(body, dict) or 'ros__parameters' not in body:
                raise ParameterError(f'parameter file {path!r}: section {key!r} has no '
                                     'ros__parameters')
            if section_reaches(key, fqn):
                mine = True
            elif name == name_here:
                elsewhere = (path, key)
    if not mine and elsewhere is not None:
        path, key = elsewhere
        raise ParameterError(f'parameter file {path!r}: section {key!r} is for '
                             f"/{str(key).strip('/')}, not for this node {fqn}; name it "
                             f"'/**/{name_here}' to reach it in any namespace")
    if not mine:
        raise ParameterError(f"parameter file {files[-1]!r}: no section for node "
                             f'{node_name!r}')


