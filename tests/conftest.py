"""Fixtures of the graph tests: a private ROS domain per test and real node processes.

Every test that talks ROS gets its own ``ROS_DOMAIN_ID`` (reserved through the
``domain_coordinator`` port scheme, so parallel test runs on this machine never share one) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Graph fixtures start nodes as real OS processes
(:class:`hdd_bringup.graph.NodeGraph`) and stop every one of them at teardown, whatever happened.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

import pytest

from hdd_bringup.graph import NodeGraph, reserve_domain_id

# A test run started as a background job of a non-interactive shell inherits SIGINT ignored,
# and every child would inherit that in turn (SIG_IGN survives exec): the tests that stop
# processes with SIGINT would then test nothing. Handled here, children start with SIG_DFL.
signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
PEERS = TESTS / 'lockstep_peers.py'


@pytest.fixture(scope='session', autouse=True)
def no_network_namespace_is_left():
    """At the end of the run: no network namespace of the netns harness is left behind (as
    root; elsewhere none can have been made)."""
    yield
    from hdd_bringup import netns

    if netns.unavailable() is None:
        left = [ns for ns in netns.list_namespaces() if netns.PREFIX_RE.match(ns)]
        assert left == [], f'network namespaces left behind: {left}'


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A reserved domain id, exported to this process's environment for in-process rclpy."""
    with reserve_domain_id() as dom:
        monkeypatch.setenv('ROS_DOMAIN_ID', str(dom))
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
        yield dom


@pytest.fixture
def rclpy_context(ros_domain):
    """An initialised rclpy context on the test's private domain (shut down afterwards)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


@pytest.fixture
def graph(ros_domain, tmp_path):
    """A :class:`NodeGraph` on the test's domain; every process is stopped at teardown."""
    with NodeGraph(domain_id=ros_domain, log_dir=tmp_path / 'graph') as g:
        yield g


def peer_command(*args: str) -> list[str]:
    """argv of a test peer (fault injector, fake recorder) of ``tests/lockstep_peers.py``."""
    return [sys.executable, str(PEERS), *args]


_GATED = """\
import importlib, pathlib, sys, time
gate, module = pathlib.Path(sys.argv[1]), sys.argv[2]
main = importlib.import_module(module).main
gate.with_suffix('.imported').touch()
while not gate.exists():
    time.sleep(0.01)
sys.argv = [module.rsplit('.', 1)[1], *sys.argv[3:]]
sys.exit(main())
"""


def gated_command(argv: list[str], gate: Path) -> list[str]:
    """``argv`` (``python -m <package>.<node> ...``) that imports its module, touches
    ``gate.with_suffix('.imported')``, waits until ``gate`` exists and only then runs the node's
    ``main()``: a test can pay a node's slow imports in advance and then start it at once."""
    assert argv[1] == '-m', argv
    return [argv[0], '-c', _GATED, str(gate), argv[2], *argv[3:]]


def wait_for_file(path: Path, proc, timeout: float = 120.0) -> None:
    """Wait until ``path`` exists (``proc``, a Popen, must not end meanwhile)."""
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f'{proc.args[:3]} ended (code {proc.returncode})'
        assert time.monotonic() < end, f'no {path} within {timeout} s'
        time.sleep(0.02)


def domain_processes(domain: int) -> list[int]:
    """Pids of the live processes on ROS domain ``domain`` (from their environment)."""
    pids = []
    for d in Path('/proc').iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / 'environ').read_bytes().split(b'\0')
            state = (d / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except OSError:
            continue
        if f'ROS_DOMAIN_ID={domain}'.encode() in env and state != 'Z':
            pids.append(int(d.name))
    return pids


def script_command(name: str, *args: str) -> list[str]:
    """argv of ``scripts/<name>``."""
    return [sys.executable, str(REPO / 'scripts' / name), *args]


@pytest.fixture
def clean_env(ros_domain):
    """Environment for a script that picks its own domain (the test's is exported too)."""
    env = dict(os.environ)
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


@pytest.fixture
def composed_graph(ros_domain, tmp_path):
    """Runs one scenario with plant, controller and NN as nodes of one process
    (``run_scenario(scenario, compose=True, **kw)``, :mod:`hdd_bringup.compose`) on the test's
    domain, its logs under ``tmp_path / 'composed'``; returns the
    :class:`~hdd_bringup.scenario_run.GraphRun`. Every process is stopped at the end of the
    run, whatever happened."""
    from hdd_bringup.scenario_run import run_scenario

    def run(scenario, **kw):
        kw.setdefault('domain_id', ros_domain)
        kw.setdefault('log_dir', tmp_path / 'composed')
        return run_scenario(scenario, compose=True, **kw)
    return run
