"""Tests of the rclpy glue (hdd_ros) and the stamps: codec, stamps, QoS, parameters, the wait
primitive, main()."""

from __future__ import annotations

import math
import time

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from hdd_common import topics, wire
from hdd_common.params import ParameterError, ParamSpec, core_error, require_positive_finite
from hdd_common.stamps import header_step, set_header_stamp, stamp_of, step_of, step_to_ns
from hdd_interfaces.msg import Control, Measurement, RunEnd
from hdd_ros.node import LockstepNode, NodeError, run_node, shutdown
from hdd_ros.params import declare_parameters
from hdd_ros.qos import create_publisher, create_subscription, lockstep_qos, message_type, qos_for
from hdd_ros.take import participant
from hdd_ros.waiter import InputWaiter, LockstepTimeoutError

# --------------------------------------------------------------------------------------------
# Stamps, QoS, message types
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize('ts_s', [1e-4, 1 / 33000])
def test_stamps_come_from_k(ts_s):
    for k in (0, 1, 9, 10, 599, 123_456, 10**7):
        sec, ns = stamp_of(k, ts_s)
        assert sec * 10**9 + ns == step_to_ns(k, ts_s)
        assert step_of(sec, ns, ts_s) == k
        m = Control()
        set_header_stamp(m.header, k, ts_s)
        assert header_step(m.header, ts_s) == k


def test_qos_profiles():
    q = lockstep_qos()
    assert q.reliability == ReliabilityPolicy.RELIABLE
    assert q.history == HistoryPolicy.KEEP_LAST and q.depth == topics.LOCKSTEP_QOS_DEPTH
    assert q.durability == DurabilityPolicy.VOLATILE
    for t in topics.LATCHED_TOPICS:
        e = qos_for(t)
        assert e.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert e.reliability == ReliabilityPolicy.RELIABLE and e.depth == 1
    for t in topics.PER_SAMPLE_TOPICS:
        assert qos_for(t) == q


def test_message_types_resolve():
    assert message_type(topics.MEASUREMENT) is Measurement
    assert message_type(topics.U_LINEAR) is Control
    assert message_type(topics.CLOCK) is Clock
    assert message_type(topics.RUN_END) is RunEnd


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------

SPECS = (
    ParamSpec('ts_s', 1e-4, 'sample period, s'),
    ParamSpec('substeps', 2, 'sub-steps'),
    ParamSpec('use_nn', False, 'with the NN'),
    ParamSpec('mode', 'full', 'a string'),
    ParamSpec('gains', (1.0, 2.0), 'an array', 'double_array'),
)


def _node(ctx, overrides) -> Node:
    return Node('ptest', context=ctx, start_parameter_services=False,
                parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_parameters_are_declared_with_descriptions(rclpy_context):
    node = _node(rclpy_context, {'ts_s': 2, 'gains': [3, 4], 'mode': 'none'})
    try:
        v = declare_parameters(node, SPECS)
        assert v == {'ts_s': 2.0, 'substeps': 2, 'use_nn': False, 'mode': 'none',
                     'gains': (3.0, 4.0)}
        assert isinstance(v['ts_s'], float)
        for spec in SPECS:
            d = node.describe_parameter(spec.name)
            assert d.description == spec.description and d.read_only
    finally:
        node.destroy_node()


@pytest.mark.parametrize('overrides, needle', [
    ({'ts_s': 'fast'}, "parameter ts_s='fast': expected a number"),
    ({'substeps': 2.5}, 'parameter substeps=2.5: expected an integer'),
    ({'use_nn': 1}, 'parameter use_nn=1: expected true or false'),
    ({'mode': False}, "parameter mode=False: expected a string (quote it: 'off')"),
    ({'gains': ['a']}, "parameter gains=['a']: expected an array of numbers"),
    ({'tss': 1.0}, 'parameter tss=1.0: not a parameter of ptest'),
])
def test_bad_parameters_name_parameter_and_value(rclpy_context, overrides, needle):
    node = _node(rclpy_context, overrides)
    try:
        with pytest.raises(ParameterError) as info:
            declare_parameters(node, SPECS)
        assert needle in str(info.value)
        assert '\n' not in str(info.value)
    finally:
        node.destroy_node()


def test_core_errors_are_mapped_to_their_parameter():
    e = core_error(ValueError('ts_s must be positive, got -0.001'), {'ts_s': -0.001,
                                                                         's': 1.0})
    assert str(e) == 'parameter ts_s=-0.001: ts_s must be positive, got -0.001'
    e = core_error(ValueError('widths_y_um[1] must be positive, got -1.0'),
                       {'widths_y_um': (1.0, -1.0)})
    assert str(e).startswith('parameter widths_y_um=(1.0, -1.0): widths_y_um[1] must')
    assert str(core_error(ValueError('something else'), {'a': 1})) == 'something else'


def test_require_positive_finite():
    require_positive_finite({'a': 1.0}, 'a')
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match=f'parameter a={bad!r}'):
            require_positive_finite({'a': bad}, 'a')


