"""The lifecycle of a node process: configure, run, always destroy and shut down, guarded; the
exit codes of :mod:`hdd_common.exits` and the one line of every failure.
"""

from __future__ import annotations

import faulthandler
import math
import os
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hdd_common import registry
from hdd_common.exit_timer import ExitTimer
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE
from hdd_common.params import ParameterError
from hdd_ros.params import check_params_files
from hdd_ros.waiter import LockstepTimeoutError

__all__ = ['LockstepNode', 'NodeError', 'domain_id', 'run_node', 'shutdown', 'wall_deadline']


class NodeError(RuntimeError):
    """A run-time failure that ends a node with :data:`EXIT_FAILURE` and one line on stderr."""


class LockstepNode(Node):
    """Base of the three nodes: a Node whose work is :meth:`configure` then :meth:`run`.

    ``configure`` declares and validates the parameters and only then creates publishers and
    subscriptions; ``run`` is the blocking loop and returns the exit code.
    """

    def __init__(self, node_name: str, *, context: Context | None = None) -> None:
        # No executor ever spins these nodes (the loop drives its own wait set), so parameter
        # services would leave clients hanging: they are not started.
        super().__init__(node_name, start_parameter_services=False, context=context)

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


def run_node(node_class: Callable[..., LockstepNode], node_name: str,
             args: list[str] | None = None, context: Context | None = None) -> int:
    """Standard ``main()`` body: init, configure, run, always destroy and shut down.

    ``context`` (a fresh, uninitialised :class:`rclpy.context.Context`): the node gets a
    context of its own, initialised from ``args`` (its parameters, remappings and namespace)
    and without signal handlers, so that several nodes can share one process
    (:mod:`hdd_bringup.compose`); default: the process's default context, with rclpy's
    SIGINT/SIGTERM handlers.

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
        rclpy.init(args=args, context=context)
    except Exception as exc:  # an unreadable parameter file or malformed --ros-args
        _say(node_name, f'invalid arguments: {" ".join(str(exc).split())}')
        return EXIT_USAGE
    node = None
    code = EXIT_FAILURE  # for an unexpected exception, which propagates with its traceback
    try:
        node = node_class() if context is None else node_class(context=context)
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
        shutdown(node, node_name, code, context=context)
    return code


SHUTDOWN_GRACE_S = 10.0


GIL_HELD_GRACE_S = 5.0
"""Extra seconds before the C-level watchdog ends a teardown that holds the GIL."""


def shutdown(node: Node | None, node_name: str, code: int,
             grace_s: float = SHUTDOWN_GRACE_S, context: Context | None = None) -> None:
    """Tear down the node, ``rclpy.try_shutdown()`` and the rcl context, guarded.

    The run's outcome is settled before this is called. A rare busy loop inside the DDS
    participant teardown (seen twice in about 70 graph runs here; cf. rmw_fastrtps issue 666)
    must not turn a finished node into a hung process that its orchestrator has to kill. Two
    watchdogs cover the whole teardown, the context's finalisation (``rmw_context_fini``)
    included, which is done here explicitly rather than at interpreter exit:

    * after ``grace_s`` a Python timer says so on stderr and ends the process with ``code``;
      it needs the GIL, which a hang in C code usually releases;
    * after ``grace_s + GIL_HELD_GRACE_S`` faulthandler's C thread, which needs no GIL, dumps
      every thread's stack to stderr, and a POSIX timer (:class:`~hdd_common.exit_timer.ExitTimer`,
      no Python either) ends the process with ``code`` a second later: the case of C code
      spinning with the GIL held, where no Python code can run any more. Without POSIX timers
      faulthandler ends it instead, with exit code 1.

    Everything the run printed is flushed first: an exit from the timers skips Python's own.

    ``context``: the node's own context, in a process it shares with other nodes
    (:mod:`hdd_bringup.compose`). faulthandler's timer is one per process, so the host arms it
    over every node's teardown and this leaves it alone; the POSIX timer is the node's own and
    stays (it ends the shared process with this node's ``code``, as the Python timer does).
    """
    def expire() -> None:
        _say(node_name, f'shutdown hung for {grace_s:g} s; exiting with code {code}')
        sys.stdout.flush()
        os._exit(code)

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said there anyway
            pass
    guard = threading.Timer(grace_s, expire)
    guard.daemon = True
    guard.start()
    hard = ExitTimer(code, grace_s + GIL_HELD_GRACE_S + 1.0)
    hard_armed = hard.arm()
    own_process = context is None
    for stream in (sys.stderr, sys.__stderr__) if own_process else ():  # the first with an fd
        try:
            faulthandler.dump_traceback_later(grace_s + GIL_HELD_GRACE_S,
                                              exit=not hard_armed, file=stream)
            break
        except (AttributeError, ValueError, OSError):  # io.UnsupportedOperation included
            continue
    try:
        default = rclpy.get_default_context()
        context = getattr(node, 'context', None) or context or default
        if node is not None:
            node.destroy_node()
        # Without an argument rclpy also replaces its default context by a fresh one.
        rclpy.try_shutdown(context=None if context is default else context)
        context.destroy()
    finally:
        if own_process:
            faulthandler.cancel_dump_traceback_later()
        hard.cancel()
        guard.cancel()


def wall_deadline(timeout_s: float) -> float:
    """``time.monotonic()`` deadline ``timeout_s`` from now (inf for a non-positive timeout)."""
    return time.monotonic() + timeout_s if timeout_s > 0.0 else math.inf


def domain_id() -> str:
    """This process's ``ROS_DOMAIN_ID`` (for messages naming a collision)."""
    return os.environ.get('ROS_DOMAIN_ID', '0') or '0'


