"""ROS 2 node of the linear controller: u_L(k) = -C(z)(y(k) - d(k)), one output per sample.

Subscribes ``/hdd/measurement`` (y(k), d(k)) and ``/hdd/run_end``; publishes ``/hdd/u_linear``
stamped with the measurement's t_k, and its description on ``/hdd/description/controller``
once it has joined a run. Purely reactive (see :class:`hdd_common.ros.ReactiveNode`):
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

from hdd_common import topics, wire
from hdd_common.describe import controller_description
from hdd_common.ros import (
    NodeError,
    ParameterError,
    ParamSpec,
    ReactiveNode,
    core_error,
    declare_parameters,
    require_positive_finite,
    run_node,
)
from hdd_controller.linear import PidParams
from hdd_controller.registry import CONTROLLERS, build_controller

NODE_NAME = 'controller'

_PID = PidParams()
PARAMS = (
    ParamSpec('kind', next(iter(CONTROLLERS)),
              'controller: ' + '; '.join(f"'{k}', {d}" for k, (d, _) in CONTROLLERS.items())),
    ParamSpec('ts_s', _PID.ts_s, 'sample period T_s, s (must equal the plant\'s)'),
    ParamSpec('kp_v_per_um', _PID.kp_v_per_um, 'PID proportional gain k_p, V/um'),
    ParamSpec('kd_v_s_per_um', _PID.kd_v_s_per_um, 'PID derivative gain k_d, V s/um'),
    ParamSpec('ki_v_per_um_s', _PID.ki_v_per_um_s, 'PID integral gain k_i, V/(um s)'),
    ParamSpec('n_filter', _PID.n_filter, 'PID derivative filter parameter N (> 0)'),
    *ReactiveNode.PEER_PARAMS,
)


class ControllerNode(ReactiveNode):
    """The controller node (parameters: :data:`PARAMS`)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)

    def configure(self) -> None:
        """Declare and validate the parameters, build the controller, create the topics."""
        v = declare_parameters(self, PARAMS)
        if v['kind'] not in CONTROLLERS:
            raise ParameterError(f"parameter kind={v['kind']!r}: must be one of "
                                 f"{', '.join(CONTROLLERS)}")
        try:
            self.ctrl = build_controller(v['kind'], v)
        except ValueError as exc:
            raise core_error(exc, v) from None
        require_positive_finite(v, 'timeout_s', 'startup_timeout_s')
        self.ts_s = v['ts_s']
        self.timeout_s = v['timeout_s']
        self.startup_timeout_s = v['startup_timeout_s']
        self.join_run_id = v['run_id']
        self.ctrl.reset()
        self._description = controller_description(v['kind'], self.ctrl, v)
        (self._pub,) = self.create_peer_topics([topics.U_LINEAR],
                                               topics.CONTROLLER_DESCRIPTION)
        self._pack = wire.CONTROL.encode
        self.get_logger().info(f"{v['kind']} controller, ts_s={self.ts_s!r}: waiting for the "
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
        self._pub.publish(self._pack(sec, nanosec, u))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node``; returns the exit code (0, 1, 2 or 130)."""
    return run_node(ControllerNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
