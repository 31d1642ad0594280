"""The parts a servo loop is composed of, by name: plants, linear controllers, adaptive add-ons.

One registry per kind of part, filled from Python entry points (:mod:`importlib.metadata`):

===============  ===========================  ========================
kind             entry-point group            an entry is a
===============  ===========================  ========================
``plant``        ``hdd_servo.plants``         :class:`PlantPart`
``controller``   ``hdd_servo.controllers``    :class:`ControllerPart`
``compensator``  ``hdd_servo.compensators``   :class:`CompensatorPart`
===============  ===========================  ========================

The project's own parts are registered exactly like a plug-in's (the ``setup.py`` of
``hdd_plant``, ``hdd_controller`` and ``hdd_nn``); a package outside this repository adds one
by declaring an entry point, with no edit to the project (``docs/extending.md``)::

    entry_points={'hdd_servo.compensators': ['my-addon = my_pkg.parts:MY_ADDON']}

The entry point's object is a part (or a callable without arguments that returns one) whose
``name`` is the entry point's name. A part knows its name, a one-line description, its
parameters (:class:`~hdd_common.params.ParamSpec`: name, default, unit, description,
validation) and its factory. The nodes declare their ROS parameters from it, the descriptions
and the bag metadata are written from it, and the orchestrator, the recorder, replay, the
analysis, the studies and the design tools resolve names here: no other module names a plant
model, a controller kind or an add-on kind.

Problems are one line each, naming the package and the name (:class:`RegistryError`): a name
registered twice, an entry point that does not load or is not a part of its group, a malformed
part, a factory whose product does not satisfy :mod:`hdd_common.protocols`. A broken entry is
left out, :func:`problems` lists it, and asking for its name raises its line. Nothing here
imports rclpy.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from hdd_common.jsonable import to_jsonable
from hdd_common.params import ParamSpec
from hdd_common.parts import (  # noqa: F401 - re-exported: what a part is
    PART_TYPES,
    CompensatorPart,
    ControllerPart,
    Part,
    PlantPart,
    RegistryError,
    _one_line,
)

__all__ = [
    'CompensatorPart', 'ControllerPart', 'DEFAULTS', 'GROUPS', 'LEGACY_COMPENSATOR', 'NO_ADDON',
    'Part', 'PartsView', 'PlantPart', 'RegistryError', 'batch_compensators', 'broken',
    'build_compensator', 'compensator', 'compensator_for', 'compensator_names', 'compensators',
    'config_dict', 'config_from_dict', 'config_label', 'config_owner', 'controller', 'controllers',
    'iter_parts', 'kind_parameter', 'parts', 'plant', 'plant_for', 'plants', 'problems', 'refusal',
    'reload', 'resolve_config', 'union_params',
]

GROUPS = {'plant': 'hdd_servo.plants', 'controller': 'hdd_servo.controllers',
          'compensator': 'hdd_servo.compensators'}
"""Kind of part -> its entry-point group."""

DEFAULTS = {'plant': 'peng', 'controller': 'pid', 'compensator': 'rbf'}
"""The part of each kind that a node or a script takes when none is named."""

NO_ADDON = ('off', 'linear')
"""Add-on names that mean "no add-on" (a scenario's ``nn='off'``, the studies' linear loop)."""

LEGACY_COMPENSATOR = 'rbf'
"""The kind of a recorded add-on configuration that names none: descriptions and bags written
before add-ons had kinds carry an RBF configuration."""

# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------

@dataclass
class _Group:
    parts: dict[str, Part]
    broken: dict[str, str]  # name -> its problem line


_GROUPS: dict[str, _Group] = {}
_CONFIGS: dict[str, str] | None = None  # compensator configuration name -> kind
_CONFIG_BROKEN: dict[str, str] = {}


def _dist_name(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, 'dist', None)
    return getattr(dist, 'name', None) or ep.value.split(':', 1)[0].split('.', 1)[0]


def _load(kind: str) -> _Group:
    group = _GROUPS.get(kind)
    if group is not None:
        return group
    ep_group = GROUPS[kind]
    by_name: dict[str, list[importlib.metadata.EntryPoint]] = {}
    for ep in importlib.metadata.entry_points(group=ep_group):
        by_name.setdefault(ep.name, []).append(ep)
    parts: dict[str, Part] = {}
    broken: dict[str, str] = {}
    for name, eps in sorted(by_name.items()):
        if len({_dist_name(ep) for ep in eps}) > 1 or len(eps) > 1:
            pkgs = ' and '.join(sorted(_dist_name(ep) for ep in eps))
            broken[name] = (f'{kind} {name!r}: registered twice in {ep_group}, by {pkgs}; '
                            'uninstall one')
            continue
        ep = eps[0]
        who = f'{kind} {name!r} (package {_dist_name(ep)})'
        try:
            obj = ep.load()
            if not isinstance(obj, Part) and callable(obj):
                obj = obj()
        except Exception as exc:  # noqa: BLE001 - any plug-in failure is one line
            broken[name] = f'{who}: entry point {ep.value!r} does not load: {_one_line(exc)}'
            continue
        cls = PART_TYPES[kind]
        if not isinstance(obj, cls):
            broken[name] = (f'{who}: entry point {ep.value!r} is a {type(obj).__name__}, not '
                            f'a hdd_common.registry.{cls.__name__}')
            continue
        if obj.name != name:
            broken[name] = (f'{who}: the entry point is named {name!r} but its part '
                            f'{obj.name!r}')
            continue
        obj = dataclasses.replace(obj, package=_dist_name(ep))
        bad = obj.problems()
        if bad:
            broken[name] = f'{obj.who}: {bad[0]}'
            continue
        parts[name] = obj
    group = _Group(parts, broken)
    _GROUPS[kind] = group
    return group


def reload() -> None:
    """Forget what was loaded; the next lookup reads the entry points again (after a
    ``sys.path`` change, in tests)."""
    global _CONFIGS
    importlib.invalidate_caches()
    _GROUPS.clear()
    _CONFIGS = None
    _CONFIG_BROKEN.clear()


def problems() -> list[str]:
    """Every problem line of every group (empty: all parts loaded)."""
    out = []
    for kind in GROUPS:
        out += list(_load(kind).broken.values())
    _config_index()
    out += [v for k, v in _CONFIG_BROKEN.items() if k not in _load('compensator').broken]
    return out


def broken(kind: str, name: str) -> str | None:
    """The problem line of ``name`` if it is a broken entry of ``kind`` (for ``'compensator'``
    also a clashing configuration name), else None."""
    line = _load(kind).broken.get(name)
    if line is None and kind == 'compensator':
        _config_index()
        line = _CONFIG_BROKEN.get(name)
    return line


def refusal(kind: str, name: str) -> str:
    """Why ``name`` cannot be used as a part of ``kind``: its problem line if it is broken,
    else ``must be one of ...`` (the end of a one-line parameter error)."""
    return broken(kind, name) or f"must be one of {', '.join(parts(kind)) or 'none'}"


def parts(kind: str) -> dict[str, Part]:
    """The loaded parts of one kind (``'plant'``, ``'controller'``, ``'compensator'``), by name,
    in name order."""
    return dict(_load(kind).parts)


def _get(kind: str, name: str) -> Part:
    g = _load(kind)
    if name in g.parts:
        return g.parts[name]
    if name in g.broken:
        raise RegistryError(g.broken[name])
    raise RegistryError(f'{kind} {name!r} is not registered (known: '
                        f"{', '.join(g.parts) or 'none'}; entry points {GROUPS[kind]})")


def plants() -> dict[str, PlantPart]:
    """Every plant model, by name."""
    return parts('plant')  # type: ignore[return-value]


def controllers() -> dict[str, ControllerPart]:
    """Every controller kind, by name."""
    return parts('controller')  # type: ignore[return-value]


def compensators() -> dict[str, CompensatorPart]:
    """Every add-on kind, by name."""
    return parts('compensator')  # type: ignore[return-value]


def plant(name: str) -> PlantPart:
    """The plant model ``name``; :class:`RegistryError` otherwise."""
    return _get('plant', name)  # type: ignore[return-value]


def controller(name: str) -> ControllerPart:
    """The controller kind ``name``; :class:`RegistryError` otherwise."""
    return _get('controller', name)  # type: ignore[return-value]


def compensator(name: str) -> CompensatorPart:
    """The add-on kind ``name``; :class:`RegistryError` otherwise."""
    return _get('compensator', name)  # type: ignore[return-value]


def plant_for(scenario: Any) -> PlantPart:
    """The plant model whose runs are scenarios of ``type(scenario)``."""
    for part in plants().values():
        if type(scenario) is part.scenario_type:
            return part
    raise RegistryError(f'no registered plant runs a {type(scenario).__name__}')


# --------------------------------------------------------------------------------------------
# Add-on names: kinds and named configurations
# --------------------------------------------------------------------------------------------

def _config_index() -> dict[str, str]:
    global _CONFIGS
    if _CONFIGS is not None:
        return _CONFIGS
    kinds = compensators()
    owners: dict[str, list[str]] = {}
    for kind, part in kinds.items():
        for c in part.configs:
            owners.setdefault(c, []).append(kind)
    index: dict[str, str] = {}
    for c, ks in owners.items():
        if c in NO_ADDON:
            _CONFIG_BROKEN[c] = (f'{kinds[ks[0]].who}: configuration {c!r} is a reserved '
                                 f"name ({', '.join(NO_ADDON)} mean no add-on)")
        elif len(ks) > 1 or (c in kinds and c != ks[0]):
            owners_of = [*ks, c] if c in kinds and c not in ks else ks
            who = ' and '.join(kinds[k].who for k in owners_of)
            _CONFIG_BROKEN[c] = f'add-on name {c!r}: declared by {who}'
        else:
            index[c] = ks[0]
    for k in [*kinds, *_load('compensator').broken]:
        if k in NO_ADDON:
            _CONFIG_BROKEN[k] = f"compensator {k!r}: a reserved name ({', '.join(NO_ADDON)})"
    _CONFIGS = index
    return index


def compensator_names() -> tuple[str, ...]:
    """What ``--nn`` accepts besides :data:`NO_ADDON`: every add-on kind and every named
    configuration (kinds first, each in name order)."""
    index = _config_index()
    kinds = [k for k in compensators() if k not in _CONFIG_BROKEN]
    return (*kinds, *sorted(c for c in index if c not in kinds))


def resolve_config(name: str) -> Any:
    """The add-on configuration ``name`` stands for: a kind (its default configuration) or a
    named configuration of one; None for :data:`NO_ADDON`.

    Raises
    ------
    RegistryError
        An unknown or broken name (one line, naming what is known).
    """
    if name in NO_ADDON:
        return None
    if name in _CONFIG_BROKEN:
        raise RegistryError(_CONFIG_BROKEN[name])
    index = _config_index()
    if name in index:
        return compensator(index[name]).config(name)
    g = _load('compensator')
    if name in g.parts:
        return g.parts[name].config()
    if name in g.broken:
        raise RegistryError(g.broken[name])
    raise RegistryError(f'unknown add-on {name!r}: must be one of '
                        f"{', '.join((*NO_ADDON, *compensator_names()))}")


def config_owner(name: str) -> str | None:
    """The add-on kind of a named configuration or kind ``name`` (None: neither)."""
    if name in compensators():
        return name
    return _config_index().get(name)


def compensator_for(config: Any) -> CompensatorPart:
    """The add-on kind of a configuration object (``type(config).kind``)."""
    kind = getattr(type(config), 'kind', None)
    if not isinstance(kind, str):
        raise RegistryError(f'a {type(config).__name__} is no add-on configuration (it has no '
                            'kind)')
    return compensator(kind)


def build_compensator(config: Any) -> Any:
    """The add-on object of a configuration of any registered kind."""
    return compensator_for(config).build(config)


def config_from_dict(d: Mapping[str, Any]) -> Any:
    """The configuration of a recorded add-on dict: its ``kind`` (else
    :data:`LEGACY_COMPENSATOR`) and fields."""
    return compensator(d.get('kind') or LEGACY_COMPENSATOR).from_dict(d)


def config_dict(config: Any) -> dict[str, Any]:
    """A configuration's fields plus ``kind``, JSON-able (the inverse of
    :func:`config_from_dict`)."""
    out = to_jsonable(config)
    out['kind'] = compensator_for(config).name
    return out


def config_label(d: Mapping[str, Any]) -> str:
    """``NAME (summary)`` of a recorded add-on configuration dict (the RBF's summary: ``l=L,
    Gamma [...], law LAW``); a kind not installed here is said so, never an error."""
    try:
        cfg = config_from_dict(d)
        return compensator_for(cfg).label(cfg)
    except (TypeError, ValueError):  # a kind not installed here, or fields it does not take
        return (f"{d.get('name') or 'custom'} (kind {d.get('kind') or LEGACY_COMPENSATOR}, "
                'not loadable here)')


def batch_compensators(configs: Sequence[Any]) -> Any:
    """The batched twin of one add-on configuration (or None) per run; None when every run is
    without add-on.

    Runs of one kind go to that kind's ``batch``; a batch of several kinds is split by kind
    (:class:`_MixedBatch`).

    Raises
    ------
    RegistryError
        A kind without a batched twin.
    """
    configs = list(configs)
    kinds = {compensator_for(c).name for c in configs if c is not None}
    if not kinds:
        return None
    for k in sorted(kinds):
        if compensator(k).batch is None:
            raise RegistryError(f'{compensator(k).who}: has no batched twin (batch); the '
                                'batched studies cannot run it')
    if len(kinds) == 1:
        return compensator(kinds.pop()).batch(configs)
    return _MixedBatch(configs)


class _MixedBatch:
    """Runs of several add-on kinds as one batched add-on: each kind's twin advances its own
    rows (the others see None), and the outputs are gathered per run."""

    def __init__(self, configs: Sequence[Any]) -> None:
        import numpy as np

        self._np = np
        self.n_runs = len(configs)
        self._parts = []
        for k in sorted({compensator_for(c).name for c in configs if c is not None}):
            rows = [i for i, c in enumerate(configs)
                    if c is not None and compensator_for(c).name == k]
            self._parts.append((np.array(rows, dtype=int),
                                compensator(k).batch([configs[i] for i in rows])))
        self.n_nodes = max(b.n_nodes for _, b in self._parts)

    def reset(self) -> None:
        """Every twin back to its start."""
        for _, b in self._parts:
            b.reset()

    @property
    def w_out(self) -> Any:
        """State that produced the last output, padded, shape (n_runs, n_nodes)."""
        out = self._np.zeros((self.n_runs, self.n_nodes))
        for rows, b in self._parts:
            w = b.w_out
            out[rows, :w.shape[1]] = w
        return out

    def update(self, y_um: Any, d_um: Any) -> tuple[Any, Any]:
        """(u_NL(k), f_hat(k)) of every run, V."""
        u = self._np.zeros(self.n_runs)
        f = self._np.zeros(self.n_runs)
        for rows, b in self._parts:
            u[rows], f[rows] = b.update(y_um[rows], d_um[rows])
        return u, f


def kind_parameter(param_name: str, kind: str, extra: str = '') -> ParamSpec:
    """The parameter that picks a part of ``kind`` (a node's ``kind`` or ``plant_model``):
    default :data:`DEFAULTS`, its description listing every registered part."""
    listing = '; '.join(f"'{n}': {p.description}" for n, p in parts(kind).items())
    return ParamSpec(param_name, DEFAULTS[kind],
                     f'{kind} ({GROUPS[kind]} entry points): {listing}{extra}')


def union_params(kind: str, *base: ParamSpec) -> tuple[ParamSpec, ...]:
    """``base`` and then every registered part's parameters of ``kind`` (a name once, its first
    spec): every parameter a node of that kind may declare."""
    out: dict[str, ParamSpec] = {}
    for spec in (*base, *(p for part in parts(kind).values() for p in part.params)):
        out.setdefault(spec.name, spec)
    return tuple(out.values())


class PartsView(Mapping):
    """A live read-only mapping name -> part of one kind, in name order (what the registry
    holds when it is read, so it can be a module constant loaded on first use)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def __getitem__(self, name: str) -> Part:
        return parts(self.kind)[name]

    def __iter__(self) -> Iterator[str]:
        return iter(parts(self.kind))

    def __len__(self) -> int:
        return len(parts(self.kind))

    def __repr__(self) -> str:
        return f'PartsView({self.kind!r}: {", ".join(self)})'


def iter_parts() -> Iterator[Part]:
    """Every loaded part of every kind (plants, controllers, compensators)."""
    for kind in GROUPS:
        yield from parts(kind).values()
