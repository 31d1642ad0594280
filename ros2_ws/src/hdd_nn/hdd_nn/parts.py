"""The adaptive add-ons of this package as registry parts (``hdd_servo.compensators`` entry
points of ``setup.py``; :mod:`hdd_common.registry`).

* ``rbf``: the Gaussian RBF add-on of eqs. (4)-(8) (:class:`~hdd_nn.rbf.RbfCompensator`), its
  configuration an :class:`~hdd_nn.rbf.RbfConfig`; named configurations
  :data:`~hdd_nn.rbf.CONFIG_NAMES` (``paper-sim``, the Table 2 sets, their Section 5
  analogues), ``paper-sim`` by default.
* ``leaky-integrator`` (:class:`~hdd_nn.baselines.LeakyIntegrator`): the RBF's small-signal
  form; named configurations ``li-NAME``, the integrator matched to each RBF configuration
  NAME (:meth:`~hdd_nn.baselines.LeakyIntegratorConfig.matched`), ``li-paper-sim`` by
  default.
* ``dob`` (:class:`~hdd_nn.baselines.DobCompensator`): the disturbance observer; named
  configurations :data:`DOB_CONFIG_NAMES` (``dob-section5``: the PID loop's, 300 Hz;
  ``dob-section6``: the spin stand's, at the low-frequency gain of ``table2-nodes235``),
  ``dob-section5`` by default.

The parameters are the configuration's fields (not ``name`` and ``ts_s``); a node presets them
from the named configuration its ``config`` parameter names, ``custom`` presets nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hdd_common import registry
from hdd_common.params import ParamSpec
from hdd_common.registry import CompensatorPart
from hdd_nn.baselines import (
    DOB_SIGNALS,
    DobCompensator,
    DobConfig,
    LeakyIntegrator,
    LeakyIntegratorConfig,
    rbf_small_signal_gain,
)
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

__all__ = ['DOB', 'DOB_CONFIG_NAMES', 'LEAKY_INTEGRATOR', 'RBF', 'RBF_ARRAYS', 'dob_config',
           'li_config']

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


# --------------------------------------------------------------------------------------------
# The baselines (hdd_nn.baselines)
# --------------------------------------------------------------------------------------------

LI_PREFIX = 'li-'
LI_CONFIG_NAMES = tuple(LI_PREFIX + n for n in CONFIG_NAMES)
"""``li-NAME``: the integrator of the small-signal gain and sigma of RBF configuration NAME."""


def li_config(name: str) -> LeakyIntegratorConfig:
    """The named integrator ``li-NAME`` (matched to the RBF configuration NAME)."""
    if name not in LI_CONFIG_NAMES:
        raise ValueError(f'unknown leaky-integrator configuration {name!r}; known: '
                         f'{", ".join(LI_CONFIG_NAMES)}')
    return LeakyIntegratorConfig.matched(name[len(LI_PREFIX):], name=name)


def _batch_li(configs: Sequence[LeakyIntegratorConfig | None]):
    from hdd_nn.batch import BatchLeakyIntegrator
    return BatchLeakyIntegrator(configs)


def _summary_li(cfg: LeakyIntegratorConfig) -> str:
    g = (f'g = {cfg.gain_v_per_um / cfg.ts_s:.4g} Ts' if cfg.ts_s
         else f'g = {cfg.gain_v_per_um:.4g} V/um per sample')
    return f'{g}, sigma {cfg.sigma:g}' + (f', matched to {cfg.matched_to}'
                                          if cfg.matched_to else '')


LEAKY_INTEGRATOR = CompensatorPart(
    name='leaky-integrator',
    description="the RBF add-on's small-signal form: f_hat(k+1) = (1 - sigma) f_hat(k) + g e(k), "
                'u_NL = -f_hat',
    params=(
        ParamSpec('gain_v_per_um', 0.01, 'integrator gain g per sample, V/um (> 0; matched to '
                                         'an RBF: sum_i Gamma_ii s_i(0, 0)^2)',
                  unit='V/um per sample'),
        ParamSpec('sigma', 1e-6, 'leak per sample, 0 <= sigma < 1', unit='per sample'),
        ParamSpec('matched_to', '', 'label: the RBF configuration whose gain and sigma these '
                                    "are ('' if none)", 'string'),
    ),
    factory=LeakyIntegrator, config_type=LeakyIntegratorConfig, configs=LI_CONFIG_NAMES,
    named=li_config, default_config=LI_PREFIX + 'paper-sim', batch=_batch_li,
    summary=_summary_li, title='leaky integrator')


DOB_CONFIG_NAMES = ('dob-section5', 'dob-section6')
"""Named observers: the Section 5 loop's (PID, Peng's K, 10 kHz, Q corner 300 Hz) and the
spin stand's (10th-order controller, its K and 0.163-sample delay, 33 kHz, at the
low-frequency gain C(1) / T of ``table2-nodes235``)."""


def dob_config(name: str) -> DobConfig:
    """A named observer of :data:`DOB_CONFIG_NAMES`: the nominal plant is the loop's plant
    model's (its registry part's ``nominal``), the controller copy the loop's kind."""
    if name == 'dob-section5':
        nominal = registry.plant('peng').nominal
        return DobConfig(bandwidth_hz=300.0, gain_um_s2_per_v=nominal['gain_um_s2_per_v'],
                         ts_s=nominal['ts_s'], controller_kind='pid', name=name)
    if name == 'dob-section6':
        nominal = registry.plant('spinstand').nominal
        ts = nominal['ts_s']
        ctrl = registry.controller('section6').build({'ts_s': ts})
        c_dc = float(abs(ctrl.frequency_response([0.0])[0]))
        return DobConfig.at_gain(
            rbf_small_signal_gain(named_config('table2-nodes235')), c_dc,
            gain_um_s2_per_v=nominal['gain_um_s2_per_v'], ts_s=ts,
            delay_samples=nominal['delay_s'] / ts, controller_kind='section6', name=name)
    raise ValueError(f'unknown dob configuration {name!r}; known: {", ".join(DOB_CONFIG_NAMES)}')


