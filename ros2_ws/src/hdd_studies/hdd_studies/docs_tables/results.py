"""The results JSONs: one named run of a tool each (its command, commit and date)."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RESULTS_DIR = 'docs/results'
"""Where the results JSONs live (relative to the repository root)."""


class DocsTablesError(ValueError):
    """A malformed marker, an unknown table, a missing or malformed results JSON (one line)."""



@dataclass(frozen=True)
class Result:
    """One named run: where its JSON is, what made it, and what it wrote."""

    path: str
    command: str | tuple[str, ...]
    commit: str
    date: str
    data: Any

    def line(self) -> str:
        """``docs/results/X.json: `scripts/x.py --flag`, commit abc1234, 2026-12-16``."""
        return (f'`{self.path}`: {display_command(self.command)}, commit {self.commit[:7]}, '
                f'{self.date}')


def load_result(root: str | Path, path: str) -> Result:
    """The results JSON at ``path`` (relative to ``root``)."""
    p = Path(root) / path
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise DocsTablesError(f'{path}: no such results JSON') from None
    except (OSError, ValueError) as exc:
        raise DocsTablesError(f'{path}: not a readable JSON ({exc})') from None
    src = doc.get('source') if isinstance(doc, dict) else None
    if not isinstance(src, dict) or 'data' not in doc or not all(
            k in src for k in ('command', 'commit', 'date')):
        raise DocsTablesError(f'{path}: a results JSON is {{"source": {{"command", "commit", '
                              '"date"}, "data": ...}')
    cmd = src['command']
    return Result(path, tuple(cmd) if isinstance(cmd, list) else str(cmd), str(src['commit']),
                  str(src['date']), doc['data'])


_OUTPUT_FLAGS = ('--json', '--out', '--bags', '--trace', '--plot')


def _short(command: str) -> list[str]:
    """The command's words without the interpreter and the flags that only name outputs."""
    words = shlex.split(command)
    if words and Path(words[0]).name.startswith('python'):
        words = words[1:]
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w in _OUTPUT_FLAGS:
            skip = True
        elif not w.startswith(tuple(f'{f}=' for f in _OUTPUT_FLAGS)):
            out.append(w)
    return out


def display_command(command: str | Sequence[str]) -> str:
    """A command as the docs show it (Markdown code): without the interpreter and the output
    paths; several commands of one script as one, the values that differ as their flags'
    names (```scripts/certify.py --loop LOOP --nn NN` x 7``)."""
    if isinstance(command, str):
        return f"`{' '.join(_short(command))}`"
    runs = [_short(c) for c in command]
    if len(runs) == 1:
        return f"`{' '.join(runs[0])}`"
    if len({len(r) for r in runs}) != 1:
        return f"`{' '.join(runs[0])}` and {len(runs) - 1} more"
    words = []
    for i, ws in enumerate(zip(*runs, strict=True)):
        if len(set(ws)) == 1:
            words.append(ws[0])
        else:
            flag = runs[0][i - 1] if i and runs[0][i - 1].startswith('--') else 'VALUE'
            words.append(flag.lstrip('-').upper().replace('-', '_'))
    return f"`{' '.join(words)}` x {len(runs)}"


def git_commit(root: str | Path) -> str:
    """HEAD of the repository at ``root``."""
    return subprocess.run(['git', '-C', str(root), 'rev-parse', 'HEAD'], check=True,
                          capture_output=True, text=True).stdout.strip()


def record(out: str | Path, data: Any, command: str | Sequence[str], commit: str,
           date: str) -> Path:
    """Write the results JSON of one named run (``data``: what the tool wrote)."""
    cmd = command if isinstance(command, str) else list(command)
    doc = {'source': {'command': cmd, 'commit': commit, 'date': date}, 'data': data}
    path = Path(out)
    path.write_text(json.dumps(doc, indent=1, sort_keys=False) + '\n')
    return path


_CELL = re.compile(r'^(?P<s>-|\d+(?:\.\d+)?)/(?P<o>\d+(?:\.\d+)?)$')


def parse_gamma_sweep(text: str) -> dict:
    """The grid ``scripts/tune_gamma.py`` prints (Markdown) as data: ``central`` (Gamma_c),
    ``ratio``, and ``cells[ratio][central]``: per step [settling ms (None: not settled),
    overshoot]. The script prints no JSON; this is its output, parsed."""
    rows = [line for line in text.splitlines() if line.startswith('|')]
    if len(rows) < 3:
        raise DocsTablesError('tune_gamma output: no table')
    head = [c.strip() for c in rows[0].strip('|').split('|')]
    central = [float(h.removeprefix('Gamma_c = ')) for h in head[1:]]
    ratios, cells = [], {}
    for line in rows[2:]:
        parts = [c.strip() for c in line.strip('|').split('|')]
        r = float(parts[0])
        ratios.append(r)
        per = {}
        for g, cell in zip(central, parts[1:], strict=True):
            steps = []
            for one in cell.split(';'):
                m = _CELL.match(one.strip())
                if m is None:
                    raise DocsTablesError(f'tune_gamma output: bad cell {one!r}')
                steps.append([None if m['s'] == '-' else float(m['s']), float(m['o'])])
            per[repr(g)] = steps
        cells[repr(r)] = per
    return {'central': central, 'ratio': ratios, 'cells': cells}


