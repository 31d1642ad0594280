"""The study runner without a cluster process: tasks in order, and the one-line errors of an
unreachable scheduler (named by --scheduler or the environment)."""

from __future__ import annotations

import socket

import pytest

from hdd_studies import cluster
from hdd_studies.montecarlo.cli import build_parser, run


@pytest.fixture
def dead_address(monkeypatch) -> str:
    """A loopback port nobody listens on, and a short connect timeout."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    monkeypatch.setattr(cluster, 'CONNECT_TIMEOUT_S', 0.5)
    return f'tcp://127.0.0.1:{port}'


def test_serial_runner_keeps_the_order_and_reports_progress():
    seen = []
    out = cluster.SerialRunner().map(pow, [(2, 3), (3, 2), (5, 0)],
                                     progress=lambda d, n: seen.append((d, n)))
    assert out == [8, 9, 1] and seen == [(1, 3), (2, 3), (3, 3)]


def test_an_unreachable_scheduler_is_one_line(dead_address, monkeypatch):
    with pytest.raises(cluster.ClusterError, match='cannot reach the Dask scheduler at') as e, \
            cluster.study_cluster(dead_address, quiet=True):
        pass
    assert dead_address in str(e.value) and '\n' not in str(e.value)
    monkeypatch.setenv(cluster.SCHEDULER_ENV, dead_address)
    with pytest.raises(cluster.ClusterError, match=dead_address), \
            cluster.study_cluster(quiet=True):
        pass


def test_a_script_with_an_unreachable_scheduler_exits_1_with_one_line(dead_address, tmp_path,
                                                                      capsys):
    p = build_parser('')
    args = p.parse_args(['--runs', '1', '--scheduler', dead_address, '--no-figures',
                         '--quiet', '--out', str(tmp_path / 'out')])
    with pytest.raises(SystemExit) as e:
        run(p, args)
    assert e.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith('montecarlo.py: error: cannot reach the Dask scheduler')
    with pytest.raises(SystemExit) as e:
        p.parse_args(['--workers', '0'])
    assert e.value.code == 2
    assert "--workers must be >= 1, got '0'" in capsys.readouterr().err


def test_the_baseline_comparison_takes_the_scheduler_flag_too(dead_address, tmp_path, capsys):
    from hdd_studies.baselines.cli import build_parser as baselines_parser
    from hdd_studies.baselines.cli import run as baselines_run

    p = baselines_parser('')
    args = p.parse_args(['--loop', 'section5', '--quick', '--quiet', '--scheduler',
                         dead_address, '--out', str(tmp_path / 'out')])
    with pytest.raises(SystemExit) as e:
        baselines_run(p, args)
    assert e.value.code == 1
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert err[-1].startswith('baselines.py: error: cannot reach the Dask scheduler'), err
    assert not (tmp_path / 'out' / 'baselines_section5.md').exists()
