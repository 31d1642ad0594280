"""The one step figure (Figs. 3/4): panels, labels, zoom and legends, for the cases it draws;
the whole run on a log time axis, u_NL on its own axis, the settling band and instants."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from hdd_common.metrics import SETTLING_BAND, step_metrics
from hdd_common.scenario import StepScenario
from hdd_plant.spinstand import SpinStandScenario
from hdd_studies.plots import (
    BAND_LABEL,
    SETTLED_PREFIX,
    Curve,
    build_step_figure,
    is_step,
    step_figure,
)
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.loops import stepwise_run

PNG_MAGIC = b'\x89PNG'


def _curve(disturbance: str, nn: str, **kw) -> Curve:
    sc = StepScenario(amplitude_um=0.5, disturbance=disturbance, nn=nn, duration_s=0.01)
    return Curve(simulate(sc), sc, **kw)


def _panels(fig):
    """The data panels (no twin axes), the twin axes, and the panels by column (0, 1, both)."""
    twins = [ax for ax in fig.axes if ax.yaxis.get_label_position() == 'right']
    panels = [ax for ax in fig.axes if ax not in twins]

    def column(ax):
        span = ax.get_subplotspec().colspan
        return span.start if span.stop - span.start == 1 else 'both'
    return panels, twins, {c: [ax for ax in panels if column(ax) == c] for c in (0, 1, 'both')}


def _labels(ax):
    return [h.get_label() for h in (*ax.get_lines(), *ax.patches)]


@pytest.mark.parametrize('cases, rows', [
    ((('full', 'off'),), 3),
    ((('full', 'paper-sim'), ('full', 'off'), ('none', 'off')), 4),
])
def test_panels_have_labels_units_zoom_and_outside_legends(cases, rows):
    fig = build_step_figure([_curve(*c) for c in cases], transient_ms=3.0)
    try:
        axes, twins, by_column = _panels(fig)
        assert len(axes) == 2 * 3 + (rows - 3)
        assert len(twins) == (2 if rows == 4 else 0)  # u_NL's own axis, both columns
        for ax in fig.axes:
            assert '(ms)' in ax.get_xlabel() or ax in twins
            assert '(um)' in ax.get_ylabel() or '(V)' in ax.get_ylabel()
        for ax in by_column[0]:  # the transient: 1 ms step time, 3 ms after it
            lo, hi = ax.get_xlim()
            assert hi == pytest.approx(4.0) and lo < 1.0
        # The left column is titled with the span it shows.
        assert by_column[0][0].get_title() == 'transient: t = 0.7 to 4 ms, step at 1 ms'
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


def test_whole_run_is_a_log_time_axis_after_the_step():
    """The right column and the weights show 1 sample to the end of the run after the step on
    a log axis, so the transient and the settling both get room; the transient stays linear."""
    fig = build_step_figure([_curve('full', 'paper-sim'), _curve('full', 'off')])
    try:
        _, _, by_column = _panels(fig)
        for ax in by_column[1] + by_column['both']:
            assert ax.get_xscale() == 'log'
            lo, hi = ax.get_xlim()  # 0.1 ms (one sample) to 9 ms after the 1 ms step
            assert lo == pytest.approx(0.1) and hi == pytest.approx(8.9)
            assert 'after the step' in ax.get_xlabel() and '(ms)' in ax.get_xlabel()
        for ax in by_column[0]:
            assert ax.get_xscale() == 'linear'
        assert 'whole run' in by_column[1][0].get_title()
        assert '0.1 to 8.9 ms after the step' in by_column[1][0].get_title()
    finally:
        plt.close(fig)


def test_u_nl_has_an_axis_of_its_own_beside_u_l():
    c = _curve('full', 'paper-sim')
    fig = build_step_figure([c])
    try:
        panels, twins, _ = _panels(fig)
        assert len(twins) == 2
        for tw in twins:
            host = next(ax for ax in panels if ax.bbox.bounds == tw.bbox.bounds)
            assert [ln.get_label() for ln in tw.get_lines()] == ['u_NL, NN-compensated']
            assert 'u_L, NN-compensated' in [ln.get_label() for ln in host.get_lines()]
            assert 'u_NL' in tw.get_ylabel() and 'u_L' in host.get_ylabel()
            assert tw.get_shared_x_axes().joined(tw, host)
            # Its own scale: the twin spans u_NL's range, a small part of u_L's.
            t_lo, t_hi = tw.get_ylim()
            h_lo, h_hi = host.get_ylim()
            assert t_hi - t_lo < 0.2 * (h_hi - h_lo)
            assert t_hi - t_lo > 0.5 * np.ptp(c.trace.u_nn[c.trace.t >= 1e-3 + 1e-4])
        # The controls' legend holds both axes' lines and clears the twin's tick labels.
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        right_twin = max(twins, key=lambda ax: ax.bbox.x0)
        host = next(ax for ax in panels if ax.bbox.bounds == right_twin.bbox.bounds)
        leg = host.get_legend()
        assert {t.get_text() for t in leg.get_texts()} == {'u_L, NN-compensated',
                                                           'u_NL, NN-compensated'}
        assert leg.get_window_extent(renderer).x0 > right_twin.yaxis.get_tightbbox(renderer).x1
    finally:
        plt.close(fig)


def test_output_panels_mark_the_settling_band_and_instants():
    """The +-2 % band of step_metrics around the step height and each run's settling instant
    (at the step time plus the settling time; on the log axis the settling time itself)."""
    curves = [_curve('full', 'paper-sim'), _curve('full', 'off')]
    fig = build_step_figure(curves)
    try:
        _, _, by_column = _panels(fig)
        left, right = by_column[0][0], by_column[1][0]
        assert BAND_LABEL == '\u00b12 % settling band'
        for ax in (left, right):
            (band,) = [p for p in ax.patches if p.get_label() == BAND_LABEL]
            bb = band.get_bbox()
            assert bb.y0 == pytest.approx(0.5 * (1 - SETTLING_BAND))
            assert bb.y1 == pytest.approx(0.5 * (1 + SETTLING_BAND))
            for c in curves:
                ts = step_metrics(c.trace.t, c.trace.y, 0.5, 1e-3)['settling_time_s']
                name = f'{SETTLED_PREFIX}, {c.name}: {1e3 * ts:.2f} ms'
                (line,) = [ln for ln in ax.get_lines() if ln.get_label() == name]
                want = 1e3 * ts if ax is right else 1.0 + 1e3 * ts
                assert np.allclose(line.get_xdata(), want)
        legend = {t.get_text() for t in right.get_legend().get_texts()}
        assert BAND_LABEL in legend
        assert sum(t.startswith(SETTLED_PREFIX) for t in legend) == 2
    finally:
        plt.close(fig)


def test_an_unsettled_run_says_so_in_the_legend():
    sc = StepScenario(amplitude_um=0.5, disturbance='full', nn='off', duration_s=0.002)
    fig = build_step_figure([Curve(simulate(sc), sc)])
    try:
        _, _, by_column = _panels(fig)
        legend = {t.get_text() for t in by_column[1][0].get_legend().get_texts()}
        assert 'not NN-compensated: not settled within the run' in legend
        assert not any(t.startswith(SETTLED_PREFIX) for t in legend)
    finally:
        plt.close(fig)


def test_a_sine_demand_gets_a_linear_whole_run_and_no_settling_marks():
    sine = SpinStandScenario(demand='sine', frequency_hz=500.0, duration_s=0.004,
                             nn='table2-node5', seed=3)
    step = SpinStandScenario(demand='step', amplitude_um=0.1, step_time_s=0.001,
                             duration_s=0.004, seed=1)
    assert not is_step(sine) and is_step(step) and is_step(StepScenario())
    fig = build_step_figure([Curve(stepwise_run('section6', sine), sine)])
    try:
        panels, twins, by_column = _panels(fig)
        assert len(twins) == 2
        for ax in by_column[1] + by_column['both']:
            assert ax.get_xscale() == 'linear'
            assert ax.get_xlim()[1] == pytest.approx(1e3 * (sine.duration_s - sine.ts_s))
        labels = [lab for ax in panels for lab in _labels(ax)]
        assert BAND_LABEL not in labels
        assert not any(lab.startswith(SETTLED_PREFIX) for lab in labels)
    finally:
        plt.close(fig)
