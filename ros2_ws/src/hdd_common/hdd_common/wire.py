"""The wire format of the servo graph: CDR encoding of the ``hdd_interfaces`` messages.

One codec for the nodes, the recorder, replay and the bag readers (``docs/topics.md``). It
imports no rclpy: the message layouts are parsed from the package's own ``.msg`` files, so a
field added there reaches every user of the codec, and the tests check the result against
``rclpy.serialization`` (values, never bytes: Fast-CDR leaves padding uninitialised).

The nodes publish and take serialized bytes (``raw=True``): rclpy's Python message
conversion costs tens of microseconds per message, a large share of a lockstep step.

A decoded message is a named tuple: ``sec``, ``nanosec`` and ``frame_id`` of its
``std_msgs/Header`` first (messages with a header), then the message's own fields in order.
Everything that arrives over the network is untrusted: :meth:`Codec.decode` raises
:class:`WireError` for any buffer that is not a well-formed message of its type.
"""

from __future__ import annotations

import math
import os
import struct
import sys
from collections import namedtuple
from collections.abc import Sequence
from pathlib import Path
from typing import Any

PACKAGE = 'hdd_interfaces'

ENCAPSULATION_LE = b'\x00\x01\x00\x00'  # CDR little endian, no options

HELLO_PREFIX = 'hello/'
"""``header.frame_id`` of a start-handshake probe or answer: ``'hello/<run id>'``, or
``'hello/<run id>/<run token>'`` for a run paired by a token (:mod:`hdd_lockstep.pairing`)."""

HELLO_SEC = -1
"""``header.stamp.sec`` of a hello: before t_0, never the stamp of a sample."""


class WireError(ValueError):
    """A buffer that is not a well-formed message of the expected type."""


# --------------------------------------------------------------------------------------------
# .msg definitions
# --------------------------------------------------------------------------------------------

_PRIMITIVES = {
    # kind: (struct code, size = alignment)
    'float64': ('d', 8), 'uint64': ('Q', 8), 'int64': ('q', 8),
    'uint32': ('I', 4), 'int32': ('i', 4), 'bool': ('?', 1), 'uint8': ('B', 1),
}
_HEADER = 'std_msgs/Header'


def msg_dir() -> Path:
    """Folder of the ``.msg`` files of ``hdd_interfaces``.

    The installed share folder (an ament prefix on ``AMENT_PREFIX_PATH`` or the interpreter's
    prefix, where ``make venv`` installs the package), else the source tree next to this
    package (an editable checkout without the built interfaces).
    """
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        d = Path(prefix) / 'share' / PACKAGE / 'msg'
        if d.is_dir():
            return d
    d = Path(__file__).resolve().parents[2] / PACKAGE / 'msg'
    if d.is_dir():
        return d
    raise FileNotFoundError(f'no share/{PACKAGE}/msg on AMENT_PREFIX_PATH or in {sys.prefix}; '
                            'build the interfaces (make venv)')


def msg_text(name: str) -> str:
    """The ``.msg`` text of message ``name`` (e.g. ``'Measurement'``)."""
    return (msg_dir() / f'{name}.msg').read_text()


def parse_fields(text: str) -> tuple[tuple[str, str], ...]:
    """``((type, name), ...)`` of a ``.msg`` text (comments and constants dropped).

    Only the types this package uses are accepted: ``std_msgs/Header`` (first), the
    primitives of :data:`_PRIMITIVES`, ``string`` and unbounded arrays of them.
    """
    fields = []
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or '=' in line:
            raise ValueError(f'unsupported .msg line {raw!r}')
        typ, name = parts
        base = typ[:-2] if typ.endswith('[]') else typ
        if base not in (*_PRIMITIVES, 'string', _HEADER):
            raise ValueError(f'unsupported .msg type {typ!r}')
        if base == _HEADER and (typ != base or fields):
            raise ValueError('std_msgs/Header is supported as the first field only')
        fields.append((typ, name))
    return tuple(fields)


# --------------------------------------------------------------------------------------------
# the codec
# --------------------------------------------------------------------------------------------

