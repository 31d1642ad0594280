"""rclpy glue shared by the plant, controller, NN and recorder nodes and replay.

What lives here, and why (the protocol itself: ``docs/topics.md``):

* QoS profiles built from :mod:`hdd_common.topics` (reliable keep-last for everything the loop
  depends on, transient local for the run end and the descriptions).
* :class:`RawTaker`: takes serialized messages together with the publisher's GID (rcl's take;
  rclpy 7.1 does not report the GID), so that every input is pinned to the peer that joined
  the run. The messages are encoded by :mod:`hdd_common.wire`, not by rclpy (faster).
* :class:`InputWaiter`: a hand-driven rcl wait set over raw subscriptions with a wall-clock
  timeout, and :meth:`InputWaiter.wait_stamped`, the lockstep primitive "wait for the message
  stamped k on these subscriptions from their pinned publishers; ignore and count everything
  else". The executor rebuilds its wait set on every spin and costs about twice as much.
* :class:`LockstepMaster` (plant, replay) and :class:`ReactiveNode` (controller, NN): the two
  sides of the start handshake, run identity and run end.
* Parameter declaration with descriptions and validation, and :func:`run_node`, the standard
  ``main()`` wrapper with its exit codes.
"""

from __future__ import annotations

import ctypes
import faulthandler
import importlib
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerGuardCondition

from hdd_common import registry, topics, wire
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from hdd_common.params import (  # noqa: F401 - re-exported: the nodes' parameter API
    ParameterError,
    ParamSpec,
    core_error,
    require,
    require_positive_finite,
)
from hdd_common.stamps import sec_nanosec_to_step, step_to_sec_nanosec

# --------------------------------------------------------------------------------------------
# Exit codes
# --------------------------------------------------------------------------------------------


ROS_STANDARD_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
"""Parameters rclpy itself declares; a parameter file may set them without an error."""


# --------------------------------------------------------------------------------------------
# QoS and message types
# --------------------------------------------------------------------------------------------

def lockstep_qos(reader: bool = False) -> QoSProfile:
    """Reliable, keep-last :data:`~hdd_common.topics.LOCKSTEP_QOS_DEPTH`, volatile.

    Used for every per-sample topic (and ``/clock``): reliable so no sample is lost, keep-last
    so a slow reader never blocks the publisher. A reader (``reader=True``) keeps
    :data:`~hdd_common.topics.LOCKSTEP_READER_DEPTH`: its history is shared by every writer of
    the topic, pinned or not.
    """
    depth = topics.LOCKSTEP_READER_DEPTH if reader else topics.LOCKSTEP_QOS_DEPTH
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=depth, durability=DurabilityPolicy.VOLATILE)


def latched_qos(reader: bool = False) -> QoSProfile:
    """Reliable, keep-last 1, transient local: a node that subscribes late still gets it.

    A reader keeps 10: several graphs' announcements may share the topic.
    """
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=10 if reader else 1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def qos_for(topic: topics.Topic, reader: bool = False) -> QoSProfile:
    """The QoS profile of one topic of the graph (of its subscriptions with ``reader``)."""
    return latched_qos(reader) if topic in topics.LATCHED_TOPICS else lockstep_qos(reader)


def message_type(topic: topics.Topic) -> type:
    """Import the message class of ``topic`` (e.g. ``sensor_msgs/msg/JointState``)."""
    pkg, sub, name = topic.type.split('/')
    return getattr(importlib.import_module(f'{pkg}.{sub}'), name)


# --------------------------------------------------------------------------------------------
# Stamps
# --------------------------------------------------------------------------------------------

def stamp_of(k: int, ts_s: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of sample ``k``: t_k from the integer k, never accumulated."""
    return step_to_sec_nanosec(k, ts_s)


def step_of(sec: int, nanosec: int, ts_s: float) -> int:
    """Sample index of a stamp (inverse of :func:`stamp_of`)."""
    return sec_nanosec_to_step(sec, nanosec, ts_s)


def set_header_stamp(header: Any, k: int, ts_s: float) -> None:
    """Set ``header.stamp`` of a message object to t_k."""
    header.stamp.sec, header.stamp.nanosec = stamp_of(k, ts_s)


def header_step(header: Any, ts_s: float) -> int:
    """Sample index of a message object's ``header.stamp``."""
    return step_of(header.stamp.sec, header.stamp.nanosec, ts_s)


# --------------------------------------------------------------------------------------------
# Taking serialized messages with the publisher's GID
# --------------------------------------------------------------------------------------------

class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcl_serialized_message_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


GID_SIZE = 16
"""``RMW_GID_STORAGE_SIZE`` of Jazzy; the first 12 bytes name the DDS participant."""


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


def _cdll(name: str) -> ctypes.CDLL:
    # rclpy has loaded the library already; dlopen by soname returns that very instance.
    try:
        return ctypes.CDLL(name)
    except OSError:
        return ctypes.CDLL(os.path.join(sys.prefix, 'lib', name))


_RCL = None


def _rcl():
    global _RCL
    if _RCL is None:
        rcl, rcutils = _cdll('librcl.so'), _cdll('librcutils.so')
        take = rcl.rcl_take_serialized_message
        take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                         ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        take.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array),
                                                     ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        _RCL = (take, rcutils)
    return _RCL


