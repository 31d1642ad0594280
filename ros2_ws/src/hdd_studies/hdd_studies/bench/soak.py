"""The soak of the benchmark (``scripts/bench.py --soak``): the memory of every node over one
long graph run, and its trace against the in-process run.
"""

from __future__ import annotations

import time
from pathlib import Path

from hdd_bringup.graph import GraphError, NodeGraph
from hdd_common.scenario import StepScenario
from hdd_studies.section5.loop import simulate

__all__ = ['SOAK_RSS_TARGET_MB', 'soak']

SOAK_RSS_TARGET_MB = 5.0


def _rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def soak(n: int, poll_s: float = 0.5) -> dict:
    """Memory of every node over one long graph run (``--soak``).

    Samples each node's resident set every ``poll_s`` from step 0 (the plant's log line) to
    the end, and reports per node the growth from 10 % to 100 % of the loop's wall time, and
    whether the plant's trace (``.npz``, streamed) equals the in-process run bit for bit.
    """
    import numpy as np

    from hdd_bringup.scenario_run import load_trace, scenario_parameters
    from hdd_common.params_yaml import write_params_file

    sc = StepScenario(nn='paper-sim', duration_s=n * 1e-4, ts_s=1e-4)
    with NodeGraph() as g:
        trace = g.log_dir / 'trace.npz'
        params = scenario_parameters(sc, trace_path=trace, record_weights=True)
        pfile = write_params_file(g.log_dir / 'params.yaml', params)
        for name in params:
            g.start_node(name, params_files=[pfile])
        series: dict[str, list[tuple[float, int]]] = {name: [] for name in params}
        t_start = None
        err = g.log_dir / 'plant.err'
        while g.running() == list(params) or 'plant' in g.running():
            now = time.monotonic()
            if t_start is None and err.exists() and 'step 0' in err.read_text():
                t_start = now
            if t_start is not None:
                for name in params:
                    rss = _rss_kb(g.pid(name))
                    if rss is not None:
                        series[name].append((now, rss))
            if any(c not in (None, 0) for c in (p.popen.poll() for p in g._procs.values())):
                break
            time.sleep(poll_s)
        result = g.wait(timeout_s=120)
        if not result.ok or t_start is None:
            raise GraphError('soak run failed:\n' + result.describe(), result)
        tr, summary = load_trace(trace)
    t_end = max(t for pts in series.values() for t, _ in pts)
    growth = {}
    for name, pts in series.items():
        at10 = next(r for t, r in pts if t >= t_start + 0.1 * (t_end - t_start))
        growth[name] = (pts[-1][1] - at10) / 1024.0
    ref = simulate(sc)
    equal = all(np.array_equal(getattr(tr, c), getattr(ref, c))
                for c in ('y', 'u_linear', 'u_nn', 'f_hat', 'f_true')) and np.array_equal(
        tr.weights, ref.weights)
    return {'soak_samples': n, 'soak_rss_growth_mb': growth,
            'soak_rss_mb_at_end': {k: v[-1][1] / 1024.0 for k, v in series.items()},
            'soak_trace_equals_inprocess': bool(equal), 'soak_step_us': summary['step_us']}
