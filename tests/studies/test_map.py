"""Design maps: the grid, the contours' data and the performance cells."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hdd_nn.rbf import resolve_config
from hdd_studies.design.certificate import fdi_certified, max_certified_gamma
from hdd_studies.design.loops import build_loop
from hdd_studies.design.maps import grid_axes, section5_performance, stability_maps


@pytest.mark.parametrize('loop_name, nn', [('section5', 'paper-sim'),
                                           ('section6', 'table2-nodes235')])
def test_stability_map_matches_the_certificate(loop_name, nn):
    loop, cfg = build_loop(loop_name), resolve_config(nn)
    gammas, sigmas = grid_axes(cfg, 4)
    st = stability_maps(loop, cfg, gammas, sigmas)
    assert st['spectral_radius'].shape == st['certified'].shape == (4, 4)
    for i, s in enumerate(sigmas):
        assert st['max_certified_gamma'][i] == pytest.approx(
            max_certified_gamma(loop, s, cfg.n_nodes, 1.0), rel=1e-9)
        for j, g in enumerate(gammas):
            assert st['certified'][i, j] == fdi_certified(loop, g, s, cfg.n_nodes, 1.0)
            # Stable exactly below the linear limit.
            assert (st['spectral_radius'][i, j] < 1.0) == (g < st['linear_limit_gamma'][i])


def test_section5_cells_are_the_single_runs():
    """Two cells of a batched map equal in-process single runs of the same Gamma, sigma."""
    import dataclasses

    from hdd_common.metrics import step_metrics
    from hdd_common.scenario import StepScenario
    from hdd_studies.section5.loop import simulate

    cfg = resolve_config('paper-sim')
    gammas = np.array([1e-3, 0.015])
    sigmas = np.array([1e-6])
    perf = section5_performance(cfg, gammas, sigmas, duration_s=0.02)
    for j, g in enumerate(gammas):
        c = dataclasses.replace(cfg, gamma=tuple(x * g / max(cfg.gamma) for x in cfg.gamma))
        sc = StepScenario(amplitude_um=1.0, duration_s=0.02)
        tr = simulate(sc, nn_config=c)
        m = step_metrics(tr.t, tr.y, 1.0, sc.step_index * sc.ts_s)
        assert perf['settling_time_s'][0, j] == pytest.approx(m['settling_time_s'], abs=1e-12)
        assert perf['overshoot'][0, j] == pytest.approx(m['overshoot'], abs=1e-9)


@pytest.mark.slow
def test_make_maps_writes_figures_and_json(tmp_path):
    from hdd_studies.design.map_figure import make_maps

    out = tmp_path / 'maps'
    run = make_maps('section6', 'table2-node5', 3, out, tmp_path / 'm.json')
    doc = json.loads((tmp_path / 'm.json').read_text())
    assert doc == json.loads(json.dumps(run.doc))
    assert len(doc['certified']) == 3 and len(doc['bandwidth_3db_hz'][0]) == 3
    pngs = sorted(p.name for p in out.glob('*.png'))
    assert len(pngs) == 3 and pngs == sorted(p.name for p in run.figures)
    assert all((out / p).read_bytes()[:4] == b'\x89PNG' for p in pngs)
    assert run.summary().startswith('section6 / table2-node5: 3 x 3 cells in ')
    with pytest.raises(ValueError, match='grid'):
        make_maps('section6', 'table2-node5', 1, out)


@pytest.mark.graph
def test_map_cli_is_a_front_end_that_refuses_a_bad_grid(tmp_path):
    import subprocess
    import sys

    from helpers import REPO

    script = [sys.executable, str(REPO / 'scripts' / 'map.py'), '--loop', 'section6', '--nn',
              'table2-node5', '--out', str(tmp_path / 'maps')]
    ok = subprocess.run([*script, '--grid', '2', '--json', str(tmp_path / 'm.json')],
                        capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith('section6 / table2-node5: 2 x 2 cells in ')
    assert len(json.loads((tmp_path / 'm.json').read_text())['certified']) == 2
    assert len(list((tmp_path / 'maps').glob('*.png'))) == 3
    bad = subprocess.run([*script, '--grid', '1'], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith("--grid must lie in 2..400, got '1'")
