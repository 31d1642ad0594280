"""Recorder node: writes one run of the graph into a rosbag2 MCAP bag, in lockstep with the plant.

Console script ``recorder_node``::

    recorder_node --ros-args -p bag_path:=bags/run1

What the run is comes from its own announcements (the description messages of the plant,
controller and NN), recorded into the bag too; other parameters are expectations
(:data:`hdd_bag.recorder_config.PARAMETERS`). Which messages count as the run's, how the
recorder acknowledges every sample so that the plant never outruns it, chunking, splitting
and what a SIGKILL loses: ``docs/recording.md``. The lockstep itself is
:class:`hdd_lockstep.recorder.RecorderSide`; this module is its ROS glue.

Exit codes: 0 the run was recorded completely; 130 stopped by SIGINT/SIGTERM (the bag holds
every sample up to the stop); 1 the plant vanished, the timeout expired or the recording
failed (the bag is still finalised); 2 an invalid parameter, an existing bag path or an
announcement that contradicts an expectation (one line ``recorder: invalid parameter ...``,
no bag).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hdd_bag import bag as hbag
from hdd_bag.recorder_config import (  # noqa: F401 - re-exported: the recorder's argv
    PARAMETERS,
    SCENARIO_EXPECTATIONS,
    Expectations,
    RecorderConfig,
    recorder_command,
    recorder_config,
    recorder_parameters,
)
from hdd_common import topics as tp
from hdd_common.describe import (
    RunDescription,
)
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from hdd_common.params import ParameterError
from hdd_lockstep.recorder import PEER_TOPICS, RecorderSide
from hdd_ros.node import shutdown
from hdd_ros.params import check_params_files, declare_parameters
from hdd_ros.qos import create_publisher, create_subscription, qos_for


class RecorderNode(Node):
    """The recorder's node: parameters, raw subscriptions and the acknowledgement publisher;
    :class:`hdd_lockstep.recorder.RecorderSide` records into the sink it opens
    (:meth:`open_sink`).

    Parameters
    ----------
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).
    """

    def __init__(self, **kwargs) -> None:
        # No executor spins this node (the loop drives its own wait set): no parameter
        # services, they would leave clients hanging.
        kwargs.setdefault('start_parameter_services', False)
        super().__init__('recorder', **kwargs)
        self.subs: dict[str, Any] = {}
        self.ack_pub = None
        self.storage_options: dict[str, Any] = {}

    # -- configuration ----------------------------------------------------------------------
    def read_config(self) -> RecorderConfig:
        """Declare the parameters and return them validated (:func:`recorder_config`)."""
        cfg = recorder_config(declare_parameters(self, PARAMETERS))
        self.storage_options = dict(cfg.storage)
        return cfg

    # -- graph ------------------------------------------------------------------------------
    def create_endpoints(self) -> None:
        """Raw subscriptions of every topic of a run, and the ack publisher.

        The measurement subscription is created last, on purpose: DDS announces a
        participant's readers to the others in creation order over a reliable channel, so
        once a hello probe arrives on it the plant has matched every earlier reader too
        (/clock, plant_truth), and none of its first messages can be lost.
        """
        plant = [t for t in tp.SAMPLE_ORDER if t.publisher == 'plant' and t is not tp.MEASUREMENT]
        order = (*tp.DESCRIPTION_TOPICS, tp.RUN_END, *plant, *PEER_TOPICS, tp.MEASUREMENT)
        for t in order:
            self.subs[t.name] = create_subscription(self, t)
        self.ack_pub = create_publisher(self, tp.RECORDER_ACK)

    def offered_qos(self, topic: str, participants: set[bytes] | None = None) -> list:
        """rosbags QoS profiles offered by the live publishers of ``topic`` (those of
        ``participants`` only, if given).

        The RMW reports a remote publisher's history as ``unknown`` with depth 0; those two
        are filled in from the graph's profile (:func:`hdd_ros.qos.qos_for`), so a player
        can recreate the publishers.
        """
        try:
            infos = self.get_publishers_info_by_topic(self.resolved(topic))
        except Exception:  # noqa: BLE001 - graph query is best effort
            infos = []
        graph = hbag.qos_from_rclpy(qos_for(hbag.TOPICS_BY_NAME[topic]))
        out = []
        for info in infos:
            if participants is not None and _info_participant(info) not in participants:
                continue
            q = hbag.qos_from_rclpy(info.qos_profile)
            if q.history.name in ('UNKNOWN', 'SYSTEM_DEFAULT'):
                q = q._replace(history=graph.history, depth=graph.depth)
            out.append(q)
        return out

    def has_publisher(self, topic: str, part: bytes) -> bool:
        """Whether a publisher of ``topic`` of participant ``part`` is in the graph."""
        try:
            infos = self.get_publishers_info_by_topic(self.resolved(topic))
        except Exception:  # noqa: BLE001 - graph query is best effort
            return self.count_publishers(self.resolved(topic)) > 0
        return any(_info_participant(i) == part for i in infos)

    def open_sink(self, path: Path, desc: RunDescription | None) -> hbag.RunBagWriter:
        """The bag the run is written into, open, with the acknowledgement topic."""
        w = hbag.RunBagWriter(path, desc, recorder='hdd_bag.recorder_node',
                              **self.storage_options)
        w.open()
        w.add_topic(tp.RECORDER_ACK, [hbag.qos_from_rclpy(qos_for(tp.RECORDER_ACK))])
        return w

    def resolved(self, topic: str) -> str:
        """The name a graph topic (by its root name) has in this node's namespace."""
        return self.resolve_topic_name(topic.lstrip('/'))


