"""Analysis from bags: metrics equal to the run's, labels from the announcements, spin-stand
error rejection, open-loop replays reported as such, refused bags, Figs. 3-4 analogues, the
study report."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from helpers import PY, start, stop

from hdd_bag import bag as hbag
from hdd_common.metrics import step_metrics
from hdd_common.scenario import StepScenario
from hdd_nn.rbf import named_config, resolve_config
from hdd_plant.spinstand import SpinStandScenario
from hdd_studies import analysis
from hdd_studies.section5 import graph_study
from hdd_studies.section5.loop import simulate, trace_metrics
from hdd_studies.section5.reproduction import CASES, run_study
from hdd_studies.spinstand.loops import stepwise_run
from hdd_studies.spinstand.measure import error_rejection_db, first_harmonic

ANALYZE = [PY, 'scripts/analyze.py']
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def _bag(path, sc):
    tr = simulate(sc)
    hbag.write_trace_bag(path, tr, sc, resolve_config(sc.nn))
    return tr


@pytest.fixture(scope='module')
def study_bags(tmp_path_factory):
    """nominal / uncompensated / nn bags of two step heights (30 ms runs)."""
    d = tmp_path_factory.mktemp('study')
    out = {}
    for a in (0.1, 1.0):
        for case, (dist, nn) in CASES.items():
            sc = StepScenario(amplitude_um=a, disturbance=dist, nn=nn, duration_s=0.03)
            p = d / graph_study.bag_name(sc)
            out[(a, case)] = (p, sc, _bag(p, sc))
    return out


def test_case_and_bag_names():
    assert analysis.case_of(StepScenario(disturbance='none')) == 'nominal'
    assert analysis.case_of(StepScenario(disturbance='friction')) == 'uncompensated'
    assert analysis.case_of(StepScenario(nn='paper-sim')) == 'nn'
    assert graph_study.bag_name(StepScenario(amplitude_um=0.5, nn='paper-sim')) == 'step_0.5um_nn'


@pytest.mark.parametrize('reader', ['rosbags', 'mcap'])
def test_metrics_are_the_runs_metrics(study_bags, reader):
    paths = [p for p, _, _ in study_bags.values()]
    runs, metrics = analysis.analyze(paths, reader)
    for (p, sc, tr), m in zip(study_bags.values(), metrics, strict=True):
        ref = trace_metrics(tr, sc)
        assert {k: m[k] for k in ref} == ref
        assert m['bag'] == str(p) and m['case'] == analysis.case_of(sc)
        assert m['status'] == 'complete'


@pytest.mark.graph
def test_cli_prints_metrics_writes_json_and_figures(study_bags, tmp_path):
    paths = [str(p) for p, _, _ in study_bags.values()]
    rc, out, err = stop(start([*ANALYZE, *paths, '--json', str(tmp_path / 'm.json'),
                               '--plot', str(tmp_path / 'fig')]), 120)
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == len(paths) + 2  # a metrics line per bag, a figure line per height
    got = json.loads((tmp_path / 'm.json').read_text())
    for (_p, sc, tr), m in zip(study_bags.values(), got, strict=True):
        ref = trace_metrics(tr, sc)
        for k, v in ref.items():
            assert m[k] == v or (math.isinf(v) and math.isinf(m[k]))
    for name in ('step_0.1um.png', 'step_1um.png'):
        data = (tmp_path / 'fig' / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 20_000


def test_every_run_is_labelled_from_its_announcements(study_bags):
    p, sc, _ = study_bags[(1.0, 'nn')]
    m = analysis.bag_metrics(hbag.read_bag(p))
    g = named_config('paper-sim').gamma
    assert m['label'] == ('peng, step 1 um at 1 ms, disturbance full, pid controller, nn '
                          f'paper-sim (l=3, Gamma [{g[0]:g}, {g[1]:g}, {g[2]:g}], law descent)')
    assert m['kind'] == 'step' and m['controller'] == 'pid' and m['plant_model'] == 'peng'
    p, sc, _ = study_bags[(0.1, 'nominal')]
    m = analysis.bag_metrics(hbag.read_bag(p))
    assert m['label'].endswith('disturbance none, pid controller, nn off')


@pytest.fixture(scope='module')
def spin_bags(tmp_path_factory):
    """A spin-stand sine run with a Table 2 set and a spin-stand step run."""
    d = tmp_path_factory.mktemp('spin')
    sine = SpinStandScenario(demand='sine', frequency_hz=500.0, duration_s=0.01,
                             nn='table2-node5', seed=3)
    step = SpinStandScenario(demand='step', amplitude_um=0.1, step_time_s=0.001,
                             duration_s=0.01, seed=1)
    out = {}
    for name, sc in (('sine', sine), ('step', step)):
        tr = stepwise_run('section6', sc)
        cfg = named_config(sc.nn) if sc.nn != 'off' else None
        hbag.write_trace_bag(d / name, tr, sc, cfg)
        out[name] = (d / name, sc, tr)
    return out


def test_a_spinstand_sine_run_gives_its_error_rejection(spin_bags):
    p, sc, tr = spin_bags['sine']
    m = analysis.bag_metrics(hbag.read_bag(p))
    assert m['kind'] == 'spinstand' and 'settling_time_s' not in m
    n = sc.n_steps  # 330 samples, 5 whole periods in the second half
    period = 1.0 / (sc.frequency_hz * sc.ts_s)
    periods = int((n - n // 2) // period)
    k0 = n - round(periods * period)
    e = tr.y - tr.d
    want = float(error_rejection_db(first_harmonic(e[k0:], sc.frequency_hz, sc.ts_s, k0),
                                    sc.amplitude_um))
    assert m['error_rejection_db'] == want and m['error_rejection_periods'] == periods
    assert m['error_rejection_window'] == [k0, n]
    assert m['label'].startswith('spinstand, sine 0.2 um at 500 Hz, disturbance full (torque), '
                                 'disk rro, windage, noise, seed 3, section6 controller, nn '
                                 'table2-node5 (l=1, ')


def test_a_spinstand_step_run_gives_its_step_metrics(spin_bags):
    p, sc, tr = spin_bags['step']
    m = analysis.bag_metrics(hbag.read_bag_mcap(p))
    want = step_metrics(tr.t, tr.y, sc.amplitude_um, sc.step_time_s)
    assert {k: m[k] for k in want} == pytest.approx(want, rel=0, abs=1e-9)
    assert 'error_rejection_db' not in m and m['label'].endswith('nn off')


@pytest.mark.graph
def test_cli_on_spinstand_bags(spin_bags, tmp_path):
    paths = [str(p) for p, _, _ in spin_bags.values()]
    rc, out, err = stop(start([*ANALYZE, *paths, '--json', str(tmp_path / 'm.json'),
                               '--plot', str(tmp_path / 'fig')]), 120)
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 2
    assert 'error rejection' in lines[0] and 'settling' in lines[1]
    assert err.count('not drawn') == 2
    got = json.loads((tmp_path / 'm.json').read_text())
    assert [m['scenario']['plant_model'] for m in got] == ['spinstand', 'spinstand']


@pytest.mark.graph
def test_bags_without_a_run_or_of_a_failed_recording_are_refused(tmp_path):
    with hbag.RunBagWriter(tmp_path / 'empty') as w:
        w.close('timeout')
    sc = StepScenario(duration_s=0.002)
    _, desc = hbag.describe_run(sc)
    with hbag.RunBagWriter(tmp_path / 'failed', desc) as w:
        w.extra['error'] = 'boom'
        w.close('error')
    for name, text in (('empty', "the bag holds no run (status 'timeout')"),
                       ('failed', "the recording failed (status 'error': boom)")):
        rc, out, err = stop(start([*ANALYZE, str(tmp_path / name)]), 60)
        assert rc == 1 and out == ''
        lines = err.strip().splitlines()
        assert lines == [f'analyze.py: error: {tmp_path / name}: {text}; not analysed'], err


@pytest.mark.graph
def test_an_open_loop_replay_is_reported_as_one(study_bags, tmp_path):
    """A replay.py --drive bag: what that run is (the source, the NN driven, max |u_NL -
    recorded u_NL| against the source bag), never the source's step metrics."""
    from hdd_nn.rbf import RbfCompensator

    src, sc, tr = study_bags[(1.0, 'nn')]
    out = tmp_path / 'drive'
    rc, _, err = stop(start([PY, 'scripts/replay.py', str(src), '--drive', 'nn', '--out',
                             str(out), '--config-json', '{"gamma": [0.03, 0.03, 0.02]}']), 180)
    assert rc == 0, err
    cfg = dataclasses.replace(named_config('paper-sim'), gamma=(0.03, 0.03, 0.02),
                              name='custom')
    nn = RbfCompensator(cfg)
    nn.reset()
    u = np.array([nn.update(y, d)[0] for y, d in zip(tr.y, tr.d, strict=True)])
    rc, text, err = stop(start([*ANALYZE, str(out), str(src), '--json',
                                str(tmp_path / 'm.json'), '--plot', str(tmp_path / 'fig')]), 120)
    assert rc == 0, err
    drive_line, src_line = text.strip().splitlines()[:2]
    assert drive_line.startswith(f'{out}: open-loop NN replay of {src} (run in-process, peng), '
                                 'nn custom (l=3, Gamma [0.03, 0.03, 0.02], law descent)')
    assert ': open loop, 300 samples, max |u_NL - recorded u_NL| = ' in drive_line
    assert '(source bag)' in drive_line
    assert 'settling' not in drive_line and 'overshoot' not in drive_line
    assert 'settling' in src_line
    m = json.loads((tmp_path / 'm.json').read_text())[0]
    assert m['kind'] == 'open_loop' and m['steps'] == 300 and m['compared'] == 'source bag'
    assert 'settling_time_s' not in m and m['plant_model'] == 'replay'
    assert m['max_abs_du_v'] == pytest.approx(float(np.max(np.abs(u - tr.u_nn))), abs=1e-12)
    assert m['nn_config']['gamma'] == [0.03, 0.03, 0.02]
    assert (tmp_path / 'fig' / 'step_1um.png').read_bytes().startswith(PNG_MAGIC)


