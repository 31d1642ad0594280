"""The errors of reading and writing bags, each with a one-line message naming the file or
the value (the scripts print it and exit 2: a bad file or path)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class BagPathError(ValueError):
    """A bag path that must not be written (it exists already, or its parent is missing)."""


class SampleOrderError(ValueError):
    """A per-sample message that is not the next sample of its topic (stale, repeated,
    skipped or beyond the run): it is not written."""


RECOVER_HINT = 'scripts/bag.py recover'


class BagReadError(ValueError):
    """A bag that cannot be read: missing, empty, truncated or not an MCAP, or a malformed
    ``metadata.yaml``. The message is one line naming the file (bad input: exit 2)."""


class UnfinishedBagError(BagReadError):
    """A bag whose writer never finalised it (no ``metadata.yaml`` or no MCAP summary, e.g.
    the recorder was killed with SIGKILL): :func:`recover_bag` (``scripts/bag.py recover``)
    rebuilds a finalised bag from its complete chunks."""


def one_line(text: Any) -> str:
    """``text`` on one line (runs of white space, newlines included, become one space)."""
    return ' '.join(str(text).split())


def unfinished_error(f: Path, why: str, bag: Path) -> UnfinishedBagError:
    """The :class:`UnfinishedBagError` of storage file ``f`` of ``bag`` (``why``: what it
    lacks), naming the command that recovers it."""
    return UnfinishedBagError(f'{str(f)!r}: unfinished bag ({why}; the writer did not '
                              f'finalise it, e.g. killed with SIGKILL); rebuild a finalised '
                              f'copy with {RECOVER_HINT} {bag} --out NEW_BAG')
