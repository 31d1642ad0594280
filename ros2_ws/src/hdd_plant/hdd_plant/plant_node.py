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
import time
from pathlib import Path

from hdd_common import registry, topics, wire
from hdd_common.describe import new_run_id, plant_description, scenario_line
from hdd_common.exits import EXIT_OK
from hdd_common.params import ParameterError, ParamSpec, core_error, require_positive_finite
from hdd_common.stamps import stamp_of, step_of, step_to_ns
from hdd_common.trace import TraceWriter
from hdd_lockstep import pairing
from hdd_lockstep.master import LockstepMaster
from hdd_lockstep.pairing import check_token_param
from hdd_ros.node import LockstepNode, NodeError, run_node
from hdd_ros.params import declare_parameters, declare_part
from hdd_ros.qos import create_publisher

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

    def __init__(self) -> None:
        super().__init__(NODE_NAME)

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
        inputs = [topics.U_LINEAR]
        if self.use_nn:
            inputs.append(topics.U_NN)
        if self.collect_nn:
            inputs.append(topics.NN_STATE)
        if self.v['wait_for_recorder']:
            inputs.append(topics.RECORDER_ACK)
        desc = plant_description(self.model, self.scenario, self.plant.params,
                                 use_nn=self.use_nn,
                                 wait_for_recorder=self.v['wait_for_recorder'])
        self.master = LockstepMaster(self, inputs, run_id=self.run_id, description=desc,
                                     passive=[topics.NN_STATE.name], token=self.run_token)
        self.waiter = self.master.waiter
        self.pub_meas = self.master.pub_meas
        self.pub_truth = create_publisher(self, topics.PLANT_TRUTH)
        self.pub_clock = create_publisher(self, topics.CLOCK)
        idx = {t.name: i for i, t in enumerate(inputs)}
        self.i_ul = idx[topics.U_LINEAR.name]
        self.i_unl = idx.get(topics.U_NN.name)
        self.i_state = idx.get(topics.NN_STATE.name)
        self.i_ack = idx.get(topics.RECORDER_ACK.name)

    # -- run ----------------------------------------------------------------------------------

    def run(self) -> int:
        """Handshake, the lockstep loop, the run end; returns the exit code.

        The trace (with ``trace_path``) is streamed while the loop runs; a run that fails or
        is interrupted still closes it, marked incomplete, and the error names the step.
        """
        log = self.get_logger()
        log.info(f"run {self.run_id}: {self._describe()}, NN {'on' if self.use_nn else 'off'}; "
                 f"waiting for {', '.join(self.waiter.names)}")
        try:
            self.master.handshake(self.v['startup_timeout_s'], self._unmatched)
        except NodeError:
            self._stop_on_collision(0)
            raise
        self.k = 0
        self.trace = (TraceWriter(self.trace_path, None if self.collect_nn else 0)
                      if self.trace_path is not None else None)
        t0 = time.perf_counter()
        try:
            self._loop()
            loop_s = time.perf_counter() - t0
            self._finish()
        except BaseException:
            self._close_trace(self._summary(time.perf_counter() - t0), complete=False)
            self._stop_on_collision(self.k)
            raise
        summary = self._summary(loop_s)
        odd = '; '.join(f'{kind} ' + ', '.join(f'{k} {v}' for k, v in per.items())
                        for kind, per in self.waiter.counts().items())
        log.info(f"run complete: {summary['samples']} samples, {summary['step_us']:.1f} "
                 f'us/sample (wall); messages {odd}')
        self._close_trace(summary, complete=True)
        return EXIT_OK

    def _stop_on_collision(self, n: int) -> None:
        """After a collision: end the run for every peer and the recorder (``collision``),
        so that none of them waits for its timeout."""
        if self.master.collided:
            last = stamp_of(max(n - 1, 0), self.ts_s)
            self.master.announce_end(n, last, min(self.v['timeout_s'], 2.0), reason='collision')

    def progress(self) -> str:
        """``' at step k of n (run R)'`` (before the loop: the handshake)."""
        k = getattr(self, 'k', None)
        if k is None:
            return f' during the start handshake of run {self.run_id}'
        return f' at step {k} of {self.scenario.n_steps} (run {self.run_id})'

    def _summary(self, loop_s: float) -> dict:
        return {
            'run_id': self.run_id,
            'run_token': self.run_token,
            'plant_model': self.model,
            'samples': self.k,
            'loop_wall_s': loop_s,
            'step_us': loop_s / max(self.k, 1) * 1e6,
            'handshake_wall_s': self.master.handshake_s,
            **self.waiter.counts(),
            'late_hellos': self.waiter.late_hellos,
            'other_runs': sorted(self.master.other_runs),
        }

    def _close_trace(self, summary: dict, complete: bool) -> None:
        if self.trace is not None and not self.trace.closed:
            self._flush_rows()
            self.trace.close(summary, complete=complete)
            state = ('written' if complete
                     else f'written, incomplete ({self.trace.samples} samples)')
            self.get_logger().info(f'trace {state} to {self.trace_path}')

    def _describe(self) -> str:
        """One line on the run: model, samples, demand, disturbances."""
        sc = self.scenario
        return f'{self.part.label or self.model}, {sc.n_steps} samples, {scenario_line(sc)}'

    def _unmatched(self) -> list[str]:
        """With a recorder: the recorded-only outputs that have no matched subscription yet.

        A reliable volatile writer sends only to the readers it has matched, and matching is
        not symmetric in time: the recorder's hello answer proves the measurement path, not
        that this side already matched its /clock and plant_truth readers.
        """
        if not self.v['wait_for_recorder']:
            return []
        return [pub.topic_name for pub in (self.pub_clock, self.pub_truth)
                if pub.get_subscription_count() < 1]

    def _loop(self) -> None:
        """Steps 0 .. n-1 (``self.k`` is the step in progress)."""
        plant, sc, ts = self.plant, self.scenario, self.ts_s
        waiter, timeout = self.waiter, self.v['timeout_s']
        i_ul, i_unl, i_ack = self.i_ul, self.i_unl, self.i_ack
        pub_meas, pub_clock, pub_truth = self.pub_meas, self.pub_clock, self.pub_truth
        pack_meas, pack_truth, pack_clock = (wire.MEASUREMENT.encode, wire.PLANT_TRUTH.encode,
                                             wire.CLOCK.encode)
        check = self.master.check_mid_run
        demand = sc.demand_um
        trace = self.trace
        # Rows waiting for their nn_state (with record_weights), by step; flushed in order.
        self._rows: dict[int, tuple] = {}
        self._states: dict[int, tuple] = {}
        self._next_row = 0
        on_state = self._on_nn_state if self.i_state is not None else None
        collect = self.collect_nn
        plant.reset()
        prev = None
        truth = None
        for k in range(sc.n_steps):
            self.k = k
            stamp = stamp_of(k, ts)
            y = plant.y_um
            d = demand(k)
            pub_meas.publish(pack_meas(stamp[0], stamp[1], y, d))
            pub_clock.publish(pack_clock(*stamp))
            if prev is not None:  # truth(k-1): after the step that produced it
                pub_truth.publish(pack_truth(prev[0], prev[1], *truth))
            check(k)
            pivot, velocity = plant.pivot_um, plant.pivot_velocity_um_s
            expected = {i_ul: stamp}
            if i_unl is not None:
                expected[i_unl] = stamp
            if i_ack is not None and prev is not None:
                expected[i_ack] = prev
            got = waiter.wait_stamped(expected, timeout, k, on_state)
            u_l = got[i_ul].u_v
            u_nl = got[i_unl].u_v if i_unl is not None else 0.0
            plant.step(u_l + u_nl)
            f_true = plant.f_true_v
            truth = (pivot, velocity, f_true)
            if trace is not None:
                t = step_to_ns(k, ts) * 1e-9
                if collect:
                    self._rows[k] = (k, t, y, d, u_l, u_nl, f_true, pivot, velocity)
                    self._flush_rows()
                else:
                    # u_NL(k) = -f_hat(k) by (5) (the core returns exactly that pair): the
                    # estimate needs no message of its own, and negation is exact.
                    trace.append(k, t, y, d, u_l, u_nl, f_true, -u_nl if self.use_nn else 0.0,
                                 pivot, velocity)
            prev = stamp
        self.k = sc.n_steps
        if prev is not None:
            pub_truth.publish(pack_truth(prev[0], prev[1], *truth))

    def _flush_rows(self) -> None:
        """Write the rows whose nn_state has arrived, in step order."""
        rows, states = getattr(self, '_rows', {}), getattr(self, '_states', {})
        while self._next_row in rows and self._next_row in states:
            k = self._next_row
            step, t, y, d, u_l, u_nl, f_true, pivot, velocity = rows.pop(k)
            f_hat, *w = states.pop(k)
            self.trace.append(step, t, y, d, u_l, u_nl, f_true, f_hat, pivot, velocity, w)
            self._next_row += 1

    def _on_nn_state(self, i: int, f) -> None:
        k = step_of(f.sec, f.nanosec, self.ts_s)
        n_w = self.trace.n_weights if self.trace is not None else None
        if (self._next_row <= k < self.scenario.n_steps and k not in self._states
                and (n_w is None or n_w == len(f.weights_v))):
            if n_w is None:
                self.trace.n_weights = len(f.weights_v)
            self._states[k] = (f.f_hat_v, *f.weights_v)
        else:
            self.waiter.ignored[self.waiter.names[i]] += 1

    def _finish(self) -> None:
        """Last ack / last NN state, then announce the run end and see it delivered."""
        n = self.scenario.n_steps
        last = stamp_of(n - 1, self.ts_s)
        expected = {}
        if self.i_ack is not None:
            expected[self.i_ack] = last
        if self.i_state is not None and (n - 1) not in self._states and self._next_row < n:
            expected[self.i_state] = last
        if expected:
            got = self.waiter.wait_stamped(expected, self.v['timeout_s'], n - 1,
                                           self._on_nn_state)
            if self.i_state in got:
                self._on_nn_state(self.i_state, got[self.i_state])
        if self.i_state is not None:
            self._flush_rows()
            if self._next_row != n:
                missing = sorted(set(range(self._next_row, n)) - set(self._states))
                raise NodeError(f'{topics.NN_STATE.name}: no message for {len(missing)} '
                                f'sample(s), first {missing[0]}')
        self.master.announce_end(n, last, self.v['timeout_s'])


def _ignore(_msg) -> None:
    """Subscription callback that is never called (no executor spins this node)."""


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant_node``; returns the exit code (0, 1, 2 or 130)."""
    return run_node(PlantNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())

