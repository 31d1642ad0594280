"""Command-line plumbing of every script and node front end: one-line usage errors (exit 2),
one-line run-time failures and Ctrl-C (exit 1 and 130, :func:`exit_on_failure`) and the checks
of derived outputs (``--json``, ``--trace``, ``--plot``, ``--out``).

The exit codes live in :mod:`hdd_common.exits`.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_USAGE


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single line on stderr and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse API
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(EXIT_USAGE)


@contextlib.contextmanager
def exit_on_failure(prog: str, failures: tuple[type[BaseException], ...] = (), *,
                    prefix: str = '', interrupted: str | None = None) -> Iterator[None]:
    """A run-time failure or a Ctrl-C inside the block becomes one line on stderr and an exit.

    As :class:`OneLineParser` does for a bad flag (exit 2), the block's failure ends the
    program with ``SystemExit`` after one line, never a traceback; whatever the caller holds
    open around the block (processes, network namespaces) is closed on the way out.

    Parameters
    ----------
    prog : str
        The program, for the line (``'run_graph.py'``).
    failures : tuple of exception types
        Reported as ``PROG: error: PREFIX<message>``; the exit code is the exception's
        ``exit_code`` if it carries one, else 1 (:data:`hdd_common.exits.EXIT_FAILURE`). A
        ``KeyboardInterrupt`` listed here is such a failure, its message ``interrupted``.
    prefix : str
        Put before the message (``'--hosts netns: '``).
    interrupted : str or None
        A ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM through
        ``hdd_bringup.graph.install_sigterm_handler``) not listed in ``failures``: the line
        ``PROG: <interrupted>`` and exit 130 (:data:`hdd_common.exits.EXIT_INTERRUPTED`).
        None: not handled here.
    """
    try:
        yield
    except failures as exc:
        print(f'{prog}: error: {prefix}{str(exc) or "interrupted"}', file=sys.stderr)
        raise SystemExit(getattr(exc, 'exit_code', EXIT_FAILURE)) from None
    except KeyboardInterrupt:
        if interrupted is None:
            raise
        print(f'{prog}: {interrupted}', file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None


def finite(kind: str, positive: bool = False, bound: float | None = None):
    """An argparse type: a finite number (positive; at most ``bound`` in magnitude)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{kind} must be a number, got {text!r}') from None
        if not math.isfinite(v) or (positive and v <= 0.0):
            cond = 'positive and finite' if positive else 'finite'
            raise argparse.ArgumentTypeError(f'{kind} must be {cond}, got {text!r}')
        if bound is not None and abs(v) > bound:
            raise argparse.ArgumentTypeError(f'{kind} must lie in [-{bound:g}, {bound:g}], '
                                             f'got {text!r}')
        return v
    return parse


def integer(kind: str, low: int):
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{kind} must be an integer, got {text!r}') \
                from None
        if v < low:
            raise argparse.ArgumentTypeError(f'{kind} must be >= {low}, got {text!r}')
        return v
    return parse


PLOT_SUFFIXES = {'.png': b'\x89PNG', '.pdf': b'%PDF', '.svg': b'<'}
"""Figure formats and the first bytes of such a file."""


def check_output_path(p: argparse.ArgumentParser, flag: str, path: Path | None, *,
                      suffixes: Sequence[str] = (), image: bool = False) -> None:
    """A derived output (``--json``, ``--trace``, ``--plot``) may be overwritten, but only a
    file of its own kind in an existing directory: anything else is a one-line usage error.

    Parameters
    ----------
    p : ArgumentParser
        Reports the error (exit 2).
    flag : str
        The option, for the message (``'--plot'``).
    path : Path or None
        The value (None: not given).
    suffixes : sequence of str
        Allowed file name endings (empty: any).
    image : bool
        An existing file there must already be an image of its suffix's format.
    """
    if path is None:
        return
    if path.is_dir():
        p.error(f'{flag} {str(path)!r}: is a directory')
    if not path.parent.is_dir():
        p.error(f'{flag}: directory {str(path.parent)!r} does not exist')
    if suffixes and path.suffix.lower() not in suffixes:
        p.error(f"{flag} {str(path)!r}: must end in {', '.join(suffixes)}")
    if image and path.exists():
        with open(path, 'rb') as fh:
            head = fh.read(8).lstrip()
        if not head.startswith(PLOT_SUFFIXES[path.suffix.lower()]):
            p.error(f'{flag} {str(path)!r}: exists and is not a {path.suffix[1:]} image; '
                    'refusing to overwrite it')


def check_output_dir(p: argparse.ArgumentParser, flag: str, path: Path | None) -> None:
    """An output directory (``--out``): created if missing, never a file."""
    if path is None:
        return
    if path.exists() and not path.is_dir():
        p.error(f'{flag} {str(path)!r}: is a file, not a directory')
    parent = next((q for q in path.absolute().parents if q.exists()), None)
    if parent is not None and not parent.is_dir():
        p.error(f'{flag} {str(path)!r}: {str(parent)!r} is a file, not a directory')
