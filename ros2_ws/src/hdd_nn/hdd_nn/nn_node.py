"""ROS 2 node of the adaptive add-on: u_NL(k) = -f_hat(k), one output per sample.

Subscribes ``/hdd/measurement`` (y(k), d(k)) and ``/hdd/run_end``; publishes ``/hdd/u_nn``
(u_NL(k)) and then ``/hdd/nn_state`` (f_hat(k) and the add-on's state w(k) that produced
u_NL(k): the RBF's weights), both stamped with the measurement's t_k, and its whole
configuration on ``/hdd/description/nn`` once it has joined a run. Purely reactive, like the
controller node.

It hosts any registered add-on (``kind``, entry points ``hdd_servo.compensators``; the RBF by
default). The configuration is a named one of that kind (``config``; the kind's default when
empty) and every field can be overridden by its own parameter, whose default is the named
configuration's value. With ``config: custom`` nothing is preset and every field takes the
kind's bare default (for the RBF: none, so every field must be given).

Run it::

    python -m hdd_nn.nn_node --ros-args --params-file ros2_ws/src/hdd_nn/config/section5.yaml
"""

from __future__ import annotations

import sys
from typing import Any

from rclpy.context import Context

from hdd_common import registry, topics, wire
from hdd_common.describe import nn_description
from hdd_common.params import (
    ParameterError,
    ParamSpec,
    core_error,
    require,
    require_positive_finite,
)
from hdd_lockstep.reactive import ReactiveNode
from hdd_ros.node import NodeError, run_node
from hdd_ros.params import declare_parameters, declare_part
from hdd_ros.qos import raw_writer, reader_check

NODE_NAME = 'nn'
CUSTOM = 'custom'

CONFIG_PARAM = ParamSpec(
    'config', '',
    "named configuration of the add-on kind (empty: the kind's default, e.g. 'paper-sim' for "
    f"'rbf'), or '{CUSTOM}' to preset nothing; the fields below override it")
BASE_PARAMS = (
    ParamSpec('ts_s', 1e-4, "sample period T_s, s (must equal the plant's and the "
                            "configuration's)", unit='s'),
    *ReactiveNode.PEER_PARAMS,
)


def kind_param() -> ParamSpec:
    """The ``kind`` parameter: every registered add-on kind."""
    return registry.kind_parameter('kind', 'compensator')


def field_params(base: Any, part: registry.CompensatorPart | None = None
                 ) -> tuple[ParamSpec, ...]:
    """The parameters of an add-on's configuration fields, defaulting to ``base``'s values
    (the part's bare defaults without one).

    Parameters
    ----------
    base : configuration or None
        A configuration of ``part``'s kind.
    part : CompensatorPart, optional
        The add-on kind (default: ``base``'s, or the default kind).
    """
    if part is None:
        part = (registry.compensator_for(base) if base is not None
                else registry.compensator(registry.DEFAULTS['compensator']))
    if base is None:
        return part.params
    return tuple(ParamSpec(p.name, getattr(base, p.name), p.description, p.kind, p.unit,
                           p.check, p.condition, p.choices) for p in part.params)


def all_param_names() -> tuple[str, ...]:
    """Every parameter the node may declare (those of every registered kind)."""
    return tuple(p.name for p in registry.union_params(
        'compensator', kind_param(), CONFIG_PARAM, *BASE_PARAMS))


class NnNode(ReactiveNode):
    """The NN add-on node (parameters: ``config``, ``ts_s``, the field overrides, timeouts)."""

    def __init__(self, *, context: Context | None = None) -> None:
        super().__init__(NODE_NAME, context=context)

    def configure(self) -> None:
        """Declare and validate the parameters, build the add-on, create the topics."""
        # Passes: the kind decides which parameters exist, the named configuration their
        # defaults.
        kind_spec = kind_param()
        part = declare_part(self, kind_spec, 'compensator')
        kind = part.name
        name = declare_parameters(self, (CONFIG_PARAM,), check_unknown=False)['config']
        if name and name != CUSTOM and name not in part.configs:
            owner = registry.config_owner(name)
            hint = f"; it is a configuration of kind '{owner}'" if owner else ''
            raise ParameterError(f'parameter config={name!r}: must be one of '
                                 f"{', '.join(part.configs) or 'none'} or '{CUSTOM}' for "
                                 f'kind {kind!r}{hint}')
        # '': the kind's default configuration, exactly what resolve_config(kind) gives
        # in-process (its name and ts_s included).
        base = part.config(name) if name != CUSTOM else None
        v = declare_parameters(self, (kind_spec, CONFIG_PARAM, *BASE_PARAMS,
                                      *field_params(base, part)))
        require_positive_finite(v, 'ts_s')
        self.peer_settings(v)
        label = base.name if base is not None else CUSTOM
        try:
            cfg = part.from_values(v, name=label, ts_s=base.ts_s if base else v['ts_s'])
        except ValueError as exc:
            raise core_error(exc, v) from None
        require(cfg.ts_s is None or cfg.ts_s == v['ts_s'], 'ts_s', v['ts_s'],
                f'{cfg.ts_s!r}, the sample period configuration {label!r} is tuned for')
        self.config = cfg
        self.ts_s = v['ts_s']
        self.nn = part.build(cfg)
        self.nn.reset()
        self._pub_u, self._pub_state = self.create_peer_topics(
            [topics.U_NN, topics.NN_STATE], topics.NN_DESCRIPTION)
        self._pack_u = wire.CONTROL.encode
        self._pack_state = wire.NN_STATE.encode
        self._write_u, self._write_state = raw_writer(self._pub_u), raw_writer(self._pub_state)
        self._state_readers = reader_check(self._pub_state)
        n = len(self.nn.weights_v)
        self.get_logger().info(f'{part.title} add-on {label!r}, {n} node{"s" * (n != 1)} '
                               f'({part.label(cfg)}), ts_s={self.ts_s!r}: waiting for the '
                               'plant')

    def description(self) -> tuple:
        """The whole configuration (``NnDescription``)."""
        return nn_description(self.config)

    def on_sample(self, sec: int, nanosec: int, y_um: float, d_um: float) -> None:
        """u_NL(k), f_hat(k) = nn.update(y, d); publish u_NL first (the plant waits for it)."""
        try:
            u_nl, f_hat = self.nn.update(y_um, d_um)
        except ArithmeticError as exc:  # NonFiniteError and FloatingPointError among them
            raise NodeError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - a plug-in's bug ends the run in one line
            raise NodeError(f'add-on {registry.compensator_for(self.config).who} failed at '
                            f'sample {self.samples}: {type(exc).__name__}: {exc}') from None
        self._write_u(self._pack_u(sec, nanosec, u_nl))
        if self._state_readers():  # nobody records or collects it: not even encoded
            self._write_state(self._pack_state(sec, nanosec, f_hat,
                                               self.nn.weights_v.tolist()))


def main(args: list[str] | None = None, context: Context | None = None) -> int:
    """Entry point of ``nn_node``; returns the exit code (0, 1, 2 or 130).

    ``context``: run in a context of its own (several nodes in one process,
    :mod:`hdd_bringup.compose`; :func:`hdd_ros.node.run_node`).
    """
    return run_node(NnNode, NODE_NAME, args, context)


if __name__ == '__main__':
    sys.exit(main())
