"""The progress bar of the spin-stand and baseline studies (plain text on stderr)."""

from __future__ import annotations

import sys
import time

__all__ = ['Progress']


class Progress:
    """A plain-text progress bar on stderr (redrawn in place on a terminal).

    Parameters
    ----------
    enabled : bool
        False: silent.
    stream : file, optional
        Default ``sys.stderr``.
    """

    def __init__(self, enabled: bool = True, stream=None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.t0 = time.perf_counter()
        self._label = ''
        self._last = -1

    def start(self, label: str) -> None:
        """Begin a new phase."""
        self._label = label
        self._last = -1

    def __call__(self, k: int, n: int) -> None:
        if not self.enabled:
            return
        pct = int(100 * k / n)
        step = 1 if self.tty else 25
        if pct // step == self._last and k != n:
            return
        self._last = pct // step
        bar = '#' * (pct // 5) + '.' * (20 - pct // 5)
        line = (f'[spinstand] {self._label:<34} [{bar}] {pct:3d}%  '
                f'{time.perf_counter() - self.t0:6.1f} s')
        if self.tty:
            self.stream.write('\r' + line + ('\n' if k == n else ''))
        else:
            self.stream.write(line + '\n')
        self.stream.flush()
