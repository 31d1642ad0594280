"""The adaptive add-ons of this package as registry parts (``hdd_servo.compensators`` entry
points of ``setup.py``; :mod:`hdd_common.registry`).

* ``rbf``: the Gaussian RBF add-on of eqs. (4)-(8) (:class:`~hdd_nn.rbf.RbfCompensator`), its
  configuration an :class:`~hdd_nn.rbf.RbfConfig`; named configurations
  :data:`~hdd_nn.rbf.CONFIG_NAMES` (``paper-sim``, the Table 2 sets, their Section 5
  analogues), ``paper-sim`` by default.

The parameters are the configuration's fields (not ``name`` and ``ts_s``); a node presets them
from the named configuration its ``config`` parameter names, ``custom`` presets nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hdd_common.params import ParamSpec
from hdd_common.registry import CompensatorPart
from hdd_nn.rbf import (
    CONFIG_NAMES,
    INPUT_UNITS,
    LAWS,
    PER_NODE_FIELDS,
    WIDTH_READINGS,
    RbfCompensator,
    RbfConfig,
    named_config,
)

__all__ = ['RBF', 'RBF_ARRAYS']

RBF_ARRAYS = PER_NODE_FIELDS
"""The per-node fields of an :class:`~hdd_nn.rbf.RbfConfig`, one value per node each."""


def _batch(configs: Sequence[RbfConfig | None]):
    from hdd_nn.batch import BatchRbf
    return BatchRbf(configs)


def _summary(cfg: RbfConfig) -> str:
    gamma = ', '.join(f'{g:g}' for g in cfg.gamma)
    return f'l={cfg.n_nodes}, Gamma [{gamma}], law {cfg.law}'


RBF = CompensatorPart(
    name='rbf',
    description='the adaptive Gaussian RBF add-on of eqs. (4)-(8), weight law (6) with '
                'forgetting factor',
    params=(
        ParamSpec('centers_y_um', (), 'centres c_y,i of the position error y - d, um (one per '
                                      'node)', 'double_array', unit='um'),
        ParamSpec('centers_dy_um', (), 'centres c_dy,i of the increment y(k) - y(k-1), um '
                                       '(one per node)', 'double_array', unit='um'),
        ParamSpec('widths_y_um', (), 'widths sigma_y,i of the Gaussians in y - d, um (> 0, '
                                     'one per node)', 'double_array', unit='um'),
        ParamSpec('widths_dy_um', (), 'widths sigma_dy,i of the Gaussians in y(k) - y(k-1), '
                                      'um (> 0, one per node)', 'double_array', unit='um'),
        ParamSpec('gamma', (), 'adaptation gains Gamma_ii, V/um per sample (> 0, one per '
                               'node)', 'double_array', unit='V/um per sample'),
        ParamSpec('sigma', math.nan, 'forgetting factor per sample, 0 < sigma < 1', 'double',
                  unit='per sample'),
        ParamSpec('law', LAWS[0], f"weight-law direction: {' or '.join(repr(x) for x in LAWS)}",
                  choices=LAWS),
        ParamSpec('width_reading', '',
                  'label of the Table 1 width reading the widths come from: '
                  f"{', '.join(repr(x) for x in WIDTH_READINGS)} or '' (none; docs/nn.md); "
                  'recorded in the bag, the widths above are what the add-on uses', 'string'),
        ParamSpec('input_unit', 'um',
                  'label of the unit the Table 1 numbers are read in: '
                  f"{' or '.join(repr(x) for x in INPUT_UNITS)} (docs/nn.md); recorded in the "
                  'bag, the fields above are already in um', 'string'),
    ),
    factory=RbfCompensator, config_type=RbfConfig, configs=CONFIG_NAMES, named=named_config,
    default_config='paper-sim', batch=_batch, summary=_summary, title='RBF')
