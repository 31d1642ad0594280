"""Launch-free orchestration of the node graph: OS processes on a private ROS domain.

There is no ``ros2 launch`` here, so this module starts the plant, controller and NN nodes (and
any extra process: a recorder, a test's fault injector) as separate OS processes, each in its own
process group, with

* a private ``ROS_DOMAIN_ID`` reserved the way ``domain_coordinator`` does it (a bound local
  port per id, so parallel test runs and other users of the coordinator never collide),
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_LOCALHOST_ONLY`` unset,

collects their exit codes and output, and stops every process it started on success, on
failure (the first process that exits non-zero stops the rest), on a wall-clock timeout and on
Ctrl-C/SIGTERM: SIGINT to the process group, then SIGTERM, then SIGKILL.

:func:`hdd_bringup.scenario_run.run_scenario` (re-exported here) runs one scenario on it end to
end.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from hdd_bringup.processes import (  # noqa: F401 - NODES, ProcessResult: re-exported
    NODES,
    ProcessResult,
    die_with,
    stop_groups,
)
from hdd_common.params_yaml import ros_overrides

# Same port scheme as ``domain_coordinator``: holding PORT_BASE + id reserves the id.
DOMAIN_PORT_BASE = 32768
DOMAIN_IDS = range(1, 101)

class Placement(Protocol):
    """Where a graph process runs (e.g. :class:`hdd_bringup.netns.NetnsHosts`, one network
    namespace per node): a command wrapper and environment overrides per process name."""

    def wrap(self, name: str, argv: Sequence[str]) -> list[str]:
        """The command line that runs ``argv`` for process ``name`` in its place."""

    def environment(self, name: str) -> Mapping[str, str]:
        """Variables set on top of the graph's environment (e.g. DDS discovery) for ``name``."""


class GraphError(RuntimeError):
    """A graph run failed; ``result`` holds every process's exit code and output."""

    def __init__(self, message: str, result: GraphResult | None = None) -> None:
        super().__init__(message)
        self.result = result


# --------------------------------------------------------------------------------------------
# Domain and environment
# --------------------------------------------------------------------------------------------

@contextlib.contextmanager
def reserve_domain_id(candidates: Sequence[int] = DOMAIN_IDS) -> Iterator[int]:
    """Reserve a ``ROS_DOMAIN_ID`` for the duration of the ``with`` block.

    Compatible with ``domain_coordinator.domain_id()`` (same ports), but picks candidates in a
    random order and never swallows exceptions of the block.
    """
    order = list(candidates)
    random.shuffle(order)
    for dom in order:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(('', DOMAIN_PORT_BASE + dom))
        except OSError:
            s.close()
            continue
        try:
            yield dom
        finally:
            s.close()
        return
    raise GraphError('no free ROS_DOMAIN_ID (every coordinator port is taken)')


