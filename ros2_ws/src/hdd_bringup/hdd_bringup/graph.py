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

:func:`run_scenario` runs one :class:`~hdd_common.scenario.StepScenario` (Section 5: Peng
plant, PID) or :class:`~hdd_plant.spinstand.SpinStandScenario` (Section 6: spin-stand plant,
the Section 6 controller, a Table 2 NN set from its parameter file) on the graph and returns
the :class:`~hdd_common.trace.Trace` built from what crossed the wire (the plant node writes it
from the values it sent and received).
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

from hdd_bringup.processes import die_with, stop_groups
from hdd_common import registry
from hdd_common.describe import new_run_id
from hdd_common.params_yaml import ros_overrides, write_params_file
from hdd_common.scenario import StepScenario
from hdd_common.trace import Trace, load_trace_npz
from hdd_lockstep import pairing
from hdd_nn.params_files import FILES as TABLE2_FILES
from hdd_plant.spinstand import SpinStandScenario

# Same port scheme as ``domain_coordinator``: holding PORT_BASE + id reserves the id.
DOMAIN_PORT_BASE = 32768
DOMAIN_IDS = range(1, 101)

NODES: dict[str, tuple[str, str]] = {
    'plant': ('hdd_plant', 'plant_node'),
    'controller': ('hdd_controller', 'controller_node'),
    'nn': ('hdd_nn', 'nn_node'),
}
"""Node name (the key of its parameter file section) -> (package, executable)."""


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
    ros = []
    for f in params_files:
        ros += ['--params-file', str(f)]
    ros += ros_overrides(params or {})
    if namespace:
        ros += ['-r', f'__ns:={check_namespace(namespace)}']
    return argv + (['--ros-args', *ros] if ros else [])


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
class ProcessResult:
    """How one process of the graph ended."""

    name: str
    argv: list[str]
    returncode: int | None
    stdout: str
    stderr: str
    stopped: bool
    """True if the orchestrator stopped it (it did not exit by itself)."""
    helper: bool = False
    ended_s: float = math.inf
    """``time.monotonic()`` when the orchestrator saw it gone (inf: never seen running out)."""

    @property
    def ok(self) -> bool:
        """Exited 0 by itself (or, for a helper, was stopped at the end)."""
        if self.stopped:
            return self.helper
        return self.returncode == 0

    def tail(self, n: int = 5) -> str:
        """The last ``n`` lines of stderr (and stdout if stderr is empty)."""
        text = self.stderr.strip() or self.stdout.strip()
        return '\n'.join(text.splitlines()[-n:])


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
        self.result = GraphResult(
            processes={n: ProcessResult(n, p.argv, p.popen.returncode, _read(p.out),
                                        _read(p.err), p.stopped, p.helper, p.ended_s)
                       for n, p in self._procs.items()},
            timed_out=timed_out or (prev.timed_out if prev else False),
            interrupted=interrupted or (prev.interrupted if prev else False))
        return self.result


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


# --------------------------------------------------------------------------------------------
# One scenario on the graph
# --------------------------------------------------------------------------------------------

@dataclass
class GraphRun:
    """A finished graph run: the trace from the wire, the plant's summary, every process."""

    trace: Trace
    summary: dict
    result: GraphResult
    domain_id: int
    run_id: str


Scenario = StepScenario | SpinStandScenario
"""A run the graph can do: a Section 5 step or a Section 6 spin-stand scenario."""


