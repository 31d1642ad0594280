"""Where the studies' batches run: in this process, or on a Dask cluster (``dask.distributed``).

A study hands its work to a *runner* as a list of tasks, each a pure function of picklable
arguments (a study configuration and a chunk of runs: an engine call), and gets the results
back in the order of the tasks:

* :class:`SerialRunner` runs them here, one after the other (the default of the library
  functions, and of the tests);
* :class:`DaskRunner` submits them to a ``distributed.Client``: the embedded
  ``LocalCluster`` of :func:`study_cluster` (one single-threaded worker process per core of
  this machine, started and stopped with the study), or an existing cluster whose scheduler
  ``--scheduler ADDRESS`` or the environment variable :data:`SCHEDULER_ENV` names (workers on
  any number of hosts, each with this package installed; docs/deployment.md).

A task's result depends on its arguments only (every run's seed is derived from the run's
index, never from a worker), so the results are the same whatever the number of workers; a
worker that dies mid-study (its process killed) costs the scheduler a retry of its tasks on
another worker, not the study. No ROS imports.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ['SCHEDULER_ENV', 'WORKER_PRELOAD', 'ClusterError', 'DaskRunner', 'SerialRunner',
           'add_cluster_arguments',
           'cluster_of', 'machine_workers', 'study_cluster']

SCHEDULER_ENV = 'HDD_SERVO_SCHEDULER'
"""Environment variable naming the scheduler of an existing cluster (``--scheduler`` wins)."""

WORKER_PRELOAD = 'hdd_studies.worker_env'
"""The nanny preload every worker of a study runs with (``dask worker --preload-nanny``): BLAS
threads as in any process of its host, so that the figures are the bits of a run here."""

CONNECT_TIMEOUT_S = 10.0
"""How long a client tries to reach a named scheduler before giving up, s."""

Progress = Callable[[int, int], None]


class ClusterError(RuntimeError):
    """The cluster cannot be used (an unreachable scheduler, no workers); one line."""


def machine_workers() -> int:
    """Worker processes of the embedded cluster: one per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


class SerialRunner:
    """Tasks run in this process, in order (no cluster)."""

    workers = 1
    description = 'in this process'

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, label: str = '',
            progress: Progress | None = None) -> list:
        """``[fn(*args) for args in tasks]``, reporting ``progress(done, total)``."""
        out = []
        for i, args in enumerate(tasks, 1):
            out.append(fn(*args))
            if progress is not None:
                progress(i, len(tasks))
        return out


class DaskRunner:
    """Tasks submitted to a ``distributed.Client``; results gathered in task order.

    Parameters
    ----------
    client : distributed.Client
    description : str
        What the client is connected to (for the line the scripts print).
    """

    def __init__(self, client, description: str = '') -> None:
        self.client = client
        self.description = description
        self._lock = threading.Lock()
        self._batch = 0

    @property
    def workers(self) -> int:
        """Workers the scheduler knows now (at least 1)."""
        return max(1, len(self.client.scheduler_info().get('workers', {})))

    def map(self, fn: Callable[..., Any], tasks: Sequence[tuple], *, label: str = '',
            progress: Progress | None = None) -> list:
        """Submit ``fn(*args)`` for every ``args`` of ``tasks``; their results, in order.

        A task that raises raises here (the remaining ones are cancelled); a worker lost
        mid-task has its tasks rerun elsewhere by the scheduler.
        """
        from distributed import as_completed

        if not tasks:
            return []
        with self._lock:  # several study threads may submit at once: keys stay unique
            self._batch += 1
            tag = f'{label or getattr(fn, "__name__", "task")}-{os.getpid()}-{self._batch}'
        futures = [self.client.submit(fn, *args, key=f'{tag}-{i}', pure=False)
                   for i, args in enumerate(tasks)]
        try:
            for done, _ in enumerate(as_completed(futures, loop=self.client.loop), 1):
                if progress is not None:
                    progress(done, len(futures))
            return self.client.gather(futures)
        finally:
            self.client.cancel(futures)


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec('bokeh') is not None


