"""The study runner, its acceptance claims, the CLI and the Table 2 parameter files."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml
from helpers import REPO

from hdd_nn.params_files import FILES, NODE_NAME, params_yaml
from hdd_nn.rbf import TABLE2_NODE_SETS, named_config
from hdd_studies.spinstand.report import JSON_CONFIG_KEYS, JSON_LOOP_KEYS
from hdd_studies.spinstand.study import StudyConfig, run_loop

ROOT = REPO
SCRIPT = ROOT / 'scripts' / 'spinstand.py'
CONFIG_DIR = ROOT / 'ros2_ws' / 'src' / 'hdd_nn' / 'config'

# A short high-frequency study of the Section 6 loop: sweep 300 Hz - 8 kHz with refinement.
SHORT = StudyConfig(loops=('section6',), f_min_hz=300.0, f_max_hz=8000.0, n_freqs=16,
                    refine=2, settle_s=0.03, spectrum_seeds=1, spectrum_resolution_hz=100.0,
                    step_runs=2, step_pre_s=0.005, step_post_s=0.005, sensitivity=False)


@pytest.fixture(scope='module')
def short_study():
    return run_loop('section6', SHORT)['summary']


@pytest.mark.slow
def test_nn_never_makes_the_high_frequency_peak_more_than_1_db_worse(short_study):
    rows = short_study['configs']
    lin = rows['linear']
    assert lin['er_peak_db'] == pytest.approx(13.6, abs=0.5)  # the resonant peak is found
    for name in TABLE2_NODE_SETS:
        assert rows[name]['er_peak_db'] - lin['er_peak_db'] < 1.0, name
        assert rows[name]['er_peak_below_4khz_db'] - lin['er_peak_below_4khz_db'] < 1.0, name


def test_short_study_reports_margins_and_bandwidth(short_study):
    assert short_study['crossover_hz'] == pytest.approx(1460.0, abs=5.0)
    assert short_study['closed_loop_max_pole'] < 1.0
    for row in short_study['configs'].values():
        assert 500.0 < row['er_bandwidth_hz'] < 1200.0
        assert row['pes_3sigma_um'] > 0.0


def test_study_config_is_validated():
    for kw in (dict(loops=('section7',)), dict(n_freqs=1), dict(f_min_hz=9000.0),
               dict(amplitude_um=0.0), dict(refine=-1), dict(pivot_scaling='amps'),
               dict(step_runs=True)):
        with pytest.raises(ValueError):
            StudyConfig(**kw)


@pytest.mark.graph
def test_cli_help_documents_the_flags():
    r = subprocess.run([sys.executable, str(SCRIPT), '--help'], capture_output=True,
                       text=True, check=True)
    for flag in ('--json', '--out', '--loops', '--n-freqs', '--sweep-seeds', '--step-runs',
                 '--pivot-scaling', '--quick', '--no-sensitivity', '--no-figures'):
        assert flag in r.stdout


@pytest.mark.graph
@pytest.mark.parametrize('argv', [['--bogus'], ['--n-freqs', 'x'], ['--loops', 'nope'],
                                  ['--f-min', '100', '--f-max', '50'],
                                  ['--json', '/nonexistent/dir/s.json']])
def test_cli_bad_flags_exit_2_with_one_line(argv, tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPT), '--out', str(tmp_path), *argv],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and 'error' in r.stderr


@pytest.mark.graph
def test_cli_writes_json_report_and_figures(tmp_path):
    js = tmp_path / 'study.json'
    r = subprocess.run(
        [sys.executable, str(SCRIPT), '--out', str(tmp_path), '--json', str(js), '--quiet',
         '--loops', 'section6', '--f-min', '300', '--n-freqs', '6', '--refine', '1',
         '--spectrum-seeds', '1', '--resolution', '100', '--step-runs', '2', '--settle',
         '0.02', '--no-sensitivity'], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads(js.read_text())
    lp = doc['loops']['section6']
    for key in JSON_LOOP_KEYS:
        assert isinstance(lp[key], float)
    assert set(lp['configs']) == {'linear', *TABLE2_NODE_SETS}
    for row in lp['configs'].values():
        for key in JSON_CONFIG_KEYS:
            assert key in row
    report = (tmp_path / 'report.md').read_text()
    assert 'Table 3 analogue' in report and 'Table 4 analogue' in report
    assert (tmp_path / 'fig13_nodes235.png').stat().st_size > 10_000


@pytest.mark.parametrize('name', list(TABLE2_NODE_SETS))
def test_table2_parameter_files_match_named_config(name):
    path = CONFIG_DIR / FILES[name]
    assert path.read_text() == params_yaml(name), f'regenerate {path.name}'
    doc = yaml.safe_load(path.read_text())
    p = doc[NODE_NAME]['ros__parameters']
    cfg = named_config(name)
    assert p['config'] == name and p['ts_s'] == cfg.ts_s
    for field in ('centers_y_um', 'centers_dy_um', 'widths_y_um', 'widths_dy_um', 'gamma'):
        assert tuple(p[field]) == getattr(cfg, field)
    assert p['sigma'] == cfg.sigma and p['law'] == cfg.law