def scenario_parameters(scenario: Scenario, *, substeps: int | None = None,
                        trace_path: str | Path = '', timeout_s: float = 10.0,
                        startup_timeout_s: float = 60.0, wait_for_recorder: bool = False,
                        record_weights: bool = False, run_id: str = '',
                        controller: str = '', run_token: str = '') -> dict[str, dict[str, Any]]:
    """Parameters of the plant, controller and NN nodes for one scenario.

    The plant is the registered model whose scenarios are of the scenario's type (every
    scenario field a parameter), the controller ``controller`` or the model's default kind with
    its default parameters: for a :class:`StepScenario` the Peng model and the paper's PID, as
    in :func:`hdd_studies.section5.loop.simulate`; for a :class:`SpinStandScenario` the spin
    stand and the Section 6 controller, as in :func:`hdd_studies.spinstand.loops.stepwise_run`.
    The NN section is present only when ``scenario.nn != 'off'``: ``kind`` the add-on kind
    ``scenario.nn`` names (itself or a named configuration of it) and ``config`` that name. The
    peers wait longer for the plant than the plant waits for them, so that a dead peer is
    reported by the plant (naming topic and step) before a peer gives up on the silent plant.
    With ``run_id`` the plant announces that id and the peers join that run only; with
    ``run_token`` every node is paired by it (:mod:`hdd_lockstep.pairing`).
    """
    use_nn = scenario.nn != 'off'
    peer_timeout_s = peer_timeout(timeout_s)
    part = registry.plant_for(scenario)
    run = {'use_nn': use_nn, 'timeout_s': timeout_s, 'startup_timeout_s': startup_timeout_s,
           'wait_for_recorder': wait_for_recorder, 'trace_path': str(trace_path),
           'record_weights': record_weights, 'run_id': run_id}
    pair = {'run_token': run_token} if run_token else {}
    run.update(pair)
    plant = {'plant_model': part.name,
             **{f: getattr(scenario, f) for f in part.scenario_fields()}, **run}
    if substeps is not None:
        plant['substeps'] = int(substeps)
    out = {'plant': plant,
           'controller': {'kind': controller or part.controller, 'ts_s': scenario.ts_s,
                          'timeout_s': peer_timeout_s, 'startup_timeout_s': startup_timeout_s,
                          'run_id': run_id, **pair}}
    if use_nn:
        kind = registry.config_owner(scenario.nn)
        if kind is None:  # an unknown name: the node refuses it in one line
            kind = registry.DEFAULTS['compensator']
        out['nn'] = {'kind': kind, 'config': '' if scenario.nn == kind else scenario.nn,
                     'ts_s': scenario.ts_s, 'timeout_s': peer_timeout_s,
                     'startup_timeout_s': startup_timeout_s, 'run_id': run_id, **pair}
    return out


def table2_params_file(name: str) -> Path:
    """The NN node's parameter file of a Table 2 set (``spinstand_<set>.yaml``).

    Looked up where ``ros2 run`` users find it, the installed ``share/hdd_nn/config`` of a
    colcon build (``AMENT_PREFIX_PATH``), else in the source tree of an editable install.

    Raises
    ------
    KeyError
        ``name`` is not a Table 2 set.
    GraphError
        The file is in neither place.
    """
    fname = TABLE2_FILES[name]
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('hdd_nn')) / 'config')
    except (ImportError, LookupError, OSError, ValueError):
        pass  # no install space: an editable install
    import hdd_nn
    dirs.append(Path(hdd_nn.__file__).resolve().parents[1] / 'config')
    for d in dirs:
        if (d / fname).is_file():
            return d / fname
    raise GraphError(f"NN parameter file {fname} not found in {', '.join(map(str, dirs))}")


def node_params_files(scenario: Scenario, params_file: Path, *,
                      table2_file: bool = True) -> dict[str, list[Path]]:
    """``--params-file`` arguments of each node of :func:`scenario_parameters`, in order.

    Every node reads the run's ``params_file``; for a spin-stand scenario with a Table 2 set
    the NN node reads that set's parameter file first (the shared file, read last, holds only
    the configuration name, ts_s and timeouts, so the set's fields come from its file). Not
    with ``table2_file`` false (a graph under a namespace: the shipped files name the root
    node); the configuration name presets the very same numbers.
    """
    files = {'plant': [params_file], 'controller': [params_file]}
    if scenario.nn != 'off':
        files['nn'] = [params_file]
        if (table2_file and isinstance(scenario, SpinStandScenario)
                and scenario.nn in TABLE2_FILES):
            files['nn'] = [table2_params_file(scenario.nn), params_file]
    return files


def peer_timeout(plant_timeout_s: float) -> float:
    """The peers' ``timeout_s`` for a plant ``timeout_s``: comfortably longer."""
    return max(2.0 * plant_timeout_s, plant_timeout_s + 5.0)


def load_trace(path: str | Path) -> tuple[Trace, dict]:
    """The :class:`Trace` and summary the plant node wrote to an ``.npz`` trace file."""
    return load_trace_npz(path)


