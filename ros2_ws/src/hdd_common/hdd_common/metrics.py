"""Step-response metrics of a track-following step."""

from __future__ import annotations

import numpy as np

SETTLING_BAND = 0.02


def step_metrics(t_s: np.ndarray, y_um: np.ndarray, amplitude_um: float,
                 step_time_s: float, band: float = SETTLING_BAND) -> dict[str, float | int]:
    """Settling time, overshoot and steady-state error of a step response.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times in seconds.
    y_um : ndarray, shape (n,)
        Measured head position in micrometres.
    amplitude_um : float
        Step height in micrometres; the demand is 0 before ``step_time_s`` and this after.
    step_time_s : float
        Time of the step in seconds.
    band : float
        Settling band as a fraction of the step height (default 2 %).

    Returns
    -------
    dict
        ``settling_time_s``: time from the step until y stays within ``band * |A|`` of A
        (``inf`` if it never settles within the record); ``overshoot``: (peak - A) / A after
        the step, as a fraction, never negative; ``steady_state_error_um``: mean of y - A over
        the last 10 % of the record; ``steps``: number of samples.
    """
    y_um = np.asarray(y_um, dtype=float)
    if y_um.ndim != 1:
        raise ValueError(f'need two equal 1-D arrays of at least 2 samples, got '
                         f'{np.shape(t_s)} and {y_um.shape}')
    rows = step_metrics_rows(t_s, y_um[None, :], amplitude_um, step_time_s, band)
    tail = max(1, y_um.size // 10)
    sse = float(np.mean(y_um[-tail:] - float(amplitude_um)))
    return {
        'settling_time_s': float(rows['settling_time_s'][0]),
        'overshoot': float(rows['overshoot'][0]),
        'steady_state_error_um': sse,
        'steps': int(y_um.size),
    }


def step_metrics_rows(t_s: np.ndarray, y_um: np.ndarray, amplitude_um: float,
                      step_time_s: float, band: float = SETTLING_BAND) -> dict[str, np.ndarray]:
    """Settling time and overshoot of many step responses at once (:func:`step_metrics`'s,
    row by row, the same values).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times in seconds, shared by the rows.
    y_um : ndarray, shape (n_runs, n)
        Head positions in micrometres, one run per row.
    amplitude_um, step_time_s, band
        As :func:`step_metrics`.

    Returns
    -------
    dict
        ``settling_time_s`` and ``overshoot``, each shape (n_runs,).
    """
    t_s = np.asarray(t_s, dtype=float)
    y_um = np.asarray(y_um, dtype=float)
    if t_s.ndim != 1 or y_um.ndim != 2 or y_um.shape[1] != t_s.size or t_s.size < 2:
        raise ValueError(f'need two equal 1-D arrays of at least 2 samples, got {t_s.shape} '
                         f'and {y_um.shape[1:]}')
    a = float(amplitude_um)
    after = t_s >= step_time_s - 1e-12
    if not np.any(after):
        raise ValueError(f'step_time_s={step_time_s!r} lies after the record')
    y_after = y_um[:, after]
    t_after = t_s[after]
    outside = np.abs(y_after - a) > band * abs(a)
    n_after = t_after.size
    last_out = n_after - 1 - np.argmax(outside[:, ::-1], axis=1)
    any_out = outside.any(axis=1)
    settling = np.where(any_out, t_after[np.minimum(last_out + 1, n_after - 1)] - step_time_s,
                        0.0)
    settling[outside[:, -1]] = np.inf
    peak = np.max(np.sign(a) * y_after, axis=1)
    rel = (peak - abs(a)) / abs(a)
    overshoot = np.where(rel > 0.0, rel, 0.0)  # max(0.0, rel), NaN included
    return {'settling_time_s': settling, 'overshoot': overshoot}
