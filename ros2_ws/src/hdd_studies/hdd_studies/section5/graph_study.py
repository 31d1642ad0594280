"""The Section 5 study through the ROS 2 graph: every run recorded, every figure and number
read back from its bag (what ``make demo`` runs; ``docs/reproduction.md``).

:func:`run_recorded` runs one scenario on the graph with a recorder; :func:`bag_runner` adapts
it so that :func:`hdd_studies.section5.reproduction.run_study` takes every run's metrics and
trace from its bag; :func:`report_from_bags` turns the nine bags into ``report.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from hdd_bag import bag as hbag
from hdd_common.scenario import StepScenario
from hdd_lockstep import pairing
from hdd_studies.analysis import bag_metrics, plot_bags
from hdd_studies.plots import TRANSIENT_MS, case_of


def study_runs_from_bags(paths: Iterable[str | Path]) -> list:
    """:class:`~hdd_studies.section5.reproduction.StudyRun` of each bag (case from its scenario,
    metrics and trace from its content)."""
    from hdd_studies.section5.reproduction import StudyRun

    out = []
    for p in paths:
        rec = hbag.read_bag(p)
        m = bag_metrics(rec)
        metrics = {k: m[k] for k in ('settling_time_s', 'overshoot', 'steady_state_error_um',
                                     'steps')}
        metrics['bag'] = m['bag']
        out.append(StudyRun(case_of(rec.scenario), rec.scenario, metrics, rec.trace))
    return out


def report_from_bags(paths: Sequence[str | Path], out_dir: str | Path, *,
                     title: str = 'Section 5 reproduction through the ROS 2 graph',
                     how: str = '', transient_ms: float = TRANSIENT_MS) -> Path:
    """``report.md``, ``metrics.json`` and the Fig. 3/4 PNGs of the study's bags.

    Parameters
    ----------
    paths : sequence of path-like
        The bags: nominal, uncompensated and nn for every step height.
    out_dir : path-like
        Report directory (created).
    title, how : str
        Report heading and the paragraph saying how the runs were made.
    transient_ms : float
        Span of the figures' zoomed panels after the step, ms.

    Returns
    -------
    Path
        The report file.
    """
    from hdd_studies.section5.reproduction import write_report

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = study_runs_from_bags(paths)
    figures = plot_bags([hbag.read_bag(p) for p in paths], out, transient_ms)
    bag_note = ('Every number and figure is computed from the recorded rosbag2 MCAP bags: '
                + ', '.join(f'`{p}`' for p in paths) + '.')
    return write_report(runs, out, title, (how + '\n\n' + bag_note).strip(), figures)


def bag_runner(run_graph: Callable[[StepScenario, Path], object], bag_dir: str | Path,
               name: Callable[[StepScenario], str] | None = None):
    """A :data:`~hdd_studies.section5.reproduction.Runner` that runs each scenario through the
    graph with a recorder and returns the metrics and trace read back from its bag.

    Parameters
    ----------
    run_graph : callable
        ``run_graph(scenario, bag_path)`` runs the graph with the recorder writing
        ``bag_path`` and raises if the run failed (its return value is ignored).
    bag_dir : path-like
        Directory of the bags (created).
    name : callable, optional
        Bag directory name of a scenario (default :func:`bag_name`).

    Returns
    -------
    callable
        ``runner(scenario) -> (metrics, trace)``; ``runner.bags`` lists the bags written.
    """
    bag_dir = Path(bag_dir)
    name = name or bag_name

    def runner(scenario: StepScenario):
        bag_dir.mkdir(parents=True, exist_ok=True)
        path = bag_dir / name(scenario)
        run_graph(scenario, path)
        rec = hbag.read_bag(path)
        problems = hbag.check_run(rec)
        if rec.run.get('status') != 'complete' or problems:
            raise RuntimeError(f'bag {path}: run {rec.run.get("status")!r}; '
                               + '; '.join(problems))
        m = bag_metrics(rec)
        runner.bags.append(path)
        return {k: m[k] for k in ('settling_time_s', 'overshoot', 'steady_state_error_um',
                                  'steps')}, rec.trace

    runner.bags = []
    return runner


def run_recorded(scenario, bag_path: str | Path, *, nn_config=None,
                 recorder_timeout_s: float | None = None, run_id: str | None = None,
                 run_token: str | None = None, namespace: str = '', **graph_kw):
    """Run one scenario through the ROS graph with the recorder writing ``bag_path``.

    The plant waits for the recorder (``wait_for_recorder``), so the bag holds every sample.
    The recorder joins the run by its id and records what the nodes announce; the scenario
    (and ``nn_config``) are passed to it as expectations, so an orchestration mistake ends
    the run before step 0 instead of recording another run than intended.

    Parameters
    ----------
    scenario : StepScenario or SpinStandScenario
        The run.
    bag_path : path-like
        New bag directory (refused with :class:`hdd_bag.bag.BagPathError` if it exists,
        before any process starts).
    nn_config : RbfConfig, optional
        The NN configuration the NN node must announce, if not ``named_config(scenario.nn)``
        (the NN node itself is configured by :func:`hdd_bringup.scenario_run.run_scenario`).
    recorder_timeout_s : float, optional
        The recorder's own give-up time (default the node's, 30 s).
    run_id : str, optional
        The run's id (default a fresh one), given to every node and the recorder.
    run_token : str, optional
        The run token that pairs every node and the recorder (default a fresh one;
        :mod:`hdd_lockstep.pairing`).
    namespace : str
        The namespace of the whole graph, recorder included ('' : the root).
    **graph_kw
        Passed to :func:`hdd_bringup.scenario_run.run_scenario` (``timeout_s``, ``log_dir``, ...).

    Returns
    -------
    hdd_bringup.scenario_run.GraphRun
        As :func:`~hdd_bringup.scenario_run.run_scenario` (trace from the plant's wire record).

    Raises
    ------
    hdd_bringup.graph.GraphError
        If any process failed (the bag is finalised all the same).
    """
    from hdd_bag.recorder_node import recorder_command
    from hdd_bringup.scenario_run import run_scenario
    from hdd_common.describe import new_run_id

    path = hbag.check_new_bag_path(bag_path)
    run_id = run_id or new_run_id()
    token = pairing.new_token() if run_token is None else run_token
    rec = recorder_command(path, scenario, nn_config, run_id=run_id,
                           timeout_s=recorder_timeout_s, run_token=token, namespace=namespace)
    return run_scenario(scenario, extra=[('recorder', rec)], wait_for_recorder=True,
                        run_id=run_id, run_token=token, namespace=namespace, **graph_kw)


def graph_bag_runner(bag_dir: str | Path, **graph_kw):
    """:func:`bag_runner` over :func:`run_recorded`: a
    :data:`~hdd_studies.section5.reproduction.Runner` that runs every scenario through the
    graph, records it into ``bag_dir`` and returns the metrics and trace read back from the bag."""
    return bag_runner(lambda sc, path: run_recorded(sc, path, **graph_kw), bag_dir)


def run_study_from_graph(out_dir: str | Path = 'results/sim_study',
                         bag_dir: str | Path | None = None, *,
                         amplitudes: Iterable[float] | None = None,
                         progress: Callable[[str], None] = print, **graph_kw) -> Path:
    """The Section 5 study end to end through the ROS graph, from the bags.

    Runs nominal, uncompensated and NN-compensated for each step height through the graph
    with the recorder (:func:`run_recorded`), then writes ``report.md``, ``metrics.json`` and
    the Fig. 3/4 PNGs from the bags alone (:func:`report_from_bags`).

    Parameters
    ----------
    out_dir : path-like
        Report directory.
    bag_dir : path-like, optional
        Directory of the run's bags; must not exist (default
        ``bags/sim_study_<YYYYmmdd-HHMMSS>``).
    amplitudes : iterable of float, optional
        Step heights (default the paper's 0.1, 0.5, 1.0 um).
    progress : callable
        Gets one line per run.
    **graph_kw
        Passed to :func:`hdd_bringup.scenario_run.run_scenario`.

    Returns
    -------
    Path
        The report file.
    """
    import time as _time

    from hdd_studies.section5.reproduction import AMPLITUDES_UM, study_scenarios

    if bag_dir is None:
        bag_dir = Path('bags') / _time.strftime('sim_study_%Y%m%d-%H%M%S')
    bag_dir = Path(bag_dir)
    if bag_dir.exists():
        raise hbag.BagPathError(f'bag directory {str(bag_dir)!r} exists already; refusing to '
                                'overwrite it')
    todo = study_scenarios(tuple(amplitudes) if amplitudes is not None else AMPLITUDES_UM)
    paths = []
    t0 = _time.perf_counter()
    for i, (case, sc) in enumerate(todo, 1):
        bag_dir.mkdir(parents=True, exist_ok=True)
        path = bag_dir / bag_name(sc)
        t1 = _time.perf_counter()
        run_recorded(sc, path, **graph_kw)
        m = bag_metrics(hbag.read_bag(path))
        ts = m['settling_time_s']
        progress(f'[{i}/{len(todo)}] {sc.amplitude_um:g} um {case}: settling '
                 f'{"not settled" if math.isinf(ts) else f"{ts * 1e3:.2f} ms"}, overshoot '
                 f'{m["overshoot"]:.3f} ({_time.perf_counter() - t1:.1f} s, bag {path})')
        paths.append(path)
    how = (f'Runs: the ROS 2 graph (plant, controller and NN nodes as separate processes, '
           f'lockstep over reliable topics), each run recorded by the recorder node into a '
           f'rosbag2 MCAP bag in `{bag_dir}`; {len(todo)} runs in '
           f'{_time.perf_counter() - t0:.0f} s.')
    return report_from_bags(paths, out_dir, how=how)


def bag_name(scenario: StepScenario) -> str:
    """Default bag name of a study run, e.g. ``step_0.5um_nn`` (see :func:`case_of`)."""
    return f'step_{scenario.amplitude_um:g}um_{case_of(scenario)}'


# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------
