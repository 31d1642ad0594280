"""What a drive of a live add-on node is given and compared by (:mod:`hdd_bag.drive`): the
source bag's measurements, the node's ``-p`` overrides and argv, the configuration to drive
with, the first field in which two configurations differ, and the comparison of the new
outputs with the bag's. No rclpy here."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from hdd_bag import bag as hbag
from hdd_bag.play import raw_messages
from hdd_bag.replay_env import ReplayError
from hdd_common import registry, wire
from hdd_common import topics as tp
from hdd_common.describe import config_to_json, to_jsonable
from hdd_common.params_yaml import ros_overrides
from hdd_common.stamps import step_to_sec_nanosec

__all__ = ['DriveResult', 'DriveSource', 'compare_with_source', 'config_difference',
           'drive_config', 'drive_source', 'nn_node_command', 'nn_node_parameters']


@dataclasses.dataclass(frozen=True)
class DriveSource:
    """A run's bag, checked for a drive (:func:`drive_source`)."""

    run: hbag.RecordedRun
    measurements: list
    """``(bytes, frame)`` of every sample's measurement, the k-th stamped t_k."""
    description: tuple
    """The replay's plant description fields after the run id (``wire.PLANT_DESCRIPTION``)."""


def drive_source(path: str | Path) -> DriveSource:
    """Read a bag to drive an add-on with: its run, its measurements (hellos left out) and the
    description the replay announces (the source's scenario with ``replay_of``).

    Raises
    ------
    ReplayError
        One line: no run, an open-loop replay, no measurement, or one off its sample time.
    """
    src = hbag.read_bag(path, topics=[tp.U_NN.name, tp.NN_STATE.name])
    sc = src.scenario
    if sc is None:
        raise ReplayError(f'bag {str(path)!r} holds no run')
    if src.open_loop:
        raise ReplayError(f'bag {str(path)!r} is itself an open-loop replay; drive its '
                          f'source {src.scenario_dict.get("replay_of")!r} instead')
    meas = []
    for _, d in raw_messages(path, [tp.MEASUREMENT.name]).get(tp.MEASUREMENT.name, []):
        f = wire.MEASUREMENT.decode(d)
        if f.frame_id:  # a hello
            continue
        k = len(meas)
        if (f.sec, f.nanosec) != step_to_sec_nanosec(k, sc.ts_s):
            raise ReplayError(f'measurement {k} of {str(path)!r} is stamped '
                              f'{f.sec}.{f.nanosec:09d}, not t_{k}')
        meas.append((d, f))
    n = len(meas)
    if n == 0:
        raise ReplayError(f'bag {str(path)!r} has no measurements')
    scen = {k: v for k, v in (src.scenario_dict or {}).items() if k != 'plant_model'}
    scen.update(source_plant_model=src.plant_model, replay_of=str(path),
                source_run_id=src.run_id, drive='nn')
    if n != sc.n_steps:
        scen['duration_s'] = n * sc.ts_s
    description = ('replay', float(sc.ts_s), n, True, False, config_to_json(scen),
                   config_to_json(src.plant or {}))
    return DriveSource(src, meas, description)


def nn_node_parameters(config: dict, ts_s: float, run_id: str | None = None,
                       run_token: str | None = None) -> list[str]:
    """``-p`` overrides that make an ``nn_node`` run exactly ``config`` (a recorded add-on
    configuration dict: its fields and ``kind``, an RBF configuration without one).

    The kind is passed as ``kind`` and a known configuration name as ``config`` (so the node's
    ``ts_s`` check applies); every field is passed explicitly, so the node runs the recorded
    values even if the named configuration changed since (recorded configurations without
    the newer fields, e.g. the RBF's reading labels, take their defaults). With ``run_id``
    the node joins that run only.
    """
    cfg = registry.config_from_dict(config)
    part = registry.compensator_for(cfg)
    name = cfg.name or ''
    p: dict[str, object] = {'kind': part.name,
                            'config': name if name in part.configs else 'custom',
                            'ts_s': float(ts_s)}
    for spec in part.params:
        v = getattr(cfg, spec.name)
        p[spec.name] = list(v) if isinstance(v, tuple) else v
    if run_id:
        p['run_id'] = run_id
    if run_token is not None:
        p['run_token'] = run_token
    return ros_overrides(p)


def nn_node_command(config: dict, ts_s: float, *, run_id: str | None = None,
                    timeout_s: float = 10.0, startup_timeout_s: float = 60.0,
                    python: str | None = None, run_token: str | None = None) -> list[str]:
    """argv of an ``nn_node`` process running ``config`` (see :func:`nn_node_parameters`)."""
    return [python or sys.executable, '-m', 'hdd_nn.nn_node', '--ros-args',
            *nn_node_parameters(config, ts_s, run_id, run_token),
            '-p', f'timeout_s:={float(timeout_s)!r}',
            '-p', f'startup_timeout_s:={float(startup_timeout_s)!r}']


