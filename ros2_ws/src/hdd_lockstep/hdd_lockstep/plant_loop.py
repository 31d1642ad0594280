"""The master's run with a plant in the loop (``hdd_plant.plant_node`` is its node): the start
handshake, samples 0 .. n-1 in lockstep, the NN states reordered into the trace, the run end.

Per sample k (``docs/topics.md``): publish the measurement (y(k), d(k)) stamped t_k, ``/clock``
t_k and the previous sample's plant truth (these two while a reader is matched); wait for
``u_linear`` stamped t_k (and ``u_nn``, and with a recorder its ack of sample k-1); integrate
u(k) = u_L(k) + u_NL(k) over [t_k, t_k+1).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from hdd_common import topics, wire
from hdd_common.stamps import stamp_of, step_of, step_to_ns
from hdd_common.trace import TraceWriter
from hdd_lockstep.master import LockstepMaster
from hdd_ros.node import NodeError
from hdd_ros.qos import create_publisher, raw_writer, reader_check

__all__ = ['PlantLoop']


class PlantLoop:
    """One run of ``plant`` (scenario ``scenario``) as the master of the lockstep.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the endpoints (and the log).
    plant, scenario
        The core objects (:class:`hdd_common.protocols.Plant`, a scenario with ``n_steps``,
        ``ts_s``, ``demand_um(k)``).
    description : tuple
        The ``PlantDescription`` fields after ``run_id``.
    run_id, run_token : str
        The run's identity and pairing (:mod:`hdd_lockstep.pairing`).
    use_nn, wait_for_recorder : bool
        Which peers the run requires.
    trace_path : Path, optional
        Where the trace is streamed (``.npz`` or ``.csv``).
    record_weights : bool
        With ``use_nn`` and a trace: collect ``nn_state`` (w(k), f_hat(k)) for it.
    timeout_s, startup_timeout_s : float
        Wall seconds for each input of a sample, and for the handshake.
    plant_model : str
        The registered plant model's name (for the summary).
    """

    def __init__(self, node: Any, plant: Any, scenario: Any, *, description: tuple,
                 run_id: str, run_token: str, use_nn: bool, wait_for_recorder: bool,
                 trace_path: Path | None, record_weights: bool, timeout_s: float,
                 startup_timeout_s: float, plant_model: str = '') -> None:
        self.node = node
        self.plant_model = plant_model
        self.plant = plant
        self.scenario = scenario
        self.run_id = run_id
        self.run_token = run_token
        self.ts_s = scenario.ts_s
        self.use_nn = use_nn
        self.wait_for_recorder = wait_for_recorder
        self.trace_path = trace_path
        self.collect_nn = use_nn and trace_path is not None and record_weights
        self.timeout_s = timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.k: int | None = None
        self.trace: TraceWriter | None = None
        inputs = [topics.U_LINEAR]
        if self.use_nn:
            inputs.append(topics.U_NN)
        if self.collect_nn:
            inputs.append(topics.NN_STATE)
        if self.wait_for_recorder:
            inputs.append(topics.RECORDER_ACK)
        self.master = LockstepMaster(node, inputs, run_id=run_id, description=description,
                                     passive=[topics.NN_STATE.name], token=run_token)
        self.waiter = self.master.waiter
        self.pub_meas = self.master.pub_meas
        self.pub_truth = create_publisher(node, topics.PLANT_TRUTH)
        self.pub_clock = create_publisher(node, topics.CLOCK)
        idx = {t.name: i for i, t in enumerate(inputs)}
        self.i_ul = idx[topics.U_LINEAR.name]
        self.i_unl = idx.get(topics.U_NN.name)
        self.i_state = idx.get(topics.NN_STATE.name)
        self.i_ack = idx.get(topics.RECORDER_ACK.name)

    def run(self) -> dict:
        """Handshake, the lockstep loop, the run end; returns the run's summary.

        The trace (with ``trace_path``) is streamed while the loop runs; a run that fails or
        is interrupted still closes it, marked incomplete, and the error names the step.
        """
        try:
            self.master.handshake(self.startup_timeout_s, self._unmatched)
        except NodeError:
            self._stop_on_collision(0)
            raise
        self.k = 0
        self.trace = (TraceWriter(self.trace_path, None if self.collect_nn else 0)
                      if self.trace_path is not None else None)
        t0, cpu0 = time.perf_counter(), time.thread_time()
        try:
            self._loop()
            loop_s, loop_cpu_s = time.perf_counter() - t0, time.thread_time() - cpu0
            self._finish()
        except BaseException:
            self._close_trace(self._summary(time.perf_counter() - t0), complete=False)
            self._stop_on_collision(self.k)
            raise
        summary = self._summary(loop_s, loop_cpu_s)
        self._close_trace(summary, complete=True)
        return summary

    def _stop_on_collision(self, n: int) -> None:
        """After a collision: end the run for every peer and the recorder (``collision``),
        so that none of them waits for its timeout."""
        if self.master.collided:
            last = stamp_of(max(n - 1, 0), self.ts_s)
            self.master.announce_end(n, last, min(self.timeout_s, 2.0), reason='collision')

    def progress(self) -> str:
        """``' at step k of n (run R)'`` (before the loop: the handshake)."""
        if self.k is None:
            return f' during the start handshake of run {self.run_id}'
        return f' at step {self.k} of {self.scenario.n_steps} (run {self.run_id})'

    def _summary(self, loop_s: float, loop_cpu_s: float | None = None) -> dict:
        # step_cpu_us: CPU time of the plant's loop thread per sample (its share of the step;
        # the rest is waiting for the peers), read once before and once after the loop; None
        # for a run that did not complete
        return {
            'run_id': self.run_id,
            'run_token': self.run_token,
            'plant_model': self.plant_model,
            'samples': self.k,
            'loop_wall_s': loop_s,
            'step_us': loop_s / max(self.k, 1) * 1e6,
            'step_cpu_us': (None if loop_cpu_s is None
                            else loop_cpu_s / max(self.k, 1) * 1e6),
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
            self.node.get_logger().info(f'trace {state} to {self.trace_path}')

    def _unmatched(self) -> list[str]:
        """With a recorder: the recorded-only outputs that have no matched subscription yet.

        A reliable volatile writer sends only to the readers it has matched, and matching is
        not symmetric in time: the recorder's hello answer proves the measurement path, not
        that this side already matched its /clock and plant_truth readers.
        """
        if not self.wait_for_recorder:
            return []
        return [pub.topic_name for pub in (self.pub_clock, self.pub_truth)
                if pub.get_subscription_count() < 1]

    def _loop(self) -> None:
        """Steps 0 .. n-1 (``self.k`` is the step in progress)."""
        plant, sc, ts = self.plant, self.scenario, self.ts_s
        waiter, timeout = self.waiter, self.timeout_s
        i_ul, i_unl, i_ack = self.i_ul, self.i_unl, self.i_ack
        pub_meas, pub_clock, pub_truth = (raw_writer(self.pub_meas), raw_writer(self.pub_clock),
                                          raw_writer(self.pub_truth))
        clock_readers = reader_check(self.pub_clock)
        truth_readers = reader_check(self.pub_truth)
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
            pub_meas(pack_meas(stamp[0], stamp[1], y, d))
            # /clock and plant_truth only while a reader is matched: a volatile writer
            # delivers to matched readers only anyway, and the two writes cost the plant
            # about a sixth of its CPU per sample while its peers compute on the same cores.
            if clock_readers():
                pub_clock(pack_clock(*stamp))
            if prev is not None and truth_readers():  # truth(k-1): after the step
                pub_truth(pack_truth(prev[0], prev[1], *truth))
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
        if prev is not None and self.pub_truth.get_subscription_count():
            pub_truth(pack_truth(prev[0], prev[1], *truth))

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
            got = self.waiter.wait_stamped(expected, self.timeout_s, n - 1,
                                           self._on_nn_state)
            if self.i_state in got:
                self._on_nn_state(self.i_state, got[self.i_state])
        if self.i_state is not None:
            self._flush_rows()
            if self._next_row != n:
                missing = sorted(set(range(self._next_row, n)) - set(self._states))
                raise NodeError(f'{topics.NN_STATE.name}: no message for {len(missing)} '
                                f'sample(s), first {missing[0]}')
        self.master.announce_end(n, last, self.timeout_s)
