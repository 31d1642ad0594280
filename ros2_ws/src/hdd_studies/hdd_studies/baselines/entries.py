"""The compensators of a loop in the baseline comparison: the RBF sets, their matched leaky
integrators, the disturbance observers, registered extras and the add-ons at the gains the
paper's figures need; and the key of each one's curves.

No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math

from hdd_common import registry
from hdd_nn.baselines import DobConfig, LeakyIntegratorConfig, rbf_small_signal_gain
from hdd_nn.rbf import (
    DEFAULT_READING,
    INPUT_UNITS,
    READINGS,
    S5_CONFIGS,
    TABLE2_NODE_SETS,
    RbfConfig,
    table1_config,
)
from hdd_studies.baselines.config import TARGET_HZ, BaselineStudyConfig, Entry
from hdd_studies.baselines.linearised import LinearisedLoop

__all__ = ['curve_key', 'entries', 'row_key']


def curve_key(entry: Entry) -> tuple:
    """Key of an entry's curves: names repeat across readings."""
    return entry.name, entry.reading, entry.unit


def row_key(row: dict) -> tuple:
    """The curve key (:func:`curve_key`) of a JSON row."""
    return row['config'], row['reading'], row['unit_um_per_unit']


def _scaled_rbf(cfg: RbfConfig, gain_v_per_um: float, name: str) -> RbfConfig:
    """``cfg`` with every Gamma_ii scaled so that its small-signal gain is ``gain_v_per_um``."""
    k = gain_v_per_um / rbf_small_signal_gain(cfg)
    return dataclasses.replace(cfg, gamma=tuple(k * g for g in cfg.gamma), name=name)


def _rbf_sets(loop: str, readings: tuple[str, ...]) -> list[tuple[RbfConfig, str | None]]:
    """The loop's RBF configurations: by registered name where they have one (Section 5, the
    default reading of Section 6), from Table 1 under the other readings."""
    if loop == 'section6':
        return [(registry.resolve_config(name) if r == DEFAULT_READING
                 else table1_config(nodes, name=name, reading=r), r)
                for r in readings for name, nodes in TABLE2_NODE_SETS.items()]
    return [(registry.resolve_config(n), None) for n in ('paper-sim', *S5_CONFIGS)]


def _matched(rbf: RbfConfig, reading: str | None) -> LeakyIntegratorConfig:
    """The integrator matched to ``rbf``: the registered ``li-NAME`` where it exists."""
    name = f'li-{rbf.name}'
    if reading in (None, DEFAULT_READING) and registry.config_owner(name) == \
            LeakyIntegratorConfig.kind:
        return registry.resolve_config(name)
    return LeakyIntegratorConfig.matched(rbf)


def entries(cfg: BaselineStudyConfig, lin: LinearisedLoop) -> tuple[list[Entry], list[dict]]:
    """The compensators of ``cfg.loop`` and the gains the paper's figures need.

    Returns
    -------
    entries : list of Entry
        Linear loop(s) first, then the RBF sets with their matched integrators, the DOBs and
        the add-ons at the needed gains.
    needed : list of dict
        Per target: ``target_db``, ``sigma``, ``gain_v_per_um`` and the names of the
        entries run at that gain.
    """
    loop = cfg.loop
    ts = lin.ts_s
    out = [Entry('linear', 'linear', None, role='linear loop')]
    units = {r: INPUT_UNITS[READINGS[r][1]] for r in cfg.readings} if loop == 'section6' \
        else {}
    if any(u != 1.0 for u in units.values()):
        out.append(Entry('linear-ldv', 'linear', None, unit=2.0,
                         role='linear loop, controller input in LDV volts'))
    seen: dict[tuple, str] = {}
    for rbf, r in _rbf_sets(loop, cfg.readings):
        unit = units.get(r, 1.0)
        out.append(Entry(rbf.name, 'rbf', rbf, unit, r, 'paper configuration'))
        li = _matched(rbf, r)
        key = (li.gain_v_per_um, li.sigma, unit)
        if key in seen:  # the same integrator under another reading: run it once
            continue
        seen[key] = li.name
        out.append(Entry(li.name, li.kind, li, unit, r, f'matched to {rbf.name}'
                         + (f' ({r})' if r else '')))
    # the registered observer of the loop ('dob-section5', 'dob-section6'), varied
    dob0 = registry.resolve_config(f'dob-{loop}')
    dob_fields = {f.name: getattr(dob0, f.name) for f in dataclasses.fields(dob0)
                  if f.name not in ('bandwidth_hz', 'observed', 'name')}
    if loop == 'section6':
        rbf_ref = registry.resolve_config('table2-nodes235')
        for obs in ('y', 'e'):  # dob-section6 sits at the gain of (2,3,5)
            d = dataclasses.replace(dob0, observed=obs, name=f'dob-{obs}-matched')
            out.append(Entry(d.name, d.kind, d, role=f'gain matched to {rbf_ref.name} '
                             f'({DEFAULT_READING})'))
    else:
        for fb in cfg.dob_bandwidths_hz:
            for obs in ('y', 'e'):
                d = dataclasses.replace(dob0, bandwidth_hz=fb, observed=obs,
                                        name=f'dob-{obs}-{fb:g}hz')
                out.append(Entry(d.name, d.kind, d, role=f'bandwidth {fb:g} Hz'))
        rbf_ref = registry.resolve_config('paper-sim')
    sigma = rbf_ref.sigma
    for name in cfg.extra:
        c = registry.resolve_config(name)
        if c is None or (getattr(c, 'ts_s', None) is not None
                         and not math.isclose(c.ts_s, ts, rel_tol=1e-9)):
            raise ValueError(f'extra add-on {name!r}: '
                             + ('no add-on' if c is None else f'its ts_s {c.ts_s!r} is not the '
                                f'{loop} loop\'s {ts!r}'))
        kind = registry.compensator_for(c).name
        out.append(Entry(getattr(c, 'name', '') or name, kind, c, role='registered add-on'))
    needed = []
    for target in cfg.targets_db:
        g = lin.gain_for_improvement(target, sigma)
        item = {'target_db': target, 'frequency_hz': TARGET_HZ, 'sigma': sigma,
                'gain_v_per_um': g, 'entries': []}
        needed.append(item)
        if not math.isfinite(g):
            continue
        tag = f'{target:g}db'
        li = LeakyIntegratorConfig(gain_v_per_um=g, sigma=sigma, name=f'li-{tag}', ts_s=ts)
        rb = _scaled_rbf(rbf_ref, g, f'{rbf_ref.name}-{tag}')
        new = [Entry(li.name, li.kind, li, role=f'{target:g} dB at {TARGET_HZ:g} Hz'),
               Entry(rb.name, 'rbf', rb, 1.0, DEFAULT_READING if loop == 'section6' else None,
                     f'{target:g} dB at {TARGET_HZ:g} Hz (Gamma scaled)')]
        if loop == 'section6':
            for obs in ('y', 'e'):
                try:
                    d = DobConfig.at_gain(g, lin.controller_dc_v_per_um, observed=obs,
                                          name=f'dob-{obs}-{tag}', **dob_fields)
                except ValueError:
                    continue
                new.append(Entry(d.name, d.kind, d, role=f'gain for {target:g} dB at '
                                 f'{TARGET_HZ:g} Hz'))
        item['entries'] = [e.name for e in new]
        out.extend(new)
    return out, needed