class RawTaker:
    """Takes one serialized message and the GID of the publisher that sent it.

    rclpy 7.1's ``take_message`` reports timestamps and sequence numbers but not the
    publisher's GID, which pinning an input to the peer that joined the run needs; rcl's own
    ``rcl_take_serialized_message`` fills the whole ``rmw_message_info_t``. One reusable buffer
    per taker; the call costs a few microseconds, like rclpy's own take.
    """

    def __init__(self) -> None:
        self._take, self._rcutils = _rcl()
        self._buf = _Uint8Array()
        alloc = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 512,
                                                  ctypes.byref(alloc)) != 0:
            raise MemoryError('rcutils_uint8_array_init failed')
        self._info = _MessageInfo()
        self._buf_ref = ctypes.byref(self._buf)
        self._info_ref = ctypes.byref(self._info)
        self._gid_at = ctypes.addressof(self._info.publisher_gid.data)

    def take(self, subscription_pointer: int) -> tuple[bytes, bytes] | None:
        """``(serialized message, publisher GID)`` or None if there is no message.

        Parameters
        ----------
        subscription_pointer : int
            ``Subscription.handle.pointer`` (the ``rcl_subscription_t`` address).
        """
        rc = self._take(subscription_pointer, self._buf_ref, self._info_ref, None)
        if rc == _RCL_RET_OK:
            return (ctypes.string_at(self._buf.buffer, self._buf.buffer_length),
                    ctypes.string_at(self._gid_at, GID_SIZE))
        if rc == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        raise RuntimeError(f'rcl_take_serialized_message failed with code {rc}')

    def __del__(self) -> None:
        try:
            self._rcutils.rcutils_uint8_array_fini(self._buf_ref)
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def participant(gid: bytes) -> bytes:
    """The DDS participant (GUID prefix) of an endpoint GID: every topic of one node shares it."""
    return gid[:12]


# --------------------------------------------------------------------------------------------
# Waiting on subscriptions
# --------------------------------------------------------------------------------------------

class LockstepTimeoutError(RuntimeError):
    """A required input did not arrive within the wall-clock timeout.

    Attributes
    ----------
    topics : tuple of str
        The topics still missing.
    step : int or None
        The awaited sample index (None during the start handshake).
    """

    def __init__(self, missing: Sequence[str], step: int | None, timeout_s: float,
                 what: str = '', hint: str = '') -> None:
        self.topics = tuple(missing)
        self.step = step
        self.timeout_s = timeout_s
        where = f'for step {step}' if step is not None else (what or 'before the run')
        super().__init__(f'timeout: no message on {", ".join(self.topics)} {where} within '
                         f'{timeout_s:g} s (wall)' + (f'; {hint}' if hint else ''))