@pytest.mark.slow
def test_several_bags_of_one_case_overlay(study_bags, tmp_path):
    p, sc, _ = study_bags[(1.0, 'nn')]
    other = tmp_path / 'nn_again'
    _bag(other, StepScenario(amplitude_um=1.0, nn='paper-sim', duration_s=0.03))
    runs = [hbag.read_bag(p), hbag.read_bag(other), hbag.read_bag(study_bags[(1.0,
                                                                              'nominal')][0])]
    labels = [c.name for c in analysis.bag_curves(runs)]
    assert labels == [f'NN-compensated [{p.name}]', 'NN-compensated [nn_again]',
                      'nominal (f_V = 0)']
    out = analysis.plot_step_figure(runs, tmp_path / 'overlay.png', transient_ms=2.0)
    assert out.read_bytes().startswith(PNG_MAGIC)


@pytest.mark.slow
def test_report_from_bags(study_bags, tmp_path):
    paths = [p for p, _, _ in study_bags.values()]
    report = graph_study.report_from_bags(paths, tmp_path / 'rep', how='Test runs.')
    text = report.read_text()
    assert 'Test runs.' in text and 'rosbag2 MCAP bags' in text
    assert text.count('| 0.1 |') == 3 and text.count('| 1 |') == 3
    assert '![1 um step](step_1um.png)' in text
    assert (tmp_path / 'rep' / 'step_0.1um.png').read_bytes().startswith(PNG_MAGIC)
    rows = json.loads((tmp_path / 'rep' / 'metrics.json').read_text())
    assert len(rows) == 6


