"""A study client for tests/graph/test_dask_cluster.py, run as a process (inside the client's
network namespace when the cluster's processes are in namespaces of their own).

``python dask_client.py ADDRESS VICTIM_NAME VICTIM_PID OUT.json RUNS SEED COMPENSATORS``:
runs the Monte Carlo study on the cluster of ADDRESS and SIGKILLs the process VICTIM_PID (the
worker named VICTIM_NAME; pids are global across network namespaces) as soon as the scheduler
shows it processing a task of the study; writes the result JSON and exits 0, or exits 1 with
one line if the study ended before the worker could be killed.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time


def main(argv: list[str]) -> int:
    from distributed import Client

    from hdd_studies.cluster import DaskRunner
    from hdd_studies.montecarlo.runs import MonteCarloConfig
    from hdd_studies.montecarlo.study import run_montecarlo

    address, victim, pid, out, runs, seed, comps = argv
    cfg = MonteCarloConfig(compensators=tuple(comps.split(',')), runs=int(runs),
                           chunk_drives=1, seed=int(seed))
    with Client(address, timeout=30, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=90)
        box: dict = {}

        def study() -> None:
            try:
                box['res'] = run_montecarlo(cfg, DaskRunner(client, address))
            except BaseException as exc:  # noqa: BLE001 - reported below
                box['exc'] = exc

        th = threading.Thread(target=study)
        th.start()
        killed_with = None
        while th.is_alive() and killed_with is None:
            names = {a: w['name'] for a, w in client.scheduler_info()['workers'].items()}
            busy = [k for a, ks in client.processing().items() if names.get(a) == victim
                    for k in ks if str(k).startswith('montecarlo-')]
            if busy:
                os.kill(int(pid), signal.SIGKILL)
                killed_with = busy
            time.sleep(0.01)
        th.join()
        if 'exc' in box:
            print(f'dask_client: the study failed: {box["exc"]!r}', file=sys.stderr)
            return 1
        if killed_with is None:
            print('dask_client: the study ended before the worker was killed', file=sys.stderr)
            return 1
        res = box['res']
        res['killed_holding'] = [str(k) for k in killed_with]
        res['workers_left'] = sorted(w['name']
                                     for w in client.scheduler_info()['workers'].values())
    with open(out, 'w') as f:
        json.dump(res, f)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
