"""The ping-pong peers of the benchmark: the raw two-process rclpy round trip with the loop's
QoS, message type and wait primitive, the floor for one lockstep step (``scripts/bench.py``).

The peers run as separate processes, ``python -m hdd_bringup.pingpong --role R --n N``
(R: ``ping``, ``pong``, ``ping-executor``, ``pong-executor``); :func:`pingpong` starts a pair
on a graph of its own (placed, e.g. in two network namespaces, if asked) and returns the ping
side's round-trip time. The ``-executor`` pair goes through ``SingleThreadedExecutor`` with
message objects and callbacks, for comparison.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from hdd_bringup.graph import GraphError, NodeGraph

__all__ = ['END_SEC', 'PING', 'PONG', 'WARMUP', 'peer', 'pingpong']

PING, PONG = '/bench/ping', '/bench/pong'
END_SEC = -7  # stamp of the "stop" message of the ping side
WARMUP = 200


def pingpong(n: int, executor: bool = False, placement=None) -> float:
    """Round-trip time in us of ``n`` ping-pongs between two processes (placed by
    ``placement``, e.g. in two network namespaces, if given)."""
    suffix = '-executor' if executor else ''
    me = [sys.executable, '-m', 'hdd_bringup.pingpong']
    with NodeGraph(placement=placement) as g:
        g.start('pong', me + ['--role', 'pong' + suffix, '--n', str(n)])
        g.start('ping', me + ['--role', 'ping' + suffix, '--n', str(n)])
        result = g.wait(timeout_s=120.0 + n * 0.01)
        if not result.ok:
            raise GraphError('ping-pong failed:\n' + result.describe(), result)
        return json.loads(result.processes['ping'].stdout.strip().splitlines()[-1])['rtt_us']


def peer(role: str, n: int, ts_s: float = 1e-4) -> int:
    """Run one peer of the pair in this process until the ping side has timed ``n`` round
    trips; the ping side prints ``{"rtt_us": ..., "n": ...}`` as its last line.

    Parameters
    ----------
    role : str
        'ping' or 'pong', with '-executor' for the executor pair.
    n : int
        Timed round trips (after :data:`WARMUP` untimed ones).
    ts_s : float
        Sample period of the stamps, s.

    Returns
    -------
    int
        Exit code, 0.
    """
    import rclpy
    from rclpy.node import Node

    from hdd_common import topics, wire
    from hdd_common.stamps import stamp_of
    from hdd_ros.qos import create_publisher, create_subscription
    from hdd_ros.waiter import InputWaiter

    rclpy.init()
    node = Node(f'bench_{role.replace("-", "_")}', start_parameter_services=False)
    try:
        ping = role.startswith('ping')
        out_t, in_t = (PING, PONG) if ping else (PONG, PING)
        executor = role.endswith('executor')
        meas_t = topics.Topic(PING, topics.MEASUREMENT.type, True, 'bench')
        ctrl_t = topics.Topic(PONG, topics.U_LINEAR.type, True, 'bench')
        out, inp = (meas_t, ctrl_t) if ping else (ctrl_t, meas_t)
        if executor:
            return _executor_peer(node, create_publisher(node, out), inp, ping, n, ts_s)
        pub = create_publisher(node, out)
        sub = create_subscription(node, inp)
        waiter = InputWaiter(node, [(inp, sub)])
        if not ping:
            while True:
                waiter.wait(60.0)
                while (r := waiter.take(0)) is not None:
                    f, gid = r
                    if f.sec == END_SEC:
                        return 0
                    waiter.pins[0] = gid  # as the peers do: the plant's writer only
                    pub.publish(wire.CONTROL.encode(f.sec, f.nanosec, -f.y_um))
        _await_match(pub, sub)
        # One round trip pins the replier (as the plant pins its peers), WARMUP more, then the
        # timed ones.
        pub.publish(wire.MEASUREMENT.encode(*stamp_of(0, ts_s), 0.0, 0.5))
        while (r := waiter.take(0)) is None:
            waiter.wait(10.0)
        waiter.pins[0] = r[1]
        for k in range(1, 1 + WARMUP + n):
            if k == 1 + WARMUP:
                t0 = time.perf_counter()
            st = stamp_of(k, ts_s)
            pub.publish(wire.MEASUREMENT.encode(st[0], st[1], float(k), 0.5))
            waiter.wait_stamped({0: st}, 10.0, k)
        dt = time.perf_counter() - t0
        pub.publish(wire.MEASUREMENT.encode(END_SEC, 0, 0.0, 0.0))
        pub.wait_for_all_acked()
        print(json.dumps({'rtt_us': dt / n * 1e6, 'n': n}))
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _await_match(pub, sub, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        if time.monotonic() > end:
            raise RuntimeError('ping-pong peers did not match')
        time.sleep(0.01)
    time.sleep(0.2)  # both directions matched on both sides


def _executor_peer(node, pub, inp, ping: bool, n: int, ts_s: float) -> int:
    from rclpy.executors import SingleThreadedExecutor

    from hdd_common.stamps import stamp_of
    from hdd_interfaces.msg import Control, Measurement
    from hdd_ros.qos import lockstep_qos

    state = {'got': None, 'stop': False}
    out = Control()

    def on_msg(m) -> None:
        if ping:
            state['got'] = m
            return
        if m.header.stamp.sec == END_SEC:
            state['stop'] = True
            return
        out.header.stamp = m.header.stamp
        out.u_v = -m.y_um
        pub.publish(out)

    sub = node.create_subscription(Control if ping else Measurement, inp.name, on_msg,
                                   lockstep_qos())
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    if not ping:
        while not state['stop']:
            ex.spin_once(timeout_sec=60.0)
        return 0
    _await_match(pub, sub)
    msg = Measurement()
    for k in range(WARMUP + n):
        if k == WARMUP:
            t0 = time.perf_counter()
        st = stamp_of(k, ts_s)
        msg.header.stamp.sec, msg.header.stamp.nanosec = st
        msg.y_um, msg.d_um = float(k), 0.5
        state['got'] = None
        pub.publish(msg)
        while state['got'] is None or (state['got'].header.stamp.sec,
                                       state['got'].header.stamp.nanosec) != st:
            ex.spin_once(timeout_sec=10.0)
    dt = time.perf_counter() - t0
    msg.header.stamp.sec = END_SEC
    pub.publish(msg)
    pub.wait_for_all_acked()
    print(json.dumps({'rtt_us': dt / n * 1e6, 'n': n}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """One peer: ``--role`` and ``--n`` (round trips after the warm-up)."""
    p = argparse.ArgumentParser(prog='hdd_bringup.pingpong', description=__doc__.split('\n\n')[0])
    p.add_argument('--role', required=True,
                   choices=('ping', 'pong', 'ping-executor', 'pong-executor'))
    p.add_argument('--n', type=int, default=10000)
    args = p.parse_args(argv)
    return peer(args.role, args.n)


if __name__ == '__main__':
    sys.exit(main())
