"""Formatting of the rendered text and the registry of renderers (:data:`TABLES`)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Iterable, Sequence

from hdd_studies.docs_tables.results import DocsTablesError, Result

WIDTH = 97
"""Line width of the rendered paragraphs (tables are never wrapped)."""


def _f(x: float | None, nd: int = 1, none: str = '-') -> str:
    """``x`` with ``nd`` decimals (never ``-0.0``); ``none`` for None or non-finite."""
    if x is None or not math.isfinite(x):
        return none
    s = f'{x:.{nd}f}'
    return s.lstrip('-') if float(s) == 0.0 else s


def _rng(values: Iterable[float], nd: int = 1) -> str:
    v = [x for x in values if x is not None]
    lo, hi = _f(min(v), nd), _f(max(v), nd)
    return lo if lo == hi else f'{lo}-{hi}'


def _within(x: float, step: float) -> str:
    """The bound ``x`` rounded up to a multiple of ``step`` (``'0.1'`` for 0.07, step 0.1)."""
    nd = max(0, -math.floor(math.log10(step) + 1e-9))
    return _f(math.ceil(x / step - 1e-9) * step, nd)


def _g(x: float, sig: int = 3) -> str:
    return f'{x:.{sig}g}'


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    out = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    out += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return out


def _block(lines: Sequence[str], results: Sequence[Result], after: Sequence[str] = ()) -> str:
    """A rendered table: the lines, the paragraphs after it, and the line naming the run."""
    out = ['', *lines, '']
    for para in [*after, 'Run: ' + '; '.join(r.line() for r in results) + '.']:
        out += [*_wrap(para), '']
    return '\n'.join(out) + '\n'


def _wrap(text: str, width: int = WIDTH) -> list[str]:
    return textwrap.wrap(text, width, break_on_hyphens=False, break_long_words=False)


def _bullet(text: str, results: Sequence[Result]) -> str:
    """A rendered README bullet, wrapped, ending with its run."""
    runs = '; '.join(r.line() for r in results)
    body = _wrap(f'{text} (run: {runs}).', WIDTH - 2)
    return '\n'.join(['- ' + body[0], *('  ' + b for b in body[1:])]) + '\n'



Renderer = Callable[[Sequence[Result]], str]
TABLES: dict[str, Renderer] = {}
"""Table name -> its renderer (the results of the marker's JSONs, in order -> text)."""


def table(name: str, n_results: int = 1) -> Callable[[Renderer], Renderer]:
    def register(fn: Renderer) -> Renderer:
        def checked(results: Sequence[Result]) -> str:
            if len(results) != n_results:
                raise DocsTablesError(f'table {name!r} is rendered from {n_results} results '
                                      f'JSON(s), its marker names {len(results)}')
            try:
                return fn(results)
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                if isinstance(exc, DocsTablesError):
                    raise
                raise DocsTablesError(
                    f"table {name!r}: {', '.join(r.path for r in results)} lacks what it "
                    f'needs ({type(exc).__name__}: {exc})') from None
        checked.__doc__ = fn.__doc__
        TABLES[name] = checked
        return checked
    return register


