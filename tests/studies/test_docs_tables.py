"""The docs' results tables equal their rendering from docs/results/*.json; the nodes' parameter
files equal their generation from the registry (hdd_studies.docs_tables, hdd_nn.params_files)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from helpers import REPO

from hdd_nn import params_files
from hdd_studies import docs_tables as dt

REPO = REPO
SCRIPT = REPO / 'scripts' / 'docs_tables.py'
SRC = REPO / 'ros2_ws' / 'src'


def _all_blocks(root: Path = REPO) -> list[dt.Block]:
    out = []
    for path in dt.doc_files(root):
        out += dt.blocks(path.read_text(), path.relative_to(root).as_posix())
    return out


def _copy_docs(tmp: Path) -> Path:
    """README, docs/*.md, docs/results/ and the parameter files under ``tmp``."""
    shutil.copy(REPO / 'README.md', tmp / 'README.md')
    (tmp / 'docs').mkdir()
    for p in (REPO / 'docs').glob('*.md'):
        shutil.copy(p, tmp / 'docs' / p.name)
    shutil.copytree(REPO / dt.RESULTS_DIR, tmp / dt.RESULTS_DIR)
    for rel in params_files.GENERATED:
        (tmp / 'ros2_ws' / 'src' / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SRC / rel, tmp / 'ros2_ws' / 'src' / rel)
    return tmp


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120)


# --------------------------------------------------------------------------------------------
# The committed docs
# --------------------------------------------------------------------------------------------

def test_every_table_and_parameter_file_equals_its_rendering():
    bad = dt.check(REPO)
    assert bad == [], f'{bad[0]}: run scripts/docs_tables.py --write'


def test_the_results_sections_are_rendered():
    """The files that carry results have their tables behind markers, and every renderer is
    used by some table (none can rot unchecked)."""
    by_file: dict[str, list[str]] = {}
    for b in _all_blocks():
        by_file.setdefault(b.file, []).append(b.name)
    for f, n in {'README.md': 4, 'docs/reproduction.md': 2, 'docs/spinstand.md': 9,
                 'docs/certificate.md': 3, 'docs/robustness.md': 2}.items():
        assert len(by_file.get(f, [])) >= n, (f, by_file.get(f))
    used = {n for names in by_file.values() for n in names}
    assert used == set(dt.TABLES), set(dt.TABLES) ^ used


def test_every_results_json_names_its_run():
    for path in sorted((REPO / dt.RESULTS_DIR).glob('*.json')):
        r = dt.load_result(REPO, path.relative_to(REPO).as_posix())
        cmds = [r.command] if isinstance(r.command, str) else list(r.command)
        assert cmds and all('scripts/' in c for c in cmds), cmds
        assert len(r.commit) == 40 and int(r.commit, 16) >= 0, r.commit
        assert len(r.date) == 10 and r.date[4] == r.date[7] == '-', r.date


# --------------------------------------------------------------------------------------------
# The check cannot pass vacuously
# --------------------------------------------------------------------------------------------

_KEEP = {'config', 'central', 'ratio', 'amplitude_um', 'gain_ts', 'target_db', 'dsa_settings',
         'df_frequencies_hz'}
"""Keys whose numbers are labels the renderers look things up by (left as they are)."""


def _perturbed(x, key: str = ''):
    if key in _KEEP:
        return x
    if isinstance(x, dict):
        return {k: _perturbed(v, k) for k, v in x.items()}
    if isinstance(x, list):
        return [_perturbed(v, key) for v in x]
    if isinstance(x, float):
        return x * 1.37 + 0.011
    return x


@pytest.mark.parametrize('block', _all_blocks(), ids=lambda b: f'{b.file}:{b.name}')
def test_a_changed_json_changes_the_rendering(block, tmp_path):
    """Every table's rendering depends on the numbers of its JSON(s)."""
    root = _copy_docs(tmp_path)
    before = dt.render(block.name, block.sources, root)
    for src in block.sources:
        p = root / src
        doc = json.loads(p.read_text())
        doc['data'] = _perturbed(doc['data'])
        p.write_text(json.dumps(doc))
    after = dt.render(block.name, block.sources, root)
    assert after != before
    assert before == block.body


@pytest.mark.graph
def test_check_and_cli_name_the_first_table_that_differs(tmp_path):
    root = _copy_docs(tmp_path)
    assert dt.check(root) == []
    p = root / dt.RESULTS_DIR / 'section5.json'
    doc = json.loads(p.read_text())
    nominal = next(r for r in doc['data'] if r['case'] == 'nominal')
    nominal['overshoot'] = 0.6
    p.write_text(json.dumps(doc))
    bad = dt.check(root)
    assert [m.what.split("'")[1] for m in bad] == ['readme-section5', 'section5-results']
    assert bad[0].where.startswith('README.md:')
    r = _run_cli('--check', '--root', str(root))
    assert r.returncode == 1
    assert r.stderr.startswith("docs_tables.py: README.md:") and 'readme-section5' in r.stderr
    assert r.stderr.count('\n') == 1
    # --write re-renders both in place; the check then passes and the new number is in
    assert dt.write(root, params=False) == ['README.md', 'docs/reproduction.md']
    assert dt.check(root) == []
    assert 'nominal overshoot 0.600' in (root / 'README.md').read_text()


def test_check_names_a_stale_parameter_file(tmp_path):
    root = _copy_docs(tmp_path)
    rel = 'hdd_nn/config/section5.yaml'
    f = root / 'ros2_ws' / 'src' / rel
    f.write_text(f.read_text().replace('0.015000000000000001', '0.006'))
    bad = dt.check(root)
    assert [m.where for m in bad] == [f'ros2_ws/src/{rel}']
    assert dt.write(root) == [f'ros2_ws/src/{rel}']
    assert f.read_text() == (SRC / rel).read_text()


# --------------------------------------------------------------------------------------------
# Markers and results JSONs that are wrong
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize('text, needle', [
    ('<!-- table: nosuch (from docs/results/section5.json) -->\nx\n<!-- end table -->\n',
     "unknown table 'nosuch'"),
    ('<!-- table: section5-results (from docs/results/none.json) -->\n<!-- end table -->\n',
     'docs/results/none.json: no such results JSON'),
    ('<!-- table: section5-results (from results/x.json) -->\n<!-- end table -->\n',
     'is not a JSON under docs/results/'),
    ('<!-- table: section5-results (from docs/results/section5.json) -->\nx\n',
     "table 'section5-results' has no '<!-- end table -->'"),
    ('<!-- table: Bad Name -->\n', 'malformed table marker'),
    ('<!-- table: spinstand-scaling (from docs/results/spinstand.json) -->\n<!-- end table -->\n',
     'is rendered from 2 results JSON(s), its marker names 1'),
])
def test_bad_markers_are_one_line_errors(text, needle, tmp_path):
    root = _copy_docs(tmp_path)
    (root / 'docs' / 'extra.md').write_text(text)
    with pytest.raises(dt.DocsTablesError) as info:
        dt.check(root)
    assert needle in str(info.value) and '\n' not in str(info.value)


@pytest.mark.graph
def test_the_cli_refuses_a_bad_marker_with_exit_2(tmp_path):
    root = _copy_docs(tmp_path)
    (root / 'docs' / 'extra.md').write_text(
        '<!-- table: nosuch (from docs/results/section5.json) -->\n<!-- end table -->\n')
    r = _run_cli('--check', '--root', str(root))
    assert r.returncode == 2 and r.stderr.count('\n') == 1
    assert r.stderr.startswith("docs_tables.py: error: unknown table 'nosuch'")


def test_a_results_json_without_its_source_is_refused(tmp_path):
    root = _copy_docs(tmp_path)
    p = root / dt.RESULTS_DIR / 'section5.json'
    p.write_text(json.dumps({'data': json.loads(p.read_text())['data']}))
    with pytest.raises(dt.DocsTablesError, match='a results JSON is'):
        dt.check(root)


# --------------------------------------------------------------------------------------------
# Recording a run
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_record_writes_a_results_json_that_loads(tmp_path):
    raw = tmp_path / 'raw.json'
    raw.write_text(json.dumps({'x': 1.5}))
    out = tmp_path / 'docs' / 'results' / 'x.json'
    out.parent.mkdir(parents=True)
    r = _run_cli('--record', str(out), '--from', str(raw), '--command',
                 '.venv/bin/python scripts/x.py --json /tmp/raw.json --flag',
                 '--commit', 'a' * 40, '--date', '2026-01-02')
    assert r.returncode == 0, r.stderr
    res = dt.load_result(tmp_path, 'docs/results/x.json')
    assert (res.data, res.commit, res.date) == ({'x': 1.5}, 'a' * 40, '2026-01-02')
    assert res.line() == ('`docs/results/x.json`: `scripts/x.py --flag`, commit aaaaaaa, '
                          '2026-01-02')
    r = _run_cli('--record', str(out), '--from', str(raw))
    assert r.returncode == 2 and 'one --command for each --from' in r.stderr


def test_display_command_of_several_runs():
    cmds = [f'python scripts/certify.py --loop {lp} --nn {n} --json /tmp/{n}.json'
            for lp, n in (('section5', 'paper-sim'), ('section6', 'table2-node5'))]
    assert dt.display_command(cmds) == '`scripts/certify.py --loop LOOP --nn NN` x 2'


def test_gamma_sweep_output_parses():
    text = ('Settling ...\n\n| ratio | Gamma_c = 0.01 | Gamma_c = 0.02 |\n|---|---|---|\n'
            '| 0.5 | 1.7/0.52 ; -/0.50 | 1.5/0.54 ; 2.5/0.50 |\n')
    d = dt.parse_gamma_sweep(text)
    assert d == {'central': [0.01, 0.02], 'ratio': [0.5],
                 'cells': {'0.5': {'0.01': [[1.7, 0.52], [None, 0.5]],
                                   '0.02': [[1.5, 0.54], [2.5, 0.5]]}}}


# --------------------------------------------------------------------------------------------
# The parameter files
# --------------------------------------------------------------------------------------------

def test_parameter_files_are_their_generation():
    assert params_files.stale_files(SRC) == []
    assert set(params_files.GENERATED) == {
        p.relative_to(SRC).as_posix() for p in SRC.glob('*/config/*.yaml')}


@pytest.mark.parametrize('rel', list(params_files.GENERATED))
def test_each_parameter_file_has_one_section_of_its_node(rel):
    doc = yaml.safe_load((SRC / rel).read_text())
    node = rel.split('/')[0].removeprefix('hdd_')
    assert list(doc) == [node] and list(doc[node]) == ['ros__parameters']


def test_parameter_files_restate_the_registry_and_the_nodes_defaults():
    from hdd_common import registry
    from hdd_lockstep.reactive import ReactiveNode
    from hdd_plant import plant_node

    def params(rel: str) -> dict:
        node = rel.split('/')[0].removeprefix('hdd_')
        return yaml.safe_load((SRC / rel).read_text())[node]['ros__parameters']

    for model, rel in (('peng', 'hdd_plant/config/section5.yaml'),
                       ('spinstand', 'hdd_plant/config/spinstand.yaml')):
        p = params(rel)
        assert p['plant_model'] == model
        for k, v in registry.plant(model).defaults().items():
            assert p[k] == v, (rel, k)
    run = {s.name: s.default for s in plant_node.RUN_PARAMS}
    peer = {s.name: s.default for s in ReactiveNode.PEER_PARAMS}
    for name, value, _ in params_files.RUN_SETTINGS:
        assert value == run[name] or name == 'use_nn', name
    for name, value, _ in params_files.PEER_SETTINGS:
        assert value == peer[name], name
    ctrl = params('hdd_controller/config/section5.yaml')
    assert {k: ctrl[k] for k in registry.controller('pid').defaults()} == \
        registry.controller('pid').defaults()
    nn = yaml.safe_load((SRC / 'hdd_nn/config/section5.yaml').read_text())['nn']
    cfg = registry.resolve_config(nn['ros__parameters']['config'])
    text = (SRC / 'hdd_nn/config/section5.yaml').read_text()
    assert f'# gamma: [{", ".join(repr(g) for g in cfg.gamma)}]' in text