def _dashboard(client) -> str | None:
    """The dashboard's address, if it runs: Dask serves its pages only where ``bokeh`` is
    installed (on the scheduler's host), though it names a link either way."""
    try:
        if not client.run_on_scheduler(_has_bokeh):
            return None
        link = client.dashboard_link
    except Exception:  # noqa: BLE001 - no dashboard (disabled, or the scheduler refuses run)
        return None
    return link or None


@contextlib.contextmanager
def study_cluster(scheduler: str | None = None, workers: int | None = None, *,
                  stream=None, quiet: bool = False) -> Iterator[DaskRunner]:
    """A :class:`DaskRunner` for one study: an existing cluster's or an embedded one's.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); default the environment's
        :data:`SCHEDULER_ENV`; neither: an embedded ``LocalCluster`` of ``workers`` worker
        processes (default :func:`machine_workers`), one thread each, stopped on exit.
    workers : int, optional
        Size of the embedded cluster (ignored with a scheduler).
    stream : file, optional
        Where the line naming the cluster (and its dashboard, if it runs) goes; default stderr.
    quiet : bool
        No such line.

    Raises
    ------
    ClusterError
        The scheduler cannot be reached within :data:`CONNECT_TIMEOUT_S`, or an embedded
        cluster cannot start (one line).
    """
    from distributed import Client, LocalCluster

    stream = stream if stream is not None else sys.stderr
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    cluster = client = None
    # distributed logs every connection and worker event at INFO: one line of ours instead.
    logging.getLogger('distributed').setLevel(logging.WARNING)
    try:
        if address is not None:
            try:
                client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ClusterError(f'cannot reach the Dask scheduler at {address!r}: {why}') \
                    from None
            where = f'Dask scheduler {address}'
        else:
            n = workers if workers is not None else machine_workers()
            try:
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address=':0', silence_logs=logging.WARNING,
                                       preload_nanny=[WORKER_PRELOAD])
                client = Client(cluster, set_as_default=False)
            except (OSError, TimeoutError, RuntimeError) as exc:
                raise ClusterError(f'cannot start the embedded Dask cluster: {exc}') from None
            where = f'embedded Dask cluster, {n} worker process{"es" if n != 1 else ""}'
        runner = DaskRunner(client, where)
        if not quiet:
            link = _dashboard(client)
            print(f'cluster: {where}; ' + (f'dashboard {link}' if link else 'no dashboard')
                  + f' ({runner.workers} worker{"s" if runner.workers != 1 else ""} now)',
                  file=stream, flush=True)
        yield runner
    finally:
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def add_cluster_arguments(p) -> None:
    """``--scheduler ADDRESS`` and ``--workers N`` of every study script."""
    from hdd_common.cli import integer

    p.add_argument('--scheduler', metavar='ADDRESS', default=None,
                   help='run the batches on the Dask cluster of this scheduler '
                        f'(tcp://host:8786; default ${SCHEDULER_ENV}, else an embedded cluster '
                        'of this machine, started and stopped with the study)')
    p.add_argument('--workers', type=integer('--workers', 1), default=None, metavar='N',
                   help=f'worker processes of the embedded cluster (default one per core: '
                        f'{machine_workers()}; ignored with --scheduler)')


@contextlib.contextmanager
def cluster_of(args, prog: str, **kw) -> Iterator[DaskRunner]:
    """The block of a study script: :func:`study_cluster` of its ``--scheduler`` /
    ``--workers``; a :class:`ClusterError` or Ctrl-C inside ends the script with one line
    (exit 1, or 130) after the cluster has been stopped (:func:`hdd_common.cli.exit_on_failure`).
    """
    from hdd_common.cli import exit_on_failure

    with exit_on_failure(prog, (ClusterError,),
                         interrupted='interrupted; the cluster was stopped'), \
            study_cluster(getattr(args, 'scheduler', None), getattr(args, 'workers', None),
                          **kw) as runner:
        yield runner