class _Writer:
    __slots__ = ('parts', 'off')

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.off = 0  # offset after the encapsulation header (CDR alignment origin)

    def align(self, n: int) -> None:
        pad = -self.off % n
        if pad:
            self.parts.append(b'\x00' * pad)
            self.off += pad

    def put(self, code: str, size: int, value: Any) -> None:
        self.align(size)
        self.parts.append(struct.pack('<' + code, value))
        self.off += size

    def string(self, s: str) -> None:
        data = s.encode('utf-8') + b'\x00'
        self.put('I', 4, len(data))
        self.parts.append(data)
        self.off += len(data)


class _Reader:
    __slots__ = ('buf', 'off', 'e', 'end')

    def __init__(self, buf: bytes | memoryview) -> None:
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            raise WireError('not a CDR-encapsulated message')
        self.e = '<' if buf[1] == 1 else '>'
        self.buf = memoryview(buf)[4:]
        self.off = 0
        self.end = len(self.buf)

    def align(self, n: int) -> None:
        self.off += -self.off % n

    def get(self, code: str, size: int) -> Any:
        self.align(size)
        if self.off + size > self.end:
            raise WireError('truncated message')
        (v,) = struct.unpack_from(self.e + code, self.buf, self.off)
        self.off += size
        return v

    def count(self, elem_size: int) -> int:
        n = self.get('I', 4)
        if n * elem_size > self.end - self.off:
            raise WireError(f'sequence length {n} exceeds the message')
        return n

    def string(self) -> str:
        n = self.count(1)
        if n == 0 or self.buf[self.off + n - 1] != 0:
            raise WireError('string without its terminating NUL')
        try:
            s = bytes(self.buf[self.off:self.off + n - 1]).decode('utf-8')
        except UnicodeDecodeError:
            raise WireError('string is not UTF-8') from None
        self.off += n
        return s


def _scalars_format(fields: Sequence[tuple[str, str]]) -> tuple[str, int]:
    """``struct`` format of a header with an empty ``frame_id`` and the scalar ``fields``
    after it, CDR-aligned, and the offset where it ends (from the encapsulation's end)."""
    fmt, off = '<iII1s', 13  # sec, nanosec, len(frame_id) = 1, its NUL
    for t, _ in fields:
        code, size = _PRIMITIVES[t]
        pad = -off % size
        fmt += f'{pad}x{code}' if pad else code
        off += pad + size
    return fmt, off