def ros_environment(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of a graph process: private domain, localhost discovery only."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    for var in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER'):
        env.pop(var, None)
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def node_command(package: str, executable: str, *, params_files: Sequence[str | Path] = (),
                 params: Mapping[str, Any] | None = None,
                 executable_path: str | Path | None = None,
                 python: str | None = None, namespace: str = '') -> list[str]:
    """argv of one node: ``python -m <package>.<executable> --ros-args ...``.

    Parameters
    ----------
    package, executable : str
        The node's package and console script (the module has the same name).
    params_files : sequence of path
        ``--params-file`` arguments, in order.
    params : mapping, optional
        ``-p name:=value`` overrides, applied after the files.
    executable_path : path, optional
        Run this executable instead (e.g. ``install/<pkg>/lib/<pkg>/<exe>`` of a colcon build).
    python : str, optional
        Interpreter for the ``-m`` form (default ``sys.executable``).
    namespace : str
        Put the node (and with it every topic, all relative) under this namespace
        (``-r __ns:=NS``; '' : the root).
    """
    argv = ([str(executable_path)] if executable_path is not None
            else [python or sys.executable, '-m', f'{package}.{executable}'])
    return argv + ros_arguments(params_files=params_files, params=params, namespace=namespace)


def ros_arguments(*, params_files: Sequence[str | Path] = (),
                  params: Mapping[str, Any] | None = None, namespace: str = '') -> list[str]:
    """The ``--ros-args ...`` of one node (see :func:`node_command`; [] if there are none)."""
    ros = []
    for f in params_files:
        ros += ['--params-file', str(f)]
    ros += ros_overrides(params or {})
    if namespace:
        ros += ['-r', f'__ns:={check_namespace(namespace)}']
    return ['--ros-args', *ros] if ros else []


_NAMESPACE = re.compile(r'^(/[A-Za-z][A-Za-z0-9_]*)+$')


def check_namespace(namespace: str) -> str:
    """A ROS namespace for a whole graph (``/drive1``, ``/rack/drive1``).

    Raises
    ------
    GraphError
        Naming the value (it must be absolute: ``/`` then names of letters, digits and ``_``,
        each starting with a letter).
    """
    if not isinstance(namespace, str) or not _NAMESPACE.match(namespace):
        raise GraphError(f'namespace {namespace!r}: must be absolute, e.g. /drive1 (names of '
                         'letters, digits and _, each starting with a letter)')
    return namespace


# --------------------------------------------------------------------------------------------
# Processes
# --------------------------------------------------------------------------------------------

@dataclass
class GraphResult:
    """Exit codes and output of every process, and why the run ended."""

    processes: dict[str, ProcessResult] = field(default_factory=dict)
    timed_out: bool = False
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        """Every node exited 0 by itself; no timeout, no interruption."""
        return (not self.timed_out and not self.interrupted
                and all(p.ok for p in self.processes.values()))

    def failures(self) -> list[ProcessResult]:
        """Processes that did not end well, the first to fail first (those that ended by
        themselves in the order they ended, then those the orchestrator stopped)."""
        return sorted((p for p in self.processes.values() if not p.ok),
                      key=lambda p: (p.stopped, p.ended_s))

    def describe(self, lines: int = 5) -> str:
        """Human-readable account of the failures."""
        out = []
        if self.timed_out:
            out.append('the graph did not finish within its wall-clock limit')
        if self.interrupted:
            out.append('interrupted')
        for p in self.failures():
            how = 'stopped' if p.stopped else f'exit code {p.returncode}'
            out.append(f'{p.name}: {how}')
            out += ['  ' + ln for ln in p.tail(lines).splitlines()]
        return '\n'.join(out)


class _Proc:
    def __init__(self, name: str, argv: list[str], popen: subprocess.Popen, out: Path,
                 err: Path, helper: bool) -> None:
        self.name, self.argv, self.popen = name, argv, popen
        self.out, self.err, self.helper = out, err, helper
        self.stopped = False
        self.ended_s = math.inf
        self.members: list[str] = []  # the nodes of a composed process (start_composed)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        code = self.popen.poll()
        if code is not None and self.ended_s == math.inf:
            self.ended_s = time.monotonic()
        return code


class NodeGraph:
    """A set of node processes on one private ROS domain; a context manager.

    Parameters
    ----------
    domain_id : int, optional
        Use this domain (default: reserve one with :func:`reserve_domain_id`).
    log_dir : path, optional
        Where each process's stdout/stderr go (default: a temporary directory, removed at the
        end).
    env : mapping, optional
        Base environment (default ``os.environ``).
    stop_timeout_s : float
        Grace time after SIGINT and again after SIGTERM before the next signal.
    placement : Placement, optional
        Run each process where this says (its command wrapped, its environment extended);
        default: here, with the localhost environment of :func:`ros_environment`.

    Examples
    --------
    >>> with NodeGraph() as g:                                          # doctest: +SKIP
    ...     g.start('plant', node_command('hdd_plant', 'plant_node'))
    ...     result = g.wait(timeout_s=60)
    """

    def __init__(self, domain_id: int | None = None, log_dir: str | Path | None = None,
                 env: Mapping[str, str] | None = None, stop_timeout_s: float = 5.0,
                 placement: Placement | None = None) -> None:
        self._want_domain = domain_id
        self.domain_id: int | None = domain_id
        self._log_dir_arg = Path(log_dir) if log_dir is not None else None
        self.log_dir: Path | None = None
        self._base_env = env
        self.stop_timeout_s = stop_timeout_s
        self.placement = placement
        self._procs: dict[str, _Proc] = {}
        self._stack = contextlib.ExitStack()
        self.result: GraphResult | None = None

    # -- context ------------------------------------------------------------------------------

    def __enter__(self) -> NodeGraph:
        try:
            if self._want_domain is None:
                self.domain_id = self._stack.enter_context(reserve_domain_id())
            if self._log_dir_arg is None:
                self.log_dir = Path(self._stack.enter_context(
                    tempfile.TemporaryDirectory(prefix='hdd_graph_')))
            else:
                self.log_dir = self._log_dir_arg
                self.log_dir.mkdir(parents=True, exist_ok=True)
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.stop()
        finally:
            self._stack.close()

    @property
    def env(self) -> dict[str, str]:
        """The environment every process of this graph gets."""
        if self.domain_id is None:
            raise GraphError('enter the NodeGraph context first')
        return ros_environment(self.domain_id, self._base_env)

    # -- processes ----------------------------------------------------------------------------

    def start(self, name: str, argv: Sequence[str], *, helper: bool = False,
              env: Mapping[str, str] | None = None) -> subprocess.Popen:
        """Start one process of the graph.

        Parameters
        ----------
        name : str
            Unique name (for results and log files).
        argv : sequence of str
            Command line.
        helper : bool
            A helper (a test's injector, an observer) may still be running when the nodes are
            done and is then stopped without counting as a failure; a node must exit 0.
        env : mapping, optional
            Extra environment variables on top of :attr:`env`.
        """
        if self.log_dir is None:
            raise GraphError('enter the NodeGraph context first')
        if name in self._procs:
            raise GraphError(f'a process named {name!r} is already part of the graph')
        full_env = self.env
        if self.placement is not None:
            full_env.update(self.placement.environment(name))
            argv = self.placement.wrap(name, argv)
        full_env.update(env or {})
        out = self.log_dir / f'{name}.out'
        err = self.log_dir / f'{name}.err'
        with open(out, 'wb') as fo, open(err, 'wb') as fe:
            popen = subprocess.Popen(list(argv), stdout=fo, stderr=fe, stdin=subprocess.DEVNULL,
                                     env=full_env, start_new_session=True,
                                     preexec_fn=die_with(os.getpid()))
        self._procs[name] = _Proc(name, list(argv), popen, out, err, helper)
        return popen

    def start_node(self, name: str, *, params_files: Sequence[str | Path] = (),
                   params: Mapping[str, Any] | None = None,
                   executable_path: str | Path | None = None,
                   namespace: str = '') -> subprocess.Popen:
        """Start one of :data:`NODES` (``plant``, ``controller``, ``nn``) by name."""
        package, executable = NODES[name]
        return self.start(name, node_command(package, executable, params_files=params_files,
                                             params=params, executable_path=executable_path,
                                             namespace=namespace))

    def start_composed(self, name: str, members: Mapping[str, Mapping[str, Any]]
                       ) -> subprocess.Popen:
        """Start several of :data:`NODES` in one process (:mod:`hdd_bringup.compose`).

        Parameters
        ----------
        name : str
            The process's name (its log files); its results are reported per node, under
            each node's name, as if each had been a process of its own.
        members : mapping
            Node name -> the keyword arguments of :meth:`start_node` (``params_files``,
            ``params``, ``namespace``).
        """
        from hdd_bringup.compose import compose_command

        popen = self.start(name, compose_command(
            {node: ros_arguments(**kw) for node, kw in members.items()}))
        self._procs[name].members = list(members)
        return popen

    def pid(self, name: str) -> int:
        """Process id (and process group id) of one process of the graph."""
        return self._procs[name].popen.pid

    def running(self) -> list[str]:
        """Names of the processes still running."""
        return [n for n, p in self._procs.items() if p.popen.poll() is None]

    def wait(self, timeout_s: float | None = None, poll_s: float = 0.02,
             until: Sequence[str] | None = None) -> GraphResult:
        """Wait until every node has exited, then stop the helpers.

        The first process that exits non-zero stops all the others; so do the wall-clock
        ``timeout_s`` (``result.timed_out``) and KeyboardInterrupt (re-raised after the stop).
        With ``until``, wait for the named processes only (whatever the others do; a test
        that watches how the plant ends uses ``until=['plant']``), then stop the rest.
        """
        deadline = math.inf if timeout_s is None else time.monotonic() + timeout_s
        timed_out = False
        try:
            while True:
                codes = {n: p.poll() for n, p in self._procs.items()}
                if until is not None:
                    if all(codes[n] is not None for n in until):
                        break
                elif any(c not in (None, 0) for c in codes.values()):
                    break
                elif all(c is not None for n, c in codes.items()
                         if not self._procs[n].helper):
                    break
                if time.monotonic() >= deadline:
                    timed_out = True
                    break
                time.sleep(poll_s)
        except KeyboardInterrupt:
            self.stop(interrupted=True)
            raise
        self.stop(timed_out=timed_out)
        return self.result

    def stop(self, *, timed_out: bool = False, interrupted: bool = False) -> GraphResult:
        """Stop every process still running (SIGINT, SIGTERM, SIGKILL) and collect results.

        Idempotent; always leaves no process of the graph behind.
        """
        def mark(p: _Proc) -> None:
            p.stopped = True
        stop_groups(list(self._procs.values()), self.stop_timeout_s, on_signal=mark)
        prev = self.result
        from hdd_bringup.compose import member_results

        processes = {}
        for n, p in self._procs.items():
            r = ProcessResult(n, p.argv, p.popen.returncode, _read(p.out), _read(p.err),
                              p.stopped, p.helper, p.ended_s)
            processes.update({m.name: m for m in member_results(r, p.members)})
        self.result = GraphResult(
            processes=processes,
            timed_out=timed_out or (prev.timed_out if prev else False),
            interrupted=interrupted or (prev.interrupted if prev else False))
        return self.result


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


def install_sigterm_handler() -> None:
    """Turn SIGTERM and SIGINT into KeyboardInterrupt, so ``finally`` blocks stop the graph.

    SIGINT explicitly too: a process started with SIGINT ignored (a non-interactive shell's
    background job inherits SIG_IGN) would otherwise never see Ctrl-C or a ``kill -INT``.
    """
    def handler(signum, frame):
        raise KeyboardInterrupt(f'signal {signum}')
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
