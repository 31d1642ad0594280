"""A Dask nanny preload (``dask worker ADDRESS --preload-nanny hdd_studies.worker_env``): the
worker processes get this host's BLAS and OpenMP thread settings as any other process here.

A Dask nanny caps OMP_NUM_THREADS, MKL_NUM_THREADS and OPENBLAS_NUM_THREADS at 1 in its
workers by default (``distributed.nanny.pre-spawn-environ``). LAPACK's results can depend on
the thread count in their last bits (an eigen-decomposition of the design maps does), so a
study's figures computed by such a worker could differ from the same computation in a plain
process. With this preload the workers see the nanny's own values (unset stays unset), and a
study on the cluster gives the bits of the study run here. Used by the embedded cluster of
:func:`hdd_studies.cluster.study_cluster` too.
"""

from __future__ import annotations

import os

THREAD_VARIABLES = ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS')


def dask_setup(nanny) -> None:
    """Give the nanny's workers this process's thread variables ('' where unset: the default)."""
    for name in THREAD_VARIABLES:
        value = os.environ.get(name, '')
        nanny.pre_spawn_env[name] = value
        nanny.env[name] = value
