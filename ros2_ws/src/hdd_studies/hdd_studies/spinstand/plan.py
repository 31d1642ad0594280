"""The sweep plan of the Section 6 study: batch lengths and spectrum settings of a loop, and
the dense bands of sweep points at the linear loop's resonant maxima.

No ROS imports.
"""

from __future__ import annotations

import math

import numpy as np

from hdd_studies.spinstand.config import StudyConfig
from hdd_studies.spinstand.loops import LOOPS

__all__ = ['BAND_TOLERANCE_DB', 'SHORT_WINDOW_S', 'geometry', 'resonance_band']

#: Window of the short sweep batches (frequencies with min_periods inside it), s.
SHORT_WINDOW_S = 0.02

#: How far below the densest band's the analytic maximum on a coarser band may lie, dB.
BAND_TOLERANCE_DB = 0.005


def resonance_band(spec, f0: float, refine: int) -> np.ndarray:
    """Sweep points within +-2 % of a resonant maximum ``f0`` of the linear loop.

    The coarsest of 2, 4 and 8 x ``refine`` + 1 log-spaced points whose analytic |S| maximum
    lies within :data:`BAND_TOLERANCE_DB` of the densest band's: a narrow peak gets the dense
    band, a broad one (where the points would repeat the same value) a coarse one.
    """
    def grid(m: int) -> np.ndarray:
        return np.geomspace(0.98 * f0, 1.02 * f0, m * refine + 1)

    def top(f: np.ndarray) -> float:
        return float(np.max(np.abs(1.0 / (1.0 + spec.loop_response(f)))))

    best = 20.0 * math.log10(top(grid(8)))
    for m in (2, 4):
        if best - 20.0 * math.log10(top(grid(m))) <= BAND_TOLERANCE_DB:
            return grid(m)
    return grid(8)


def geometry(loop: str, cfg: StudyConfig) -> dict:
    """Batch lengths and spectrum settings of a loop (equal for every reading of a study)."""
    ts = LOOPS[loop].ts_s
    nyq = 0.5 / ts
    nperseg = round(1.0 / (cfg.spectrum_resolution_hz * ts))
    dsa = [(a, b) for a, b in cfg.dsa if a < nyq]
    n_dsa = max([round(b / a / ts) for a, b in dsa], default=0)
    return {
        'nyq': nyq, 'f_hi': min(cfg.f_max_hz, 0.8 * nyq), 'n_settle': round(cfg.settle_s / ts),
        'nperseg': nperseg, 'dsa': dsa,
        'n_window': max(math.ceil(cfg.min_periods / (cfg.f_min_hz * ts)), 2 * nperseg, n_dsa),
        'n_short': round(SHORT_WINDOW_S / ts), 'n_pre': round(cfg.step_pre_s / ts),
        'n_post': round(cfg.step_post_s / ts)}
