"""Test helpers of the bag tests: an isolated ROS domain, a fake plant that drives the
lockstep against a recorder process, and process handling.

The fake plant speaks the plant's side of the protocol (``docs/topics.md``) as
``hdd_plant.plant_node`` does: it announces its ``PlantDescription`` (transient local), probes
with hellos (``frame_id 'hello/<run id>'``, stamp ``(-1, seq)``) on the measurement topic until
the recorder answers on ``recorder_ack``; then per sample measurement(k), /clock(k),
plant_truth(k-1), u_linear(k) [, u_nn(k), nn_state(k)], waits for ack(k-1); at the end
plant_truth(n-1), waits for ack(n-1), announces the run end. The controller's and the NN's
part (their descriptions, hello answers and outputs) come from a second DDS participant in the
same process, as they would from other processes. It keeps what it published so a test can
compare the bag with it, and it can inject foreign, stale and malformed messages.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.describe import (
    controller_description,
    new_run_id,
    nn_description,
    plant_description,
)
from hdd_common.scenario import StepScenario
from hdd_common.stamps import ns_to_step, step_to_sec_nanosec
from hdd_ros.qos import create_publisher, create_subscription, message_type
from hdd_ros.qos import qos_for as graph_qos
from hdd_ros.waiter import InputWaiter
from helpers import PY, REPO, private_domain, start, stop  # noqa: F401 - used by the fakes


def _context() -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    return ctx


def _subscriber_nodes(node: Node, topic: str) -> set[str]:
    return {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}


class FakePlant:
    """Plant side of the lockstep, plus the controller and NN (another participant), in the
    test process.

    Parameters
    ----------
    scenario : StepScenario
        Gives n, Ts and whether the NN topics are published (``nn != 'off'``; the NN
        description announces ``named_config(scenario.nn)``).
    n_weights : int
        Weights per nn_state message.
    seed : int
        Values are random (exactly representable round trips are then a real check).
    run_id : str, optional
        The run id to announce (default a fresh one).
    wait_for_recorder : bool
        What the plant description announces.
    """

    def __init__(self, scenario: StepScenario, n_weights: int = 3, seed: int = 0, *,
                 run_id: str | None = None, wait_for_recorder: bool = True) -> None:
        from hdd_controller.linear import PidController, PidParams
        from hdd_nn.rbf import named_config
        from hdd_plant.model import PlantParams

        self.sc = scenario
        self.nn = scenario.nn != 'off'
        self.n = scenario.n_steps
        self.run_id = run_id or new_run_id()
        rng = np.random.default_rng(seed)
        n = self.n
        self.values = {c: rng.standard_normal(n) for c in (
            'y', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot', 'pivot_velocity')}
        self.values['d'] = np.array([scenario.demand_um(k) for k in range(n)])
        self.values['weights'] = rng.standard_normal((n, n_weights))
        # the plant's participant
        self.ctx = _context()
        self.node = Node('fake_plant', context=self.ctx, start_parameter_services=False)
        self.pub = {t.name: create_publisher(self.node, t) for t in (
            tp.MEASUREMENT, tp.CLOCK, tp.PLANT_TRUTH, tp.RUN_END, tp.PLANT_DESCRIPTION)}
        self.waiter = InputWaiter(self.node, [(tp.RECORDER_ACK,
                                               create_subscription(self.node, tp.RECORDER_ACK))])
        # the controller's and NN's participant
        self.peer_ctx = _context()
        self.peer = Node('fake_peers', context=self.peer_ctx, start_parameter_services=False)
        peer_topics = [tp.U_LINEAR, tp.CONTROLLER_DESCRIPTION]
        if self.nn:
            peer_topics += [tp.U_NN, tp.NN_STATE, tp.NN_DESCRIPTION]
        self.pub.update({t.name: create_publisher(self.peer, t) for t in peer_topics})
        self.plant_params = PlantParams(ts_s=scenario.ts_s, disturbance=scenario.disturbance)
        plant_sc = dataclasses.replace(scenario, nn='on' if self.nn else 'off')
        self.description = wire.PLANT_DESCRIPTION.encode(
            0, 0, self.run_id, *plant_description('peng', plant_sc, self.plant_params,
                                                  use_nn=self.nn,
                                                  wait_for_recorder=wait_for_recorder))
        pid = PidParams(ts_s=scenario.ts_s)
        self.pid = pid
        self.controller_description = wire.CONTROLLER_DESCRIPTION.encode(
            0, 0, self.run_id, *controller_description('pid', PidController(pid),
                                                       dataclasses.asdict(pid)))
        self.nn_config = named_config(scenario.nn) if self.nn else None
        self.nn_description = (wire.NN_DESCRIPTION.encode(
            0, 0, self.run_id, *nn_description(self.nn_config)) if self.nn else None)
        self.acks: list[int] = []
        self.hello_acked = False
        self.k_done = -1
        self._seq = 0
        self._foreign = None

    # -- receiving ---------------------------------------------------------------------------
    def _take_acks(self, timeout: float) -> None:
        for _ in self.waiter.wait(timeout):
            while (r := self.waiter.take(0)) is not None:
                f = r[0]
                if f.frame_id:
                    if wire.hello_run_id(f.frame_id) == self.run_id:
                        self.hello_acked = True
                    continue
                self.acks.append(ns_to_step(f.sec * 10**9 + f.nanosec, self.sc.ts_s))

    def _wait_until(self, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(f'fake plant: no {what} within {timeout} s')
            self._take_acks(0.05)

    # -- the run -----------------------------------------------------------------------------
    def announce(self) -> None:
        """Publish the descriptions (transient local)."""
        self.pub[tp.PLANT_DESCRIPTION.name].publish(self.description)
        self.pub[tp.CONTROLLER_DESCRIPTION.name].publish(self.controller_description)
        if self.nn:
            self.pub[tp.NN_DESCRIPTION.name].publish(self.nn_description)

    def hello(self) -> None:
        """One hello probe and the controller's and NN's answers to it."""
        seq = self._seq
        self._seq += 1
        self.pub[tp.MEASUREMENT.name].publish(wire.MEASUREMENT.hello(self.run_id, seq))
        self.pub[tp.U_LINEAR.name].publish(wire.CONTROL.hello(self.run_id, seq))
        if self.nn:
            self.pub[tp.U_NN.name].publish(wire.CONTROL.hello(self.run_id, seq))
            self.pub[tp.NN_STATE.name].publish(wire.NN_STATE.hello(self.run_id, seq, 0.0, ()))

    def handshake(self, timeout: float = 60.0) -> None:
        """Announce, then probe with hellos until the recorder answers (it answers only when
        matched and announced)."""
        self.announce()
        end = time.monotonic() + timeout
        while not self.hello_acked:
            if time.monotonic() > end:
                raise TimeoutError('fake plant: recorder never answered hello')
            self.hello()
            self._take_acks(0.05)

    def _truth(self, k: int) -> None:
        v = self.values
        self.pub[tp.PLANT_TRUTH.name].publish(wire.PLANT_TRUTH.encode(
            *step_to_sec_nanosec(k, self.sc.ts_s), v['pivot'][k], v['pivot_velocity'][k],
            v['f_true'][k]))

    def step(self, k: int, timeout: float = 60.0, inject: bool = False) -> None:
        """Publish sample k and plant_truth(k-1); wait for ack(k-1) before 'integrating'.

        With ``inject``, first a truncated and a non-finite u_linear of the pinned
        controller (malformed), a copy of u_linear(k-1) (ignored: stale) and a u_linear(k)
        of a publisher that never joined the run (foreign); see :meth:`injected`.
        """
        v, ts = self.values, self.sc.ts_s
        s = step_to_sec_nanosec(k, ts)
        self.pub[tp.MEASUREMENT.name].publish(wire.MEASUREMENT.encode(*s, v['y'][k], v['d'][k]))
        self.pub[tp.CLOCK.name].publish(wire.CLOCK.encode(*s))
        if k > 0:
            self._truth(k - 1)
        ul = self.pub[tp.U_LINEAR.name]
        if inject:
            ul.publish(wire.CONTROL.encode(*s, 1.0)[:10])
            ul.publish(wire.CONTROL.encode(*s, math.nan))
            if k > 0:
                ul.publish(wire.CONTROL.encode(*step_to_sec_nanosec(k - 1, ts),
                                               v['u_linear'][k - 1]))
            self.foreign_publisher().publish(wire.CONTROL.encode(*s, 99.0))
        ul.publish(wire.CONTROL.encode(*s, v['u_linear'][k]))
        if self.nn:
            w = v['weights'][k]
            self.pub[tp.U_NN.name].publish(wire.CONTROL.encode(*s, v['u_nn'][k]))
            self.pub[tp.NN_STATE.name].publish(wire.NN_STATE.encode(
                *s, v['f_hat'][k], [float(x) for x in w]))
        if k > 0:
            self._wait_until(lambda: self.acks and self.acks[-1] >= k - 1, timeout,
                             f'ack({k - 1})')
        self.k_done = k

    @staticmethod
    def injected(k: int) -> dict[str, int]:
        """What :meth:`step` with ``inject`` adds to the recorder's counts on u_linear."""
        return {'malformed': 2, 'ignored': 1 if k > 0 else 0, 'foreign': 1}

    def foreign_publisher(self):
        """A u_linear publisher of a third participant, matched with the recorder."""
        if self._foreign is None:
            ctx = _context()
            node = Node('stranger', context=ctx, start_parameter_services=False)
            pub = create_publisher(node, tp.U_LINEAR)
            end = time.monotonic() + 60
            while 'recorder' not in _subscriber_nodes(node, tp.U_LINEAR.name):
                if time.monotonic() > end:
                    raise TimeoutError('stranger: the recorder never matched')
                time.sleep(0.05)
            while pub.get_subscription_count() < 1:
                time.sleep(0.05)
            self._foreign = (ctx, node, pub)
        return self._foreign[2]

    def finish(self, timeout: float = 60.0) -> None:
        """Wait for the last ack and announce the run end."""
        n = self.n
        self._truth(n - 1)
        self._wait_until(lambda: self.acks and self.acks[-1] >= n - 1, timeout,
                         f'ack({n - 1})')
        self.pub[tp.RUN_END.name].publish(wire.RUN_END.encode(
            *step_to_sec_nanosec(n - 1, self.sc.ts_s), self.run_id, n))
        # give the latched message time to go out before the node may be destroyed
        self.pub[tp.RUN_END.name].wait_for_all_acked(Duration(seconds=10))

    def run(self, upto: int | None = None, inject_at: tuple[int, ...] = ()) -> None:
        """Handshake and samples 0 .. upto-1 (all, then the run end, if upto is None)."""
        self.handshake()
        for k in range(self.n if upto is None else upto):
            self.step(k, inject=k in inject_at)
        if upto is None:
            self.finish()

    def close(self) -> None:
        self.waiter.destroy()
        pairs = [(self.node, self.ctx), (self.peer, self.peer_ctx)]
        if self._foreign is not None:
            pairs.append((self._foreign[1], self._foreign[0]))
        for node, ctx in pairs:
            node.destroy_node()
            ctx.try_shutdown()


