"""Studies on a real Dask cluster: ``dask scheduler`` and ``dask worker`` as OS processes of
their own (as root each in a network namespace of the netns harness, on 198.18.0.0/24; on
loopback otherwise), the embedded cluster of the scripts, and a worker SIGKILLed mid-study.

Every result is compared with the same study run here, in order (:class:`SerialRunner`): bit
for bit (JSON floats round-trip exactly). Every process started is stopped, and checked gone.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from helpers import PY, REPO, script_command

from hdd_bringup import netns
from hdd_studies.cluster import DaskRunner
from hdd_studies.montecarlo.runs import MonteCarloConfig
from hdd_studies.montecarlo.study import run_montecarlo

DASK = str(Path(PY).with_name('dask'))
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
def test_a_study_through_separate_scheduler_and_workers_equals_the_local_run(
        tmp_path, local_result):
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
                address = f'tcp://{host["sched"]}:{PORT}'
                sched_argv = [DASK, 'scheduler', '--host', host['sched'], '--port', str(PORT),
                              '--no-dashboard']
            else:
                host = {'w1': '127.0.0.1', 'w2': '127.0.0.1'}
                sfile = tmp_path / 'scheduler.json'
                sched_argv = [DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                              '--no-dashboard', '--scheduler-file', str(sfile)]
            slog = tmp_path / 'scheduler.log'
            procs.append(_spawn(wrap('sched', sched_argv), slog))
            text = _wait_for(slog, 'Scheduler at:', procs[0])
            if net is None:
                address = text.split('Scheduler at:', 1)[1].split()[0]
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
            if net is not None:  # the study really crossed the emulated network
                assert address.startswith('tcp://198.18.')
        finally:
            _end(procs)
    if net is not None:
        assert net.leftovers() == []


@pytest.mark.graph
def test_a_worker_killed_mid_study_costs_a_retry_not_the_study(tmp_path, local_result):
    from distributed import Client

    sfile = tmp_path / 'scheduler.json'
    procs = [_spawn([DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                     '--no-dashboard', '--scheduler-file', str(sfile)],
                    tmp_path / 'scheduler.log')]
    try:
        text = _wait_for(tmp_path / 'scheduler.log', 'Scheduler at:', procs[0])
        address = text.split('Scheduler at:', 1)[1].split()[0]
        for w in ('w1', 'w2'):
            procs.append(_spawn(_worker(address, w), tmp_path / f'{w}.log'))
        with Client(address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=90)
            runner = DaskRunner(client, address)
            box: dict = {}

            def study():
                try:
                    box['res'] = run_montecarlo(STUDY, runner)
                except BaseException as exc:  # noqa: BLE001 - reported below
                    box['exc'] = exc

            th = threading.Thread(target=study)
            th.start()
            # SIGKILL w1 while it has a task of the study
            names = {}
            end = time.monotonic() + 120
            while True:
                assert th.is_alive(), f'the study ended before a worker was killed: {box}'
                assert time.monotonic() < end, 'w1 never got a task'
                names = {a: i['name'] for a, i in client.scheduler_info()['workers'].items()}
                busy = [k for a, ks in client.processing().items() if names.get(a) == 'w1'
                        for k in ks if str(k).startswith('montecarlo-section5')]
                if busy:
                    break
                time.sleep(0.01)
            os.kill(procs[1].pid, signal.SIGKILL)
            assert procs[1].wait(timeout=20) == -signal.SIGKILL
            th.join(timeout=300)
            assert not th.is_alive()
            assert 'exc' not in box, box.get('exc')
            _same_result(json.loads(json.dumps(box['res'])), local_result)
            left = [i['name'] for i in client.scheduler_info()['workers'].values()]
            assert left == ['w2']
    finally:
        _end(procs)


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