def drive_config(recorded: dict | None, name: str | None = None,
                 config_json: str | None = None, law: str | None = None) -> dict:
    """The add-on configuration to drive with, validated, as a dict of its fields.

    Parameters
    ----------
    recorded : dict or None
        The bag's ``hdd_servo.nn_config`` (its ``kind``; none: an RBF configuration).
    name : str, optional
        A registered add-on kind or named configuration (``--nn`` names) instead of the
        recorded one.
    config_json : str, optional
        JSON object text, or the path of a JSON file, of the configuration's fields (and
        ``kind``); fields not given come from ``name``/the recorded configuration.
    law : str, optional
        Weight-law direction override (an add-on with a ``law`` field, the RBF's).

    Returns
    -------
    dict
        The configuration's fields, and ``kind`` unless it is an RBF configuration given
        without one.

    Raises
    ------
    ValueError
        One line naming the bad value.
    """
    if name is not None:
        base = registry.config_dict(registry.resolve_config(name))
    elif recorded is not None:
        base = dict(recorded)
    else:
        base = None
    if config_json is not None:
        text = config_json
        if not text.lstrip().startswith('{'):
            try:
                text = Path(text).read_text()
            except OSError as exc:
                raise ValueError(f'--config-json: cannot read {config_json!r} '
                                 f'({exc.strerror})') from None
        try:
            extra = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f'--config-json: not JSON ({exc.msg}): {config_json!r}') from None
        if not isinstance(extra, dict):
            raise ValueError(f'--config-json must be a JSON object, got {config_json!r}')
        kind = extra.get('kind') or (base or {}).get('kind') or registry.LEGACY_COMPENSATOR
        names = {f.name for f in dataclasses.fields(registry.compensator(kind).config_type)}
        unknown = sorted(set(extra) - names - {'kind'})
        if unknown:
            raise ValueError(f'--config-json: unknown field {unknown[0]!r} (fields: '
                             f'{", ".join(sorted(names))})')
        if base is not None and extra.get('kind', base.get('kind')) != base.get('kind'):
            base = None  # another kind: its own fields only
        base = {**(base or {}), **extra}
        if 'name' not in extra and (name is not None or recorded is not None):
            base['name'] = 'custom'
    if base is None:
        raise ValueError('the bag was recorded without the NN add-on: give --config NAME or '
                         '--config-json')
    kind = base.get('kind') or registry.LEGACY_COMPENSATOR
    part = registry.compensator(kind)
    if law is not None:
        if 'law' not in {f.name for f in dataclasses.fields(part.config_type)}:
            raise ValueError(f'--law {law!r}: the {part.title} add-on has no weight law')
        base['law'] = law
    try:
        cfg = part.from_dict(base)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'invalid {part.title} configuration: {exc}') from None
    out = to_jsonable(cfg)
    if 'kind' in base or kind != registry.LEGACY_COMPENSATOR:
        out['kind'] = kind
    return out


def config_difference(announced: dict, requested: dict) -> tuple[str, object, object] | None:
    """The first parameter field in which two configuration dicts of one add-on kind differ,
    as ``(field, announced, requested)`` (``kind`` first); None if they compute the same
    (``name`` and ``ts_s`` are labels)."""
    kinds = [d.get('kind') or registry.LEGACY_COMPENSATOR for d in (announced, requested)]
    if kinds[0] != kinds[1]:
        return 'kind', kinds[0], kinds[1]
    for f in (p.name for p in registry.compensator(kinds[0]).params):
        a, r = announced.get(f), requested.get(f)
        if isinstance(a, (list, tuple)) or isinstance(r, (list, tuple)):
            a = list(a) if a is not None else None
            r = list(r) if r is not None else None
        if a != r:
            return f, a, r
    return None


@dataclasses.dataclass
class DriveResult:
    """Outcome of :func:`drive_nn`."""

    out_bag: Path
    samples: int
    status: str
    max_abs_du_v: float | None
    """max |u_NL(new) - u_NL(recorded)| (None if the source bag has no u_nn)."""
    max_abs_dfhat_v: float | None
    node_returncode: int | None
    run_id: str = ''
    counts: dict = dataclasses.field(default_factory=dict)


def compare_with_source(src: hbag.RecordedRun, u_nn: np.ndarray, f_hat: np.ndarray
                        ) -> tuple[float | None, float | None]:
    """max |u_NL - recorded u_NL| and max |f_hat - recorded f_hat| over the samples both
    have (None: the source bag has no NN)."""
    if not src.messages.get(tp.U_NN.name):
        return None, None
    a = np.array([float(m.u_v) for _, m in src.messages[tp.U_NN.name]])
    fa = np.array([float(m.f_hat_v) for _, m in src.messages.get(tp.NN_STATE.name, [])])
    m = min(a.size, u_nn.size)
    du = float(np.max(np.abs(a[:m] - u_nn[:m]))) if m else math.nan
    m = min(fa.size, f_hat.size)
    dfh = float(np.max(np.abs(fa[:m] - f_hat[:m]))) if m else math.nan
    return du, dfh
