"""The parts a servo loop is composed of: what a registered plant model, controller kind or
add-on kind is, checks itself against and builds (:mod:`hdd_common.registry` loads them from
entry points and resolves names).

Every problem is one :class:`RegistryError` line naming the package and the name.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from hdd_common import protocols
from hdd_common.params import ParamSpec

__all__ = ['CompensatorPart', 'ControllerPart', 'PART_TYPES', 'Part', 'PlantPart',
           'RegistryError']

_NAME = re.compile(r'^[a-z][a-z0-9]*([._-][a-z0-9]+)*$')


class RegistryError(ValueError):
    """A registry problem or an unknown name: one line naming the package and the name."""


def _one_line(exc: BaseException) -> str:
    text = ' '.join(str(exc).split())
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


# --------------------------------------------------------------------------------------------
# Parts
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Part:
    """One registered part.

    Parameters
    ----------
    name : str
        Its registry name (lower case, digits and ``-_.``), the entry point's name.
    description : str
        One line.
    params : tuple of ParamSpec
        The parameters a node declares for it (beyond the node's own).
    factory : callable
        Builds the part's object (signature by kind, see the subclasses).
    package : str
        The distribution that registered it (set by the registry).
    """

    KIND: ClassVar[str] = ''

    name: str
    description: str
    params: tuple[ParamSpec, ...] = ()
    factory: Callable[..., Any] | None = None
    package: str = ''

    @property
    def who(self) -> str:
        """``"compensator 'rbf' (package hdd_nn)"``, the start of every line about it."""
        return f'{self.KIND} {self.name!r} (package {self.package or "unknown"})'

    def param(self, name: str) -> ParamSpec:
        """The parameter called ``name``."""
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict[str, Any]:
        """Every parameter's default, by name."""
        return {p.name: p.default for p in self.params}

    def problems(self) -> list[str]:
        """What is malformed about this part (empty: nothing)."""
        out = []
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            out.append(f'name {self.name!r} is not a lower-case name of letters, digits, '
                       "'-', '_' and '.'")
        if (not isinstance(self.description, str) or not self.description.strip()
                or '\n' in self.description):
            out.append('description must be one non-empty line')
        if not callable(self.factory):
            out.append(f'factory {self.factory!r} is not callable')
        names = []
        for p in self.params:
            if not isinstance(p, ParamSpec):
                out.append(f'parameter {p!r} is not a hdd_common.params.ParamSpec')
                continue
            names.append(p.name)
            try:
                p.resolved_kind()
            except ValueError as exc:
                out.append(f'parameter {p.name!r}: {exc}')
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            out.append(f'parameter {dup[0]!r} is declared twice')
        return out

    def describe(self) -> dict:
        """Name, kind, package, description and parameters, JSON-able."""
        return {'kind': self.KIND, 'name': self.name, 'package': self.package,
                'description': self.description, 'params': [p.as_dict() for p in self.params]}

    def _check(self, obj: Any, protocol: type, what: str = 'factory') -> Any:
        missing = protocols.missing(obj, protocol)
        if missing:
            raise RegistryError(f'{self.who}: its {what} returned a {type(obj).__name__}, '
                                f'which is not a {protocol.__name__} (missing '
                                f"{', '.join(missing)}; hdd_common.protocols)")
        return obj

    def _call(self, *args: Any) -> Any:
        """The factory's product; a ValueError (a refused value) passes as it is, any other
        exception becomes this part's one line."""
        try:
            return self.factory(*args)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - a plug-in's bug, reported in one line
            raise RegistryError(f'{self.who}: its factory failed: {_one_line(exc)}') from None


@dataclass(frozen=True)
class PlantPart(Part):
    """A plant model: ``factory(scenario, substeps) -> Plant``.

    Parameters
    ----------
    scenario_type : type
        Frozen dataclass of its runs: fields ``ts_s``, ``nn`` and the demand's, validated in
        ``__post_init__``; ``n_steps`` and ``demand_um(k)`` (:class:`hdd_common.protocols.
        Scenario`).
    params_type : type
        Frozen dataclass of the plant's own parameters with a ``substeps`` default.
    label : str
        Short name for log lines.
    controller : str
        The registered controller kind an orchestrator closes the loop with by default.
    analysis : str
        How a recorded run is analysed (``hdd_studies.analysis``): ``'step'`` (step metrics of
        the demand's ``amplitude_um`` at ``step_time_s``) or ``'spinstand'`` (the spin-stand
        measurements: position-error spectra and, for a sine demand, error rejection).
    nominal : mapping, optional
        The nominal rigid-body model a designer or an observer starts from: ``gain_um_s2_per_v``
        (K of K/s^2), ``delay_s`` (input delay) and ``ts_s`` (its sample period).
    """

    KIND: ClassVar[str] = 'plant'
    ANALYSES: ClassVar[tuple[str, ...]] = ('step', 'spinstand')

    scenario_type: type | None = None
    params_type: type | None = None
    label: str = ''
    controller: str = ''
    analysis: str = 'step'
    nominal: Mapping[str, float] | None = None

    def problems(self) -> list[str]:
        out = super().problems()
        for attr in ('scenario_type', 'params_type'):
            t = getattr(self, attr)
            if not (isinstance(t, type) and dataclasses.is_dataclass(t)):
                out.append(f'{attr} {t!r} is not a dataclass')
        if not out:
            fields = {f.name for f in dataclasses.fields(self.scenario_type)}
            lack = [f for f in ('ts_s', 'nn') if f not in fields]
            lack += [m for m in ('n_steps', 'demand_um') if not hasattr(self.scenario_type, m)]
            if lack:
                out.append(f'scenario_type {self.scenario_type.__name__} lacks '
                           f"{', '.join(lack)}")
            if 'substeps' not in {f.name for f in dataclasses.fields(self.params_type)}:
                out.append(f'params_type {self.params_type.__name__} has no substeps field')
        if self.analysis not in self.ANALYSES:
            out.append(f"analysis {self.analysis!r} is not one of {', '.join(self.ANALYSES)}")
        return out

    def scenario_fields(self) -> tuple[str, ...]:
        """The scenario's fields a node takes as parameters (all but ``nn``)."""
        return tuple(f.name for f in dataclasses.fields(self.scenario_type) if f.name != 'nn')

    def scenario(self, values: Mapping[str, Any], *, nn: str = 'off') -> Any:
        """The scenario of ``values`` (its fields by name; missing ones take the defaults).

        Raises
        ------
        ValueError
            From the scenario's validation, naming the bad value.
        """
        kw = {k: values[k] for k in self.scenario_fields() if k in values}
        return self.scenario_type(**kw, nn=nn)

    def build(self, values: Mapping[str, Any], *, nn: str = 'off') -> tuple[Any, Any]:
        """``(scenario, plant)`` of one run from parameter values by field name (the
        scenario's fields and ``substeps``; missing ones take their defaults).

        Raises
        ------
        ValueError
            From the dataclasses' validation, naming the bad value.
        RegistryError
            The factory failed or returned no :class:`~hdd_common.protocols.Plant`.
        """
        scenario = self.scenario(values, nn=nn)
        substeps = values.get('substeps', self.params_type().substeps)
        return scenario, self._check(self._call(scenario, substeps), protocols.Plant)


@dataclass(frozen=True)
class ControllerPart(Part):
    """A linear controller: ``factory(values) -> Controller``, values by parameter name
    (``ts_s`` always among them; missing ones take the parameters' defaults), and optionally
    its batched twin (``batch``).

    Its product may also have ``sos`` (second-order sections, rows ``[b0 b1 b2 1 a1 a2]``) or
    ``transfer_function()``; the description then announces C(z).
    """

    KIND: ClassVar[str] = 'controller'

    batch: Callable[[Any, int], Any] | None = None
    """``batch(controller, n_runs)``: the batched twin of a controller object over runs, for
    the batched engine and for add-ons that keep a copy of the loop's controller (None:
    none)."""

    def build(self, values: Mapping[str, Any] | None = None) -> Any:
        """The controller of ``values`` (see the class docstring).

        Raises
        ------
        ValueError
            A value the controller's validation refuses (named).
        RegistryError
            The factory failed or returned no :class:`~hdd_common.protocols.Controller`.
        """
        return self._check(self._call(dict(values or {})), protocols.Controller)


@dataclass(frozen=True)
class CompensatorPart(Part):
    """An adaptive add-on: ``factory(config) -> Compensator``.

    Parameters
    ----------
    config_type : type
        Frozen dataclass of its configuration, validated in ``__post_init__``: one field per
        parameter plus ``name`` (the configuration's label) and ``ts_s`` (the sample period it
        is tuned for, s, or None), and the class attribute ``kind`` = the part's name.
    configs : tuple of str
        Its named configurations (``--nn NAME``, the node's ``config``).
    named : callable, optional
        ``named(name) -> config`` for a name of ``configs``.
    default_config : str
        The named configuration the kind's own name stands for ('': the parameters' defaults).
    batch : callable, optional
        ``batch(configs) -> batched twin`` over runs (one config or None each) for the batched
        engine of the studies (``update(y, d)``, ``n_nodes``, ``w_out``, as
        ``hdd_nn.batch.BatchRbf``).
    summary : callable, optional
        ``summary(config) -> str``: a few words on a configuration for labels.
    title : str
        Its name in a sentence ("the RBF add-on"; default: ``name``).
    """

    KIND: ClassVar[str] = 'compensator'
    RESERVED: ClassVar[tuple[str, ...]] = ('name', 'ts_s')

    config_type: type | None = None
    configs: tuple[str, ...] = ()
    named: Callable[[str], Any] | None = None
    default_config: str = ''
    batch: Callable[[Sequence[Any]], Any] | None = None
    summary: Callable[[Any], str] | None = None
    title: str = ''

    def __post_init__(self) -> None:
        if not self.title:
            object.__setattr__(self, 'title', self.name)

    def problems(self) -> list[str]:
        out = super().problems()
        t = self.config_type
        if not (isinstance(t, type) and dataclasses.is_dataclass(t)):
            return [*out, f'config_type {t!r} is not a dataclass']
        fields = {f.name for f in dataclasses.fields(t)}
        if getattr(t, 'kind', None) != self.name:
            out.append(f'config_type {t.__name__}.kind is {getattr(t, "kind", None)!r}, not '
                       f'{self.name!r}')
        lack = [f for f in self.RESERVED if f not in fields]
        if lack:
            out.append(f"config_type {t.__name__} has no {', '.join(lack)} field")
        stray = [p.name for p in self.params if p.name not in fields or p.name in self.RESERVED]
        if stray:
            out.append(f'parameter {stray[0]!r} is not a settable field of {t.__name__}')
        if self.configs and not callable(self.named):
            out.append('configs are listed but named is not callable')
        if self.default_config and self.default_config not in self.configs:
            out.append(f'default_config {self.default_config!r} is not one of its configs')
        for c in self.configs:
            if not isinstance(c, str) or not _NAME.match(c):
                out.append(f'configuration name {c!r} is not a lower-case name')
        return out

    def config(self, name: str = '') -> Any:
        """The named configuration ``name`` ('': :attr:`default_config`, or the parameters'
        defaults labelled with the kind's name)."""
        name = name or self.default_config
        if name:
            if name not in self.configs:
                raise RegistryError(f"{self.who}: no configuration {name!r} (known: "
                                    f"{', '.join(self.configs) or 'none'})")
            return self._check_config(self._named(name))
        return self.from_values(self.defaults(), name=self.name, ts_s=None)

    def _named(self, name: str) -> Any:
        try:
            return self.named(name)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - a plug-in's bug, reported in one line
            raise RegistryError(f'{self.who}: its configuration {name!r} failed: '
                                f'{_one_line(exc)}') from None

    def _check_config(self, cfg: Any) -> Any:
        if type(cfg) is not self.config_type:
            raise RegistryError(f'{self.who}: a configuration is a {type(cfg).__name__}, not '
                                f'its config_type {self.config_type.__name__}')
        return cfg

    def from_values(self, values: Mapping[str, Any], *, name: str,
                    ts_s: float | None) -> Any:
        """A configuration from parameter values (every parameter's by name).

        Raises
        ------
        ValueError
            From the configuration's validation, naming the bad value.
        """
        kw = {p.name: values[p.name] for p in self.params if p.name in values}
        return self.config_type(**kw, name=name, ts_s=ts_s)

    def from_dict(self, d: Mapping[str, Any]) -> Any:
        """The configuration of a recorded dict (its fields; lists become tuples, other keys
        are ignored), equal to the one that was recorded."""
        names = {f.name for f in dataclasses.fields(self.config_type)}
        return self.config_type(**{k: tuple(v) if isinstance(v, list) else v
                                   for k, v in d.items() if k in names})

    def build(self, config: Any) -> Any:
        """The add-on of a configuration of this kind.

        Raises
        ------
        RegistryError
            The factory failed or returned no :class:`~hdd_common.protocols.Compensator`.
        """
        self._check_config(config)
        return self._check(self._call(config), protocols.Compensator)

    def label(self, config: Any) -> str:
        """``"paper-sim (l=3, Gamma [...], law descent)"``: the configuration's name and its
        summary (``kind NAME`` without one)."""
        extra = f'kind {self.name}'
        if self.summary is not None:
            try:
                extra = self.summary(config)
            except Exception:  # noqa: BLE001 - a label never fails a command
                pass
        return f'{getattr(config, "name", "") or "custom"} ({extra})'


PART_TYPES: dict[str, type[Part]] = {'plant': PlantPart, 'controller': ControllerPart,
                                      'compensator': CompensatorPart}
