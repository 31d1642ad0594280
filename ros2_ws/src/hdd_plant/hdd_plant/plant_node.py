"""ROS 2 node of the VCM plant: the master of the lockstep loop.

Per sample k (see ``docs/topics.md``):

1. publish ``/hdd/measurement`` (y(k), d(k)) stamped t_k, ``/clock`` t_k, and the previous
   sample's ``/hdd/plant_truth`` (off the critical path: the peers are already computing);
2. wait for ``/hdd/u_linear`` stamped t_k and, with ``use_nn``, ``/hdd/u_nn`` stamped t_k (and,
   with ``wait_for_recorder``, the recorder's ack of sample k-1); anything else is ignored and
   counted; a missing input ends the node with exit code 1 and a line naming topic and step;
3. integrate u(k) = u_L(k) + u_NL(k) over [t_k, t_k+1).

Before step 0 the plant repeats a hello probe until every required peer has answered once (and,
with a recorder, until its ``/clock`` and ``/hdd/plant_truth`` publishers have a matched
subscription); after the last sample it announces the end of the run on ``/hdd/run_end`` and
exits 0. With
``trace_path`` it writes the run's trace from the values it sent and received (``.npz`` with
pivot state, a summary and, with ``record_weights``, the NN weights from ``/hdd/nn_state``; or
``.csv`` with the columns of ``simulate.py --trace``). Without ``record_weights`` the trace's
f_hat(k) is -u_NL(k), its definition in (5).

The plant model is any registered one (parameter ``plant_model``, entry points
``hdd_servo.plants``; :mod:`hdd_plant.parts` has this package's: the Section 5 VCM and the
Section 6 spin stand). Its parameters map one to one onto its scenario and plant dataclasses,
which validate them; the loop is the same for every model.

Run it::

    python -m hdd_plant.plant_node --ros-args \\
        --params-file ros2_ws/src/hdd_plant/config/section5.yaml
    python -m hdd_plant.plant_node --ros-args \\
        --params-file ros2_ws/src/hdd_plant/config/spinstand.yaml
"""

from __future__ import annotations

import sys
from pathlib import Path

from rclpy.context import Context

from hdd_common import registry
from hdd_common.describe import new_run_id, plant_description, scenario_line
from hdd_common.exits import EXIT_OK
from hdd_common.params import ParameterError, ParamSpec, core_error, require_positive_finite
from hdd_lockstep import pairing
from hdd_lockstep.pairing import check_token_param
from hdd_lockstep.plant_loop import PlantLoop
from hdd_ros.node import LockstepNode, run_node
from hdd_ros.params import declare_parameters, declare_part

NODE_NAME = 'plant'


def model_param() -> ParamSpec:
    """The ``plant_model`` parameter: every registered plant model."""
    return registry.kind_parameter(
        'plant_model', 'plant', '; the defaults of the other parameters are the chosen '
        "model's")


RUN_PARAMS = (
    ParamSpec('use_nn', False, 'the NN add-on is part of the run: wait for /hdd/u_nn too'),
    ParamSpec('timeout_s', 10.0, 'wall seconds to wait for each input of a sample before '
                                 'exiting 1 (a dead peer never lets the loop run on)',
              unit='s'),
    ParamSpec('startup_timeout_s', 60.0, 'wall seconds to wait for every peer to answer the '
                                         'start handshake', unit='s'),
    ParamSpec('wait_for_recorder', False,
              'a recorder is a required peer: it must answer the handshake on '
              '/hdd/recorder_ack (and match /clock and /hdd/plant_truth), and step k waits for '
              'its ack of sample k-1'),
    ParamSpec('trace_path', '', "write the run's trace here ('.npz' or '.csv'; empty: none)"),
    ParamSpec('run_id', '', "the run's id, announced to every peer (empty: a fresh UUID)"),
    ParamSpec('run_token', pairing.default_token(),
              'pair the run by this token: only peers with it are taken (default: the '
              f'environment variable {pairing.TOKEN_ENV}); empty: the first answer per input, '
              'and any second one is a collision (hdd_lockstep.pairing)'),
    ParamSpec('record_weights', False,
              'with use_nn and trace_path: also collect /hdd/nn_state (w(k) and f_hat(k)) '
              'for the trace; otherwise f_hat(k) = -u_NL(k), its definition, and no weights'),
)


