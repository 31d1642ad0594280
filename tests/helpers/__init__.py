"""Helpers of the test suite: paths, starting and stopping processes, test peers.

Importable from every test folder as ``helpers`` (``tests/`` is on ``sys.path``: its
``conftest.py`` puts it there). The ROS fakes (a plant driving the lockstep against a recorder
process, a listener) are :mod:`helpers.fakes`; the peer processes :mod:`helpers.lockstep_peers`
(started by path, :func:`peer_command`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
"""The repository root."""
TESTS = REPO / 'tests'
PY = sys.executable
PEERS = Path(__file__).resolve().parent / 'lockstep_peers.py'


def script_command(name: str, *args: str) -> list[str]:
    """argv of ``scripts/<name>``."""
    return [sys.executable, str(REPO / 'scripts' / name), *args]


def peer_command(*args: str) -> list[str]:
    """argv of a test peer (fault injector, fake recorder) of :mod:`helpers.lockstep_peers`."""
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


def start_gated(graph, names, pfile: Path) -> list[tuple[Path, subprocess.Popen]]:
    """Start nodes of ``graph`` (names of ``hdd_bringup.graph.NODES``, parameter file
    ``pfile``) that import their modules now and run once :func:`open_gates` says so."""
    from hdd_bringup.graph import NODES, node_command

    gated = []
    for name in names:
        gate = graph.log_dir / f'{name}.go'
        gated.append((gate, graph.start(name, gated_command(
            node_command(*NODES[name], params_files=[pfile]), gate))))
    return gated


def open_gates(gated: list[tuple[Path, subprocess.Popen]]) -> None:
    """Let the nodes of :func:`start_gated` run, once each has imported its module."""
    for gate, proc in gated:
        wait_for_file(gate.with_suffix('.imported'), proc)
    for gate, _ in gated:
        gate.touch()


def wait_for_file(path: Path, proc, timeout: float = 120.0) -> None:
    """Wait until ``path`` exists (``proc``, a Popen, must not end meanwhile)."""
    end = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, f'{proc.args[:3]} ended (code {proc.returncode})'
        assert time.monotonic() < end, f'no {path} within {timeout} s'
        time.sleep(0.02)


def wait_for_log(graph, name: str, text: str, timeout_s: float = 120.0) -> None:
    """Wait until process ``name`` of ``graph`` has written ``text`` to its stderr log; fail if
    it ends first or ``timeout_s`` passes."""
    path = graph.log_dir / f'{name}.err'
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors='replace'):
            return
        assert name in graph.running(), f'{name} ended before logging {text!r}'
        time.sleep(0.02)
    raise AssertionError(f'{name} did not log {text!r} within {timeout_s} s')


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


@contextlib.contextmanager
def private_domain() -> Iterator[int]:
    """Reserve a unique ROS domain id and export it, localhost discovery only (replay's own
    :func:`hdd_bag.replay.replay_domain`)."""
    from hdd_bag.replay import replay_domain

    with replay_domain() as did:
        yield did


def start(argv: list[str], **kw) -> subprocess.Popen:
    """Start a process in its own process group, output captured."""
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, cwd=REPO, **kw)


def stop(proc: subprocess.Popen, timeout: float = 30.0) -> tuple[int, str, str]:
    """Wait for ``proc`` (SIGINT, then SIGKILL, if it does not end); return rc and output."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
    return proc.returncode, out, err


def invalid_lines(err: str, who: str = 'recorder') -> list[str]:
    """The ``<who>: invalid ...`` lines of a process's stderr (its log lines left out)."""
    return [ln for ln in err.splitlines() if ln.startswith(f'{who}: invalid')]
