"""Several nodes of the graph in one process: the composed graph.

``python -m hdd_bringup.compose --node plant ARGS --node controller ARGS --node nn ARGS`` runs
each named node (:data:`hdd_bringup.processes.NODES`) in this one process, each with its own
rclpy context initialised from its own ``ARGS`` (``--ros-args`` with its parameter files,
``-p`` overrides and namespace): every node keeps its name, parameters, topics, description,
DDS participant, run token and pairing, and runs exactly the code it runs as a process of its
own (:func:`hdd_ros.node.run_node`, the node's ``main``). Only the transport changes: a sample
crosses no process boundary and wakes no DDS listener thread.

The nodes run as greenlets of the host's main thread (:class:`hdd_ros.cooperative.Hub`): a node
that would block in its wait set parks in the hub, which resumes it when its input is there.
Their per-sample topics go through the hub's intra-process bus
(:class:`hdd_ros.local.LocalBus`, as rclcpp's intra-process communication): a sample of the
loop passes through the three nodes without a DDS publish and take, a thread switch, a futex
wake-up or a GIL hand-over (each of which costs more than a node's Python work), and through
DDS too for readers in other processes (a recorder). Without ``greenlet``, or with
``HDD_COMPOSE_THREADS=1`` in the environment, each node runs in a thread of its own instead,
blocking in its own rcl wait set (which releases the GIL) with Fast DDS between the nodes, and
the host says so in one line. Either way the protocol logic is the nodes' own. The host
behaves like :class:`hdd_bringup.graph.NodeGraph` does for separate processes:

* SIGINT/SIGTERM (rclpy's handler, installed once for the process) triggers every node's wait
  set guard and shuts every context down: each node says ``interrupted ...`` in its one line;
* the first node that ends non-zero stops the others the same way, as the orchestrator's
  SIGINT stops the remaining processes of a graph;
* the process exits with the code of the first node that ended non-zero (0 if none did), after
  every node is torn down (a teardown that hangs longer than the nodes' own watchdogs allow ends
  the process all the same), and prints one JSON line on stdout as its last,
  ``{"compose": {"plant": {"code": 0, "ended_s": ...}, ...}}`` (``ended_s``:
  ``time.monotonic()``), from which :class:`~hdd_bringup.graph.NodeGraph` reports every node
  as if it had been a process.

A bad command line is one line and exit 2 (:data:`hdd_common.exits.EXIT_USAGE`).
"""

from __future__ import annotations

import faulthandler
import importlib
import json
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Mapping, Sequence

from hdd_bringup.processes import NODES, ProcessResult
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE
from hdd_ros import cooperative

__all__ = ['STATUS_KEY', 'ComposeError', 'compose_command', 'main', 'member_results',
           'parse_members', 'run_members']

STATUS_KEY = 'compose'
"""Key of the JSON status line the host prints last on stdout."""

PROG = 'hdd_bringup.compose'
RESEND_S = 0.5
"""While nodes are being stopped: SIGINT again every this many seconds, for a node whose
context was not initialised yet when the first one arrived."""


class ComposeError(ValueError):
    """A bad composition (unknown or repeated node, nothing to run): one line, exit 2."""


def _nodes() -> dict[str, tuple[str, str]]:
    return NODES


def compose_command(members: Mapping[str, Sequence[str]], python: str | None = None
                    ) -> list[str]:
    """argv of one process that runs ``members`` (node name -> its ROS arguments, e.g.
    ``['--ros-args', '--params-file', 'p.yaml']``: the arguments after the executable of
    :func:`hdd_bringup.graph.node_command`)."""
    argv = [python or sys.executable, '-m', PROG]
    for name, args in members.items():
        argv += ['--node', name, *args]
    return argv


