"""Compile the studies' kernels into their on-disk cache: ``python -m hdd_studies.warm_kernels``
(``make venv`` runs it, so that no test or study process of a new checkout pays the compile
time). Apart from :mod:`hdd_studies.engine` because it runs the loops that import that module.
"""

from __future__ import annotations

import os

from hdd_common import jit
from hdd_studies import engine

__all__ = ['warm']


def warm() -> str:
    """Compile the kernels into the cache by running each loop's kernels once, briefly, as
    the studies call them (the in-process loop; Section 5 and Section 6 batches with disk
    disturbances, group-mean weights and progress calls); the one line to print."""
    if not jit.AVAILABLE:
        return engine.describe('python')
    import time

    import numpy as np

    from hdd_common.scenario import StepScenario
    from hdd_studies.section5.loop import simulate
    from hdd_studies.spinstand.loops import batched_runs

    t0 = time.perf_counter()
    simulate(StepScenario(nn='rbf', duration_s=0.003), engine='compiled')
    os.environ[engine.ENV] = 'compiled'
    for loop in ('section5', 'section6'):
        batched_runs(loop, ['rbf', None], [1, 2], np.zeros((2, 20)),
                     record=('y', 'u_linear', 'weights'), weight_groups=[0, 0],
                     progress=lambda k, n: None)
        batched_runs(loop, ['rbf', None], [1, 2], np.zeros((2, 20)), record=('y',))
    where = jit.CACHE_DIR or 'nowhere (no writable cache directory)'
    took = time.perf_counter() - t0
    return f'kernels ready (compiled or loaded) in {took:.1f} s, cached in {where}'


if __name__ == '__main__':
    print(warm())
