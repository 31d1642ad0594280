"""ROS 2 node of the linear controller: u_L(k) = -C(z)(y(k) - d(k)), one output per sample.

Subscribes ``/hdd/measurement`` (y(k), d(k)) and ``/hdd/run_end``; publishes ``/hdd/u_linear``
stamped with the measurement's t_k, and its description on ``/hdd/description/controller``
once it has joined a run. Purely reactive (see :class:`hdd_lockstep.reactive.ReactiveNode`):
no timers, no wall-clock pacing; it exits 0 when the plant announces the end of the run.

Run it::

    ros2 run hdd_controller controller_node --ros-args --params-file \\
        install/hdd_controller/share/hdd_controller/config/section5.yaml
    # without ros2cli, from the venv:
    python -m hdd_controller.controller_node --ros-args --params-file \\
        ros2_ws/src/hdd_controller/config/section5.yaml
"""

from __future__ import annotations

import sys

from rclpy.context import Context

from hdd_common import registry, topics, wire
from hdd_common.describe import controller_description
from hdd_common.params import ParamSpec, core_error
from hdd_controller.linear import PidParams
from hdd_lockstep.reactive import ReactiveNode
from hdd_ros.node import NodeError, run_node
from hdd_ros.params import declare_parameters, declare_part
from hdd_ros.qos import raw_writer

NODE_NAME = 'controller'

BASE_PARAMS = (
    ParamSpec('ts_s', PidParams().ts_s, 'sample period T_s, s (must equal the plant\'s)',
              unit='s'),
    *ReactiveNode.PEER_PARAMS,
)


def kind_param() -> ParamSpec:
    """The ``kind`` parameter: every registered controller kind, the default first."""
    return registry.kind_parameter('kind', 'controller')


PARAMS = registry.union_params('controller', kind_param(), *BASE_PARAMS)
"""Every parameter the node can declare: ``kind``, ``ts_s``, the timeouts and every registered
kind's own parameters (a node declares ``kind`` and the parameters of its kind)."""


class ControllerNode(ReactiveNode):
    """The controller node (parameters: :data:`PARAMS`)."""

    def __init__(self, *, context: Context | None = None) -> None:
        super().__init__(NODE_NAME, context=context)

    def configure(self) -> None:
        """Declare and validate the parameters, build the controller, create the topics."""
        # Two passes: the kind decides which parameters exist.
        kind_spec = kind_param()
        part = declare_part(self, kind_spec, 'controller')
        kind = part.name
        v = declare_parameters(self, (kind_spec, *BASE_PARAMS, *part.params))
        values = {'ts_s': v['ts_s'], **{p.name: v[p.name] for p in part.params}}
        try:
            self.ctrl = part.build(values)
        except registry.RegistryError:
            raise
        except ValueError as exc:
            raise core_error(exc, v) from None
        self.ts_s = v['ts_s']
        self.peer_settings(v)
        self.ctrl.reset()
        self._description = controller_description(kind, self.ctrl, values)
        (self._pub,) = self.create_peer_topics([topics.U_LINEAR],
                                               topics.CONTROLLER_DESCRIPTION)
        self._pack = wire.CONTROL.encode
        self._write = raw_writer(self._pub)
        self.get_logger().info(f"{kind} controller, ts_s={self.ts_s!r}: waiting for the "
                               'plant')

    def description(self) -> tuple:
        """Kind, gains and C(z) (``ControllerDescription``)."""
        return self._description

    def on_sample(self, sec: int, nanosec: int, y_um: float, d_um: float) -> None:
        """u_L(k) = ctrl.update(y, d), published stamped t_k."""
        try:
            u = self.ctrl.update(y_um, d_um)
        except FloatingPointError as exc:
            raise NodeError(str(exc)) from None
        self._write(self._pack(sec, nanosec, u))


def main(args: list[str] | None = None, context: Context | None = None) -> int:
    """Entry point of ``controller_node``; returns the exit code (0, 1, 2 or 130).

    ``context``: run in a context of its own (several nodes in one process,
    :mod:`hdd_bringup.compose`; :func:`hdd_ros.node.run_node`).
    """
    return run_node(ControllerNode, NODE_NAME, args, context)


if __name__ == '__main__':
    sys.exit(main())
