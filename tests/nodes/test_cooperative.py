"""The hub that runs composed nodes as greenlets of one thread (hdd_ros.cooperative) and its
intra-process bus (hdd_ros.local), over real rclpy endpoints of one process: a lockstep
exchange through DDS and through the bus, a stranger's publisher and reader beside the bus,
timeouts, the signal guard, and misuse."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hdd_common import topics, wire
from hdd_common.stamps import stamp_of
from hdd_ros import cooperative
from hdd_ros.qos import create_publisher, create_subscription, raw_writer
from hdd_ros.take import RawTaker, publisher_gid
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


def _make_peers(context):
    """Two nodes: ``a`` publishes PING and waits on PONG, ``b`` the other way round; returns
    ``(nodes, ((write_a, wait_a), (write_b, wait_b)), (pub_a, pub_b))``."""
    a = Node('a', context=context, start_parameter_services=False)
    b = Node('b', context=context, start_parameter_services=False)
    pub_a, pub_b = create_publisher(a, PING), create_publisher(b, PONG)
    wait_a = InputWaiter(a, [(PONG, create_subscription(a, PONG))])
    wait_b = InputWaiter(b, [(PING, create_subscription(b, PING))])
    return (a, b), ((raw_writer(pub_a), wait_a), (raw_writer(pub_b), wait_b)), (pub_a, pub_b)


def _destroy(nodes, pairs) -> None:
    for _, waiter in pairs:
        waiter.destroy()
    for n in nodes:
        n.destroy_node()


@pytest.fixture
def peers(rclpy_context):
    """The two nodes made outside the hub: their messages go through DDS."""
    nodes, pairs, pubs = _make_peers(rclpy_context)
    end = time.monotonic() + 30.0
    while not all(p.get_subscription_count() for p in pubs):
        assert time.monotonic() < end, 'no match'
        time.sleep(0.01)
    try:
        yield pairs
    finally:
        _destroy(nodes, pairs)


@pytest.fixture
def bus_peers(hub, rclpy_context):
    """The two nodes made by a member of the hub: their messages go through its bus."""
    made = {}

    def make():
        made['nodes'], made['pairs'], made['pubs'] = _make_peers(rclpy_context)

    hub.spawn(make)
    _run(hub)
    # Matched, and shown by the ROS graph: the bus's first look at its readers is then
    # settled (a reader matched before the graph shows it counts as a stranger's for a while).
    a = made['nodes'][0]
    end = time.monotonic() + 30.0
    while not all(p.get_subscription_count() and a.get_subscriptions_info_by_topic(p.topic_name)
                  for p in made['pubs']):
        assert time.monotonic() < end, 'no match'
        time.sleep(0.01)
    try:
        yield made['pairs'], made['pubs']
    finally:
        _destroy(made['nodes'], made['pairs'])


@pytest.fixture
def stranger(ros_domain):
    """A node of another context (another DDS participant, as another process would be)."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = Node('stranger', context=ctx, start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        ctx.try_shutdown()


def _wait_matched(pub, n: int = 1) -> None:
    end = time.monotonic() + 30.0
    while pub.get_subscription_count() < n:
        assert time.monotonic() < end, 'no match'
        time.sleep(0.01)


def _control(k: int, value: float) -> bytes:
    return wire.CONTROL.encode(*stamp_of(k, TS), value)


