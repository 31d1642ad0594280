"""Studies on a real Dask cluster: ``dask scheduler`` and ``dask worker`` as OS processes of
their own (as root each in a network namespace of the netns harness, on 198.18.0.0/24; on
loopback otherwise), a worker SIGKILLed mid-study, and the embedded cluster of the scripts.

Every result is compared with the same study run here, in order (:class:`SerialRunner`): bit
for bit (JSON floats round-trip exactly). Every process started is stopped, and checked gone.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from helpers import PY, REPO, script_command

from hdd_bringup import netns
from hdd_studies.montecarlo.runs import MonteCarloConfig
from hdd_studies.montecarlo.study import run_montecarlo

DASK = str(Path(PY).with_name('dask'))
CLIENT = REPO / 'tests' / 'helpers' / 'dask_client.py'
COMPENSATORS = ('linear', 'paper-sim', 'dob-section5')
STUDY = MonteCarloConfig(compensators=COMPENSATORS, runs=4, chunk_drives=1, seed=11)
PORT = 8786


@pytest.fixture(scope='module')
def local_result() -> dict:
    """The study of :data:`STUDY` here, in order, as its JSON reads back."""
    return json.loads(json.dumps(run_montecarlo(STUDY)))


def _same_result(res: dict, ref: dict) -> None:
    for key in ('values', 'unstable', 'summary'):
        assert res[key] == ref[key], key


def _spawn(argv: list[str], log: Path) -> subprocess.Popen:
    """``argv`` in a session of its own, its output to ``log`` (read while it runs)."""
    with log.open('w') as f:
        return subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, cwd=REPO,
                                start_new_session=True, text=True)


def _wait_for(log: Path, text: str, proc: subprocess.Popen, timeout_s: float = 90.0) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out = log.read_text(errors='replace') if log.exists() else ''
        if text in out:
            return out
        assert proc.poll() is None, f'{proc.args[:4]} ended (code {proc.returncode}): {out}'
        time.sleep(0.05)
    raise AssertionError(f'{proc.args[:4]} did not log {text!r} within {timeout_s} s')


def _end(procs: list[subprocess.Popen]) -> None:
    """SIGTERM every process's group, SIGKILL what is left after 20 s; check them gone."""
    for p in procs:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=20)
    for p in procs:  # nothing of its session is left (a child may take a moment to end)
        end = time.monotonic() + 20
        while _group_alive(p.pid):
            if time.monotonic() > end:
                left = subprocess.run(['ps', '-o', 'pid,args', '-g', str(p.pid)],
                                      capture_output=True, text=True).stdout
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                raise AssertionError(f'processes of {p.args[:3]} left behind:\n{left}')
            time.sleep(0.05)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _worker(address: str, name: str, host: str | None = None) -> list[str]:
    # No nanny: the worker is the process started here (a SIGKILL ends it, nothing respawns).
    return [DASK, 'worker', address, '--name', name, '--nthreads', '1', '--no-nanny',
            '--no-dashboard', *(['--host', host] if host else [])]


@pytest.mark.graph
@pytest.mark.slow
def test_studies_through_separate_scheduler_and_workers_equal_the_local_run(
        tmp_path, local_result):
    """A scheduler and two workers as OS processes (as root each in a network namespace, the
    clients in a fourth). First ``montecarlo.py --scheduler``; then a client that SIGKILLs
    worker w1 while it holds a task of the study: a retry on w2, the same bits."""
    use_netns = netns.unavailable() is None
    out = tmp_path / 'mc.json'
    study = script_command('montecarlo.py', '--compensators', ','.join(COMPENSATORS),
                           '--runs', str(STUDY.runs), '--chunk', '2', '--seed',
                           str(STUDY.seed), '--json', str(out), '--no-figures', '--quiet')
    procs: list[subprocess.Popen] = []
    net = netns.NetnsHosts(hosts=('sched', 'w1', 'w2', 'client')) if use_netns else None
    with net if net is not None else contextlib.nullcontext():
        def wrap(host, argv):
            return net.wrap(host, argv) if net is not None else argv

        try:
            if net is not None:
                host = {h: net.address(h) for h in ('sched', 'w1', 'w2')}
                sched_argv = [DASK, 'scheduler', '--host', host['sched'], '--port', str(PORT),
                              '--no-dashboard']
            else:
                host = {h: '127.0.0.1' for h in ('sched', 'w1', 'w2')}
                sched_argv = [DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                              '--no-dashboard']
            slog = tmp_path / 'scheduler.log'
            procs.append(_spawn(wrap('sched', sched_argv), slog))
            address = _wait_for(slog, 'Scheduler at:', procs[0]).split(
                'Scheduler at:', 1)[1].split()[0]
            assert address.startswith(f'tcp://{host["sched"]}:')
            for w in ('w1', 'w2'):
                procs.append(_spawn(wrap(w, _worker(address, w, host[w])),
                                    tmp_path / f'{w}.log'))
            for w, p in zip(('w1', 'w2'), procs[1:], strict=True):
                _wait_for(tmp_path / f'{w}.log', 'Registered to:', p)
            r = subprocess.run(wrap('client', [*study, '--scheduler', address]), cwd=REPO,
                               capture_output=True, text=True, timeout=300)
            assert r.returncode == 0, r.stderr
            res = json.loads(out.read_text())
            _same_result(res, local_result)
            assert res['workers'] == 2
            # the same study again, w1 SIGKILLed while it holds one of its tasks
            killed = tmp_path / 'killed.json'
            r = subprocess.run(wrap('client', [PY, str(CLIENT), address, 'w1',
                                               str(procs[1].pid), str(killed), str(STUDY.runs),
                                               str(STUDY.seed), ','.join(COMPENSATORS)]),
                               cwd=REPO, capture_output=True, text=True, timeout=300)
            assert r.returncode == 0, r.stderr
            assert procs[1].wait(timeout=20) == -signal.SIGKILL
            res = json.loads(killed.read_text())
            assert res['killed_holding'] and res['workers_left'] == ['w2']
            _same_result(res, local_result)
        finally:
            _end(procs)
    if net is not None:
        assert net.leftovers() == []


@pytest.mark.graph
def test_the_script_runs_on_an_embedded_cluster_it_stops(tmp_path, local_result):
    out = tmp_path / 'mc.json'
    proc = subprocess.Popen(
        script_command('montecarlo.py', '--compensators', ','.join(COMPENSATORS),
                       '--runs', str(STUDY.runs), '--seed', str(STUDY.seed), '--workers', '1',
                       '--json', str(out), '--out', str(tmp_path / 'figs')),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        _end([proc])  # also: no process of its session (the cluster's workers) is left
    assert proc.returncode == 0, stderr
    assert 'cluster: embedded Dask cluster, 1 worker process;' in stderr
    _same_result(json.loads(out.read_text()), local_result)
    assert 'linear: unstable 0.0%' in stdout
    assert len(list((tmp_path / 'figs').glob('montecarlo_section5_*.png'))) == 3
