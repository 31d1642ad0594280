"""The suite's fixtures and tiers (helpers that are no fixtures: :mod:`helpers`).

Tiers, by marker (registered in ``pyproject.toml``): ``graph`` tests start OS processes (nodes,
scripts, builds, workers), ``slow`` ones take more than a few seconds, ``root`` ones need root
and skip with one line without it (every test that uses the ``netns_ok`` or ``hosts`` fixture
is marked ``root`` here). ``make test-fast`` runs the rest with ``HDD_SERVO_TEST_TIER=fast``:
a test of that tier that starts a process then fails, naming the process, so the tier stays
what it says. ``make test`` runs every tier.

Every test that talks ROS gets its own ``ROS_DOMAIN_ID`` (reserved through the
``domain_coordinator`` port scheme, so parallel test runs on this machine never share one) with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Graph fixtures start nodes as real OS processes
(:class:`hdd_bringup.graph.NodeGraph`) and stop every one of them at teardown, whatever happened.
"""

from __future__ import annotations

import os
import signal

import pytest

from hdd_bringup.graph import NodeGraph, reserve_domain_id

# A test run started as a background job of a non-interactive shell inherits SIGINT ignored,
# and every child would inherit that in turn (SIG_IGN survives exec): the tests that stop
# processes with SIGINT would then test nothing. Handled here, children start with SIG_DFL.
signal.signal(signal.SIGINT, signal.default_int_handler)

# The suite runs the loops on the Python engine (the reference) unless HDD_SERVO_ENGINE says
# otherwise: then no test process, nor any script a test starts, loads or compiles the numba
# kernels; tests/core/test_kernels.py and tests/studies/test_engine_studies.py ask for the
# compiled engine themselves. HDD_SERVO_ENGINE=compiled runs the whole suite on the kernels.
os.environ.setdefault('HDD_SERVO_ENGINE', 'python')

FAST_TIER = os.environ.get('HDD_SERVO_TEST_TIER', '') == 'fast'
ROOT_FIXTURES = {'netns_ok', 'hosts'}


# The longest files first: with one file per xdist worker at a time (make test), a long file
# collected last would run alone at the end of the run.
LONG_FILES = ('tests/nodes/test_colcon.py', 'tests/nodes/test_extending.py',
              'tests/graph/test_pairing.py')


def pytest_collection_modifyitems(config, items):
    for item in items:
        if ROOT_FIXTURES & set(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.root)
    rank = {f: i for i, f in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split('::')[0], len(rank)))


class ProcessInFastTierError(RuntimeError):
    """A test of the fast tier started an OS process."""


def _refuse(what: str) -> None:
    raise ProcessInFastTierError(f'the fast tier starts no process, but this test started {what}: '
                            'mark it graph (or slow)')


@pytest.fixture(autouse=True)
def _no_process_in_the_fast_tier(monkeypatch):
    """With ``HDD_SERVO_TEST_TIER=fast``: starting a process (subprocess, fork, a
    multiprocessing or concurrent.futures worker) fails the test."""
    if not FAST_TIER:
        yield
        return
    import multiprocessing.util
    import subprocess

    init = subprocess.Popen.__init__

    def popen(self, args, *a, **kw):
        _refuse(repr(args if isinstance(args, str) else list(args)[:3]))
        return init(self, args, *a, **kw)

    monkeypatch.setattr(subprocess.Popen, '__init__', popen)
    monkeypatch.setattr(os, 'fork', lambda: _refuse('os.fork()'))
    monkeypatch.setattr(multiprocessing.util, 'spawnv_passfds',
                        lambda *a, **kw: _refuse('a multiprocessing worker'))
    yield


@pytest.fixture(scope='session', autouse=True)
def no_network_namespace_is_left():
    """At the end of the run: no network namespace of the netns harness is left behind (as
    root; elsewhere none can have been made). Not in the fast tier, which makes none."""
    yield
    if FAST_TIER:
        return
    from hdd_bringup import netns

    if netns.unavailable() is None:
        # Ours, or of a process that is gone (a script this run started); a live other
        # creator is a parallel run (another xdist worker) with its own check.
        left = [ns for ns in netns.list_namespaces()
                if (m := netns.PREFIX_RE.match(ns)) and not _alive_other(int(m.group(1)))]
        assert left == [], f'network namespaces left behind: {left}'


def _alive_other(pid: int) -> bool:
    from hdd_bringup import netns

    return pid != os.getpid() and netns.creator_alive(pid)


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


@pytest.fixture
def clean_env(ros_domain):
    """Environment for a script that picks its own domain (the test's is exported too)."""
    env = dict(os.environ)
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


@pytest.fixture
def composed_graph(ros_domain, tmp_path):
    """Runs one scenario with plant, controller and NN as nodes of one process
    (``run_scenario(scenario, compose=True, **kw)``, :mod:`hdd_bringup.compose`; ``compose``
    may name some nodes instead) on the test's
    domain, its logs under ``tmp_path / 'composed'``; returns the
    :class:`~hdd_bringup.scenario_run.GraphRun`. Every process is stopped at the end of the
    run, whatever happened."""
    from hdd_bringup.scenario_run import run_scenario

    def run(scenario, **kw):
        kw.setdefault('domain_id', ros_domain)
        kw.setdefault('log_dir', tmp_path / 'composed')
        kw.setdefault('compose', True)
        return run_scenario(scenario, **kw)
    return run
