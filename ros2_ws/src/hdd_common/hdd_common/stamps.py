"""Conversion between the integer sample index k and the simulated time t_k.

Every per-sample message is stamped with t_k computed from k alone, so stamps never drift by
accumulated floating-point additions, and a receiver recovers k exactly from the stamp.
"""

from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def step_to_ns(k: int, ts_s: float) -> int:
    """Simulated time of sample ``k`` in integer nanoseconds.

    Parameters
    ----------
    k : int
        Sample index (>= 0).
    ts_s : float
        Sample period in seconds.

    Returns
    -------
    int
        ``round(k * ts_s * 1e9)``; exact for any k below 2**53 / 1e9 * ts_s.
    """
    return round(k * ts_s * NS_PER_S)


def ns_to_step(t_ns: int, ts_s: float) -> int:
    """Sample index whose stamp is ``t_ns`` (inverse of :func:`step_to_ns`)."""
    return round(t_ns / (ts_s * NS_PER_S))


def step_to_sec_nanosec(k: int, ts_s: float) -> tuple[int, int]:
    """``(sec, nanosec)`` pair of ``builtin_interfaces/Time`` for sample ``k``."""
    return divmod(step_to_ns(k, ts_s), NS_PER_S)


def sec_nanosec_to_step(sec: int, nanosec: int, ts_s: float) -> int:
    """Sample index of a ``builtin_interfaces/Time`` ``(sec, nanosec)``."""
    return ns_to_step(sec * NS_PER_S + nanosec, ts_s)


MIN_TS_S = 1e-6
"""Shortest sample period, s: 1000 ns per sample keeps every stamp distinct and k exact."""

MAX_SAMPLES = 100_000_000
"""Most samples one run may ask for (about 9 h of graph at 3000 samples/s)."""


def check_ts_s(ts_s: float) -> float:
    """``ts_s`` as a float if it is a valid sample period, else ValueError naming it.

    Raises
    ------
    ValueError
        Not a finite number of at least :data:`MIN_TS_S` (shorter periods make stamps of
        consecutive samples collide once rounded to nanoseconds).
    """
    if isinstance(ts_s, bool) or not isinstance(ts_s, (int, float)) or not ts_s == ts_s:
        raise ValueError(f'ts_s must be a finite number of seconds, got {ts_s!r}')
    if not MIN_TS_S <= ts_s < float('inf'):
        raise ValueError(f'ts_s must lie in [{MIN_TS_S:g}, inf) s (shorter periods make '
                         f'the stamps of consecutive samples collide), got {ts_s!r}')
    return float(ts_s)


def check_n_samples(duration_s: float, ts_s: float) -> int:
    """Number of samples of ``duration_s`` if at most :data:`MAX_SAMPLES`, else ValueError."""
    n = round(duration_s / ts_s)
    if n > MAX_SAMPLES:
        raise ValueError(f'duration_s={duration_s!r} gives {n:.3g} samples; a run is limited '
                         f'to {MAX_SAMPLES:,} samples ({MAX_SAMPLES * ts_s:g} s at ts_s '
                         f'{ts_s:g})')
    return n


def stamp_of(k: int, ts_s: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of sample ``k``: t_k from the integer k, never accumulated."""
    return step_to_sec_nanosec(k, ts_s)


def step_of(sec: int, nanosec: int, ts_s: float) -> int:
    """Sample index of a stamp (inverse of :func:`stamp_of`)."""
    return sec_nanosec_to_step(sec, nanosec, ts_s)


def set_header_stamp(header: Any, k: int, ts_s: float) -> None:
    """Set ``header.stamp`` of a message object to t_k."""
    header.stamp.sec, header.stamp.nanosec = stamp_of(k, ts_s)


def header_step(header: Any, ts_s: float) -> int:
    """Sample index of a message object's ``header.stamp``."""
    return step_of(header.stamp.sec, header.stamp.nanosec, ts_s)