def _run(hub, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while hub.alive():
        assert time.monotonic() < end, 'the members did not finish'
        hub.run_for(0.05)


def _exchange(hub, pairs, n: int, on_a=None) -> tuple[list, list]:
    """``a`` sends k and waits for ``b``'s answer -2k stamped k, n times (``on_a(k)`` after
    each of a's sends)."""
    (write_a, wait_a), (write_b, wait_b) = pairs
    got_a, got_b = [], []

    def side_a():
        for k in range(n):
            write_a(_control(k, float(k)))
            if on_a is not None:
                on_a(k)
            got_a.append(wait_a.wait_stamped({0: stamp_of(k, TS)}, 10.0, k)[0].u_v)

    def side_b():
        for k in range(n):
            got_b.append(wait_b.wait_stamped({0: stamp_of(k, TS)}, 10.0, k)[0].u_v)
            write_b(_control(k, -2.0 * got_b[-1]))

    hub.spawn(side_a)
    hub.spawn(side_b)
    _run(hub)
    return got_a, got_b


def test_a_lockstep_exchange_through_dds_waits_for_each_message(hub, peers):
    """Endpoints made outside the hub have no bus: every message is seen by a wait."""
    n = 200
    got_a, got_b = _exchange(hub, peers, n)
    assert got_b == [float(k) for k in range(n)]
    assert got_a == [-2.0 * k for k in range(n)]
    assert hub.waits >= n
    (_, wait_a), (_, wait_b) = peers
    assert wait_a.ignored == {PONG.name: 0} and wait_b.ignored == {PING.name: 0}


def test_a_lockstep_exchange_through_the_bus_needs_no_dds(hub, bus_peers):
    """Endpoints made by members go through the bus: a wait only every WAIT_EVERY rounds,
    nothing written to DDS (no reader in another participant) and every message once."""
    pairs, _ = bus_peers
    n = 300
    got_a, got_b = _exchange(hub, pairs, n)
    assert got_b == [float(k) for k in range(n)]
    assert got_a == [-2.0 * k for k in range(n)]
    assert hub.waits <= hub.rounds // hub.WAIT_EVERY + 3, (hub.waits, hub.rounds)
    (_, wait_a), (_, wait_b) = pairs
    for w, t in ((wait_a, PONG), (wait_b, PING)):
        assert w.counts() == {kind: {t.name: 0} for kind in ('ignored', 'foreign', 'malformed')}
        assert RawTaker().take(w._pointers[0]) is None  # no DDS copy in its history


def test_a_strangers_reader_gets_every_message_and_the_bus_no_copy(hub, bus_peers, stranger):
    """A subscription of another participant makes the bus write through DDS too; the local
    reader drops the DDS copies of what it got through the bus."""
    pairs, (pub_a, _) = bus_peers
    sub = create_subscription(stranger, PING)
    _wait_matched(pub_a, 2)  # b's and the stranger's
    n = 100
    got_a, got_b = _exchange(hub, pairs, n)
    assert got_b == [float(k) for k in range(n)]
    assert got_a == [-2.0 * k for k in range(n)]
    taker, seen = RawTaker(), []
    end = time.monotonic() + 10.0
    while len(seen) < n and time.monotonic() < end:
        r = taker.take(sub.handle.pointer)
        if r is None:
            time.sleep(0.01)
            continue
        seen.append(wire.CONTROL.decode(r[0]).u_v)
        assert r[1] == publisher_gid(pub_a)
    assert seen == [float(k) for k in range(n)]
    (_, wait_b) = pairs[1]
    assert wait_b.ignored == {PING.name: 0}  # the DDS copies were dropped, not counted


def test_a_subscription_of_a_member_without_a_queue_gets_every_message(hub, bus_peers,
                                                                        rclpy_context):
    """A subscription made under the hub but outside any waiter has no local queue: the bus
    writes through DDS for it, as for a reader of another process."""
    pairs, (pub_a, _) = bus_peers
    made = {}

    def subscribe():
        node = Node('plain', context=rclpy_context, start_parameter_services=False)
        made['node'], made['sub'] = node, create_subscription(node, PING)

    hub.spawn(subscribe)
    _run(hub)
    try:
        _wait_matched(pub_a, 2)
        n = 50
        _exchange(hub, pairs, n)
        taker, seen = RawTaker(), []
        end = time.monotonic() + 10.0
        while len(seen) < n and time.monotonic() < end:
            r = taker.take(made['sub'].handle.pointer)
            if r is None:
                time.sleep(0.01)
                continue
            seen.append(wire.CONTROL.decode(r[0]).u_v)
        assert seen == [float(k) for k in range(n)]
    finally:
        made['node'].destroy_node()


def test_a_strangers_publisher_beside_the_bus_is_counted_never_applied(hub, bus_peers,
                                                                        stranger):
    """A stranger publishing on b's input while the bus carries a's messages: b (pinned to
    a) counts each foreign message and applies only a's, as it would between processes."""
    pairs, (pub_a, _) = bus_peers
    (_, wait_b) = pairs[1]
    wait_b.pins[0] = publisher_gid(pub_a)
    evil = create_publisher(stranger, PING)
    _wait_matched(evil)
    sent = []

    def inject(k: int) -> None:
        if k % 7 == 0:
            evil.publish(_control(k, 1e3))  # the awaited stamp, another value
            sent.append(k)

    n = 150
    got_a, got_b = _exchange(hub, pairs, n, on_a=inject)
    assert got_b == [float(k) for k in range(n)]
    assert got_a == [-2.0 * k for k in range(n)]
    # every stranger's message reaches b's wait set in time except those after its last take
    assert len(sent) - 1 <= wait_b.foreign[PING.name] <= len(sent)
    assert wait_b.ignored == {PING.name: 0} and wait_b.malformed == {PING.name: 0}


def test_a_bus_subscription_takes_from_a_matched_publisher_of_another_process(hub, bus_peers,
                                                                               stranger):
    """No wait has seen it, yet a take finds the stranger's message: a subscription with a
    publisher of another participant matched takes from DDS first, as a node process would
    (the plant's passive ``nn_state`` from an NN process is taken that way)."""
    pairs, _ = bus_peers
    (_, wait_a) = pairs[0]
    evil = create_publisher(stranger, PONG)
    _wait_matched(evil)
    evil.publish(_control(3, 7.0))
    assert wait_a.wait(30.0) == [0]  # in a's DDS history (a wait outside the hub takes nothing)
    got = []
    hub.spawn(lambda: got.append(wait_a.take(0)))
    _run(hub)
    frame, gid = got[0]
    assert (frame.u_v, gid) == (7.0, publisher_gid(evil)) and hub.waits == 0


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
    would."""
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