def parse_members(argv: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``--node NAME ARGS ...`` sections of ``argv``: [(name, [name, *ARGS]), ...] (each
    node's arguments in ``sys.argv`` form, its name first).

    Raises
    ------
    ComposeError
        No ``--node``, an unknown or repeated name, or anything before the first ``--node``.
    """
    nodes = _nodes()
    out: list[tuple[str, list[str]]] = []
    i = 0
    argv = list(argv)
    if not argv or argv[0] != '--node':
        raise ComposeError('usage: --node NAME [ARGS ...] [--node NAME [ARGS ...] ...], got '
                           + (repr(argv[0]) if argv else 'nothing'))
    while i < len(argv):
        if i + 1 >= len(argv):
            raise ComposeError('--node needs a node name')
        name = argv[i + 1]
        if name not in nodes:
            raise ComposeError(f"--node {name!r}: must be one of {', '.join(nodes)}")
        if any(n == name for n, _ in out):
            raise ComposeError(f'--node {name!r}: given twice (one node of each role)')
        j = i + 2
        while j < len(argv) and argv[j] != '--node':
            j += 1
        out.append((name, [name, *argv[i + 2:j]]))
        i = j
    return out


class _Member(threading.Thread):
    """One node of the process: its module's ``main(args, context)`` in a thread."""

    def __init__(self, name: str, args: list[str], entry) -> None:
        super().__init__(name=name, daemon=True)
        self.args, self.entry = args, entry
        self.code: int | None = None
        self.ended_s = float('inf')
        self.done = False  # polled: Thread.join interrupted by a signal can lose track of a
        # running thread (Python 3.11 marks it stopped), and signals arrive here by design

    def run(self) -> None:
        from rclpy.context import Context

        try:
            self.code = self.entry(self.args, context=Context())
        except BaseException:  # an unexpected error: its traceback (threading's hook) and 1
            self.code = EXIT_FAILURE
            raise
        finally:
            self.ended_s = time.monotonic()
            self.done = True


class _Greenlet:
    """One node of the process: its module's ``main(args, context)`` as a member of ``hub``."""

    def __init__(self, name: str, args: list[str], entry, hub) -> None:
        self.name, self.args, self.entry = name, args, entry
        self.code: int | None = None
        self.ended_s = float('inf')
        self.done = False
        hub.spawn(self._run)

    def _run(self) -> None:
        from rclpy.context import Context

        try:
            self.code = self.entry(self.args, context=Context())
        except KeyboardInterrupt:  # before the node's own handling started
            self.code = EXIT_INTERRUPTED
        except BaseException:  # an unexpected error: its traceback, as threading's hook does
            self.code = EXIT_FAILURE
            sys.stderr.write(f'Exception in node {self.name}:\n')
            traceback.print_exc()
        finally:
            self.ended_s = time.monotonic()
            self.done = True


THREADS_ENV = 'HDD_COMPOSE_THREADS'
"""Set to 1: run the composed nodes in threads even where greenlet is installed."""


def _gil_watchdog(seconds: float) -> None:
    """faulthandler's C-thread timer over the nodes' teardown (one per process, so the host's,
    not each node's: :func:`hdd_ros.node.shutdown`): after ``seconds`` it dumps every thread's
    stack to stderr and ends the process with exit code 1, even while C code holds the GIL."""
    faulthandler.dump_traceback_later(seconds, exit=True)  # the host's stderr is a file


def _ignore_signals() -> None:
    """Once every node has ended: a SIGINT still in flight (sent to stop the others) or a late
    one must not interrupt the host before its status line (a KeyboardInterrupt there would
    end it with a traceback and no status); a signal already pending runs the handler now
    installed, which ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def run_members(members: Sequence[tuple[str, list[str]]]) -> tuple[int, dict[str, dict]]:
    """Run the nodes, each with a context of its own (greenlets of one hub, or threads),
    until all have ended.

    Returns
    -------
    code : int
        The code of the first node that ended non-zero (0 if none did).
    status : dict
        Per node ``{'code': int, 'ended_s': float}``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions, install_signal_handlers

    nodes = _nodes()
    entries = {}
    for name, _ in members:
        package, executable = nodes[name]
        entries[name] = importlib.import_module(f'{package}.{executable}').main
    # rclpy's handlers: a signal triggers every node's guard and shuts every context down
    # (then raises KeyboardInterrupt here, in the main thread, through Python's handler).
    install_signal_handlers(SignalHandlerOptions.ALL)
    hub = None
    if cooperative.AVAILABLE and os.environ.get(THREADS_ENV, '') in ('', '0'):
        hub_context = Context()
        rclpy.init(args=[], context=hub_context)
        hub = cooperative.Hub(hub_context)
        threads = [_Greenlet(name, args, entries[name], hub) for name, args in members]
    else:
        why = cooperative.UNAVAILABLE_REASON or f'{THREADS_ENV} is set'
        sys.stderr.write(f'{PROG}: nodes in threads ({why})\n')
        threads = [_Member(name, args, entries[name]) for name, args in members]
        for t in threads:
            t.start()
    try:
        return _supervise(threads, hub)
    finally:
        if hub is not None:
            hub.close()
            rclpy.try_shutdown(context=hub_context)
            hub_context.destroy()


def _supervise(threads: Sequence, hub) -> tuple[int, dict[str, dict]]:
    """:func:`run_members`' loop over its members (threads, or greenlets of ``hub``)."""
    from hdd_ros.node import GIL_HELD_GRACE_S, SHUTDOWN_GRACE_S

    stopping_since: float | None = None
    last_signal = 0.0
    armed = False
    while True:
        try:
            if all(t.done for t in threads):
                _ignore_signals()
                break
            if hub is not None and hub.alive():
                hub.run_for(0.02)
            else:
                time.sleep(0.02)
            if not armed and any(t.done for t in threads):
                # the run is ending: the others' teardowns follow within the nodes' own grace
                armed = True
                _gil_watchdog(2 * (SHUTDOWN_GRACE_S + GIL_HELD_GRACE_S))
            failed = [t for t in threads if t.done and t.code != EXIT_OK]
            now = time.monotonic()
            if failed and stopping_since is None:
                stopping_since = now  # the first failure stops the rest
            if stopping_since is not None and now - last_signal >= RESEND_S:
                last_signal = now
                if not all(t.done for t in threads):
                    os.kill(os.getpid(), signal.SIGINT)
            if (stopping_since is not None
                    and now - stopping_since > SHUTDOWN_GRACE_S + GIL_HELD_GRACE_S):
                alive = ', '.join(t.name for t in threads if not t.done)
                sys.stderr.write(f'{PROG}: {alive} did not stop; exiting\n')
                _ignore_signals()
                break
        except KeyboardInterrupt:
            if stopping_since is None:
                stopping_since = time.monotonic()
                armed = True
                _gil_watchdog(2 * (SHUTDOWN_GRACE_S + GIL_HELD_GRACE_S))
            last_signal = time.monotonic()
    status = {t.name: {'code': EXIT_INTERRUPTED if t.code is None else t.code,
                       'ended_s': t.ended_s} for t in threads}
    ended = sorted((t for t in threads if t.code not in (None, EXIT_OK)),
                   key=lambda t: t.ended_s)
    code = ended[0].code if ended else (EXIT_OK if all(t.code == EXIT_OK for t in threads)
                                        else EXIT_INTERRUPTED)
    return code, status


def member_results(result, members: Sequence[str]) -> list:
    """The :class:`~hdd_bringup.processes.ProcessResult` of every node of a composed process
    ``result`` (from its status line; each node's stderr: its own lines, ``NAME: ...`` and
    its logger's; lines of no node go to the first that failed). ``[result]`` itself for a
    plain process, or a composed one that ended without its status line (killed)."""

    status = None
    for line in reversed(result.stdout.splitlines()):
        if line.startswith('{"' + STATUS_KEY + '"'):
            status = json.loads(line)[STATUS_KEY]
            break
    if not members or status is None or set(status) != set(members):
        return [result]
    marks = {m: (f'{m}: ', re.compile(rf'\[(?:[\w.]+\.)?{m}\]')) for m in members}
    lines: dict[str | None, list[str]] = {m: [] for m in [*members, None]}
    for line in result.stderr.splitlines():
        owner = next((m for m, (head, logger) in marks.items()
                      if line.startswith(head) or logger.search(line)), None)
        lines[owner].append(line)
    failed = sorted((m for m in members if status[m]['code'] != EXIT_OK),
                    key=lambda m: status[m]['ended_s'])
    if failed:
        lines[failed[0]] += lines[None]
    return [ProcessResult(m, result.argv, status[m]['code'], result.stdout,
                          '\n'.join(lines[m]) + '\n' if lines[m] else '', result.stopped,
                          result.helper, status[m]['ended_s'])
            for m in members]


def main(argv: list[str] | None = None) -> int:
    """The host process: ``--node NAME ARGS ...`` (see the module docstring)."""
    try:
        members = parse_members(sys.argv[1:] if argv is None else argv)
    except ComposeError as exc:
        sys.stderr.write(f'{PROG}: error: {exc}\n')
        return EXIT_USAGE
    try:
        code, status = run_members(members)
    finally:
        sys.stderr.flush()
    print(json.dumps({STATUS_KEY: status}), flush=True)
    return code


if __name__ == '__main__':
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # The nodes' threads are done (or stuck in a teardown the watchdog gave up on): no
    # interpreter finalisation that could wait for them.
    os._exit(code)