@pytest.mark.slow
def test_bag_runner_feeds_the_study_from_bags(tmp_path):
    """reproduction.run_study over bag_runner: metrics and traces come from the bags."""
    written = []

    def fake_graph(sc, path):  # stands in for run_recorded: writes the bag of the run
        _bag(path, sc)
        written.append(path)

    runner = graph_study.bag_runner(fake_graph, tmp_path / 'bags')
    runs = run_study(tmp_path / 'out', runner=runner, amplitudes=(0.5,), progress=lambda s: None)
    assert [p.name for p in runner.bags] == ['step_0.5um_nominal', 'step_0.5um_uncompensated',
                                             'step_0.5um_nn']
    assert runner.bags == written
    for r in runs:
        ref = simulate(r.scenario)
        np.testing.assert_array_equal(r.trace.y, ref.y)
        assert r.metrics == trace_metrics(ref, r.scenario)
    assert (tmp_path / 'out' / 'report.md').is_file()


def test_bag_runner_refuses_an_incomplete_bag(tmp_path):
    def broken(sc, path):
        with hbag.RunBagWriter(path, hbag.describe_run(sc)[1]) as w:
            w.close('interrupted')

    runner = graph_study.bag_runner(broken, tmp_path / 'bags')
    with pytest.raises(RuntimeError, match="'interrupted'"):
        runner(StepScenario(duration_s=0.01))


@pytest.mark.graph
def test_study_through_the_graph_one_step_height(tmp_path):
    """run_study_from_graph end to end (one step height, 30 ms runs): the demo's path."""
    lines = []
    report = graph_study.run_study_from_graph(tmp_path / 'out', tmp_path / 'bags',
                                           amplitudes=(0.5,), progress=lines.append)
    assert len(lines) == 3 and all('bag ' in ln for ln in lines)
    bags = sorted(p.name for p in (tmp_path / 'bags').iterdir())
    assert bags == ['step_0.5um_nn', 'step_0.5um_nominal', 'step_0.5um_uncompensated']
    for b in bags:
        rec = hbag.read_bag(tmp_path / 'bags' / b)
        assert rec.run['status'] == 'complete' and hbag.check_run(rec) == []
        np.testing.assert_array_equal(rec.trace.y, simulate(rec.scenario).y)
    assert 'through the ROS 2 graph' in report.read_text()
    with pytest.raises(hbag.BagPathError, match='exists already'):
        graph_study.run_study_from_graph(tmp_path / 'out2', tmp_path / 'bags', amplitudes=(0.5,))


@pytest.mark.parametrize('args, text', [
    (['@MISSING@'], 'no metadata.yaml'),
    (['@BAG@', '--json', '/no/such/dir/m.json'], 'does not exist'),
    (['@BAG@', '--window', '-1'], '--window'),
])
@pytest.mark.graph
def test_bad_input_gives_one_line_and_exit_2(study_bags, tmp_path, args, text):
    p = str(study_bags[(1.0, 'nn')][0])
    argv = [p if a == '@BAG@' else str(tmp_path / 'x') if a == '@MISSING@' else a for a in args]
    rc, _, err = stop(start([*ANALYZE, *argv]), 60)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], err