class SecondMaster:
    """Another plant on the domain: announces its own run and probes with hellos, as a second
    graph's plant would, once the recorder's readers have matched it (so every message reaches
    the recorder)."""

    def __init__(self, scenario: StepScenario, run_id: str | None = None) -> None:
        from hdd_plant.model import PlantParams

        self.run_id = run_id or new_run_id()
        self.ctx = _context()
        self.node = Node('second_plant', context=self.ctx, start_parameter_services=False)
        self.pub_desc = create_publisher(self.node, tp.PLANT_DESCRIPTION)
        self.pub_meas = create_publisher(self.node, tp.MEASUREMENT)
        self.desc = wire.PLANT_DESCRIPTION.encode(0, 0, self.run_id, *plant_description(
            'peng', scenario, PlantParams(ts_s=scenario.ts_s), use_nn=False,
            wait_for_recorder=True))

    def probe(self, hellos: int = 5, timeout: float = 60.0) -> None:
        """Wait until the recorder matched both writers, then announce and send ``hellos``
        probes."""
        end = time.monotonic() + timeout
        for pub, name in ((self.pub_desc, tp.PLANT_DESCRIPTION.name),
                          (self.pub_meas, tp.MEASUREMENT.name)):
            while 'recorder' not in _subscriber_nodes(self.node, name) or \
                    pub.get_subscription_count() < 1:
                if time.monotonic() > end:
                    raise TimeoutError(f'second plant: the recorder never matched {name}')
                time.sleep(0.05)
        self.pub_desc.publish(self.desc)
        for seq in range(hellos):
            self.pub_meas.publish(wire.MEASUREMENT.hello(self.run_id, seq))
        # a sample of the other run, too
        self.pub_meas.publish(wire.MEASUREMENT.encode(0, 0, 1.0, 1.0))
        for pub in (self.pub_desc, self.pub_meas):
            pub.wait_for_all_acked(Duration(seconds=10))

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


