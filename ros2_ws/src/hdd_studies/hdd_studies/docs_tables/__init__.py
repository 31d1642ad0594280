"""The results tables of the docs, rendered from committed JSONs of named runs (no rclpy).

Every results table (or results paragraph) of ``README.md`` and ``docs/*.md`` sits between two
markers::

    <!-- table: NAME (from docs/results/X.json) -->
    ...rendered text...
    <!-- end table -->

and its text is what :data:`TABLES` ``[NAME]`` renders from the named JSONs (several: separated
by commas). A results JSON holds one named run of one of the project's tools::

    {"source": {"command": "scripts/spinstand.py --sensitivity ...", "commit": "<sha>",
                "date": "YYYY-MM-DD"},
     "data": <what the tool wrote: its --json, or metrics.json, ...>}

(``command`` may be a list: one run of several commands, e.g. the certificate of every
configuration). Every rendering ends with a line naming its run, so a table says where its
numbers come from. :func:`record` writes such a JSON from a tool's output.

:func:`check` compares every marked block with its rendering, and the nodes' parameter files
with their generation from the registry (:mod:`hdd_nn.params_files`); :func:`write`
re-renders both in place. Front end: ``scripts/docs_tables.py [--check] [--write]``;
``tests/studies/test_docs_tables.py`` runs the check.
"""

from __future__ import annotations

from hdd_studies.docs_tables import (  # noqa: F401
    certificate,
    montecarlo,
    readme,
    section5,
    spinstand,
)
from hdd_studies.docs_tables.blocks import (
    BEGIN,
    END,
    Block,
    Mismatch,
    blocks,
    check,
    doc_files,
    render,
    render_text,
    write,
)
from hdd_studies.docs_tables.render import TABLES
from hdd_studies.docs_tables.results import (
    RESULTS_DIR,
    DocsTablesError,
    Result,
    display_command,
    git_commit,
    load_result,
    parse_gamma_sweep,
    record,
)

__all__ = ['BEGIN', 'END', 'RESULTS_DIR', 'TABLES', 'Block', 'DocsTablesError', 'Mismatch',
           'Result', 'blocks', 'check', 'display_command', 'doc_files', 'git_commit',
           'load_result', 'parse_gamma_sweep', 'record', 'render', 'render_text', 'write']
