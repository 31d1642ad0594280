"""Metrics and the paper's Figs. 3-4 from recorded bags, every run labelled from its
announcements.

``scripts/analyze.py BAG... [--json PATH] [--plot DIR]`` (console script ``analyze_bags``):
reads each bag (:func:`hdd_bag.bag.read_bag`) and labels it from what its nodes announced
(plant model, scenario, controller kind, NN configuration name, number of nodes l and Gamma,
or off). What it computes depends on the run:

* a run of a plant model whose analysis is ``'step'`` (:class:`hdd_common.registry.PlantPart`;
  the Section 5 VCM's): the step metrics of :func:`hdd_studies.section5.loop.trace_metrics`
  (what ``run_graph.py`` and ``simulate.py`` print);
* a run of a ``'spinstand'`` model (the Section 6 stand's): the position error e = y - d and,
  for a sine demand, the first-harmonic error rejection over the whole periods of the second
  half of the run (:mod:`hdd_studies.spinstand.measure`), for a step demand the step metrics;
* an open-loop NN replay (``'replay'``, ``replay.py --drive nn``): what that run is, max
  |u_NL - recorded u_NL| and max |f_hat - recorded f_hat| against its source bag, the samples
  and the NN configuration driven -- never step metrics, since its y is the source run's.

A bag whose recording (or drive) failed, status ``error``, or that holds no run is refused
with one line. Per step height one figure (:func:`hdd_studies.plots.step_figure`, the analogue
of the paper's Figs. 3 and 4); several bags overlay; spin-stand runs are not drawn there. The
Section 5 study through the graph and its bags is :mod:`hdd_studies.section5.graph_study`.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from hdd_bag import bag as hbag
from hdd_common import registry
from hdd_common import topics as tp
from hdd_common.describe import scenario_line
from hdd_common.scenario import StepScenario
from hdd_studies.plots import (
    CASE_LABEL,
    TRANSIENT_MS,
    Curve,
    case_of,
    step_figure,
)


class AnalysisError(ValueError):
    """A bag the analysis refuses (one line naming the bag and why)."""


def is_open_loop(rec: hbag.RecordedRun) -> bool:
    """Whether a bag is an open-loop NN replay (``replay.py --drive nn``, ``plant_model
    'replay'``): its y is another run's, not a response to its own u_NL."""
    return rec.open_loop


def check_analysable(rec: hbag.RecordedRun) -> None:
    """Refuse a bag that holds no run or whose recording (or replay drive) failed.

    Raises
    ------
    AnalysisError
        One line naming the bag and the reason.
    """
    status = rec.run.get('status', 'unknown')
    if rec.scenario is None:
        raise AnalysisError(f'{rec.path}: the bag holds no run (status {status!r}); '
                            'not analysed')
    if status == 'error':
        what = 'the open-loop replay' if rec.open_loop else 'the recording'
        why = (rec.run.get('extra') or {}).get('error')
        raise AnalysisError(f'{rec.path}: {what} failed (status {status!r}'
                            + (f': {why}' if why else '') + '); not analysed')
    if not rec.messages.get(tp.MEASUREMENT.name):
        raise AnalysisError(f'{rec.path}: the bag holds no sample of its run (status '
                            f'{status!r}, 0 measurements); not analysed')


def nn_label(nn_config: dict | None) -> str:
    """``nn NAME (summary)`` of a recorded add-on configuration (for the RBF ``l=L, Gamma
    [...], law LAW``), ``nn off`` without one."""
    return 'nn off' if nn_config is None else 'nn ' + registry.config_label(nn_config)


def scenario_label(rec: hbag.RecordedRun) -> str:
    """The run's demand and disturbances as announced."""
    return scenario_line(rec.scenario)


def run_label(rec: hbag.RecordedRun) -> str:
    """Everything a run is, from its announcements: model, scenario, controller, NN."""
    if rec.open_loop:
        d = rec.scenario_dict
        return (f"open-loop NN replay of {d.get('replay_of')} (run {d.get('source_run_id')}, "
                f"{d.get('source_plant_model')}), {nn_label(rec.nn_config_dict)}")
    ctrl = (rec.controller or {}).get('kind', 'unknown controller')
    return (f'{rec.plant_model}, {scenario_label(rec)}, {ctrl} controller, '
            f'{nn_label(rec.nn_config_dict)}')


