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


def test_map_cli_writes_figures_and_json(tmp_path):
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / 'scripts' / 'map.py'
    spec = importlib.util.spec_from_file_location('map_script', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / 'maps'
    assert mod.main(['--loop', 'section6', '--nn', 'table2-node5', '--grid', '3', '--out',
                     str(out), '--json', str(tmp_path / 'm.json')]) == 0
    doc = json.loads((tmp_path / 'm.json').read_text())
    assert len(doc['certified']) == 3 and len(doc['bandwidth_3db_hz'][0]) == 3
    pngs = sorted(p.name for p in out.glob('*.png'))
    assert len(pngs) == 3
    assert all((out / p).read_bytes()[:4] == b'\x89PNG' for p in pngs)
    with pytest.raises(SystemExit) as exc:
        mod.main(['--loop', 'section6', '--nn', 'table2-node5', '--grid', '1', '--out',
                  str(out)])
    assert exc.value.code == 2