# --------------------------------------------------------------------------------------------
# The wait primitive
# --------------------------------------------------------------------------------------------


A = topics.Topic('/test/a', topics.U_LINEAR.type, True, 'test')
B = topics.Topic('/test/b', topics.U_LINEAR.type, True, 'test')


def _matched(pubs, subs) -> None:
    end = time.monotonic() + 30.0
    while not all(p.get_subscription_count() and s.get_publisher_count()
                  for p in pubs for s in subs):
        assert time.monotonic() < end, 'no match'
        time.sleep(0.01)
    time.sleep(0.3)


@pytest.fixture
def pair(rclpy_context):
    """Two nodes: a sender with publishers on two topics, a receiver with an InputWaiter."""
    tx = Node('tx', context=rclpy_context, start_parameter_services=False)
    rx = Node('rx', context=rclpy_context, start_parameter_services=False)
    pubs = [create_publisher(tx, t) for t in (A, B)]
    subs = [(t, create_subscription(rx, t)) for t in (A, B)]
    waiter = InputWaiter(rx, subs)
    _matched(pubs, [s for _, s in subs])
    try:
        yield pubs, waiter, tx
    finally:
        waiter.destroy()
        tx.destroy_node()
        rx.destroy_node()


def _u(k: int, value: float, frame_id: str = '') -> bytes:
    if frame_id:
        return wire.CONTROL.hello(frame_id, 0, value)
    return wire.CONTROL.encode(*stamp_of(k, 1e-4), value)


def test_wait_stamped_ignores_stale_future_and_duplicate(pair):
    (pa, pb), waiter, _tx = pair
    k = 50
    for buf in (_u(k - 1, -1.0), _u(k + 1, -2.0), _u(0, 0.0, 'run'), _u(k, 7.0), _u(k, -3.0)):
        pa.publish(buf)
    pb.publish(_u(k, 8.0))
    got = waiter.wait_stamped({0: stamp_of(k, 1e-4), 1: stamp_of(k, 1e-4)}, 10.0, k)
    assert got[0].u_v == 7.0 and got[1].u_v == 8.0
    # Whatever else is still queued is taken by the next wait: counted, never applied.
    with pytest.raises(LockstepTimeoutError):
        waiter.wait_stamped({0: stamp_of(k + 5, 1e-4)}, 1.0, k + 5)
    assert waiter.ignored == {'/test/a': 3, '/test/b': 0}
    assert waiter.late_hellos == 1


def test_malformed_messages_of_the_pinned_publisher_are_counted_never_applied(pair):
    (pa, _pb), waiter, _tx = pair
    k = 9
    for buf in (_u(k, math.nan), _u(k, 1.0)[:10], b'', _u(k, math.inf),
                wire.CONTROL.encode(*stamp_of(k, 1e-4), 1.0, frame_id='junk'),
                _u(k, 4.0)):
        pa.publish(buf)
    got = waiter.wait_stamped({0: stamp_of(k, 1e-4)}, 10.0, k)
    assert got[0].u_v == 4.0
    assert waiter.malformed['/test/a'] == 5


def test_a_pinned_input_ignores_every_other_publisher(pair, rclpy_context):
    (pa, _pb), waiter, tx = pair
    rogue = Node('rogue', context=rclpy_context, start_parameter_services=False)
    try:
        pr = create_publisher(rogue, A)
        _matched([pr], [waiter._subs[0]])
        pa.publish(_u(0, 0.0, 'run'))
        end = time.monotonic() + 10
        while (r := waiter.take_raw(0)) is None:
            assert time.monotonic() < end
            time.sleep(0.01)
        waiter.pins[0] = r[1]
        assert participant(r[1]) == participant(r[1][:12] + bytes(4))
        k = 3
        for _ in range(5):
            pr.publish(_u(k, 5.0))
        pr.publish(b'\x00\x01')  # not even decodable: still only "foreign"
        pa.publish(_u(k, 1.0))
        got = waiter.wait_stamped({0: stamp_of(k, 1e-4)}, 10.0, k)
        assert got[0].u_v == 1.0
        with pytest.raises(LockstepTimeoutError):
            waiter.wait_stamped({0: stamp_of(k + 1, 1e-4)}, 0.5, k + 1)
        assert waiter.foreign['/test/a'] == 6 and waiter.malformed['/test/a'] == 0
    finally:
        rogue.destroy_node()


