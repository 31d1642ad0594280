"""What a recorder is told: its parameters and their validation, the ``-p`` overrides and argv
an orchestrator starts it with, and the expectations it checks the run's announcements against
(``hdd_bag.recorder_node``)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hdd_bag import bag as hbag
from hdd_common import registry
from hdd_common.describe import config_to_json
from hdd_common.params import ParameterError, ParamSpec, require, require_positive_finite
from hdd_common.params_yaml import ros_overrides
from hdd_common.scenario import DISTURBANCES
from hdd_lockstep import pairing
from hdd_lockstep.pairing import check_token_param

__all__ = ['PARAMETERS', 'SCENARIO_EXPECTATIONS', 'Expectations', 'RecorderConfig',
           'recorder_command', 'recorder_config', 'recorder_parameters']

SCENARIO_EXPECTATIONS = ('amplitude_um', 'disturbance', 'duration_s', 'ts_s', 'step_time_s')
"""Scenario fields a recorder can be told to expect (both plant models have them)."""


def recorder_parameters(bag_path: str | Path, scenario: Any = None, nn_config: Any = None, *,
                        run_id: str | None = None, timeout_s: float | None = None,
                        startup_timeout_s: float | None = None,
                        chunk_duration_s: float | None = None,
                        chunk_size_bytes: int | None = None,
                        compression: str | None = None,
                        max_bag_size_bytes: int | None = None,
                        max_bag_duration_s: float | None = None) -> list[str]:
    """``--ros-args`` parameter overrides (``['-p', 'name:=value', ...]``) of a recorder.

    Parameters
    ----------
    bag_path : path-like
        New bag directory (the only required parameter).
    scenario : StepScenario or SpinStandScenario, optional
        Expectations: the run's plant model, ``amplitude_um``, ``disturbance``, ``nn``,
        ``duration_s``, ``ts_s`` and ``step_time_s`` must be these (else exit 2 before step
        0). None: record whatever run is announced.
    nn_config : add-on configuration, optional
        Expectation: the NN announces exactly this configuration (e.g. an ``RbfConfig``).
    run_id : str, optional
        Join only this run (the orchestrator's choice, as the nodes get it).
    timeout_s : float, optional
        Seconds without a message of the run before the recorder gives up (default: the
        node's, 30 s).
    startup_timeout_s : float, optional
        Seconds to wait for the run to start (default: the node's, 120 s).
    chunk_duration_s, chunk_size_bytes, compression : optional
        The bag's MCAP chunking (default: the node's, 100 ms of simulated time, 1 MiB,
        ``'none'``); see :class:`hdd_bag.bag.McapBagStorage`.
    max_bag_size_bytes, max_bag_duration_s : optional
        Split the bag into several files by size or simulated duration (default: the
        node's, 0 = no split).
    """
    p: dict[str, Any] = {'bag_path': str(bag_path)}
    if run_id:
        p['run_id'] = run_id
    if scenario is not None:
        p['plant_model'] = hbag.scenario_dict(scenario)['plant_model']
        p.update({'amplitude_um': float(scenario.amplitude_um),
                  'disturbance': scenario.disturbance, 'nn': scenario.nn,
                  'duration_s': float(scenario.duration_s), 'ts_s': float(scenario.ts_s),
                  'step_time_s': float(scenario.step_time_s)})
    if nn_config is not None:
        p['nn_config_json'] = config_to_json(registry.config_dict(nn_config))
    optional = {'timeout_s': timeout_s, 'startup_timeout_s': startup_timeout_s,
                'chunk_duration_s': chunk_duration_s}
    p.update({k: float(v) for k, v in optional.items() if v is not None})
    if chunk_size_bytes is not None:
        p['chunk_size_bytes'] = int(chunk_size_bytes)
    if compression is not None:
        p['compression'] = str(compression)
    if max_bag_size_bytes is not None:
        p['max_bag_size_bytes'] = int(max_bag_size_bytes)
    if max_bag_duration_s is not None:
        p['max_bag_duration_s'] = float(max_bag_duration_s)
    return ros_overrides(p)


def recorder_command(bag_path: str | Path, scenario: Any = None, nn_config: Any = None, *,
                     run_id: str | None = None, timeout_s: float | None = None,
                     startup_timeout_s: float | None = None,
                     python: str | None = None, run_token: str | None = None,
                     namespace: str = '', **storage: Any) -> list[str]:
    """argv of a recorder process (``python -m hdd_bag.recorder_node ...``).

    Check the path first with :func:`hdd_bag.bag.check_new_bag_path` to fail before any
    process starts; the recorder checks again and exits 2 if the path exists.

    Parameters
    ----------
    bag_path, scenario, nn_config, run_id, timeout_s, startup_timeout_s
        See :func:`recorder_parameters`.
    python : str, optional
        Interpreter (default ``sys.executable``).
    run_token : str, optional
        Record only the run paired by this token (default: the node's,
        :data:`hdd_lockstep.pairing.TOKEN_ENV`).
    namespace : str
        The graph's namespace (``-r __ns:=NS``; '' : the root).
    **storage
        ``chunk_duration_s``, ``chunk_size_bytes``, ``compression``, ``max_bag_size_bytes``,
        ``max_bag_duration_s`` (see :func:`recorder_parameters`).
    """
    args = recorder_parameters(bag_path, scenario, nn_config, run_id=run_id,
                               timeout_s=timeout_s, startup_timeout_s=startup_timeout_s,
                               **storage)
    if run_token is not None:
        args += ros_overrides({'run_token': run_token})
    if namespace:
        args += ['-r', f'__ns:={namespace}']
    return [python or sys.executable, '-m', 'hdd_bag.recorder_node', '--ros-args', *args]


@dataclasses.dataclass(frozen=True)
class Expectations:
    """What the recorder was told to expect (None / empty: anything)."""

    run_id: str = ''
    plant_model: str = ''
    scenario: dict = dataclasses.field(default_factory=dict)
    nn: str = ''
    nn_config: dict | None = None
    nn_config_text: str = ''
    run_token: str = ''

    def check_plant(self, f: Any) -> None:
        """Compare a plant description frame with the expectations.

        Raises
        ------
        ParameterError
            ``parameter NAME=VALUE: run <id> announces NAME <announced>`` for the first
            field that differs.
        """
        rid = f.run_id
        if self.plant_model and self.plant_model != f.plant_model:
            raise _mismatch('plant_model', self.plant_model, rid, f.plant_model)
        announced = json.loads(f.scenario_json)
        for name, want in self.scenario.items():
            got = announced.get(name)
            if got != want:
                raise _mismatch(name, want, rid, got)
        if not f.use_nn and self.nn not in ('', 'off'):
            raise _mismatch('nn', self.nn, rid, 'off')
        if not f.use_nn and self.nn_config is not None:
            raise ParameterError(f'parameter nn_config_json={self.nn_config_text!r}: run '
                                 f'{rid} runs without the NN add-on')

    def check_nn(self, rid: str, f: Any) -> None:
        """Compare an NN description frame with the expectations (see :meth:`check_plant`)."""
        announced = json.loads(f.config_json)
        kind = announced.get('kind') or registry.LEGACY_COMPENSATOR
        if self.nn in registry.compensators():  # a kind: any configuration of it
            if kind != self.nn:
                raise _mismatch('nn', self.nn, rid, kind)
        elif self.nn and self.nn != f.name:
            raise _mismatch('nn', self.nn, rid, f.name)
        if self.nn_config is not None:
            want = self.nn_config.get('kind') or registry.LEGACY_COMPENSATOR
            if kind != want:
                raise ParameterError(f'parameter nn_config_json: run {rid} announces kind '
                                     f'{kind!r}, expected {want!r}')
            for name, want in self.nn_config.items():
                if name == 'kind':
                    continue
                got = announced.get(name)
                if _plain(got) != _plain(want):
                    raise ParameterError(f'parameter nn_config_json: run {rid} announces '
                                         f'{name} {got!r}, expected {want!r}')


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


def _mismatch(name: str, want: Any, rid: str, got: Any) -> ParameterError:
    return ParameterError(f'parameter {name}={want!r}: run {rid} announces {name} {got!r}')


PARAMETERS = (
    ParamSpec('bag_path', '', 'bag directory to create (must not exist); required'),
    ParamSpec('run_id', '',
              'join only the run with this id; empty: the first run whose start '
              'handshake the recorder sees'),
    ParamSpec('run_token', pairing.default_token(),
              'record only a run paired by this token (default: the environment variable '
              f'{pairing.TOKEN_ENV}); empty: only a run without one'),
    ParamSpec('plant_model', '',
              'expected plant model, a registered one (empty: any)'),
    ParamSpec('amplitude_um', math.nan,
              'expected step height / sine amplitude of the demand, um (NaN: any)'),
    ParamSpec('disturbance', '',
              f'expected plant disturbance switch, one of {", ".join(DISTURBANCES)} '
              '(empty: any)'),
    ParamSpec('nn', '',
              "expected add-on configuration name (or kind), 'off' for a run without the "
              'add-on (empty: any)'),
    ParamSpec('nn_config_json', '',
              'expected add-on configuration, a JSON object of its fields (and its '
              "'kind'; none: an RBF configuration); each field given must equal the "
              'announced one (empty: any)'),
    ParamSpec('duration_s', math.nan, 'expected simulated duration, s (NaN: any)'),
    ParamSpec('ts_s', math.nan, 'expected sample period, s (NaN: any)'),
    ParamSpec('step_time_s', math.nan, 'expected time of the demand step, s (NaN: any)'),
    ParamSpec('timeout_s', 30.0,
              'wall-clock seconds without any message of the run after which the '
              "recorder finalises the bag and exits 1 (longer than the plant's)"),
    ParamSpec('chunk_duration_s', hbag.DEFAULT_CHUNK_DURATION_S,
              'simulated seconds one MCAP chunk spans at most; a chunk is written to the '
              'file when it closes, so a SIGKILL loses at most this much of the run'),
    ParamSpec('chunk_size_bytes', hbag.DEFAULT_CHUNK_SIZE_BYTES,
              'uncompressed bytes after which a chunk closes at the next sample'),
    ParamSpec('compression', 'none', "MCAP chunk compression, 'none' or 'zstd'"),
    ParamSpec('max_bag_size_bytes', 0,
              'split the bag into NAME_0.mcap, NAME_1.mcap, ... once a file holds this '
              'many bytes, at the next sample (0: no split; else at least '
              f'{hbag.MIN_SPLIT_SIZE_BYTES}), as ros2 bag record --max-bag-size'),
    ParamSpec('max_bag_duration_s', 0.0,
              'split the bag once a file spans this many simulated seconds (0: no '
              'split), as ros2 bag record --max-bag-duration'),
    ParamSpec('startup_timeout_s', 120.0,
              'wall-clock seconds to wait for a run to start before the recorder '
              "finalises an empty bag and exits 1 (longer than the plant's)"),
)
"""The recorder's ROS parameters (declared by :class:`hdd_bag.recorder_node.RecorderNode`)."""


@dataclasses.dataclass(frozen=True)
class RecorderConfig:
    """A recorder's validated parameters (:func:`recorder_config`)."""

    bag_path: Path
    expectations: Expectations
    timeout_s: float
    startup_timeout_s: float
    storage: dict
    """Keyword arguments of :class:`hdd_bag.bag.RunBagWriter`: chunking and splitting."""


def recorder_config(g: Mapping[str, Any]) -> RecorderConfig:
    """Validate the values of :data:`PARAMETERS` (by name) into a :class:`RecorderConfig`.

    Raises
    ------
    ParameterError
        One line naming the parameter and its value (an existing bag path included).
    """
    require(bool(g['bag_path']), 'bag_path', g['bag_path'],
            'the bag directory to create (required)')
    try:
        path = hbag.check_new_bag_path(g['bag_path'])
    except hbag.BagPathError as exc:
        raise ParameterError(f'parameter bag_path={g["bag_path"]!r}: {exc}') from None
    require_positive_finite(g, 'timeout_s', 'startup_timeout_s', 'chunk_duration_s')
    require(g['chunk_size_bytes'] > 0, 'chunk_size_bytes', g['chunk_size_bytes'],
            'a positive number of bytes')
    require(g['compression'] in hbag.COMPRESSIONS, 'compression', g['compression'],
            "'none' or 'zstd'")
    size, duration = g['max_bag_size_bytes'], g['max_bag_duration_s']
    require(size == 0 or size >= hbag.MIN_SPLIT_SIZE_BYTES, 'max_bag_size_bytes', size,
            f'0 (no split) or at least {hbag.MIN_SPLIT_SIZE_BYTES} bytes')
    require(math.isfinite(duration) and duration >= 0.0, 'max_bag_duration_s', duration,
            '0 (no split) or positive and finite simulated seconds')
    storage = {'chunk_duration_s': float(g['chunk_duration_s']),
               'chunk_size_bytes': int(g['chunk_size_bytes']), 'compression': g['compression'],
               'max_bag_size_bytes': int(size), 'max_bag_duration_s': float(duration)}
    models = tuple(registry.plants())
    require(g['plant_model'] in ('', *models), 'plant_model', g['plant_model'],
            f"one of {', '.join(models)} or empty")
    require(g['disturbance'] in ('', *DISTURBANCES), 'disturbance', g['disturbance'],
            f'one of {", ".join(DISTURBANCES)} or empty')
    scenario = {}
    for name in SCENARIO_EXPECTATIONS:
        v = g[name]
        if isinstance(v, str):
            if v:
                scenario[name] = v
        elif not math.isnan(v):
            require(math.isfinite(v), name, v, 'finite (NaN: no expectation)')
            scenario[name] = v
    nn, text = g['nn'], g['nn_config_json']
    nn_config = _nn_expectation(nn, text)
    exp = Expectations(run_id=g['run_id'], plant_model=g['plant_model'], scenario=scenario,
                       nn=nn, nn_config=nn_config, nn_config_text=text,
                       run_token=check_token_param(g['run_token']))
    return RecorderConfig(bag_path=path, expectations=exp, timeout_s=g['timeout_s'],
                          startup_timeout_s=g['startup_timeout_s'], storage=storage)


def _nn_expectation(nn: str, text: str) -> dict | None:
    """Check the ``nn`` and ``nn_config_json`` expectations; the configuration's fields."""
    if nn not in ('', 'off', 'custom'):
        names = registry.compensator_names()
        require(nn in names, 'nn', nn, f"one of {', '.join(names)}, 'custom', 'off' or empty")
    nn_config = None
    if text:
        try:
            nn_config = json.loads(text)
        except json.JSONDecodeError:
            nn_config = None
        require(isinstance(nn_config, dict), 'nn_config_json', text,
                "a JSON object of an add-on configuration's fields")
        kind = nn_config.get('kind') or registry.LEGACY_COMPENSATOR
        try:
            cls = registry.compensator(kind).config_type
        except registry.RegistryError as exc:
            raise ParameterError(f'parameter nn_config_json={text!r}: {exc}') from None
        names = {f.name for f in dataclasses.fields(cls)} | {'kind'}
        unknown = sorted(set(nn_config) - names)
        require(not unknown, 'nn_config_json', text,
                f'{cls.__name__} fields only ({unknown[0] if unknown else ""!r} is not one)')
        require(nn != 'off', 'nn_config_json', text, "empty when nn is 'off'")
    return nn_config
