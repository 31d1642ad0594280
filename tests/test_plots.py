"""The one step figure (Figs. 3/4): panels, labels, zoom and legends, for the cases it draws."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pytest

from hdd_common.scenario import StepScenario
from hdd_studies.plots import Curve, build_step_figure, step_figure
from hdd_studies.section5.loop import simulate

PNG_MAGIC = b'\x89PNG'


def _curve(disturbance: str, nn: str, **kw) -> Curve:
    sc = StepScenario(amplitude_um=0.5, disturbance=disturbance, nn=nn, duration_s=0.01)
    return Curve(simulate(sc), sc, **kw)


@pytest.mark.parametrize('cases, rows', [
    ((('full', 'off'),), 3),
    ((('full', 'paper-sim'), ('full', 'off'), ('none', 'off')), 4),
])
def test_panels_have_labels_units_zoom_and_outside_legends(cases, rows):
    fig = build_step_figure([_curve(*c) for c in cases], transient_ms=3.0)
    try:
        axes = fig.axes
        assert len(axes) == 2 * 3 + (rows - 3)
        for ax in axes:
            assert '(ms)' in ax.get_xlabel()
            assert '(um)' in ax.get_ylabel() or '(V)' in ax.get_ylabel()
        left = [ax for ax in axes if ax.get_subplotspec().colspan.start == 0
                and ax.get_subplotspec().colspan.stop == 1]
        for ax in left:  # the transient: 1 ms step time, 3 ms after it
            lo, hi = ax.get_xlim()
            assert hi == pytest.approx(4.0) and lo < 1.0
        for ax in axes:
            leg = ax.get_legend()
            if leg is not None:  # beside the panel, off the data
                assert leg.get_bbox_to_anchor().transformed(ax.transAxes.inverted()).x0 > 1.0
        assert any(leg is not None for leg in (ax.get_legend() for ax in axes))
    finally:
        plt.close(fig)


def test_nn_rows_draw_u_nl_and_weights():
    fig = build_step_figure([_curve('full', 'paper-sim')])
    try:
        labels = [line.get_label() for ax in fig.axes for line in ax.get_lines()]
        assert 'u_NL, NN-compensated' in labels and 'f_hat, NN-compensated' in labels
        assert {'w1', 'w2', 'w3'} <= set(labels)
    finally:
        plt.close(fig)


def test_open_loop_curve_draws_only_its_add_on():
    fig = build_step_figure([_curve('full', 'paper-sim', open_loop=True, label='replay')])
    try:
        labels = [line.get_label() for ax in fig.axes for line in ax.get_lines()]
        assert 'replay' not in labels and 'u_L, replay' not in labels
        assert 'u_NL, replay' in labels
    finally:
        plt.close(fig)


def test_writes_a_png_and_refuses_nothing_to_draw(tmp_path):
    out = step_figure([_curve('none', 'off')], tmp_path / 'f.png')
    assert out.read_bytes().startswith(PNG_MAGIC)
    with pytest.raises(ValueError, match='no runs'):
        step_figure([], tmp_path / 'g.png')
    with pytest.raises(ValueError, match='transient_ms'):
        step_figure([_curve('none', 'off')], tmp_path / 'g.png', transient_ms=0.0)
