"""The marked blocks of the Markdown files: find, render, check and write them."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hdd_studies.docs_tables.render import TABLES
from hdd_studies.docs_tables.results import RESULTS_DIR, DocsTablesError, load_result

BEGIN = re.compile(r'^<!-- table: (?P<name>[a-z0-9][a-z0-9-]*) \(from (?P<src>[^()]+)\) -->$')
END = '<!-- end table -->'


@dataclass(frozen=True)
class Block:
    """One marked table in a Markdown file."""

    file: str
    line: int
    name: str
    sources: tuple[str, ...]
    body: str
    start: int
    end: int


@dataclass(frozen=True)
class Mismatch:
    """A table (or a parameter file) that differs from its rendering."""

    where: str
    what: str

    def __str__(self) -> str:
        return f'{self.where}: {self.what}'


def blocks(text: str, file: str = '') -> list[Block]:
    """The marked tables of one Markdown text, in order."""
    out = []
    lines = text.splitlines(keepends=True)
    pos, i = 0, 0
    offsets = []
    for ln in lines:
        offsets.append(pos)
        pos += len(ln)
    offsets.append(pos)
    while i < len(lines):
        m = BEGIN.match(lines[i].rstrip('\n'))
        if m is None:
            if lines[i].startswith('<!-- table:') or lines[i].rstrip('\n') == END:
                raise DocsTablesError(f'{file}:{i + 1}: malformed table marker '
                                      f'{lines[i].strip()!r}')
            i += 1
            continue
        j = i + 1
        while j < len(lines) and lines[j].rstrip('\n') != END:
            if lines[j].startswith('<!-- table:'):
                raise DocsTablesError(f'{file}:{j + 1}: table marker inside table '
                                      f"{m['name']!r} (opened at line {i + 1})")
            j += 1
        if j == len(lines):
            raise DocsTablesError(f"{file}:{i + 1}: table {m['name']!r} has no {END!r}")
        sources = tuple(s.strip() for s in m['src'].split(','))
        out.append(Block(file, i + 1, m['name'], sources,
                         ''.join(lines[i + 1:j]), offsets[i + 1], offsets[j]))
        i = j + 1
    return out


def render(name: str, sources: Sequence[str], root: str | Path = '.') -> str:
    """The text of table ``name`` rendered from the results JSONs ``sources``."""
    if name not in TABLES:
        raise DocsTablesError(f'unknown table {name!r}; known: {", ".join(sorted(TABLES))}')
    for s in sources:
        if not s.startswith(RESULTS_DIR + '/') or not s.endswith('.json'):
            raise DocsTablesError(f'table {name!r}: {s!r} is not a JSON under {RESULTS_DIR}/')
    return TABLES[name]([load_result(root, s) for s in sources])


def render_text(text: str, root: str | Path = '.', file: str = '') -> str:
    """``text`` with every marked table re-rendered."""
    out, pos = [], 0
    for b in blocks(text, file):
        out += [text[pos:b.start], render(b.name, b.sources, root)]
        pos = b.end
    out.append(text[pos:])
    return ''.join(out)


EXCLUDED_DOCS = ()
"""Docs never scanned (none: a file without markers has nothing to check)."""


def doc_files(root: str | Path = '.') -> list[Path]:
    """README.md and docs/*.md under ``root``."""
    r = Path(root)
    return [p for p in [r / 'README.md', *sorted((r / 'docs').glob('*.md'))]
            if p.is_file() and p.name not in EXCLUDED_DOCS]


def _param_mismatches(root: Path) -> list[Mismatch]:
    from hdd_nn.params_files import stale_files

    src = root / 'ros2_ws' / 'src'
    return [Mismatch(f'ros2_ws/src/{p}', 'differs from its generation from the registry '
                     '(hdd_nn.params_files)') for p in stale_files(src)]


def check(root: str | Path = '.', params: bool = True) -> list[Mismatch]:
    """Every table that differs from its rendering (and, with ``params``, every generated
    parameter file that differs from its generation), in file order."""
    root = Path(root)
    out = []
    for path in doc_files(root):
        rel = path.relative_to(root).as_posix()
        text = path.read_text()
        for b in blocks(text, rel):
            if b.body != render(b.name, b.sources, root):
                out.append(Mismatch(f'{rel}:{b.line}', f'table {b.name!r} differs from its '
                                    f"rendering from {', '.join(b.sources)}"))
    if params:
        out += _param_mismatches(root)
    return out


def write(root: str | Path = '.', params: bool = True) -> list[str]:
    """Re-render every table in place (and write the parameter files); returns the files
    changed."""
    root = Path(root)
    changed = []
    for path in doc_files(root):
        text = path.read_text()
        new = render_text(text, root, path.relative_to(root).as_posix())
        if new != text:
            path.write_text(new)
            changed.append(path.relative_to(root).as_posix())
    if params:
        from hdd_nn.params_files import write_files

        src = root / 'ros2_ws' / 'src'
        changed += [p.relative_to(root).as_posix() for p in write_files(src)]
    return changed