def run_scenario(scenario: Scenario, *, substeps: int | None = None,
                 timeout_s: float = 10.0, startup_timeout_s: float = 60.0,
                 wall_timeout_s: float | None = None, domain_id: int | None = None,
                 log_dir: str | Path | None = None,
                 extra: Sequence[tuple[str, Sequence[str]]] = (),
                 wait_for_recorder: bool = False, record_weights: bool = False,
                 executables: Mapping[str, str | Path] | None = None,
                 run_id: str | None = None, placement: Placement | None = None,
                 controller: str = '', run_token: str | None = None,
                 namespace: str = '') -> GraphRun:
    """Run one scenario on the three-process graph and return the trace from the wire.

    Parameters
    ----------
    scenario : StepScenario or SpinStandScenario
        The run (Section 5 or the spin stand, see :func:`scenario_parameters`);
        ``scenario.nn == 'off'`` runs without the NN node.
    substeps : int, optional
        Plant integration sub-steps (the plant's default if None).
    timeout_s, startup_timeout_s : float
        The nodes' wall-clock timeouts (per input of a sample; for the start handshake).
    wall_timeout_s : float, optional
        Limit for the whole run (default: generous, from the scenario length).
    domain_id : int, optional
        ROS domain (default: a reserved private one).
    log_dir : path, optional
        Keep the processes' output there.
    extra : sequence of (name, argv)
        Further processes started before the nodes, e.g. a recorder (then pass
        ``wait_for_recorder=True``) or a test's fault injector; they must exit 0 by themselves.
    wait_for_recorder : bool
        Make the plant wait for a recorder's acknowledgements.
    record_weights : bool
        Collect the NN weights (``/hdd/nn_state``) into the trace too (``trace.weights``);
        by default f_hat is -u_NL and ``trace.weights`` is empty, which saves one message
        delivery per sample.
    executables : mapping, optional
        Node name -> executable path (e.g. colcon-installed ones) instead of ``python -m``.
    run_id : str, optional
        The run's id (default: a fresh UUID): the plant announces it and the controller and
        NN join that run only; give a recorder in ``extra`` the same id.
    placement : Placement, optional
        Where each process runs (see :class:`NodeGraph`), e.g. one network namespace each.
    controller : str
        The controller kind (default: the plant model's, see :func:`scenario_parameters`).
    run_token : str, optional
        The run token every node is paired by (default: a fresh one,
        :func:`hdd_lockstep.pairing.new_token`); the processes of ``extra`` get it as the
        environment variable :data:`hdd_lockstep.pairing.TOKEN_ENV`, their ``run_token``
        default. ``''`` pairs the run without a token (as nodes started by hand).
    namespace : str
        Run the whole graph under this namespace (``/drive1``; the processes of ``extra``
        must be given it themselves, e.g. ``recorder_command(namespace=...)``).

    Raises
    ------
    GraphError
        If any process failed; ``exc.result`` has every exit code and the output.
    KeyboardInterrupt
        After stopping every process.
    """
    if wall_timeout_s is None:
        wall_timeout_s = startup_timeout_s + 120.0 + scenario.n_steps * 0.01
    token = pairing.new_token() if run_token is None else pairing.check_token(run_token)
    if namespace:
        check_namespace(namespace)
    env = {**os.environ, pairing.TOKEN_ENV: token}
    with NodeGraph(domain_id=domain_id, log_dir=log_dir, placement=placement, env=env) as g:
        trace_path = g.log_dir / 'trace.npz'
        params = scenario_parameters(scenario, substeps=substeps, trace_path=trace_path,
                                     timeout_s=timeout_s, startup_timeout_s=startup_timeout_s,
                                     wait_for_recorder=wait_for_recorder,
                                     record_weights=record_weights,
                                     run_id=run_id or new_run_id(), controller=controller,
                                     run_token=token)
        pfile = write_params_file(g.log_dir / 'params.yaml', params,
                                  any_namespace=bool(namespace))
        files = node_params_files(scenario, pfile, table2_file=not namespace)
        (g.log_dir / 'domain_id').write_text(f'{g.domain_id}\n')
        for name, argv in extra:
            g.start(name, argv)
        for name in params:
            g.start_node(name, params_files=files[name],
                         executable_path=(executables or {}).get(name), namespace=namespace)
        result = g.wait(timeout_s=wall_timeout_s)
        if not result.ok:
            raise GraphError('graph run failed:\n' + result.describe(), result)
        trace, summary = load_trace(trace_path)
        return GraphRun(trace, summary, result, g.domain_id, params['plant']['run_id'])


def install_sigterm_handler() -> None:
    """Turn SIGTERM and SIGINT into KeyboardInterrupt, so ``finally`` blocks stop the graph.

    SIGINT explicitly too: a process started with SIGINT ignored (a non-interactive shell's
    background job inherits SIG_IGN) would otherwise never see Ctrl-C or a ``kill -INT``.
    """
    def handler(signum, frame):
        raise KeyboardInterrupt(f'signal {signum}')
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
