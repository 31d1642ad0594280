"""The hub that runs composed nodes as greenlets of one thread (hdd_ros.cooperative), over real
rclpy endpoints of one process: a lockstep exchange without waits, timeouts, the signal guard,
and misuse."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hdd_common import topics
from hdd_common.stamps import stamp_of
from hdd_ros import cooperative
from hdd_ros.qos import create_publisher, create_subscription, raw_writer
from hdd_ros.waiter import InputWaiter, LockstepTimeoutError

pytestmark = pytest.mark.skipif(not cooperative.AVAILABLE,
                                reason=cooperative.UNAVAILABLE_REASON or 'no greenlet')

PING = topics.Topic('/test/ping', topics.U_LINEAR.type, True, 'test')
PONG = topics.Topic('/test/pong', topics.U_LINEAR.type, True, 'test')
TS = 1e-4


@pytest.fixture
def hub(ros_domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    h = cooperative.Hub(ctx)
    try:
        yield h
    finally:
        h.close()
        ctx.try_shutdown()


@pytest.fixture
def peers(rclpy_context):
    """Two nodes: ``a`` publishes PING and waits on PONG, ``b`` the other way round."""
    a = Node('a', context=rclpy_context, start_parameter_services=False)
    b = Node('b', context=rclpy_context, start_parameter_services=False)
    pub_a, pub_b = create_publisher(a, PING), create_publisher(b, PONG)
    wait_a = InputWaiter(a, [(PONG, create_subscription(a, PONG))])
    wait_b = InputWaiter(b, [(PING, create_subscription(b, PING))])
    end = time.monotonic() + 30.0
    while not (pub_a.get_subscription_count() and pub_b.get_subscription_count()):
        assert time.monotonic() < end, 'no match'
        time.sleep(0.01)
    try:
        yield (raw_writer(pub_a), wait_a), (raw_writer(pub_b), wait_b)
    finally:
        wait_a.destroy()
        wait_b.destroy()
        a.destroy_node()
        b.destroy_node()


def _control(k: int, value: float) -> bytes:
    from hdd_common import wire

    return wire.CONTROL.encode(*stamp_of(k, TS), value)


def _run(hub, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while hub.alive():
        assert time.monotonic() < end, 'the members did not finish'
        hub.run_for(0.05)


def test_a_lockstep_exchange_needs_no_wait(hub, peers):
    """Each side publishes, then waits for the other's answer stamped k: the hub resumes the
    waiting side on speculation (the message is there), so almost no round waits."""
    (write_a, wait_a), (write_b, wait_b) = peers
    n = 300
    got_a, got_b = [], []

    def side_a():
        for k in range(n):
            write_a(_control(k, float(k)))
            got_a.append(wait_a.wait_stamped({0: stamp_of(k, TS)}, 10.0, k)[0].u_v)

    def side_b():
        for k in range(n):
            got_b.append(wait_b.wait_stamped({0: stamp_of(k, TS)}, 10.0, k)[0].u_v)
            write_b(_control(k, -2.0 * got_b[-1]))

    hub.spawn(side_a)
    hub.spawn(side_b)
    _run(hub)
    assert got_b == [float(k) for k in range(n)]
    assert got_a == [-2.0 * k for k in range(n)]
    assert hub.guesses >= n
    assert hub.waits < n // 10, (hub.waits, hub.guesses)  # a wait per message without guesses
    assert wait_a.ignored == {PONG.name: 0} and wait_b.ignored == {PING.name: 0}


def test_a_member_times_out_while_the_other_runs(hub, peers):
    (_write_a, wait_a), (write_b, _wait_b) = peers
    out = {}

    def waits_in_vain():
        t0 = time.monotonic()
        try:
            wait_a.wait_stamped({0: stamp_of(5, TS)}, 0.3, 5)
        except LockstepTimeoutError as exc:
            out['error'] = (exc.topics, exc.step, time.monotonic() - t0)

    def sends_other_stamps():
        assert cooperative.active_hub() is hub
        for k in range(20):  # never stamp 5: taken, counted, never applied
            write_b(_control(k if k != 5 else 50, 1.0))
        out['sent'] = True

    hub.spawn(waits_in_vain)
    hub.spawn(sends_other_stamps)
    _run(hub)
    assert out['sent']
    missing, step, waited = out['error']
    assert missing == (PONG.name,) and step == 5 and waited >= 0.3
    assert wait_a.ignored[PONG.name] == 20


def test_a_signal_ends_a_parked_wait(hub, peers):
    """What rclpy's SIGINT handler does (fire every guard, shut every context down, the hub's
    included) resumes a parked member with ExternalShutdownException, as its own wait set
    would; a member resumed on speculation meanwhile finds nothing and parks again first."""
    (_write_a, wait_a), _ = peers
    out = {}

    def waits():
        try:
            while True:
                for i in wait_a.wait(30.0):
                    wait_a.take(i)
        except ExternalShutdownException:
            out['interrupted'] = True

    def signal():
        wait_a._guard.trigger()
        hub._context.shutdown()

    hub.spawn(waits)
    hub.spawn(signal)
    t0 = time.monotonic()
    _run(hub)
    assert out == {'interrupted': True} and time.monotonic() - t0 < 10.0


def test_an_error_in_a_member_reaches_the_hub_and_parking_outside_is_refused(hub, peers):
    (_write_a, wait_a), _ = peers

    def fails():
        raise ValueError('a bug')

    hub.spawn(fails)
    with pytest.raises(ValueError, match='a bug'):
        hub.run_for(1.0)
    with pytest.raises(RuntimeError, match='outside a member'):
        hub.park(hub.entities([], [], wait_a._guard.handle), 0.1)
    assert cooperative.active_hub() is None