def model_params(model: str) -> tuple[ParamSpec, ...]:
    """The parameters of one plant model, with that model's defaults (besides plant_model):
    the model's own (its scenario's fields and ``substeps``) and the run's.

    Parameters
    ----------
    model : str
        A registered plant model.
    """
    return (*registry.plant(model).params, *RUN_PARAMS)


PARAMS = registry.union_params('plant', model_param(), *RUN_PARAMS)
"""Every parameter the node can declare: ``plant_model``, the run's and every registered
model's own (a node declares ``plant_model`` and ``model_params(plant_model)``)."""


class PlantNode(LockstepNode):
    """The plant node (parameters: :data:`PARAMS`)."""

    def __init__(self, *, context: Context | None = None) -> None:
        super().__init__(NODE_NAME, context=context)

    # -- setup --------------------------------------------------------------------------------

    def configure(self) -> None:
        """Declare and validate the parameters, build the plant, create the topics."""
        # Two passes: the model supplies the defaults (and the set) of the other parameters.
        spec = model_param()
        self.part = declare_part(self, spec, 'plant')
        model = self.part.name
        v = declare_parameters(self, (spec, *model_params(model)))
        nn = 'on' if v['use_nn'] else 'off'
        try:
            self.scenario, self.plant = self.part.build(v, nn=nn)
        except registry.RegistryError:
            raise
        except ValueError as exc:
            raise core_error(exc, v) from None
        require_positive_finite(v, 'timeout_s', 'startup_timeout_s')
        self.run_token = check_token_param(v['run_token'])
        self.trace_path = Path(v['trace_path']) if v['trace_path'] else None
        if self.trace_path is not None:
            if self.trace_path.suffix not in ('.npz', '.csv'):
                raise ParameterError(f"parameter trace_path={v['trace_path']!r}: must end in "
                                     "'.npz' or '.csv'")
            if not self.trace_path.parent.is_dir():
                raise ParameterError(f"parameter trace_path={v['trace_path']!r}: directory "
                                     'does not exist')
        self.v = v
        self.model = model
        self.ts_s = v['ts_s']
        self.use_nn = v['use_nn']
        self.collect_nn = self.use_nn and self.trace_path is not None and v['record_weights']
        self._create_topics()

    def _create_topics(self) -> None:
        self.run_id = self.v['run_id'] or new_run_id()
        desc = plant_description(self.model, self.scenario, self.plant.params,
                                 use_nn=self.use_nn,
                                 wait_for_recorder=self.v['wait_for_recorder'])
        self.loop = PlantLoop(self, self.plant, self.scenario, description=desc,
                              run_id=self.run_id, run_token=self.run_token, use_nn=self.use_nn,
                              wait_for_recorder=self.v['wait_for_recorder'],
                              trace_path=self.trace_path,
                              record_weights=self.v['record_weights'],
                              timeout_s=self.v['timeout_s'],
                              startup_timeout_s=self.v['startup_timeout_s'],
                              plant_model=self.model)

    # -- run ----------------------------------------------------------------------------------

    def run(self) -> int:
        """The run (:class:`hdd_lockstep.plant_loop.PlantLoop`); returns the exit code."""
        log = self.get_logger()
        log.info(f"run {self.run_id}: {self._describe()}, NN {'on' if self.use_nn else 'off'}; "
                 f"waiting for {', '.join(self.loop.waiter.names)}")
        summary = self.loop.run()
        odd = '; '.join(f'{kind} ' + ', '.join(f'{k} {v}' for k, v in per.items())
                        for kind, per in self.loop.waiter.counts().items())
        log.info(f"run complete: {summary['samples']} samples, {summary['step_us']:.1f} "
                 f'us/sample (wall); messages {odd}')
        return EXIT_OK

    def progress(self) -> str:
        """``' at step k of n (run R)'`` (before the loop: the handshake)."""
        loop = getattr(self, 'loop', None)
        return loop.progress() if loop is not None else ''

    def _describe(self) -> str:
        """One line on the run: model, samples, demand, disturbances."""
        sc = self.scenario
        return f'{self.part.label or self.model}, {sc.n_steps} samples, {scenario_line(sc)}'


def main(args: list[str] | None = None, context: Context | None = None) -> int:
    """Entry point of ``plant_node``; returns the exit code (0, 1, 2 or 130).

    ``context``: run in a context of its own (several nodes in one process,
    :mod:`hdd_bringup.compose`; :func:`hdd_ros.node.run_node`).
    """
    return run_node(PlantNode, NODE_NAME, args, context)


if __name__ == '__main__':
    sys.exit(main())

