#!/usr/bin/env python3
"""Test-only peers of the graph, run as their own processes.

``inject``: a fault injector (a publisher the plant never pinned). Once it is matched with the
graph it waits for a measurement of sample k >= ``--min-k`` and then publishes, once each: an
exact copy of ``u_linear(k-1)`` (a duplicate of a past message), a ``u_linear`` stamped with
the awaited t_k+1 and a garbage value, a ``u_linear`` stamped far beyond the run, a copy of
``u_nn(k-1)`` (with ``--nn``), a copy of ``measurement(k-1)`` (a stale measurement for the
controller and NN) and a truncated ``u_linear``. It prints what it injected as one JSON line
and exits 0 on the run end (1 if the run ended before it could inject). On stderr it says
``inject: matched the plant`` once the plant's readers are discovered and its hellos arrive,
and ``inject: ready`` once every peer's readers are discovered and ``--settle`` has passed
(a test can hold the run until then).

``rogue``: answers every measurement of the plant with a ``u_linear`` of ``--value`` V stamped
with that measurement's (the awaited) t_k, from the moment it is matched. On stderr it says
``rogue: matched the plant`` once its writer matched the plant's reader and a hello arrived.

``ack``: a stand-in for the recorder. It joins the run of the first hello, answers it on
``/hdd/recorder_ack`` once it is matched with the plant, and acknowledges sample k when
``plant_truth(k)`` arrives (up to ``--stop-after``, then it falls silent). Like the recorder
it also subscribes ``/clock`` (not with ``--no-clock``: the plant then never sees that reader
and must not start). It prints the number of acks and exits 0 on the run end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.node import Node

from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.stamps import stamp_of, step_of
from hdd_ros.qos import create_publisher, create_subscription
from hdd_ros.waiter import InputWaiter

FAR_STEP = 10**7


def _waiter(node: Node, topics: list[tp.Topic]) -> InputWaiter:
    return InputWaiter(node, [(t, create_subscription(node, t)) for t in topics])


def _readers(node: Node, topic: str) -> set[str]:
    return {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}


def _say(role: str, text: str, said: set[str], key: str | None = None) -> None:
    """One readiness line on stderr (once per ``key``), for tests that wait on it."""
    said.add(key or text)
    print(f'{role}: {text}', file=sys.stderr, flush=True)


def inject(args: argparse.Namespace, node: Node) -> int:
    outs = [tp.MEASUREMENT, tp.U_LINEAR] + ([tp.U_NN] if args.nn else [])
    pubs = {t.name: create_publisher(node, t) for t in outs}
    # The nodes whose readers must be discovered before injecting (by name: the counts of
    # matched readers include this process's own readers or not, depending on timing).
    need = {tp.MEASUREMENT.name: {'controller', 'nn'} if args.nn else {'controller'},
            tp.U_LINEAR.name: {'plant'}, tp.U_NN.name: {'plant'}}
    waiter = _waiter(node, [*outs, tp.RUN_END])
    last: dict[str, dict[int, bytes]] = {t.name: {} for t in outs}
    ready_at = None
    said = set()  # the readiness lines already printed
    injected = None
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        if ready_at is None and all(need[n] <= _readers(node, n) for n in pubs):
            ready_at = time.monotonic() + args.settle
        if ('plant' in said and 'ready' not in said and ready_at is not None
                and time.monotonic() >= ready_at):
            _say('inject', 'ready', said)
        for i in waiter.wait(0.05):
            name = waiter.names[i]
            while (r := waiter.take_raw(i)) is not None:
                buf = r[0]
                if (name == tp.MEASUREMENT.name and 'plant' not in said
                        and all('plant' in _readers(node, n) for n in pubs
                                if 'plant' in need[n])):
                    _say('inject', 'matched the plant', said, 'plant')  # a hello or a sample
                if name == tp.RUN_END.name:
                    if injected is None:
                        print(f'run ended before the injection (ready {ready_at is not None}, '
                              f'last k { {n: max(v, default=None) for n, v in last.items()} })',
                              file=sys.stderr)
                        return 1
                    print(json.dumps(injected), flush=True)
                    return 0
                try:
                    f = wire.codec(waiter.topics[i].type).decode(buf)
                except wire.WireError:  # its own truncated message
                    continue
                if f.frame_id:
                    continue
                k = step_of(f.sec, f.nanosec, args.ts)
                last[name][k] = buf
                last[name].pop(k - 3, None)
                if (name == tp.MEASUREMENT.name and injected is None and ready_at is not None
                        and time.monotonic() >= ready_at and k >= args.min_k
                        and all(k - 1 in last[n] for n in last)):
                    ul = pubs[tp.U_LINEAR.name]
                    ul.publish(last[tp.U_LINEAR.name][k - 1])
                    ul.publish(wire.CONTROL.encode(*stamp_of(k + 1, args.ts), 1e3))
                    ul.publish(wire.CONTROL.encode(*stamp_of(FAR_STEP, args.ts), 1e3))
                    ul.publish(wire.CONTROL.encode(*stamp_of(k + 1, args.ts), 1e3)[:10])
                    injected = {'at': k, tp.U_LINEAR.name: 4, tp.MEASUREMENT.name: 1}
                    if args.nn:
                        pubs[tp.U_NN.name].publish(last[tp.U_NN.name][k - 1])
                        injected[tp.U_NN.name] = 1
                    pubs[tp.MEASUREMENT.name].publish(last[tp.MEASUREMENT.name][k - 1])
    print('no run end within the timeout', file=sys.stderr)
    return 1


def rogue(args: argparse.Namespace, node: Node) -> int:
    pub = create_publisher(node, tp.U_LINEAR)
    waiter = _waiter(node, [tp.MEASUREMENT, tp.RUN_END])
    sent = 0
    said: set[str] = set()
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        for i in waiter.wait(0.1):
            while (r := waiter.take(i)) is not None:
                f = r[0]
                if i == 1:
                    print(json.dumps({'sent': sent}), flush=True)
                    return 0
                if (not said and 'plant' in _readers(node, tp.U_LINEAR.name)
                        and pub.get_subscription_count() > 0):  # the plant's is the one reader
                    _say('rogue', 'matched the plant', said)  # its hello or sample arrived
                if not f.frame_id and 'plant' in _readers(node, tp.U_LINEAR.name):
                    pub.publish(wire.CONTROL.encode(f.sec, f.nanosec, args.value))
                    sent += 1
    print(json.dumps({'sent': sent, 'timeout': True}), flush=True)
    return 1


def ack(args: argparse.Namespace, node: Node) -> int:
    pub = create_publisher(node, tp.RECORDER_ACK)
    waiter = _waiter(node, [tp.MEASUREMENT, tp.PLANT_TRUTH, tp.RUN_END])
    meas_sub, truth_sub = (waiter._subs[0], waiter._subs[1])
    # Never waited on: the plant only needs to see a matched /clock reader.
    clock_sub = None if args.no_clock else create_subscription(node, tp.CLOCK)
    run_id = None
    acked = 0
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        for i in waiter.wait(0.1):
            while (r := waiter.take(i)) is not None:
                f = r[0]
                deadline = time.monotonic() + args.timeout
                if i == 2:
                    if f.run_id == run_id:
                        print(json.dumps({'acked': acked}), flush=True)
                        return 0
                    continue
                rid = wire.hello_run_id(f.frame_id)
                if i == 0:
                    # Like the recorder: join the first run, answer once every input matched.
                    run_id = run_id or rid
                    if (rid is not None and rid == run_id
                            and meas_sub.get_publisher_count() > 0
                            and truth_sub.get_publisher_count() > 0
                            and (clock_sub is None or clock_sub.get_publisher_count() > 0)):
                        pub.publish(wire.RECORDER_ACK.hello(run_id, f.nanosec))
                    continue
                k = step_of(f.sec, f.nanosec, args.ts)
                if not f.frame_id and (args.stop_after < 0 or k <= args.stop_after):
                    pub.publish(wire.RECORDER_ACK.encode(f.sec, f.nanosec))
                    acked += 1
    print(json.dumps({'acked': acked, 'timeout': True}), flush=True)
    return 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('role', choices=('inject', 'rogue', 'ack'))
    p.add_argument('--ts', type=float, default=1e-4)
    p.add_argument('--nn', action='store_true', help='the graph runs with the NN node')
    p.add_argument('--min-k', type=int, default=20)
    p.add_argument('--settle', type=float, default=0.5,
                   help='seconds between matching and injecting')
    p.add_argument('--stop-after', type=int, default=-1)
    p.add_argument('--value', type=float, default=5.0, help='rogue: the u_L it sends, V')
    p.add_argument('--timeout', type=float, default=120.0)
    p.add_argument('--no-clock', action='store_true', help='ack: no /clock subscription')
    args = p.parse_args(argv)
    rclpy.init()
    node = Node(f'test_{args.role}', start_parameter_services=False)
    try:
        return {'inject': inject, 'rogue': rogue, 'ack': ack}[args.role](args, node)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