class InputWaiter:
    """A hand-driven rcl wait set over raw subscriptions plus the SIGINT/SIGTERM guard.

    Every message is taken with its publisher's GID (:class:`RawTaker`) and decoded by the
    topic's codec (:mod:`hdd_common.wire`). A subscription can be *pinned* to the publisher
    that joined the run (:attr:`pins`): a message from any other publisher is never decoded,
    only counted in :attr:`foreign`.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscriptions.
    subscriptions : sequence of (Topic, Subscription)
        The topic and a subscription of it created with ``raw=True``.
    passive : iterable of str
        Topics that never wake the waiting thread: they are only drained (taken without
        blocking) at the end of every :meth:`wait_stamped`, unless awaited. The plant collects
        ``nn_state`` this way: it is published right after ``u_nn``, and a wake-up of its own
        would cost the loop a context switch per sample.

    Attributes
    ----------
    pins : dict of int to bytes
        Subscription index -> GID of the only publisher whose messages count.
    ignored : dict of str to int
        Per topic, well-formed messages of the pinned publisher that :meth:`wait_stamped`
        discarded: stale, future or duplicated stamps (never applied).
    foreign : dict of str to int
        Per topic, messages from a publisher other than the pinned one (never decoded).
    malformed : dict of str to int
        Per topic, messages that do not decode, or carry non-finite numbers or an unknown
        ``frame_id`` (never applied).
    late_hellos : int
        Handshake messages that arrived after the handshake (harmless, not counted as faults).
    """

    def __init__(self, node: Node, subscriptions: Sequence[tuple[topics.Topic, Any]],
                 passive: Iterable[str] = ()) -> None:
        self._context = node.context
        self.topics = [t for t, _ in subscriptions]
        self.names = [t.name for t in self.topics]
        self._subs = [sub for _, sub in subscriptions]
        self._handles = [sub.handle for sub in self._subs]
        self._pointers = [h.pointer for h in self._handles]
        self._codecs = [wire.codec(t.type) for t in self.topics]
        passive = set(passive)
        self._passive = [i for i, n in enumerate(self.names) if n in passive]
        self._active = [i for i, n in enumerate(self.names) if n not in passive]
        self._guard = SignalHandlerGuardCondition(node.context)
        self._ws = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, node.context.handle)
        self._taker = RawTaker()
        self._last = -1
        self.pins: dict[int, bytes] = {}
        self.ignored = dict.fromkeys(self.names, 0)
        self.foreign = dict.fromkeys(self.names, 0)
        self.malformed = dict.fromkeys(self.names, 0)
        self.late_hellos = 0

    def destroy(self) -> None:
        """Release the guard condition (the wait set goes with the object)."""
        self._guard.destroy()

    def index(self, name: str) -> int:
        """Position of topic ``name`` in the wait set."""
        return self.names.index(name)

    def counts(self) -> dict[str, dict[str, int]]:
        """``{'ignored': ..., 'foreign': ..., 'malformed': ...}``, each per topic."""
        return {'ignored': dict(self.ignored), 'foreign': dict(self.foreign),
                'malformed': dict(self.malformed)}

    def take_raw(self, i: int) -> tuple[bytes, bytes] | None:
        """``(serialized message, publisher GID)`` from subscription ``i``, or None."""
        return self._taker.take(self._pointers[i])

    def take(self, i: int) -> tuple[Any, bytes] | None:
        """``(frame, publisher GID)`` of the next message of subscription ``i`` that is from
        its pinned publisher (if any) and decodes; None when there is none left. Everything
        else taken on the way is counted."""
        name = self.names[i]
        pin = self.pins.get(i)
        while (r := self._taker.take(self._pointers[i])) is not None:
            buf, gid = r
            if pin is not None and gid != pin:
                self.foreign[name] += 1
                continue
            try:
                return self._codecs[i].decode(buf), gid
            except wire.WireError:
                self.malformed[name] += 1
        return None

    def wait(self, timeout_s: float, include: Iterable[int] = (),
             only: Sequence[int] | None = None) -> list[int]:
        """Block until an active subscription has data or ``timeout_s`` passed.

        Parameters
        ----------
        timeout_s : float
            Wall-clock limit (s).
        include : iterable of int
            Passive subscriptions to wait on this time as well.
        only : sequence of int, optional
            Wait on these subscriptions only (and the signal guard).

        Returns
        -------
        list of int
            Indices of the subscriptions with data.

        Raises
        ------
        ExternalShutdownException
            On SIGINT/SIGTERM (rclpy's handler triggers the guard and shuts the context down).
        """
        ws = self._ws
        ws.clear_entities()
        idx = (list(only) if only is not None
               else [*self._active, *(i for i in include if i in self._passive)])
        for i in idx:
            ws.add_subscription(self._handles[i])
        ws.add_guard_condition(self._guard.handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
        if ws.get_ready_entities('guard_condition') or not self._context.ok():
            raise ExternalShutdownException()
        ready = ws.get_ready_entities('subscription')
        return [i for i in idx if self._pointers[i] in ready]

    def wait_stamped(self, expected: Mapping[int, tuple[int, int]], timeout_s: float,
                     step: int | None = None,
                     on_message: Callable[[int, Any], None] | None = None,
                     ) -> dict[int, Any]:
        """Wait for one message with a given stamp on each of several subscriptions.

        Every message taken on the way that is not an awaited one (another stamp, or a second
        copy of an awaited stamp) is discarded and counted in :attr:`ignored`; messages of
        other publishers in :attr:`foreign`, undecodable or non-finite ones in
        :attr:`malformed`. Messages on subscriptions not in ``expected`` are handed to
        ``on_message`` (the plant collects ``nn_state`` that way) or discarded.

        Parameters
        ----------
        expected : mapping of int to (int, int)
            Subscription index -> awaited stamp ``(sec, nanosec)``.
        timeout_s : float
            Wall-clock limit for the whole wait.
        step : int, optional
            Sample index, for the timeout message.
        on_message : callable, optional
            ``on_message(index, frame)`` for messages on subscriptions not in ``expected``.

        Returns
        -------
        dict of int to frame
            The awaited message of every subscription in ``expected``.

        Raises
        ------
        LockstepTimeoutError
            Naming the topics still missing and the step.
        ExternalShutdownException
            On SIGINT/SIGTERM.
        """
        got: dict[int, Any] = {}
        deadline = time.monotonic() + timeout_s
        while len(got) < len(expected):
            pending = [i for i in expected if i not in got]
            # Sleep on the input that completed the previous sample only: the others have
            # usually arrived by then and are taken without a second wake-up (a context switch
            # and an rmw wait cost tens of us here).
            last = self._last
            only = [last] if last in pending and len(pending) > 1 else pending
            ready = self.wait(deadline - time.monotonic(), only=only)
            for i in pending:  # non-blocking for the ones not waited on
                if i in ready or i not in only:
                    self._drain(i, expected[i], got, on_message)
            if len(got) == len(expected):
                if len(pending) == 1:
                    self._last = pending[0]
                break
            if time.monotonic() >= deadline:
                missing = [self.names[i] for i in expected if i not in got]
                raise LockstepTimeoutError(missing, step, timeout_s)
        for i in range(len(self._subs)):
            if i not in expected:
                self._drain(i, None, got, on_message)
        return got

    def _drain(self, i: int, stamp: tuple[int, int] | None, got: dict,
               on_message: Callable[[int, Any], None] | None) -> None:
        """Take every message of subscription ``i``; keep the one stamped ``stamp``."""
        name = self.names[i]
        while (r := self.take(i)) is not None:
            f = r[0]
            if f.frame_id:
                if wire.hello_run_id(f.frame_id) is not None:
                    self.late_hellos += 1
                else:
                    self.malformed[name] += 1
            elif not wire.finite_frame(f):
                self.malformed[name] += 1
            elif stamp is None:
                if on_message is not None:
                    on_message(i, f)
            elif f.sec == stamp[0] and f.nanosec == stamp[1] and i not in got:
                got[i] = f
            else:
                self.ignored[name] += 1


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------

def declare_parameters(node: Node, specs: Iterable[ParamSpec],
                       check_unknown: bool = True) -> dict[str, Any]:
    """Declare every parameter (read-only, with its description) and return checked values.

    Parameters are dynamically typed at the ROS level so that ``timeout_s: 5`` in a YAML file
    is accepted for a double; the kind is then checked here. A parameter already declared (by
    an earlier call) is only read.

    Parameters
    ----------
    node : rclpy.node.Node
        The node.
    specs : iterable of ParamSpec
        The parameters.
    check_unknown : bool
        Also refuse overrides that name no parameter in ``specs`` (give the complete list).

    Raises
    ------
    ParameterError
        A value of the wrong kind, or a parameter in the overrides (parameter file or ``-p``)
        that the node does not declare (a typo would otherwise be ignored silently).
    """
    specs = list(specs)
    values: dict[str, Any] = {}
    for spec in specs:
        kind = spec.resolved_kind()
        default = list(spec.default) if kind.endswith('_array') else spec.default
        descriptor = ParameterDescriptor(description=spec.description, read_only=True,
                                         dynamic_typing=True)
        try:
            if node.has_parameter(spec.name):
                param = node.get_parameter(spec.name)
            else:
                param = node.declare_parameter(spec.name, default, descriptor)
        except Exception as exc:  # rclpy raises several types for bad overrides
            raise ParameterError(f'parameter {spec.name}: {exc}') from None
        values[spec.name] = spec.validate(param.value)
    if not check_unknown:
        return values
    # rclpy keeps the parsed overrides here; there is no public accessor.
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    declared = {s.name for s in specs} | ROS_STANDARD_PARAMETERS
    unknown = sorted(n for n in overrides if n not in declared and not n.startswith('qos_'))
    if unknown:
        value = overrides[unknown[0]].value
        raise ParameterError(f'parameter {unknown[0]}={value!r}: not a parameter of '
                             f'{node.get_name()} (known: {", ".join(s.name for s in specs)})')
    return values


def declare_part(node: Node, spec: ParamSpec, kind: str) -> Any:
    """Declare the parameter ``spec`` that picks a registered part of ``kind`` (a node's
    ``kind``, the plant's ``plant_model``) and return that part, before the part's own
    parameters are declared.

    Raises
    ------
    ParameterError
        ``parameter NAME=VALUE: must be one of ...`` (or the broken part's problem line).
    """
    name = declare_parameters(node, (spec,), check_unknown=False)[spec.name]
    try:
        return registry.parts(kind)[name]
    except KeyError:
        raise ParameterError(f'parameter {spec.name}={name!r}: '
                             f'{registry.refusal(kind, name)}') from None


def params_files(args: Sequence[str]) -> list[str]:
    """The ``--params-file`` paths among the ``--ros-args`` of ``args``."""
    out, in_ros = [], False
    it = iter(args)
    for a in it:
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file':
            out.append(next(it, ''))
    return out


def check_params_files(node_name: str, args: Sequence[str]) -> None:
    """Refuse parameter files whose sections reach no node, or none of which reaches this one.

    rclpy silently ignores a section named after no node (``plnt:``), and the node would run
    on its defaults.

    Raises
    ------
    ParameterError
        ``parameter file 'F': ...`` naming the file and the section.
    """
    import yaml
    files = params_files(args)
    if not files:
        return
    mine = False
    for path in files:
        try:
            with open(path) as fh:
                data = yaml.safe_load(fh)
        except (OSError, yaml.YAMLError) as exc:
            raise ParameterError(f'parameter file {path!r}: '
                                 f'{getattr(exc, "strerror", None) or "not valid YAML"}') from None
        if not isinstance(data, dict) or not data:
            raise ParameterError(f'parameter file {path!r}: must map node names to '
                                 '{ros__parameters: ...}')
        for key, body in data.items():
            name = str(key).rstrip('/').rsplit('/', 1)[-1]
            if str(key).strip('/') not in ('**', '*') and name not in topics.NODE_NAMES:
                raise ParameterError(f'parameter file {path!r}: section {key!r} reaches no '
                                     f"node (nodes: {', '.join(topics.NODE_NAMES)}, /**)")
            if not isinstance(body, dict) or 'ros__parameters' not in body:
                raise ParameterError(f'parameter file {path!r}: section {key!r} has no '
                                     'ros__parameters')
            mine = mine or name in (node_name, '**', '*')
    if not mine:
        raise ParameterError(f"parameter file {files[-1]!r}: no section for node "
                             f'{node_name!r}')


# --------------------------------------------------------------------------------------------
# main() wrapper
# --------------------------------------------------------------------------------------------

class NodeError(RuntimeError):
    """A run-time failure that ends a node with :data:`EXIT_FAILURE` and one line on stderr."""


class LockstepNode(Node):
    """Base of the three nodes: a Node whose work is :meth:`configure` then :meth:`run`.

    ``configure`` declares and validates the parameters and only then creates publishers and
    subscriptions; ``run`` is the blocking loop and returns the exit code.
    """

    def __init__(self, node_name: str) -> None:
        # No executor ever spins these nodes (the loop drives its own wait set), so parameter
        # services would leave clients hanging: they are not started.
        super().__init__(node_name, start_parameter_services=False)

    def configure(self) -> None:  # pragma: no cover - abstract
        """Declare parameters, validate them, create the topics."""
        raise NotImplementedError

    def run(self) -> int:  # pragma: no cover - abstract
        """The node's loop; returns the process exit code."""
        raise NotImplementedError

    def progress(self) -> str:
        """Where the run stands, for the line of an interrupted node (``' at step k'``)."""
        return ''


def _say(node_name: str, text: str) -> None:
    sys.stderr.write(f'{node_name}: {text}\n')
    sys.stderr.flush()


def run_node(node_class: Callable[[], LockstepNode], node_name: str,
             args: list[str] | None = None) -> int:
    """Standard ``main()`` body: init, configure, run, always destroy and shut down.

    Exit codes: 0 when the run ended normally, 1 on a run-time failure (:class:`NodeError`,
    :class:`LockstepTimeoutError`), 2 on an invalid parameter (one line ``<node>: invalid
    parameter ...`` before any topic is created) or a broken registry part (one line
    ``<node>: error: ...``), 130 on SIGINT/SIGTERM.
    """
    try:  # before rcl parses them (its own error is a log line plus a traceback)
        check_params_files(node_name, sys.argv if args is None else args)
    except ParameterError as exc:
        _say(node_name, f'invalid {exc}')
        return EXIT_USAGE
    try:
        rclpy.init(args=args)
    except Exception as exc:  # an unreadable parameter file or malformed --ros-args
        _say(node_name, f'invalid arguments: {" ".join(str(exc).split())}')
        return EXIT_USAGE
    node = None
    code = EXIT_FAILURE  # for an unexpected exception, which propagates with its traceback
    try:
        node = node_class()
        node.configure()
        code = node.run()
    except ParameterError as exc:
        _say(node_name, f'invalid {exc}')
        code = EXIT_USAGE
    except registry.RegistryError as exc:  # a broken plug-in part: one line, like a bad parameter
        _say(node_name, f'error: {exc}')
        code = EXIT_USAGE
    except (LockstepTimeoutError, NodeError) as exc:
        _say(node_name, f'error: {exc}')
        code = EXIT_FAILURE
    except (KeyboardInterrupt, ExternalShutdownException):
        _say(node_name, 'interrupted' + (node.progress() if node is not None else ''))
        code = EXIT_INTERRUPTED
    except Exception:
        # rclpy's SIGINT/SIGTERM handler shuts the context down at once: a publish or take
        # in progress then fails with an RCLError instead of reaching the wait set's guard.
        if node is None or node.context.ok():
            raise
        _say(node_name, 'interrupted' + node.progress())
        code = EXIT_INTERRUPTED
    finally:
        shutdown(node, node_name, code)
    return code


SHUTDOWN_GRACE_S = 10.0


GIL_HELD_GRACE_S = 5.0
"""Extra seconds before the C-level watchdog ends a teardown that holds the GIL."""


def shutdown(node: Node | None, node_name: str, code: int,
             grace_s: float = SHUTDOWN_GRACE_S) -> None:
    """Tear down the node, ``rclpy.try_shutdown()`` and the rcl context, guarded.

    The run's outcome is settled before this is called. A rare busy loop inside the DDS
    participant teardown (seen twice in about 70 graph runs here; cf. rmw_fastrtps issue 666)
    must not turn a finished node into a hung process that its orchestrator has to kill. Two
    watchdogs cover the whole teardown, the context's finalisation (``rmw_context_fini``)
    included, which is done here explicitly rather than at interpreter exit:

    * after ``grace_s`` a Python timer says so on stderr and ends the process with ``code``;
      it needs the GIL, which a hang in C code usually releases;
    * after ``grace_s + GIL_HELD_GRACE_S`` faulthandler's C thread, which needs no GIL, dumps
      every thread's stack to stderr and ends the process with exit code 1: the case of C code
      spinning with the GIL held, where no Python code can run any more.
    """
    def expire() -> None:
        _say(node_name, f'shutdown hung for {grace_s:g} s; exiting with code {code}')
        sys.stdout.flush()
        os._exit(code)

    guard = threading.Timer(grace_s, expire)
    guard.daemon = True
    guard.start()
    for stream in (sys.stderr, sys.__stderr__):  # the first with a file descriptor
        try:
            faulthandler.dump_traceback_later(grace_s + GIL_HELD_GRACE_S, exit=True,
                                              file=stream)
            break
        except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation included
            continue
    try:
        default = rclpy.get_default_context()
        context = getattr(node, 'context', None) or default
        if node is not None:
            node.destroy_node()
        # Without an argument rclpy also replaces its default context by a fresh one.
        rclpy.try_shutdown(context=None if context is default else context)
        context.destroy()
    finally:
        faulthandler.cancel_dump_traceback_later()
        guard.cancel()


def wall_deadline(timeout_s: float) -> float:
    """``time.monotonic()`` deadline ``timeout_s`` from now (inf for a non-positive timeout)."""
    return time.monotonic() + timeout_s if timeout_s > 0.0 else math.inf


def domain_id() -> str:
    """This process's ``ROS_DOMAIN_ID`` (for messages naming a collision)."""
    return os.environ.get('ROS_DOMAIN_ID', '0') or '0'


# --------------------------------------------------------------------------------------------
# The master side of the lockstep (plant, replay's open-loop driver)
# --------------------------------------------------------------------------------------------

class LockstepMaster:
    """The master's side of the protocol: run id, description, start handshake, run end.

    Creates the measurement, plant-description and run-end publishers, a subscription of
    every required input (pinned, during the handshake, to the publisher whose hello answer
    for this run arrived first) and one of the plant descriptions on the domain (another
    master on the domain is a collision). ``docs/topics.md`` has the protocol.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the endpoints.
    inputs : sequence of Topic
        Inputs the loop waits for; each is a required peer of the handshake.
    run_id : str
        The run's id.
    description : sequence
        The :data:`~hdd_common.wire.PLANT_DESCRIPTION` fields after ``run_id``.
    passive : iterable of str
        Inputs that do not wake the loop (see :class:`InputWaiter`).
    pinned : mapping of int to bytes
        Inputs pinned in advance (index -> GID of a peer the caller started itself, from the
        ROS graph): another publisher answering the run there is foreign, not a collision.
    """

    HELLO_PERIOD_S = 0.05
    COLLISION_CHECK_EVERY = 1000  # samples between checks for another master mid-run

    def __init__(self, node: Node, inputs: Sequence[topics.Topic], *, run_id: str,
                 description: Sequence[Any], passive: Iterable[str] = (),
                 pinned: Mapping[int, bytes] | None = None) -> None:
        self.node = node
        self.run_id = run_id
        self.pub_meas = create_publisher(node, topics.MEASUREMENT)
        self.pub_desc = create_publisher(node, topics.PLANT_DESCRIPTION)
        self.pub_end = create_publisher(node, topics.RUN_END)
        self._desc = wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *description)
        subs = [(t, create_subscription(node, t)) for t in inputs]
        self.waiter = InputWaiter(node, subs, passive=passive)
        self._prepinned = dict(pinned or {})
        self.waiter.pins.update(self._prepinned)
        desc_sub = create_subscription(node, topics.PLANT_DESCRIPTION)
        self._others = InputWaiter(node, [(topics.PLANT_DESCRIPTION, desc_sub)])
        self.other_runs: dict[str, str] = {}  # run id -> participant, other masters seen
        self.handshake_s = math.nan
        self.hellos = 0

    def other_masters(self) -> list[tuple[str, str]]:
        """Drain the plant descriptions: ``(run id, participant hex)`` of masters first seen
        now on this domain (this master's own description excluded)."""
        new = []
        while (r := self._others.take(0)) is not None:
            f, gid = r
            if f.run_id != self.run_id and f.run_id not in self.other_runs:
                self.other_runs[f.run_id] = participant(gid).hex()
                new.append((f.run_id, self.other_runs[f.run_id]))
        return new

    def _collision(self, run_id: str, part: str) -> NodeError:
        return NodeError(f'collision: another plant runs {run_id} (participant {part}) on '
                         f'ROS_DOMAIN_ID {domain_id()}; one graph per domain, start this one '
                         'on another ROS_DOMAIN_ID')

    def handshake(self, startup_timeout_s: float,
                  unmatched: Callable[[], list[str]] = list) -> None:
        """Publish the description, then probe with hellos until every input answered once
        for this run (so all matched), and until ``unmatched()`` is empty.

        Raises
        ------
        NodeError
            Another master on the domain, two publishers answering for one input, or
            ``unmatched()`` not empty at the deadline.
        LockstepTimeoutError
            An input that never answered, naming it.
        """
        waiter = self.waiter
        self.pub_desc.publish(self._desc)
        t_start = time.monotonic()
        deadline = t_start + startup_timeout_s
        need = set(range(len(waiter.names)))
        answered: set[int] = set()
        seq = 0
        while True:
            for rid, part in self.other_masters():
                raise self._collision(rid, part)
            now = time.monotonic()
            if answered == need:
                missing = unmatched()
                if not missing:
                    break
                if now >= deadline:
                    raise NodeError(f"timeout: no matched subscription on {', '.join(missing)}"
                                    f' within {startup_timeout_s:g} s (wall) of the start '
                                    'handshake; does the recorder record them?')
                waiter.wait(min(0.005, deadline - now), only=())  # SIGINT-aware poll
                continue
            if now >= deadline:
                missing = [waiter.names[i] for i in sorted(need - answered)]
                raise LockstepTimeoutError(missing, None, startup_timeout_s,
                                           what='answering the start handshake',
                                           hint='is every peer running on this ROS_DOMAIN_ID?')
            self.pub_meas.publish(wire.MEASUREMENT.hello(self.run_id, seq))
            seq += 1
            next_hello = min(now + self.HELLO_PERIOD_S, deadline)
            while time.monotonic() < next_hello and answered != need:
                for i in waiter.wait(next_hello - time.monotonic(), need):
                    self._answers(i, answered)
        self.hellos = seq
        self.handshake_s = time.monotonic() - t_start
        self.node.get_logger().info(
            f'run {self.run_id}: every peer answered after {seq} hello(s), '
            f'{self.handshake_s:.2f} s; step 0')

    def _answers(self, i: int, answered: set[int]) -> None:
        waiter = self.waiter
        name = waiter.names[i]
        while (r := waiter.take_raw(i)) is not None:
            buf, gid = r
            pin = waiter.pins.get(i)
            if pin is not None and gid != pin and i in self._prepinned:
                waiter.foreign[name] += 1
                continue
            if pin is not None and gid != pin:
                # A second publisher answering this run: two graphs (or two peers of one
                # role) on one domain. Never let it in; refuse to start.
                try:
                    f = waiter._codecs[i].decode(buf)
                except wire.WireError:
                    f = None
                if f is not None and wire.hello_run_id(f.frame_id) == self.run_id:
                    raise NodeError(f'collision: two publishers answered run {self.run_id} on '
                                    f'{name} (participants {participant(pin).hex()} and '
                                    f'{participant(gid).hex()}); one graph per ROS_DOMAIN_ID')
                waiter.foreign[name] += 1
                continue
            try:
                f = waiter._codecs[i].decode(buf)
            except wire.WireError:
                waiter.malformed[name] += 1
                continue
            rid = wire.hello_run_id(f.frame_id)
            if rid == self.run_id:
                waiter.pins[i] = gid
                answered.add(i)
            elif rid is not None:
                waiter.foreign[name] += 1  # an answer to another master's probe
            else:
                waiter.ignored[name] += 1

    def check_mid_run(self, k: int) -> None:
        """Every :attr:`COLLISION_CHECK_EVERY` samples: log a master that appeared on the
        domain (its messages never reach the loop: every input is pinned)."""
        if k % self.COLLISION_CHECK_EVERY == 0:
            for rid, part in self.other_masters():
                self.node.get_logger().warning(
                    f'another plant runs {rid} (participant {part}) on ROS_DOMAIN_ID '
                    f'{domain_id()}; its messages are ignored')

    def announce_end(self, n: int, last_stamp: tuple[int, int], timeout_s: float) -> None:
        """Publish the run end (transient local) and wait until every subscriber has it."""
        self.pub_end.publish(wire.RUN_END.encode(*last_stamp, self.run_id, n))
        # Transient local keeps it for late joiners; wait until the current ones have it.
        if not self.pub_end.wait_for_all_acked(Duration(seconds=timeout_s)):
            self.node.get_logger().warning('run end not acknowledged by every subscriber '
                                           f'within {timeout_s:g} s')