def _info_participant(info) -> bytes:
    return bytes(bytearray(info.endpoint_gid))[:12]


class _StopFlag:
    """Set by SIGINT/SIGTERM; the loop polls it (no exception at an arbitrary point)."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum, _frame) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder_node`` (see the module docstring for the exit codes)."""
    stop = _StopFlag()
    argv = sys.argv if args is None else args
    try:  # before rcl parses them (its own error is a log line plus a traceback)
        check_params_files('recorder', argv)
        for a, b in zip(argv, argv[1:], strict=False):
            if a in ('-p', '--param') and b.endswith(':=') and b.count(':=') == 1:
                # rcl refuses an empty override with a log line of its own
                raise ParameterError(f'parameter {b[:-2]}=\'\': an empty value (give '
                                     f"{b}\"''\" for an empty string)")
    except ParameterError as exc:
        sys.stderr.write(f'recorder: invalid {exc}\n')
        return EXIT_USAGE
    # Own handlers, not rclpy's: the loop finishes the message in hand, drains what already
    # arrived and finalises the bag instead of being interrupted mid-write.
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - an unreadable parameter file, bad --ros-args
        sys.stderr.write(f'recorder: invalid arguments: {" ".join(str(exc).split())}\n')
        return EXIT_USAGE
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    loop = None
    status = 'error'
    code = None
    try:
        node = RecorderNode()
        try:
            cfg = node.read_config()
        except ParameterError as exc:
            sys.stderr.write(f'recorder: invalid {exc}\n')
            return EXIT_USAGE
        node.create_endpoints()
        path, expect = cfg.bag_path, cfg.expectations
        node.get_logger().info(f'waiting for a run to record into {path}'
                               + (f' (run {expect.run_id})' if expect.run_id else ''))
        loop = RecorderSide(node, str(path), expect, cfg.timeout_s, cfg.startup_timeout_s,
                            lambda: bool(stop), lambda desc: node.open_sink(path, desc))
        try:
            status = loop.run()
        except ParameterError as exc:
            sys.stderr.write(f'recorder: invalid {exc}\n')
            status, code = 'error', EXIT_USAGE
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 'interrupted'
    except Exception as exc:  # noqa: BLE001 - finalise the bag whatever went wrong
        sys.stderr.write(f'recorder: error: {type(exc).__name__}: {exc}\n')
        status = 'error'
    finally:
        if loop is not None and code != EXIT_USAGE:
            try:
                w = loop.finalise(status)
                odd = {k: sum(v.values()) for k, v in loop.counts.items()}
                sys.stderr.write(f'recorder: {w.complete_samples} samples ({status}) in '
                                 f'{w.path}; ignored {odd["ignored"]}, foreign '
                                 f'{odd["foreign"]}, malformed {odd["malformed"]}\n')
            except Exception as exc:  # noqa: BLE001 - report, keep the exit code path
                sys.stderr.write(f'recorder: error finalising the bag: {exc}\n')
                status = 'error'
        elif loop is not None and loop.writer is not None and loop.writer.is_open:
            loop.writer.close('error')  # pragma: no cover - expectations fail before the bag
        if loop is not None:
            loop.waiter.destroy()
        # The bag is closed; a hung DDS teardown must not keep the process alive.
        shutdown(node, 'recorder', code if code is not None else
                 EXIT_OK if status == 'complete' else EXIT_FAILURE)
        for s, h in previous.items():
            signal.signal(s, h)
    if code is not None:
        return code
    if status == 'complete':
        return EXIT_OK
    if status == 'interrupted' and stop:
        return EXIT_INTERRUPTED
    return EXIT_FAILURE


if __name__ == '__main__':
    sys.exit(main())