def test_wait_stamped_times_out_naming_topic_and_step(pair):
    (pa, _pb), waiter, _tx = pair
    pa.publish(_u(3, 1.0))
    t0 = time.monotonic()
    with pytest.raises(LockstepTimeoutError) as info:
        waiter.wait_stamped({0: stamp_of(3, 1e-4), 1: stamp_of(3, 1e-4)}, 0.5, 3)
    assert time.monotonic() - t0 >= 0.5
    assert info.value.topics == ('/test/b',) and info.value.step == 3
    assert str(info.value) == ('timeout: no message on /test/b for step 3 within 0.5 s '
                               '(wall)')


def test_wait_stamped_hands_other_topics_to_a_callback(pair):
    (pa, pb), waiter, _tx = pair
    seen = []
    pb.publish(_u(4, 2.0))
    pa.publish(_u(4, 1.0))
    end = time.monotonic() + 10
    while not seen and time.monotonic() < end:
        got = waiter.wait_stamped({0: stamp_of(4, 1e-4)}, 10.0, 4,
                                  on_message=lambda i, f: seen.append((i, f.u_v)))
        assert got[0].u_v == 1.0
        if not seen:
            pa.publish(_u(4, 1.0))
    assert seen == [(1, 2.0)]


# --------------------------------------------------------------------------------------------
# main() wrapper
# --------------------------------------------------------------------------------------------


class _Node(LockstepNode):
    outcome = 'ok'

    def __init__(self) -> None:
        super().__init__('wrapper_test')

    def configure(self) -> None:
        if self.outcome == 'param':
            raise ParameterError('parameter x=-1.0: must be positive and finite')
        self.pub = self.create_publisher(Control, '/test/out', 1)

    def run(self) -> int:
        if self.outcome == 'fail':
            raise NodeError('the plant is gone')
        return 0


@pytest.mark.parametrize('outcome, code, line', [
    ('ok', 0, ''),
    ('param', 2, 'wrapper_test: invalid parameter x=-1.0: must be positive and finite\n'),
    ('fail', 1, 'wrapper_test: error: the plant is gone\n'),
])
def test_run_node_exit_codes(ros_domain, capsys, monkeypatch, outcome, code, line):
    monkeypatch.setattr(_Node, 'outcome', outcome)
    assert run_node(_Node, 'wrapper_test', ['x']) == code
    assert capsys.readouterr().err == line
    assert not rclpy.ok()


_HANGS = {
    # Sleeps in Python's time.sleep release the GIL: the Python timer ends the process with
    # the run's code.
    'gil released, node': ('node', 'time.sleep(3600)'),
    # A PyDLL call keeps the GIL for its whole duration, like C code spinning inside rmw:
    # only the C-level watchdog can end it.
    'gil held, node': ('node', 'ctypes.PyDLL(None).sleep(3600)'),
    'gil held, context fini': ('context', 'ctypes.PyDLL(None).sleep(3600)'),
}


@pytest.mark.graph
@pytest.mark.parametrize('case', list(_HANGS))
def test_shutdown_guard_ends_a_hung_teardown(tmp_path, ros_domain, case):
    import subprocess
    import sys
    import textwrap

    where, hang = _HANGS[case]
    script = tmp_path / 'hang.py'
    script.write_text(textwrap.dedent(f'''
        import ctypes, time
        import rclpy
        from rclpy.node import Node
        from hdd_ros.node import shutdown

        rclpy.init()
        node = Node('stuck', start_parameter_services=False)
        if {where!r} == 'node':
            node.destroy_node = lambda: {hang}
        else:
            ctx = node.context
            ctx.destroy = lambda: {hang}
        shutdown(node, 'stuck', 3, grace_s=0.5)
    '''))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120)
    assert time.monotonic() - t0 < 60  # not the hour of the hang
    if case.startswith('gil released'):
        assert r.returncode == 3
        last = r.stderr.strip().splitlines()[-1]
        assert last == 'stuck: shutdown hung for 0.5 s; exiting with code 3'
    else:  # the stacks dumped for diagnosis, then the C timer keeps the settled code
        assert r.returncode == 3, r.stderr
        assert 'Timeout (0:00:05.500000)!' in r.stderr
        assert 'shutdown' in r.stderr  # the stack of the hung teardown


def test_shutdown_guard_is_silent_on_a_normal_teardown():
    import rclpy


    ctx_node = None
    rclpy.init()
    shutdown(ctx_node, 'quiet', 0, grace_s=30.0)
    assert not rclpy.ok()