# --------------------------------------------------------------------------------------------
# The reactive peers (controller, NN)
# --------------------------------------------------------------------------------------------

class ReactiveNode(LockstepNode):
    """Base of the controller and NN nodes: one output per measurement, nothing else.

    The loop blocks on the measurement, run-end and plant-description subscriptions (no
    timers, no executor). The node joins exactly one run: the first whose hello it sees (or
    the one named by the ``run_id`` parameter), once that plant's description has arrived
    and its ``ts_s`` is the node's. It then pins the measurement and the run end to that
    plant, announces its own description for the run, and answers that run's hellos on every
    output topic without touching the core; hellos of any other run are never answered. A
    measurement of the plant stamped with the next expected t_k goes to :meth:`on_sample`;
    anything else is ignored and counted. The node exits 0 on its run's end, 1 if the plant
    stays silent for longer than ``startup_timeout_s`` before its first message or
    ``timeout_s`` afterwards.

    Subclasses set ``ts_s``, ``timeout_s``, ``startup_timeout_s``, ``join_run_id`` in
    :meth:`configure` and call :meth:`create_peer_topics`.
    """

    PEER_PARAMS = (
        ParamSpec('timeout_s', 10.0,
                  'wall seconds without any message from the plant during the run after which '
                  'the node gives up and exits 1 (the plant is gone)'),
        ParamSpec('startup_timeout_s', 60.0,
                  'wall seconds to wait for the first message of the plant (its start '
                  'handshake) before giving up and exiting 1'),
        ParamSpec('run_id', '',
                  "join only the run with this id (an orchestrator's choice); empty: the "
                  'first run whose start handshake this node sees'),
    )

    ts_s: float
    timeout_s: float
    startup_timeout_s: float
    join_run_id: str = ''

    def create_peer_topics(self, outputs: Sequence[topics.Topic],
                           description: topics.Topic) -> list:
        """Create the subscriptions, the output publishers and the description publisher.

        Parameters
        ----------
        outputs : sequence of Topic
            Output topics (answers to the hello go to each).
        description : Topic
            The topic of this node's description.

        Returns
        -------
        list of Publisher
            The output publishers, in the order of ``outputs``.
        """
        subs = [(t, create_subscription(self, t))
                for t in (topics.MEASUREMENT, topics.RUN_END, topics.PLANT_DESCRIPTION)]
        self._waiter = InputWaiter(self, subs)
        pubs = [create_publisher(self, t) for t in outputs]
        self._outputs = [(p, wire.codec(t.type)) for p, t in zip(pubs, outputs, strict=True)]
        self._pub_desc = create_publisher(self, description)
        self._desc_codec = wire.codec(description.type)
        self.samples = 0
        self.run_id: str | None = None
        self.foreign_hellos = 0
        self._plants: dict[bytes, Any] = {}  # participant -> its latest description
        return pubs

    def description(self) -> tuple:
        """This node's description fields after ``run_id`` (subclass hook)."""
        raise NotImplementedError  # pragma: no cover

    def on_sample(self, sec: int, nanosec: int, y_um: float, d_um: float) -> None:
        """Compute and publish the outputs of one sample (subclass hook)."""
        raise NotImplementedError  # pragma: no cover

    def _on_hello(self, f: Any, gid: bytes) -> None:
        """A probe: join its run if free, answer it if it is this node's run."""
        rid = wire.hello_run_id(f.frame_id)
        waiter = self._waiter
        if self.run_id is None:
            if self.join_run_id and rid != self.join_run_id:
                self.foreign_hellos += 1
                return
            desc = self._plants.get(participant(gid))
            if desc is None or desc.run_id != rid:
                return  # its description is still on the way; the plant probes again
            if desc.ts_s != self.ts_s:
                raise ParameterError(f'parameter ts_s={self.ts_s!r}: the plant of run {rid} '
                                     f'samples at ts_s={desc.ts_s!r}')
            self.run_id = rid
            waiter.pins[0] = gid
            self._plant = participant(gid)
            self._pub_desc.publish(self._desc_codec.encode(0, 0, rid, *self.description()))
            self.get_logger().info(f'joined run {rid}')
        elif rid != self.run_id or gid != waiter.pins[0]:
            self.foreign_hellos += 1  # serving a run already: never answer another plant
            return
        for pub, codec in self._outputs:
            pub.publish(codec.hello(rid, f.nanosec))

    def run(self) -> int:
        """The reactive loop (see the class docstring); returns the exit code."""
        waiter = self._waiter
        log = self.get_logger()
        k = 0
        sec, nanosec = stamp_of(0, self.ts_s)
        heard = False
        deadline = wall_deadline(self.startup_timeout_s)
        while True:
            ready = waiter.wait(min(deadline - time.monotonic(), 3600.0))
            if not ready:
                if time.monotonic() < deadline:
                    continue
                limit = self.timeout_s if heard else self.startup_timeout_s
                state = f'after sample {k - 1}' if k else 'before the run'
                raise NodeError(f'no message on {topics.MEASUREMENT.name} for {limit:g} s '
                                f'(wall) {state}: the plant is gone')
            progressed = False
            for i in ready:
                while (r := waiter.take(i)) is not None:
                    f, gid = r
                    if i == 2:  # a plant description
                        self._plants[participant(gid)] = f
                    elif i == 1:  # a run end
                        if self.run_id is None or f.run_id != self.run_id or (
                                participant(gid) != self._plant):
                            waiter.foreign[topics.RUN_END.name] += 1
                            continue
                        return self._end(f.samples)
                    elif f.frame_id:
                        if wire.hello_run_id(f.frame_id) is None:
                            waiter.malformed[topics.MEASUREMENT.name] += 1
                            continue
                        self._on_hello(f, gid)
                        progressed = progressed or self.run_id is not None
                    elif self.run_id is None:
                        waiter.foreign[topics.MEASUREMENT.name] += 1
                    elif f.sec == sec and f.nanosec == nanosec and wire.finite_frame(f):
                        self.on_sample(sec, nanosec, f.y_um, f.d_um)
                        self.samples += 1
                        k += 1
                        sec, nanosec = stamp_of(k, self.ts_s)
                        progressed = True
                    else:
                        waiter.ignored[topics.MEASUREMENT.name] += 1
                        log.warning(f'ignored a measurement stamped {f.sec}.{f.nanosec:09d} '
                                    f'while awaiting sample {k}')
            if progressed:
                heard = True
                deadline = wall_deadline(self.timeout_s)

    def progress(self) -> str:
        """``' after N samples of run R'`` once joined."""
        if getattr(self, 'run_id', None) is None:
            return ' before joining a run'
        return f' after {self.samples} samples of run {self.run_id}'

    def _end(self, n: int) -> int:
        if n != self.samples:
            raise NodeError(f'run {self.run_id} ended after {n} samples but {self.samples} '
                            'were processed')
        counts = self._waiter.counts()
        odd = {k: sum(v.values()) for k, v in counts.items()}
        self.get_logger().info(
            f'run {self.run_id} ended after {n} samples; ignored {odd["ignored"]}, foreign '
            f'{odd["foreign"]} (hellos of other runs {self.foreign_hellos}), malformed '
            f'{odd["malformed"]}')
        return EXIT_OK


def create_publisher(node: Node, topic: topics.Topic):
    """A publisher of ``topic`` with its message class and QoS."""
    return node.create_publisher(message_type(topic), topic.name, qos_for(topic))


def create_subscription(node: Node, topic: topics.Topic):
    """A raw subscription of ``topic`` (never called back: nothing spins these nodes)."""
    return node.create_subscription(message_type(topic), topic.name, _ignore,
                                    qos_for(topic, reader=True), raw=True)


def _ignore(_msg: Any) -> None:
    """Subscription callback that is never called (no executor spins these nodes)."""