class Codec:
    """Encoder and decoder of one message type.

    Parameters
    ----------
    ros_type : str
        ``pkg/msg/Name``.
    fields : sequence of (str, str)
        ``(type, name)`` of every field, as :func:`parse_fields` returns them.

    Attributes
    ----------
    frame : type
        The named tuple :meth:`decode` returns (header fields flattened into ``sec``,
        ``nanosec``, ``frame_id``).
    """

    def __init__(self, ros_type: str, fields: Sequence[tuple[str, str]]) -> None:
        self.ros_type = ros_type
        self.fields = tuple(fields)
        self.has_header = bool(fields) and fields[0][0] == _HEADER
        body = self.fields[1:] if self.has_header else self.fields
        names = (('sec', 'nanosec', 'frame_id') if self.has_header else ()) + tuple(
            n for _, n in body)
        self.frame = namedtuple(ros_type.rsplit('/', 1)[-1] + 'Frame', names)
        self._body = body
        self._fixed = self._compile_fixed()
        self._tail = self._compile_tail()

    def _compile_fixed(self) -> struct.Struct | None:
        """One struct for a sample with ``frame_id == ''`` and scalar fields only."""
        if not self.has_header or any(t not in _PRIMITIVES for t, _ in self._body):
            return None
        return struct.Struct(_scalars_format(self._body)[0])

    def _compile_tail(self) -> tuple[struct.Struct, int, str, bytes] | None:
        """For a header, scalar fields and one trailing sequence of a fixed-size primitive
        (``NnState``): the struct of everything up to and including the sequence's length
        (``frame_id == ''``), the number of scalar fields, the element code and the padding
        before the first element."""
        if (not self.has_header or not self._body or not self._body[-1][0].endswith('[]')
                or self._body[-1][0][:-2] not in _PRIMITIVES
                or any(t not in _PRIMITIVES for t, _ in self._body[:-1])):
            return None
        fmt, off = _scalars_format(self._body[:-1])
        pad = -off % 4
        fmt += f'{pad}xI' if pad else 'I'
        off += pad + 4
        code, size = _PRIMITIVES[self._body[-1][0][:-2]]
        return struct.Struct(fmt), len(self._body) - 1, code, b'\x00' * (-off % size)

    # -- encoding -----------------------------------------------------------------------------
    def encode(self, *values: Any, frame_id: str = '') -> bytes:
        """Serialized message: ``sec, nanosec`` (with a header), then every field in order.

        The hot paths (a header with an empty ``frame_id`` and scalar fields, or scalar
        fields and one trailing sequence of numbers) are one or two ``struct.pack`` calls.
        """
        if not frame_id:
            if self._fixed is not None:
                sec, nanosec, *rest = values
                return ENCAPSULATION_LE + self._fixed.pack(sec, nanosec, 1, b'\x00', *rest)
            if self._tail is not None and len(values) == self._tail[1] + 3:
                head, n_scalars, code, pad = self._tail
                seq = values[-1]
                n = len(seq)
                return b''.join((ENCAPSULATION_LE,
                                 head.pack(values[0], values[1], 1, b'\x00',
                                           *values[2:2 + n_scalars], n),
                                 pad if n else b'', struct.pack(f'<{n}{code}', *seq)))
        w = _Writer()
        vals = list(values)
        if self.has_header:
            w.put('i', 4, vals.pop(0))
            w.put('I', 4, vals.pop(0))
            w.string(frame_id)
        if len(vals) != len(self._body):
            raise ValueError(f'{self.ros_type}: {len(self._body)} field values expected, '
                             f'got {len(vals)}')
        for (t, _), v in zip(self._body, vals, strict=True):
            if t.endswith('[]'):
                base = t[:-2]
                seq = list(v)
                w.put('I', 4, len(seq))
                if base == 'string':
                    for s in seq:
                        w.string(s)
                elif seq:
                    code, size = _PRIMITIVES[base]
                    w.align(size)
                    w.parts.append(struct.pack(f'<{len(seq)}{code}', *seq))
                    w.off += size * len(seq)
            elif t == 'string':
                w.string(v)
            else:
                w.put(*_PRIMITIVES[t], v)
        return ENCAPSULATION_LE + b''.join(w.parts)

    def hello(self, run_id: str, seq: int, *values: Any, token: str = '') -> bytes:
        """A start-handshake message (``frame_id = 'hello/<run id>[/<token>]'``, stamp
        ``(-1, seq)``); ``values`` default to zeros for scalar-only types."""
        if not values:
            values = tuple(() if t.endswith('[]') else '' if t == 'string' else
                           False if t == 'bool' else 0 for t, _ in self._body)
        fid = HELLO_PREFIX + run_id + (f'/{token}' if token else '')
        return self.encode(HELLO_SEC, seq, *values, frame_id=fid)

    # -- decoding -----------------------------------------------------------------------------
    def decode(self, buf: bytes | memoryview) -> Any:
        """The message in ``buf`` as a :attr:`frame` tuple.

        Raises
        ------
        WireError
            Not CDR, truncated, a sequence longer than the buffer, a string without its NUL
            or not UTF-8.
        """
        fx = self._fixed
        if (fx is not None and len(buf) >= 4 + fx.size and buf[:2] == b'\x00\x01'
                and buf[12:17] == b'\x01\x00\x00\x00\x00'):
            v = fx.unpack_from(buf, 4)
            return self.frame(v[0], v[1], '', *v[4:])
        try:
            return self._decode_full(buf)
        except struct.error as exc:  # pragma: no cover - the reader checks lengths itself
            raise WireError(f'truncated message: {exc}') from None

    def _decode_full(self, buf: bytes | memoryview) -> Any:
        r = _Reader(buf)
        out: list[Any] = []
        if self.has_header:
            out += [r.get('i', 4), r.get('I', 4), r.string()]
        for t, _ in self._body:
            if t.endswith('[]'):
                base = t[:-2]
                if base == 'string':
                    out.append(tuple(r.string() for _ in range(r.count(4))))
                    continue
                code, size = _PRIMITIVES[base]
                n = r.count(size)
                if n:
                    r.align(size)
                    if r.off + n * size > r.end:
                        raise WireError('truncated message')
                    out.append(struct.unpack_from(f'{r.e}{n}{code}', r.buf, r.off))
                    r.off += n * size
                else:
                    out.append(())
            elif t == 'string':
                out.append(r.string())
            else:
                out.append(r.get(*_PRIMITIVES[t]))
        return self.frame(*out)