def graph_commands(sc: StepScenario, bag: Path | None, *, plant_timeout_s: float = 30.0,
                   run_id: str | None = None,
                   recorder_args: dict | None = None) -> dict[str, list[str]]:
    """argv of the real nodes (plant, controller, [nn,] recorder) for one scenario.

    The recorder gets ``bag_path`` only (plus ``recorder_args`` for
    :func:`hdd_bag.recorder_node.recorder_command`): it records what the nodes announce.
    """
    from hdd_bag.recorder_node import recorder_command

    nn = sc.nn != 'off'
    rid = ['-p', f"run_id:='{run_id}'"] if run_id else []
    cmds = {
        'plant': [PY, '-m', 'hdd_plant.plant_node', '--ros-args',
                  '-p', f'wait_for_recorder:={"true" if bag is not None else "false"}',
                  '-p', f'use_nn:={"true" if nn else "false"}',
                  '-p', f'amplitude_um:={sc.amplitude_um!r}',
                  '-p', f"disturbance:='{sc.disturbance}'",
                  '-p', f'duration_s:={sc.duration_s!r}',
                  '-p', f'step_time_s:={sc.step_time_s!r}',
                  '-p', f'timeout_s:={plant_timeout_s!r}', *rid],
        'controller': [PY, '-m', 'hdd_controller.controller_node', '--ros-args', *rid],
    }
    if nn:
        cmds['nn'] = [PY, '-m', 'hdd_nn.nn_node', '--ros-args', '-p', f"config:='{sc.nn}'",
                      *rid]
    if bag is not None:
        cmds['recorder'] = recorder_command(bag, **(recorder_args or {}))
    return cmds