def _batch_dob(configs: Sequence[DobConfig | None]):
    from hdd_nn.batch import BatchDob
    return BatchDob(configs)


def _summary_dob(cfg: DobConfig) -> str:
    return (f'{cfg.controller_kind}, Q corner {cfg.bandwidth_hz:.4g} Hz, n={cfg.q_order}, '
            f'delay {cfg.delay_samples:.3g} samples, observes {cfg.observed}')


DOB = CompensatorPart(
    name='dob',
    description='a disturbance observer of the matched input disturbance: nominal K/s^2, '
                "binomial Q, its own copy of the loop's controller",
    params=(
        ParamSpec('bandwidth_hz', 300.0, 'corner frequency of each first-order stage of the '
                                         'binomial Q filter, Hz (below Nyquist)', unit='Hz'),
        ParamSpec('gain_um_s2_per_v', 2.35e8, 'gain K of the nominal plant K/s^2, um/s^2 per V '
                                              "(the loop's rigid body)", unit='um/s^2 per V'),
        ParamSpec('q_order', 2, 'order n of the binomial Q filter, 1..8'),
        ParamSpec('delay_samples', 0.0, 'nominal input delay of the plant, samples '
                                        '(0 <= delay < 16)', unit='samples'),
        ParamSpec('controller_kind', 'pid', "the loop's controller kind, run by the observer "
                                            'on the same y and d to know u_L', 'string'),
        ParamSpec('observed', DOB_SIGNALS[0], "signal inverted through the nominal plant: 'y' "
                  "(the position) or 'e' (y - d, a PES-only observer)", choices=DOB_SIGNALS),
    ),
    factory=DobCompensator, config_type=DobConfig, configs=DOB_CONFIG_NAMES, named=dob_config,
    default_config=DOB_CONFIG_NAMES[0], batch=_batch_dob, summary=_summary_dob,
    title='disturbance observer')