def hello_run_id(frame_id: str) -> str | None:
    """The run id of a hello ``frame_id`` (None if ``frame_id`` is not a hello)."""
    if not frame_id.startswith(HELLO_PREFIX):
        return None
    return frame_id[len(HELLO_PREFIX):].split('/', 1)[0]


def hello_token(frame_id: str) -> str:
    """The run token of a hello ``frame_id`` ('' for none, or if it is not a hello)."""
    if not frame_id.startswith(HELLO_PREFIX):
        return ''
    parts = frame_id[len(HELLO_PREFIX):].split('/', 1)
    return parts[1] if len(parts) == 2 else ''


def finite(*values: float) -> bool:
    """Every value is a finite float (a non-finite input is malformed, never applied)."""
    return all(math.isfinite(v) for v in values)


# --------------------------------------------------------------------------------------------
# the message types of the graph
# --------------------------------------------------------------------------------------------

MESSAGE_NAMES = ('Measurement', 'Control', 'NnState', 'PlantTruth', 'RecorderAck', 'RunEnd',
                 'PlantDescription', 'ControllerDescription', 'NnDescription')


def _load() -> dict[str, Codec]:
    return {f'{PACKAGE}/msg/{n}': Codec(f'{PACKAGE}/msg/{n}', parse_fields(msg_text(n)))
            for n in MESSAGE_NAMES}


CODECS: dict[str, Codec] = _load()
CODECS['rosgraph_msgs/msg/Clock'] = Codec('rosgraph_msgs/msg/Clock',
                                          (('int32', 'sec'), ('uint32', 'nanosec')))

MEASUREMENT = CODECS[f'{PACKAGE}/msg/Measurement']
CONTROL = CODECS[f'{PACKAGE}/msg/Control']
NN_STATE = CODECS[f'{PACKAGE}/msg/NnState']
PLANT_TRUTH = CODECS[f'{PACKAGE}/msg/PlantTruth']
RECORDER_ACK = CODECS[f'{PACKAGE}/msg/RecorderAck']
RUN_END = CODECS[f'{PACKAGE}/msg/RunEnd']
PLANT_DESCRIPTION = CODECS[f'{PACKAGE}/msg/PlantDescription']
CONTROLLER_DESCRIPTION = CODECS[f'{PACKAGE}/msg/ControllerDescription']
NN_DESCRIPTION = CODECS[f'{PACKAGE}/msg/NnDescription']
CLOCK = CODECS['rosgraph_msgs/msg/Clock']


def codec(ros_type: str) -> Codec:
    """The codec of a ROS type name (``pkg/msg/Name``)."""
    try:
        return CODECS[ros_type]
    except KeyError:
        raise KeyError(f'no codec for {ros_type!r}') from None


def msg_definitions() -> dict[str, str]:
    """``{ros type: .msg text}`` of the package's messages (to register on a typestore)."""
    return {f'{PACKAGE}/msg/{n}': msg_text(n) for n in MESSAGE_NAMES}


def finite_frame(frame: Any) -> bool:
    """Every float of a decoded frame (arrays included) is finite."""
    for v in frame:
        if type(v) is float:
            if not math.isfinite(v):
                return False
        elif type(v) is tuple and v and type(v[0]) is float:
            if not all(math.isfinite(x) for x in v):
                return False
    return True
