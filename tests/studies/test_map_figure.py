"""The design-map figure: a key for every line and colour, the legend off the cells, colour
scales that keep neighbouring cells apart (checked on the figure's artists, never pixels)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import QuadMesh
from matplotlib.colors import to_rgba

from hdd_nn.rbf import resolve_config
from hdd_studies.design.loops import build_loop
from hdd_studies.design.map_figure import (
    BAD_COLOR,
    LINEAR_LABEL,
    METRICS,
    THEOREM1_LABEL,
    CentredNorm,
    build_map_figure,
)
from hdd_studies.design.maps import grid_axes, stability_maps

N = 6


@pytest.fixture(scope='module')
def grid():
    """A Section 5 grid's stability maps, and settling times shaped like the simulated ones:
    3.6 ms at small Gamma, faster towards the linear limit, beyond it slow or unsettled."""
    cfg = resolve_config('paper-sim')
    gammas, sigmas = grid_axes(cfg, N)
    stab = stability_maps(build_loop('section5'), cfg, gammas, sigmas)
    settle = np.tile(np.array([3.6, 3.5, 3.0, 2.2, 1.8, 2.3]) * 1e-3, (N, 1))
    settle[1, 5], settle[3, 5] = 0.0589, np.inf  # one slow cell, one never settled
    return cfg, gammas, sigmas, stab, settle


def _mesh(ax) -> QuadMesh:
    (mesh,) = [c for c in ax.collections if isinstance(c, QuadMesh)]
    return mesh


def _cells_ax(fig):
    return next(ax for ax in fig.axes if any(isinstance(c, QuadMesh) for c in ax.collections))


@pytest.mark.slow
@pytest.mark.parametrize('key', ['settling_time_s', 'spectral_radius'])
def test_every_line_and_the_grey_cells_have_a_legend_entry_off_the_cells(grid, key):
    cfg, gammas, sigmas, stab, settle = grid
    values = settle if key == 'settling_time_s' else stab['spectral_radius']
    fig = build_map_figure(key, gammas, sigmas, values, stab, cfg, loop='section5')
    try:
        ax = _cells_ax(fig)
        legend = ax.get_legend()
        texts = [t.get_text() for t in legend.get_texts()]
        drawn = [ln.get_label() for ln in ax.get_lines() if not ln.get_label().startswith('_')]
        assert len(drawn) == 3 and set(drawn) <= set(texts)
        assert any(t.startswith(THEOREM1_LABEL) for t in texts)
        assert any(t.startswith(LINEAR_LABEL) for t in texts)
        assert any("paper-sim's own point" in t for t in texts)
        assert not [c for c in ax.collections if not isinstance(c, QuadMesh)]  # no contours
        # Cells without a finite value: the map's 'bad' colour, and a legend entry of it.
        bad = [(t, h) for t, h in zip(texts, legend.legend_handles, strict=True)
               if 'cells)' in t]
        if key == 'settling_time_s':
            ((text, handle),) = bad
            assert text == f'{METRICS[key].missing} (1 cells)'
            assert to_rgba(handle.get_facecolor()) == to_rgba(BAD_COLOR)
            assert to_rgba(_mesh(ax).get_cmap().get_bad()) == to_rgba(BAD_COLOR)
        else:
            assert bad == []
        # The legend lies below the axes and its tick labels, off the cells.
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        box = legend.get_window_extent(renderer)
        assert box.y1 <= ax.xaxis.get_tightbbox(renderer).y0
        assert box.y1 < ax.bbox.y0
        assert box.x0 >= 0 and box.y0 >= 0  # inside the figure
    finally:
        plt.close(fig)


def test_settling_colours_are_diverging_around_the_smallest_gamma(grid):
    cfg, gammas, sigmas, stab, settle = grid
    fig = build_map_figure('settling_time_s', gammas, sigmas, settle, stab, cfg)
    try:
        ax = _cells_ax(fig)
        mesh = _mesh(ax)
        norm, cmap = mesh.norm, mesh.get_cmap()
        assert isinstance(norm, CentredNorm) and norm.kind == 'log'
        assert norm.center == pytest.approx(3.6) and norm(3.6) == pytest.approx(0.5)
        # The ends enclose the cells; the faster side spans at least a quarter of the slower
        # one (log 2 against log 16.4: stretched from 1.8 to 1.79 ms).
        assert norm.vmax == pytest.approx(58.9) and 1.78 < norm.vmin <= 1.8
        lo, hi = np.log(3.6 / norm.vmin), np.log(norm.vmax / 3.6)
        assert lo == pytest.approx(max(np.log(2.0), 0.25 * hi))
        # Shown in ms; better (shorter) is the green end of PRGn, reversed.
        shown = np.ma.getdata(mesh.get_array()).reshape(N, N)
        assert shown[0, 4] == pytest.approx(1.8) and np.isnan(shown[3, 5])
        assert cmap(norm(1.8))[1] > cmap(norm(1.8))[0]  # green
        assert cmap(norm(58.9))[0] > cmap(norm(58.9))[1]  # purple
        # Neighbouring cells of different values get different colours.
        colours = cmap(norm(np.ma.masked_invalid(shown)))
        for i in range(N):
            for j in range(N - 1):
                a, b = shown[i, j], shown[i, j + 1]
                if np.isfinite(a) and np.isfinite(b) and abs(a - b) > 0.02 * min(a, b):
                    assert not np.allclose(colours[i, j], colours[i, j + 1], atol=0.01)
        label = fig.axes[1].get_ylabel()
        assert '(ms)' in label and 'white: 3.6 ms' in label and 'green shorter' in label
    finally:
        plt.close(fig)


def test_spectral_radius_is_drawn_as_rho_minus_one_on_a_signed_log_scale(grid):
    cfg, gammas, sigmas, stab, _ = grid
    rho = stab['spectral_radius']
    fig = build_map_figure('spectral_radius', gammas, sigmas, rho, stab, cfg)
    try:
        mesh = _mesh(_cells_ax(fig))
        norm = mesh.norm
        assert norm.kind == 'symlog' and norm.center == 0.0 and norm.half == 'both'
        np.testing.assert_allclose(np.ma.getdata(mesh.get_array()).reshape(N, N), rho - 1.0)
        stable = rho < 1.0
        t = norm(rho - 1.0)
        assert np.all(t[stable] < 0.5) and np.all(t[~stable] > 0.5)
        # Stable cells a decade apart in 1 - rho stay apart in colour.
        margin = (1.0 - rho)[stable]
        for a in margin:
            for b in margin:
                if b > 10.0 * a:
                    assert abs(float(norm(-a)) - float(norm(-b))) > 0.02
        label = fig.axes[1].get_ylabel()
        assert 'rho - 1' in label and '(dimensionless)' in label
    finally:
        plt.close(fig)


def test_a_side_without_cells_is_left_off_the_colour_bar(grid):
    """Overshoot never falls below the smallest Gamma's: only the worse half is drawn, and a
    difference too small to matter stays pale."""
    cfg, gammas, sigmas, stab, _ = grid
    over = np.full((N, N), 0.49494)
    over[:, 5] = [1.5, 2.2, 2.5, 0.49494, 0.49494, 0.49494]
    over[0, 1] = 0.49494 + 1e-6
    fig = build_map_figure('overshoot', gammas, sigmas, over, stab, cfg)
    try:
        mesh = _mesh(_cells_ax(fig))
        norm = mesh.norm
        assert norm.half == 'upper' and norm.center == pytest.approx(49.494)
        assert norm(49.494) == pytest.approx(0.0) and norm(250.0) == pytest.approx(1.0)
        assert float(norm(49.494 + 1e-4)) < 0.01
        assert '% of the step' in fig.axes[1].get_ylabel()
    finally:
        plt.close(fig)


def test_centred_norm_round_trips_and_masks_missing_values():
    for norm in (CentredNorm(3.6, 1.8, 58.9, 'log'), CentredNorm(-78.3, -107.0, -71.2),
                 CentredNorm(0.0, -6.7e-3, 0.22, 'symlog', floor=1e-8),
                 CentredNorm(1.0, 1.0, 4.0, 'log')):
        x = np.linspace(norm.vmin, norm.vmax, 41)
        np.testing.assert_allclose(norm.inverse(norm(x)), x, rtol=1e-9, atol=1e-15)
        assert float(norm(norm.vmin)) == pytest.approx(0.0)
        assert float(norm(norm.vmax)) == pytest.approx(1.0)
        assert np.all(np.diff(norm(x)) > 0)
        assert np.ma.is_masked(norm(np.array([np.nan, norm.center]))[0])
    with pytest.raises(ValueError, match='vmin <= center'):
        CentredNorm(5.0, 1.0, 4.0)
    with pytest.raises(ValueError, match='log norm'):
        CentredNorm(1.0, 0.0, 4.0, 'log')
