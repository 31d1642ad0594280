"""The earlier, shorter look at the readings of the paper (``--sensitivity``): the Section 6
low-frequency figures under alternative readings, beside the linear loop.

Nothing here feeds the main tables. No ROS imports.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hdd_common import registry
from hdd_studies.spinstand.batching import sine_demand
from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS, batched_runs
from hdd_studies.spinstand.measure import (
    amplitude_spectrum,
    error_rejection_db,
    first_harmonic,
    value_at,
    welch_psd,
)
from hdd_studies.spinstand.progress import Progress

__all__ = ['SENSITIVITY_CONFIGS', 'SENSITIVITY_VARIANTS', 'run_sensitivity']

SENSITIVITY_VARIANTS: dict[str, tuple[str, dict, bool]] = {
    'documented': ('as documented (torque scaling, controller input in um, widths of '
                   'docs/nn.md)', {}, False),
    'volt': ("bias and friction scaled at equal volts ('volt')", {'pivot_scaling': 'volt'},
             False),
    'ldv': ('controller input in LDV volts (2 um/V)', {'sensor_um_per_unit': 2.0}, False),
    'widths': ('Table 1 widths read as printed (20/sqrt(17), 20/sqrt(5.17) um)', {}, True),
    'ldv+widths': ('both of the last two', {'sensor_um_per_unit': 2.0}, True),
}
"""Alternative readings of the paper tried by :func:`run_sensitivity`: label, plant/loop
options, widths as printed."""
SENSITIVITY_CONFIGS = ('linear', 'table2-node5', 'table2-nodes235', 'table2-all9')


def run_sensitivity(cfg: StudyConfig, progress: Progress | None = None,
                    seeds: int = 4) -> dict:
    """Section 6 low-frequency figures under the alternative readings of the paper.

    For every variant of :data:`SENSITIVITY_VARIANTS` and configuration of
    :data:`SENSITIVITY_CONFIGS`: error rejection at 10 Hz (one run) and the FFT/PSD at 30 Hz
    (``seeds`` realisations), and their improvement over the linear loop. Nothing here feeds
    the main tables; it shows what the size of the low-frequency improvement hangs on.

    Returns
    -------
    dict
        variant -> {'label', 'configs': {config: {er_10hz_db, fft_30hz_db, psd_30hz_db,
        er_improvement_10hz_db, fft_improvement_30hz_db}}}
    """
    loop = 'section6'
    ts = LOOPS[loop].ts_s
    prog = progress if progress is not None else Progress(False)
    n_settle = round(cfg.settle_s / ts)
    nperseg = round(1.0 / (cfg.spectrum_resolution_hz * ts))
    n_window = max(round(0.2 / ts), 2 * nperseg)
    n = n_settle + n_window
    out = {}
    for key, (label, opts, printed) in SENSITIVITY_VARIANTS.items():
        cfgs = []
        for c in SENSITIVITY_CONFIGS:
            rc = registry.resolve_config(c)
            if printed and rc is not None:
                m = rc.n_nodes
                rc = dataclasses.replace(rc, widths_y_um=(20.0 / math.sqrt(17.0),) * m,
                                         widths_dy_um=(20.0 / math.sqrt(5.17),) * m)
            cfgs.append(rc)
        run_c = [c for c in cfgs for _ in range(1 + seeds)]
        run_s = [cfg.seed + (0 if j == 0 else 100_000 + j) for _ in cfgs
                 for j in range(1 + seeds)]
        f = np.array([10.0 if j == 0 else 0.0 for _ in cfgs for j in range(1 + seeds)])
        dem = np.where(f > 0.0, cfg.amplitude_um, 0.0)[:, None] * sine_demand(f, 1.0, n, ts)
        prog.start(f'{loop}: sensitivity, {key} ({len(run_c)} runs)')
        res = batched_runs(loop, run_c, run_s, dem, record=('y', 'd'), progress=prog,
                           **opts)
        e = res['y'] - res['d']
        rows = {}
        for i, c in enumerate(SENSITIVITY_CONFIGS):
            r0 = i * (1 + seeds)
            k0 = n - 3300
            er = float(error_rejection_db(first_harmonic(e[r0, k0:], 10.0, ts, k0),
                                          cfg.amplitude_um))
            fs, a = amplitude_spectrum(e[r0 + 1:r0 + 1 + seeds, n_settle:], ts, nperseg)
            _, p = welch_psd(e[r0 + 1:r0 + 1 + seeds, n_settle:], ts, nperseg)
            rows[c] = {'er_10hz_db': er,
                       'fft_30hz_db': 20.0 * math.log10(value_at(fs, a, 30.0)),
                       'psd_30hz_db': 10.0 * math.log10(value_at(fs, p, 30.0))}
        lin = rows['linear']
        for r in rows.values():
            r['er_improvement_10hz_db'] = lin['er_10hz_db'] - r['er_10hz_db']
            r['fft_improvement_30hz_db'] = lin['fft_30hz_db'] - r['fft_30hz_db']
        out[key] = {'label': label, 'configs': rows}
    return out
