"""The wire codec (``hdd_common.wire``) against rclpy's own serialization of the messages.

Values are compared, never bytes: Fast-CDR leaves padding bytes uninitialised.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import rclpy.serialization as serialization

import hdd_interfaces.msg as msg
from hdd_common import topics, wire

_STRINGS = 'abc_xyz-é0'


def _value(rng: random.Random, typ: str):
    if typ.endswith('[]'):
        return [_value(rng, typ[:-2]) for _ in range(rng.randint(0, 6))]
    if typ == 'float64':
        return rng.choice([0.0, -0.0, rng.uniform(-1e6, 1e6), 1e-300, math.inf, -2.5])
    if typ == 'uint64':
        return rng.randint(0, 2**64 - 1)
    if typ == 'bool':
        return rng.random() < 0.5
    if typ == 'string':
        return ''.join(rng.choice(_STRINGS) for _ in range(rng.randint(0, 12)))
    raise AssertionError(typ)


def _random(rng: random.Random, codec: wire.Codec):
    """(rclpy message, values in codec order) with random contents."""
    cls = getattr(msg, codec.ros_type.rsplit('/', 1)[-1])
    m = cls()
    values = []
    if codec.has_header:
        m.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
        m.header.stamp.nanosec = rng.randint(0, 999_999_999)
        m.header.frame_id = rng.choice(['', 'hello/' + _value(rng, 'string'),
                                        _value(rng, 'string')])
        values += [m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id]
    for typ, name in codec.fields[1:] if codec.has_header else codec.fields:
        v = _value(rng, typ)
        setattr(m, name, v)
        values.append(tuple(v) if isinstance(v, list) else v)
    return m, values


CODECS = [c for t, c in wire.CODECS.items() if t.startswith('hdd_interfaces/')]


def _equal(a, b) -> bool:
    if isinstance(a, (tuple, list, np.ndarray)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b or (a != a and b != b)


@pytest.mark.parametrize('codec', CODECS, ids=lambda c: c.ros_type.rsplit('/', 1)[-1])
def test_codec_matches_rclpy_serialization(codec):
    cls = getattr(msg, codec.ros_type.rsplit('/', 1)[-1])
    rng = random.Random(codec.ros_type)
    for _ in range(150):
        m, values = _random(rng, codec)
        f = codec.decode(serialization.serialize_message(m))
        assert _equal(tuple(f), tuple(values)), (f, values)
        back = serialization.deserialize_message(codec.encode(*values[:2], *values[3:],
                                                              frame_id=values[2]), cls)
        again = codec.decode(serialization.serialize_message(back))
        assert _equal(tuple(again), tuple(values))


@pytest.mark.parametrize('codec', CODECS, ids=lambda c: c.ros_type.rsplit('/', 1)[-1])
def test_fields_are_those_of_the_generated_class(codec):
    cls = getattr(msg, codec.ros_type.rsplit('/', 1)[-1])
    generated = cls.get_fields_and_field_types()
    assert list(generated) == [n for _, n in codec.fields]


@pytest.mark.parametrize('codec', CODECS, ids=lambda c: c.ros_type.rsplit('/', 1)[-1])
def test_truncated_and_foreign_bytes_raise_wire_error(codec):
    rng = random.Random(1)
    for _ in range(20):
        m, _ = _random(rng, codec)
        buf = serialization.serialize_message(m)
        for cut in range(0, len(buf) - 1):
            try:
                f = codec.decode(buf[:cut])
            except wire.WireError:
                continue
            # A prefix that decodes must be a complete message of its own (trailing fields
            # were empty) -- never garbage.
            assert codec.decode(codec.encode(*f[:2], *f[3:], frame_id=f[2])) == f
    with pytest.raises(wire.WireError):
        codec.decode(b'\x07\x01\x00\x00' + bytes(40))
    with pytest.raises(wire.WireError):
        codec.decode(b'')


def test_hot_path_ignores_uninitialised_padding():
    buf = wire.MEASUREMENT.encode(5, 6, 1.5, -2.0)
    assert len(buf) == 36
    dirty = buf[:17] + b'\x7f\x7f\x7f' + buf[20:]
    assert wire.MEASUREMENT.decode(dirty) == wire.MEASUREMENT.frame(5, 6, '', 1.5, -2.0)


def test_big_endian_is_decoded():
    body = (b'\x00\x00\x00\x05' + b'\x00\x00\x00\x06' + b'\x00\x00\x00\x01\x00' + b'\x00' * 3
            + b'\x40\x04\x00\x00\x00\x00\x00\x00')
    f = wire.CONTROL.decode(b'\x00\x00\x00\x00' + body)
    assert (f.sec, f.nanosec, f.frame_id, f.u_v) == (5, 6, '', 2.5)


def test_sequence_longer_than_the_buffer_is_refused():
    buf = bytearray(wire.NN_STATE.encode(1, 2, 0.5, [1.0, 2.0]))
    buf[28:32] = (10**6).to_bytes(4, 'little')  # the weights' count
    with pytest.raises(wire.WireError, match='exceeds'):
        wire.NN_STATE.decode(bytes(buf))


def test_hello_carries_the_run_id():
    f = wire.CONTROL.decode(wire.CONTROL.hello('run-1', 7))
    assert (f.sec, f.nanosec, wire.hello_run_id(f.frame_id)) == (wire.HELLO_SEC, 7, 'run-1')
    assert wire.hello_run_id('') is None and wire.hello_run_id('other') is None


def test_clock_codec():
    from rosgraph_msgs.msg import Clock
    c = serialization.deserialize_message(wire.CLOCK.encode(12, 345), Clock)
    assert (c.clock.sec, c.clock.nanosec) == (12, 345)


def test_every_topic_has_a_codec_and_finite_check():
    for t in topics.ALL_TOPICS:
        assert wire.codec(t.type).ros_type == t.type
    assert wire.finite_frame(wire.NN_STATE.frame(0, 0, '', 1.0, (2.0, 3.0)))
    assert not wire.finite_frame(wire.NN_STATE.frame(0, 0, '', 1.0, (2.0, math.nan)))
    assert not wire.finite_frame(wire.CONTROL.frame(0, 0, '', math.inf))


def test_parse_fields_refuses_what_the_codec_cannot_encode():
    with pytest.raises(ValueError):
        wire.parse_fields('geometry_msgs/Point p\n')
    with pytest.raises(ValueError):
        wire.parse_fields('float64 a\nstd_msgs/Header header\n')
    assert wire.parse_fields('# c\nstd_msgs/Header header  # x\nfloat64[] w\n') == (
        ('std_msgs/Header', 'header'), ('float64[]', 'w'))
