"""The Foxglove layout of a run (``docs/foxglove/layout.json``): four time plots.

(a) y_um against the demand d_um, (b) u_L and u_NL (u_NL on the right axis, so a small
compensation shows beside the linear control), (c) f_hat against the true f_V, (d) the NN
weights (up to nine nodes, the Section 6 sets'). Every series is plotted against the log time,
which is the simulated time both on a live view (``--foxglove``) and in a bag, so the same
layout shows either. The file is Foxglove's layout JSON (``configById``, ``layout``,
``globalVariables``, ``userNodes``, ``playbackConfig``), what the app's "Import from file"
takes; ``python -m hdd_bag.foxglove_layout`` prints it.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from hdd_common import topics as tp

MAX_WEIGHTS = 9
"""Weight series in the layout: the largest add-on of the project (Table 2's all nine)."""


def _series(path: str, label: str, **extra: Any) -> dict[str, Any]:
    return {'value': path, 'enabled': True, 'timestampMethod': 'receiveTime', 'label': label,
            **extra}


def _plot(title: str, y_label: str, series: list[dict], right: str | None = None) -> dict:
    cfg: dict[str, Any] = {
        'foxglovePanelTitle': title, 'paths': series, 'showXAxisLabels': True,
        'showYAxisLabels': True, 'showLegend': True, 'legendDisplay': 'top',
        'showPlotValuesInLegend': True, 'isSynced': True, 'xAxisVal': 'timestamp',
        'xAxisLabel': 'sim time (s)', 'yAxisLabel': y_label, 'sidebarDimension': 240,
    }
    if right is not None:
        cfg['secondaryAxes'] = [{'id': 'right', 'label': right}]
    return cfg


def layout() -> dict[str, Any]:
    """The layout as a dict (what ``docs/foxglove/layout.json`` holds)."""
    meas, ul, unn = tp.MEASUREMENT.name, tp.U_LINEAR.name, tp.U_NN.name
    state, truth = tp.NN_STATE.name, tp.PLANT_TRUTH.name
    panels = {
        'Plot!position': _plot('y_um against d_um', 'um', [
            _series(f'{meas}.y_um', 'y (um)'),
            _series(f'{meas}.d_um', 'd, demand (um)', lineStyle='dashed')]),
        'Plot!control': _plot('u_L and u_NL', 'u_L (V)', [
            _series(f'{ul}.u_v', 'u_L, linear (V)'),
            _series(f'{unn}.u_v', 'u_NL, NN (V, right axis)', yAxisId='right')],
            right='u_NL (V)'),
        'Plot!estimate': _plot('f_hat against f_V', 'V', [
            _series(f'{state}.f_hat_v', 'f_hat, NN estimate (V)'),
            _series(f'{truth}.f_true_v', 'f_V, true (V)', lineStyle='dashed')]),
        'Plot!weights': _plot('NN weights', 'V', [
            _series(f'{state}.weights_v[{i}]', f'w{i + 1}') for i in range(MAX_WEIGHTS)]),
    }
    return {
        'configById': panels,
        'globalVariables': {},
        'userNodes': {},
        'playbackConfig': {'speed': 1.0},
        'layout': {
            'direction': 'row',
            'first': {'direction': 'column', 'first': 'Plot!position',
                      'second': 'Plot!control', 'splitPercentage': 50},
            'second': {'direction': 'column', 'first': 'Plot!estimate',
                       'second': 'Plot!weights', 'splitPercentage': 50},
            'splitPercentage': 50,
        },
    }


def layout_json() -> str:
    """:func:`layout` as the text of ``docs/foxglove/layout.json``."""
    return json.dumps(layout(), indent=2) + '\n'


if __name__ == '__main__':
    sys.stdout.write(layout_json())