def spinstand_metrics(trace, sc) -> dict:
    """Position error e = y - d of a spin-stand run, and what its demand measures.

    Always ``error_rms_um``, ``error_3sigma_um`` (about the mean), ``error_max_abs_um`` and
    ``steps``. Sine: ``error_rejection_db`` = 20 log10(|E| / A), E the first harmonic of e
    (:func:`hdd_studies.spinstand.measure.first_harmonic`) over the whole periods in the second
    half of the run (from rest, the first half is the transient; NaN if no whole period
    fits), and that window. Step: the step metrics of :func:`hdd_common.metrics.step_metrics`.
    (The same as ``run_graph.py --spinstand`` prints.)
    """
    from hdd_common.metrics import step_metrics
    from hdd_studies.spinstand.measure import error_rejection_db, first_harmonic, sigma3

    e = trace.y - trace.d
    n = e.size
    out: dict = {'steps': n, 'error_rms_um': float(np.sqrt(np.mean(e * e))),
                 'error_3sigma_um': sigma3(e), 'error_max_abs_um': float(np.max(np.abs(e)))}
    if sc.demand == 'sine':
        period = 1.0 / (sc.frequency_hz * sc.ts_s)  # samples per period
        m = math.floor((n - n // 2) / period)
        if m >= 1:
            size = round(m * period)
            k0 = n - size
            er = error_rejection_db(first_harmonic(e[k0:], sc.frequency_hz, sc.ts_s, k0),
                                    sc.amplitude_um)
            out.update(error_rejection_db=float(er), error_rejection_window=[k0, n],
                       error_rejection_periods=m)
        else:
            out.update(error_rejection_db=math.nan, error_rejection_window=None,
                       error_rejection_periods=0)
    elif sc.demand == 'step':
        out.update(step_metrics(trace.t, trace.y, sc.amplitude_um,
                                round(sc.step_time_s / sc.ts_s) * sc.ts_s))
    return out


def open_loop_metrics(rec: hbag.RecordedRun) -> dict:
    """What an open-loop NN replay is: samples, and max |u_NL - recorded u_NL| and max
    |f_hat - recorded f_hat| against the source bag (read again if it is still there, else
    the values the drive stored, ``compared: 'stored'``)."""
    from hdd_bag.replay import compare_with_source

    d = rec.scenario_dict
    extra = rec.run.get('extra') or {}
    src_path = Path(d.get('replay_of') or extra.get('replay_of') or '')
    out = {'steps': int(rec.run.get('samples', 0)), 'source_bag': str(src_path),
           'source_run_id': d.get('source_run_id')}
    du, dfh, how = extra.get('max_abs_du_v'), extra.get('max_abs_dfhat_v'), 'stored'
    if (src_path / 'metadata.yaml').is_file():
        src = hbag.read_bag(src_path, topics=[tp.U_NN.name, tp.NN_STATE.name])
        if src.run_id == d.get('source_run_id'):
            tr = rec.trace
            du, dfh = compare_with_source(src, tr.u_nn, tr.f_hat)
            how = 'source bag'
    out.update(max_abs_du_v=du, max_abs_dfhat_v=dfh, compared=how)
    return out


def bag_metrics(rec: hbag.RecordedRun) -> dict:
    """Metrics of a recorded run (what they are depends on the run, see the module notes)
    plus where they come from.

    Returns
    -------
    dict
        ``kind`` (``'step'``, ``'spinstand'`` or ``'open_loop'``); for a Section 5 run
        :func:`hdd_studies.section5.loop.trace_metrics` (``settling_time_s``, ``overshoot``,
        ``steady_state_error_um``, ``steps``); for a spin-stand run
        :func:`spinstand_metrics`; for an open-loop replay :func:`open_loop_metrics`; and
        ``bag``, ``label``, ``run_id``, ``plant_model``, ``case``, ``status``, ``controller``
        (kind), the ``scenario`` and ``nn_config``; for Section 5 runs the scenario fields
        too.

    Raises
    ------
    AnalysisError
        See :func:`check_analysable`.
    """
    from hdd_studies.section5.loop import trace_metrics

    check_analysable(rec)
    sc = rec.scenario
    if rec.open_loop:
        m = open_loop_metrics(rec)
        m['kind'] = 'open_loop'
    elif registry.plant(rec.plant_model).analysis == 'spinstand':
        m = spinstand_metrics(rec.complete_trace, sc)
        m['kind'] = 'spinstand'
    else:  # the samples whose every message is in the bag, as the run's status counts them
        m = trace_metrics(rec.complete_trace, sc)
        m['kind'] = 'step'
        m.update(amplitude_um=sc.amplitude_um, disturbance=sc.disturbance, nn=sc.nn,
                 duration_s=sc.duration_s, ts_s=sc.ts_s, step_time_s=sc.step_time_s)
    m.update(bag=str(rec.path), label=run_label(rec), run_id=rec.run_id,
             plant_model=rec.plant_model, case=case_of(sc),
             status=rec.run.get('status', 'unknown'),
             controller=(rec.controller or {}).get('kind'), scenario=rec.scenario_dict,
             nn_config=rec.nn_config_dict)
    return m


def _figure_runs(runs: Iterable[hbag.RecordedRun]) -> list[hbag.RecordedRun]:
    """The runs Figs. 3/4 show: Section 5 runs and open-loop replays of them."""
    return [r for r in runs if isinstance(r.scenario, StepScenario)]


def _by_amplitude(runs: Iterable[hbag.RecordedRun]) -> dict[float, list[hbag.RecordedRun]]:
    out: dict[float, list[hbag.RecordedRun]] = {}
    for r in runs:
        out.setdefault(r.scenario.amplitude_um, []).append(r)
    return dict(sorted(out.items()))


def bag_curves(runs: Sequence[hbag.RecordedRun]) -> list[Curve]:
    """The figure's curves of bags: a run's legend names its bag where two runs share a case;
    an open-loop replay adds only its add-on's curves."""
    cases = [case_of(r.scenario) for r in runs]
    return [Curve(r.trace, r.scenario, open_loop=is_open_loop(r),
                  label=(f'{CASE_LABEL[c]} [{r.path.name}]' if cases.count(c) > 1 else ''))
            for r, c in zip(runs, cases, strict=True)]


def plot_step_figure(runs: Sequence[hbag.RecordedRun], path: str | Path,
                     transient_ms: float = TRANSIENT_MS, title: str | None = None) -> Path:
    """The step figure (:func:`hdd_studies.plots.step_figure`) of :func:`bag_curves`.

    Parameters
    ----------
    runs : sequence of RecordedRun
        Bags to overlay, normally of one step height.
    path : path-like
        Figure to write.
    transient_ms : float
        Span of the zoomed panels after the step, ms.
    title : str, optional
        Figure title (default: the step heights).
    """
    return step_figure(bag_curves(runs), path, title=title, transient_ms=transient_ms)


def plot_bags(runs: Sequence[hbag.RecordedRun], out_dir: str | Path,
              transient_ms: float = TRANSIENT_MS) -> dict[float, str]:
    """One :func:`plot_step_figure` per step height into ``out_dir`` (Section 5 runs and
    open-loop replays of them; spin-stand runs are left out).

    Returns
    -------
    dict
        Step height (um) -> file name (``step_<A>um.png``) inside ``out_dir``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = {}
    for a, group in _by_amplitude(_figure_runs(runs)).items():
        name = f'step_{a:g}um.png'
        plot_step_figure(group, out / name, transient_ms)
        names[a] = name
    return names


def analyze(paths: Sequence[str | Path], reader: str = 'rosbags'
            ) -> tuple[list[hbag.RecordedRun], list[dict]]:
    """Read bags and compute their metrics: ``(runs, metrics)`` in the given order."""
    read = hbag.read_bag if reader == 'rosbags' else hbag.read_bag_mcap
    runs = [read(p) for p in paths]
    return runs, [bag_metrics(r) for r in runs]


# --------------------------------------------------------------------------------------------
# the Section 5 study from bags
# --------------------------------------------------------------------------------------------

def format_spinstand(m: dict) -> str:
    """One human-readable line of :func:`spinstand_metrics`."""
    from hdd_studies.section5.cli import format_metrics

    parts = [f"error rms {m['error_rms_um'] * 1e3:.2f} nm, "
             f"3 sigma {m['error_3sigma_um'] * 1e3:.2f} nm"]
    if m.get('error_rejection_periods'):
        parts.append(f"error rejection {m['error_rejection_db']:.2f} dB (last "
                     f"{m['error_rejection_periods']} periods)")
    if 'settling_time_s' in m:
        parts.append(format_metrics(m).rsplit(', ', 1)[0])
    return ', '.join(parts) + f", {m['steps']} samples"


def _line(m: dict) -> str:
    """One line of :func:`bag_metrics`: the label, then what was measured."""
    from hdd_studies.section5.cli import format_metrics

    head = f'{m["bag"]}: {m["label"]} [{m["status"]}]'
    if m['kind'] == 'open_loop':
        du, dfh = m['max_abs_du_v'], m['max_abs_dfhat_v']
        cmp = ('no NN in the source run' if du is None else
               f'max |u_NL - recorded u_NL| = {du:.3g} V, max |f_hat - recorded f_hat| = '
               f'{dfh:.3g} V ({m["compared"]})')
        return f'{head}: open loop, {m["steps"]} samples, {cmp}'
    if m['kind'] == 'spinstand':
        return f'{head}: {format_spinstand(m)}'
    return f'{head}: {format_metrics(m)}'


def main(argv: list[str] | None = None) -> int:
    """``analyze.py BAG... [--json PATH] [--plot DIR]``; returns the exit code."""
    from hdd_common.cli import OneLineParser

    p = OneLineParser(prog='analyze.py', description='Metrics (step metrics, spin-stand error '
                      'rejection, open-loop replay comparison) and Figs. 3-4 analogues from '
                      'rosbag2 MCAP bags of servo runs, each run labelled from its '
                      'announcements.')
    p.add_argument('bags', nargs='+', type=Path, metavar='BAG', help='bag directories')
    p.add_argument('--json', type=Path, metavar='PATH', help='write the metrics as JSON')
    p.add_argument('--plot', type=Path, metavar='DIR',
                   help='write one figure per step height (step_<A>um.png) into DIR')
    p.add_argument('--window', type=float, default=TRANSIENT_MS, metavar='MS',
                   help='span of the zoomed panels after the step in ms (default '
                        f'{TRANSIENT_MS:g}; the right-hand panels show the whole run)')
    p.add_argument('--reader', choices=('rosbags', 'mcap'), default='rosbags',
                   help='bag reader: rosbags AnyReader (default) or mcap + mcap-ros2-support')
    args = p.parse_args(argv)
    for b in args.bags:  # unfinished, missing, empty, truncated: one line, exit 2
        try:
            hbag.check_bag(b)
        except hbag.BagReadError as exc:
            p.error(str(exc))
    if args.json is not None and not args.json.absolute().parent.is_dir():
        p.error(f'--json: directory {str(args.json.parent)!r} does not exist')
    if not math.isfinite(args.window) or args.window <= 0:
        p.error(f'--window must be a positive number of ms, got {args.window!r}')
    try:
        runs, metrics = analyze(args.bags, args.reader)
    except AnalysisError as exc:
        sys.stderr.write(f'analyze.py: error: {exc}\n')
        return 1
    except hbag.BagReadError as exc:
        p.error(str(exc))
    except (ValueError, KeyError) as exc:
        sys.stderr.write(f'analyze.py: error: {" ".join(str(exc).split())}\n')
        return 1
    for m in metrics:
        print(_line(m))
    for r in runs:
        for problem in hbag.check_run(r):
            print(f'{r.path}: warning: {problem}', file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps(metrics, indent=2, allow_nan=True) + '\n')
    if args.plot is not None:
        for r in (r for r in runs if not isinstance(r.scenario, StepScenario)):
            print(f'{r.path}: not drawn (Figs. 3/4 show Section 5 steps)', file=sys.stderr)
        names = plot_bags(runs, args.plot, args.window)
        for a, n in names.items():
            print(f'figure: {args.plot / n} ({a:g} um)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
