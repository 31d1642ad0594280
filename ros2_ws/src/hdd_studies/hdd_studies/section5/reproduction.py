"""The Section 5 study: nominal, uncompensated and NN-compensated steps of 0.1, 0.5, 1.0 um.

The runner is a function argument so the same study, table and figures come from the
in-process loop or from the ROS graph.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from hdd_common.scenario import StepScenario

AMPLITUDES_UM = (0.1, 0.5, 1.0)

# case name -> (disturbance, nn)
CASES = {
    'nominal': ('none', 'off'),
    'uncompensated': ('full', 'off'),
    'nn': ('full', 'paper-sim'),
}

# What Section 5.2 states, and the acceptance bands of the reproduction.
PAPER_STATEMENTS = {
    'nominal': 'f_V = 0: overshoot about 0.6, settling about 2 ms',
    'uncompensated': 'full f_V, no NN: settling more than 3 ms',
    'nn': '3-node NN: settling about 2 ms recovered, overshoot generally below 0.6',
}
BANDS = {
    'nominal': 'overshoot 0.55-0.65, settling 1.8-2.6 ms',
    'uncompensated': 'settling >= 3.0 ms',
    'nn': 'settling <= 2.3 ms, overshoot <= nominal',
}


@dataclass(frozen=True)
class StudyRun:
    """One run of the study: its case, scenario, metrics and trace."""

    case: str
    scenario: StepScenario
    metrics: dict
    trace: object


Runner = Callable[[StepScenario], tuple[dict, object]]


def study_scenarios(amplitudes: Iterable[float] = AMPLITUDES_UM,
                    duration_s: float = 0.06) -> list[tuple[str, StepScenario]]:
    """The (case, scenario) list of the study, nominal/uncompensated/nn per amplitude."""
    out = []
    for a in amplitudes:
        for case, (dist, nn) in CASES.items():
            out.append((case, StepScenario(amplitude_um=a, disturbance=dist, nn=nn,
                                           duration_s=duration_s)))
    return out


def inprocess_runner(scenario: StepScenario) -> tuple[dict, object]:
    """Run a scenario with the in-process loop; return (metrics, trace)."""
    from hdd_studies.section5.loop import simulate, trace_metrics

    tr = simulate(scenario)
    return trace_metrics(tr, scenario), tr


def check_claims(runs: list[StudyRun]) -> dict[float, dict[str, bool]]:
    """Whether each case of each amplitude lies in its acceptance band (see :data:`BANDS`)."""
    by = {(r.scenario.amplitude_um, r.case): r.metrics for r in runs}
    out: dict[float, dict[str, bool]] = {}
    for a in sorted({r.scenario.amplitude_um for r in runs}):
        nom, unc, nn = by[(a, 'nominal')], by[(a, 'uncompensated')], by[(a, 'nn')]
        out[a] = {
            'nominal': (0.55 <= nom['overshoot'] <= 0.65
                        and 1.8e-3 <= nom['settling_time_s'] <= 2.6e-3),
            'uncompensated': unc['settling_time_s'] >= 3.0e-3,
            'nn': nn['settling_time_s'] <= 2.3e-3 and nn['overshoot'] <= nom['overshoot'],
        }
    return out


def _ms(v: float) -> str:
    return 'not settled' if math.isinf(v) else f'{v * 1e3:.2f}'


def write_report(runs: list[StudyRun], out_dir: Path, title: str, how: str,
                 figures: dict[float, str]) -> Path:
    """Write ``report.md`` and ``metrics.json`` of the study into ``out_dir``."""
    verdict = check_claims(runs)
    lines = [f'# {title}', '', how, '',
             '| step (um) | case | settling (ms) | overshoot | steady-state error (um) | '
             'paper (Section 5.2) | band | in band |',
             '|---|---|---|---|---|---|---|---|']
    for r in runs:
        a, m = r.scenario.amplitude_um, r.metrics
        ok = 'yes' if verdict[a][r.case] else '**no**'
        lines.append(f'| {a:g} | {r.case} | {_ms(m["settling_time_s"])} | '
                     f'{m["overshoot"]:.3f} | {m["steady_state_error_um"]:+.5f} | '
                     f'{PAPER_STATEMENTS[r.case]} | {BANDS[r.case]} | {ok} |')
    lines += ['', 'Settling: 2 % band about the step; overshoot: fraction of the step height; '
              'steady-state error: mean of y - d over the last 10 % of the run.', '']
    for a, fig in figures.items():
        lines += [f'## {a:g} um step', '', f'![{a:g} um step]({fig})', '']
    path = out_dir / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    (out_dir / 'metrics.json').write_text(json.dumps(
        [{'case': r.case, 'amplitude_um': r.scenario.amplitude_um,
          'disturbance': r.scenario.disturbance, 'nn': r.scenario.nn, **r.metrics}
         for r in runs], indent=2) + '\n')
    return path


def run_study(out_dir: Path, runner: Runner = inprocess_runner,
              amplitudes: Iterable[float] = AMPLITUDES_UM, progress=print,
              title: str = 'Section 5 reproduction', how: str = '',
              cluster=None) -> list[StudyRun]:
    """Run every case of the study with ``runner``, write figures and the report.

    With a ``cluster`` (:mod:`hdd_studies.cluster`) every scenario is one task of it, all
    submitted at once (``runner`` must then be a picklable function, such as
    :func:`inprocess_runner`); the results are those of ``runner`` here, bit for bit.
    """
    from hdd_studies.plots import Curve, step_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    todo = study_scenarios(amplitudes)
    results = (cluster.map(runner, [(sc,) for _, sc in todo], label='section5-study')
               if cluster is not None else None)
    runs = []
    for i, (case, sc) in enumerate(todo, 1):
        metrics, trace = results[i - 1] if results is not None else runner(sc)
        runs.append(StudyRun(case, sc, metrics, trace))
        progress(f'[{i}/{len(todo)}] {sc.amplitude_um:g} um {case}: settling '
                 f'{_ms(metrics["settling_time_s"])} ms, overshoot {metrics["overshoot"]:.3f}')
    figures = {}
    for a in amplitudes:
        name = f'step_{a:g}um.png'
        step_figure([Curve(r.trace, r.scenario) for r in runs if r.scenario.amplitude_um == a],
                    out_dir / name, title=f'{a:g} um step, PID (13) with and without the NN')
        figures[a] = name
    write_report(runs, out_dir, title, how, figures)
    return runs


def gamma_sweep(central_gammas: Iterable[float], ratio: float = 0.3,
                amplitudes: Iterable[float] = AMPLITUDES_UM) -> list[dict]:
    """Section 5 NN runs for a range of adaptation gains.

    Parameters
    ----------
    central_gammas : iterable of float
        Gamma of the central node (V/um per sample); the two off-centre nodes get
        ``ratio`` times that (Table 1's ratio of outer to central learning rates is 60/200).
    ratio : float
        Off-centre to central gain ratio.
    amplitudes : iterable of float
        Step heights in um.

    Returns
    -------
    list of dict
        One row per (gamma, amplitude) with the step metrics and the peak |w|.
    """
    from dataclasses import replace

    import numpy as np

    from hdd_nn.rbf import NonFiniteError, named_config
    from hdd_studies.section5.loop import simulate, trace_metrics

    base = named_config('paper-sim')
    rows = []
    for g in central_gammas:
        gam = tuple(g if (cy == 0.0 and cdy == 0.0) else ratio * g
                    for cy, cdy in zip(base.centers_y_um, base.centers_dy_um, strict=True))
        cfg = replace(base, gamma=gam)
        for a in amplitudes:
            sc = StepScenario(amplitude_um=a, disturbance='full', nn='paper-sim')
            try:
                tr = simulate(sc, nn_config=cfg)
                m = trace_metrics(tr, sc)
                m['max_abs_weight_v'] = float(np.max(np.abs(tr.weights)))
            except NonFiniteError as exc:
                m = {'settling_time_s': math.inf, 'overshoot': math.inf,
                     'steady_state_error_um': math.nan, 'error': str(exc)}
            rows.append({'gamma_central': g, 'gamma': gam, 'amplitude_um': a, **m})
    return rows
