"""A timer that ends the process with a chosen exit code and needs no Python at all.

A teardown that spins in C code holding the GIL (a DDS participant's, for instance) stops every
Python thread, so a Python timer cannot end it, and :mod:`faulthandler`'s C thread can only
exit with code 1. :class:`ExitTimer` arms a POSIX timer (``timer_create`` with
``SIGEV_THREAD``) whose expiry calls libc's ``_exit(code)`` in a thread glibc starts: the
``union sigval`` the notification function receives carries the code, in the register where
``_exit`` reads its ``int`` argument (every Linux ABI passes an 8-byte integer union like an
integer). Where that is not available (not Linux/glibc), :func:`ExitTimer.arm` says so by
returning False and the caller keeps a fallback.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
import sys

__all__ = ['ExitTimer']

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2


class _Sigval(ctypes.Union):
    _fields_ = [('sival_int', ctypes.c_int), ('sival_ptr', ctypes.c_void_p)]


class _SigevThread(ctypes.Structure):
    _fields_ = [('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p)]


class _SigevUn(ctypes.Union):
    _fields_ = [('pad', ctypes.c_int * 12), ('tid', ctypes.c_int), ('thread', _SigevThread)]


class _Sigevent(ctypes.Structure):  # glibc's struct sigevent, 64 bytes
    _fields_ = [('value', _Sigval), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('un', _SigevUn)]


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [('interval', _Timespec), ('value', _Timespec)]


@functools.cache
def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith('linux'):
        return None
    # glibc >= 2.34 has the POSIX timers in libc proper, older ones in librt (looked up only
    # then: find_library runs ldconfig).
    for name in (None, 'rt'):
        try:
            libc = ctypes.CDLL(name if name is None else ctypes.util.find_library(name),
                               use_errno=True)
        except OSError:
            continue
        if hasattr(libc, 'timer_create') and hasattr(libc, '_exit'):
            return libc
    return None


class ExitTimer:
    """One-shot ``_exit(code)`` after ``after_s`` seconds, unless :meth:`cancel` comes first.

    Parameters
    ----------
    code : int
        The exit status the process ends with (0..255).
    after_s : float
        Seconds from :meth:`arm` to the exit; positive and finite.
    """

    def __init__(self, code: int, after_s: float) -> None:
        if not 0 <= code <= 255:
            raise ValueError(f'exit code {code!r} is not in 0..255')
        if not (math.isfinite(after_s) and after_s > 0.0):
            raise ValueError(f'after_s {after_s!r} is not a positive finite number of seconds')
        self.code = code
        self.after_s = after_s
        self._libc = None
        self._timer = ctypes.c_void_p()
        self._armed = False

    def arm(self) -> bool:
        """Start the timer; False (and nothing armed) where POSIX timers are not available."""
        libc = _libc()
        if libc is None:
            return False
        exit_fn = ctypes.cast(libc._exit, ctypes.c_void_p).value
        event = _Sigevent()
        event.value.sival_ptr = None
        event.value.sival_int = self.code
        event.notify = _SIGEV_THREAD
        event.un.thread.function = exit_fn
        event.un.thread.attribute = None
        if libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event),
                             ctypes.byref(self._timer)) != 0:
            return False
        spec = _Itimerspec()
        whole = math.floor(self.after_s)
        spec.value.tv_sec = whole
        spec.value.tv_nsec = min(int((self.after_s - whole) * 1e9), 999_999_999)
        if libc.timer_settime(self._timer, 0, ctypes.byref(spec), None) != 0:
            libc.timer_delete(self._timer)
            return False
        self._libc = libc
        self._armed = True
        return True

    def cancel(self) -> None:
        """Disarm and delete the timer (no effect when it was never armed)."""
        if self._armed:
            self._libc.timer_delete(self._timer)
            self._armed = False