class Graph:
    """The real graph's processes for one scenario; every process is stopped on close."""

    def __init__(self, sc: StepScenario, bag: Path | None, **kw) -> None:
        self.procs = {name: start(cmd) for name, cmd in graph_commands(sc, bag, **kw).items()}
        self.results: dict[str, tuple[int, str, str]] = {}

    def signal(self, sig: int, names=None) -> None:
        for name in names or list(self.procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.procs[name].pid, sig)

    def wait(self, timeout: float = 180.0) -> dict[str, tuple[int, str, str]]:
        for name, p in self.procs.items():
            if name not in self.results:
                self.results[name] = stop(p, timeout)
        return self.results

    def close(self) -> None:
        self.wait(timeout=30.0)


class Listener:
    """Counts measurements in a background thread (to act once a run is under way); with
    ``tools``, also keeps the stamps ``(sec, nanosec)`` of each of those topics, as a tool that
    watches a live graph would receive them (:attr:`stamps`, by topic name)."""

    def __init__(self, tools: tuple[tp.Topic, ...] = ()) -> None:
        import threading

        self.ctx = _context()
        self.node = Node('listener', context=self.ctx, start_parameter_services=False)
        self.count = 0
        self.node.create_subscription(message_type(tp.MEASUREMENT), tp.MEASUREMENT.name,
                                      self._on, graph_qos(tp.MEASUREMENT))
        self.stamps: dict[str, list[tuple[int, int]]] = {t.name: [] for t in tools}
        self.subs = {t.name: self.node.create_subscription(
            message_type(t), t.name, self._keeper(t.name), graph_qos(t, reader=True))
            for t in tools}
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on(self, m) -> None:
        if not m.header.frame_id:
            self.count += 1

    def _keeper(self, name: str):
        def keep(m) -> None:
            if hasattr(m, 'clock'):
                self.stamps[name].append((m.clock.sec, m.clock.nanosec))
            elif not m.header.frame_id:  # a sample, not a handshake probe
                self.stamps[name].append((m.header.stamp.sec, m.header.stamp.nanosec))
        return keep

    def _spin(self) -> None:
        while not self._stop:
            self.ex.spin_once(timeout_sec=0.05)

    def wait_for(self, n: int, timeout: float = 120.0) -> None:
        end = time.monotonic() + timeout
        while self.count < n:
            if time.monotonic() > end:
                raise TimeoutError(f'only {self.count} measurements within {timeout} s')
            time.sleep(0.02)

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=10)
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()
