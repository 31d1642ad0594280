"""The tolerances of a population of drives and their command-line spec.

Every factor is drawn uniformly within +-tol % of the nominal value (1): the drive's gain K,
each flexible mode's frequency and pole damping (one factor per mode, drawn independently),
and the levels of pivot friction and bias force. docs/robustness.md gives the defaults and
where they come from. No ROS imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ['SPEC_KEYS', 'Tolerance', 'parse_tolerance']


@dataclass(frozen=True)
class Tolerance:
    """Half-widths of the uniform spreads, % of the nominal value (each in [0, 100)).

    Parameters
    ----------
    gain_pct : float
        Actuator gain K (torque constant over inertia).
    mode_frequency_pct : float
        Frequency of each flexible mode.
    mode_damping_pct : float
        Damping ratio of each flexible mode.
    friction_pct : float
        Level of the pivot friction (every term of Peng's friction law alike).
    bias_pct : float
        Amplitude of the bias (flex-cable) force.
    """

    gain_pct: float = 10.0
    mode_frequency_pct: float = 5.0
    mode_damping_pct: float = 30.0
    friction_pct: float = 50.0
    bias_pct: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and 0.0 <= v < 100.0):
                raise ValueError(f'{f.name} must be a percentage in [0, 100), got {v!r}')
            object.__setattr__(self, f.name, float(v))

    def spec(self) -> str:
        """The spec :func:`parse_tolerance` reads back."""
        return ','.join(f'{k}={getattr(self, a):g}' for k, a in SPEC_KEYS.items())


SPEC_KEYS = {'gain': 'gain_pct', 'freq': 'mode_frequency_pct', 'damping': 'mode_damping_pct',
             'friction': 'friction_pct', 'bias': 'bias_pct'}
"""Keys of a tolerance spec and the :class:`Tolerance` field each sets."""


def parse_tolerance(text: str) -> Tolerance:
    """A :class:`Tolerance` from ``'gain=10,freq=5,damping=30,friction=50,bias=50'``.

    Keys left out keep their defaults; ``'none'`` sets every spread to 0 (the nominal drive,
    only the disturbance realisations differ).

    Raises
    ------
    ValueError
        One line naming the offending item.
    """
    text = text.strip()
    if text == 'none':
        return Tolerance(**{a: 0.0 for a in SPEC_KEYS.values()})
    values: dict[str, float] = {}
    for item in (t.strip() for t in text.split(',')):
        key, sep, val = item.partition('=')
        key = key.strip()
        if not sep or key not in SPEC_KEYS:
            raise ValueError(f'tolerance item {item!r}: expected KEY=PERCENT with KEY one of '
                             f"{', '.join(SPEC_KEYS)} (or the spec 'none')")
        if SPEC_KEYS[key] in values:
            raise ValueError(f'tolerance item {item!r}: {key} given twice')
        try:
            values[SPEC_KEYS[key]] = float(val.rstrip('%'))
        except ValueError:
            raise ValueError(f'tolerance item {item!r}: {val!r} is not a number') from None
    try:
        return Tolerance(**values)
    except ValueError as exc:
        raise ValueError(f'tolerance {text!r}: {exc}') from None
