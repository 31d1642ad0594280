"""ROS 2 node of the adaptive RBF add-on: u_NL(k) = -w(k)'s(Phi_k), one output per sample.

Subscribes ``/hdd/measurement`` (y(k), d(k)) and ``/hdd/run_end``; publishes ``/hdd/u_nn``
(u_NL(k)) and then ``/hdd/nn_state`` (f_hat(k) and w(k), the weights that produced u_NL(k)),
both stamped with the measurement's t_k, and its whole configuration on
``/hdd/description/nn`` once it has joined a run. Purely reactive, like the controller node.

The configuration is a named one (``config``, see :data:`hdd_nn.rbf.CONFIG_NAMES`); every field
can be overridden by its own parameter, whose default is the named configuration's value.
With ``config: custom`` nothing is preset and every field must be given.

Run it::

    python -m hdd_nn.nn_node --ros-args --params-file ros2_ws/src/hdd_nn/config/section5.yaml
"""

from __future__ import annotations

import math
import sys

from hdd_common import topics, wire
from hdd_common.describe import nn_description
from hdd_common.ros import (
    NodeError,
    ParameterError,
    ParamSpec,
    ReactiveNode,
    core_error,
    declare_parameters,
    require,
    require_positive_finite,
    run_node,
)
from hdd_nn.rbf import (
    CONFIG_NAMES,
    INPUT_UNITS,
    LAWS,
    WIDTH_READINGS,
    NonFiniteError,
    RbfCompensator,
    RbfConfig,
    named_config,
)

NODE_NAME = 'nn'
CUSTOM = 'custom'

CONFIG_PARAM = ParamSpec(
    'config', 'paper-sim',
    f"named RBF configuration ({', '.join(CONFIG_NAMES)}), or '{CUSTOM}' to give every field "
    'below explicitly; the fields below override it')
BASE_PARAMS = (
    ParamSpec('ts_s', 1e-4, "sample period T_s, s (must equal the plant's and the "
                            "configuration's)"),
    *ReactiveNode.PEER_PARAMS,
)
FIELD_DESCRIPTIONS = {
    'centers_y_um': 'centres c_y,i of the position error y - d, um (one per node)',
    'centers_dy_um': 'centres c_dy,i of the increment y(k) - y(k-1), um (one per node)',
    'widths_y_um': 'widths sigma_y,i of the Gaussians in y - d, um (> 0, one per node)',
    'widths_dy_um': 'widths sigma_dy,i of the Gaussians in y(k) - y(k-1), um (> 0, one per node)',
    'gamma': 'adaptation gains Gamma_ii, V/um per sample (> 0, one per node)',
    'sigma': 'forgetting factor per sample, 0 < sigma < 1',
    'law': f"weight-law direction: {' or '.join(repr(x) for x in LAWS)}",
    'width_reading': "label of the Table 1 width reading the widths come from: "
                     f"{', '.join(repr(x) for x in WIDTH_READINGS)} or '' (none; docs/nn.md); "
                     'recorded in the bag, the widths above are what the add-on uses',
    'input_unit': 'label of the unit the Table 1 numbers are read in: '
                  f"{' or '.join(repr(x) for x in INPUT_UNITS)} (docs/nn.md); recorded in the "
                  'bag, the fields above are already in um',
}
_ARRAYS = ('centers_y_um', 'centers_dy_um', 'widths_y_um', 'widths_dy_um', 'gamma')


def field_params(base: RbfConfig | None) -> tuple[ParamSpec, ...]:
    """Parameters of the configuration fields, defaulting to ``base`` (empty without one)."""
    specs = [ParamSpec(f, tuple(getattr(base, f)) if base else (), FIELD_DESCRIPTIONS[f],
                       'double_array') for f in _ARRAYS]
    specs.append(ParamSpec('sigma', base.sigma if base else math.nan,
                           FIELD_DESCRIPTIONS['sigma'], 'double'))
    specs.append(ParamSpec('law', base.law if base else LAWS[0], FIELD_DESCRIPTIONS['law']))
    for f, default in (('width_reading', ''), ('input_unit', 'um')):
        specs.append(ParamSpec(f, getattr(base, f) if base else default,
                               FIELD_DESCRIPTIONS[f], 'string'))
    return tuple(specs)


def all_param_names() -> tuple[str, ...]:
    """Every parameter the node declares."""
    return (CONFIG_PARAM.name, *(p.name for p in BASE_PARAMS),
            *(p.name for p in field_params(None)))


class NnNode(ReactiveNode):
    """The NN add-on node (parameters: ``config``, ``ts_s``, the field overrides, timeouts)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)

    def configure(self) -> None:
        """Declare and validate the parameters, build the compensator, create the topics."""
        # Two passes: the named configuration supplies the defaults of the field parameters.
        name = declare_parameters(self, (CONFIG_PARAM,), check_unknown=False)['config']
        if name != CUSTOM and name not in CONFIG_NAMES:
            raise ParameterError(f'parameter config={name!r}: must be one of '
                                 f"{', '.join(CONFIG_NAMES)} or '{CUSTOM}'")
        base = named_config(name) if name != CUSTOM else None
        v = declare_parameters(self, (CONFIG_PARAM, *BASE_PARAMS, *field_params(base)))
        require_positive_finite(v, 'ts_s', 'timeout_s', 'startup_timeout_s')
        try:
            cfg = RbfConfig(**{f: v[f] for f in (*_ARRAYS, 'sigma', 'law', 'width_reading',
                                                 'input_unit')},
                            name=name, ts_s=base.ts_s if base else v['ts_s'])
        except ValueError as exc:
            raise core_error(exc, v) from None
        require(cfg.ts_s is None or cfg.ts_s == v['ts_s'], 'ts_s', v['ts_s'],
                f'{cfg.ts_s!r}, the sample period configuration {name!r} is tuned for')
        self.config = cfg
        self.ts_s = v['ts_s']
        self.timeout_s = v['timeout_s']
        self.startup_timeout_s = v['startup_timeout_s']
        self.join_run_id = v['run_id']
        self.nn = RbfCompensator(cfg)
        self.nn.reset()
        self._pub_u, self._pub_state = self.create_peer_topics(
            [topics.U_NN, topics.NN_STATE], topics.NN_DESCRIPTION)
        self._pack_u = wire.CONTROL.encode
        self._pack_state = wire.NN_STATE.encode
        self.get_logger().info(f'RBF add-on {name!r}, {cfg.n_nodes} nodes, law {cfg.law}, '
                               f'ts_s={self.ts_s!r}: waiting for the plant')

    def description(self) -> tuple:
        """The whole RbfConfig (``NnDescription``)."""
        return nn_description(self.config)

    def on_sample(self, sec: int, nanosec: int, y_um: float, d_um: float) -> None:
        """u_NL(k), f_hat(k) = nn.update(y, d); publish u_NL first (the plant waits for it)."""
        try:
            u_nl, f_hat = self.nn.update(y_um, d_um)
        except NonFiniteError as exc:
            raise NodeError(str(exc)) from None
        self._pub_u.publish(self._pack_u(sec, nanosec, u_nl))
        self._pub_state.publish(self._pack_state(sec, nanosec, f_hat,
                                                 self.nn.weights_v.tolist()))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``nn_node``; returns the exit code (0, 1, 2 or 130)."""
    return run_node(NnNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
