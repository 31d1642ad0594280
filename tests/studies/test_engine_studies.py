"""The studies on either engine: the same figures, ``--engine`` on the command line, and a
machine without numba running everything on the Python engine."""

from __future__ import annotations

import json
import os
import subprocess

import numpy as np
import pytest
from helpers import PY, REPO

from hdd_common import jit
from hdd_nn.rbf import named_config
from hdd_studies import engine
from hdd_studies.design.maps import grid_axes, section5_performance

needs_numba = pytest.mark.skipif(not jit.AVAILABLE, reason='numba is not installed')

# simulate.py with numba made unimportable (a None entry in sys.modules fails its import).
_NO_NUMBA = ("import runpy, sys; sys.modules['numba'] = None; sys.argv = sys.argv[1:]; "
             "runpy.run_path(sys.argv[0], run_name='__main__')")


@needs_numba
def test_map_cells_are_the_same_on_both_engines(monkeypatch):
    """The stable cells (the grid's highest gain, near instability, turns the numpy batch's
    last-bit differences into other figures: docs/performance.md)."""
    cfg = named_config('paper-sim')
    gammas, sigmas = grid_axes(cfg, 3)
    got = {}
    for eng in engine.ENGINES:
        monkeypatch.setenv(engine.ENV, eng)
        got[eng] = section5_performance(cfg, gammas[:2], sigmas, duration_s=0.03)
    np.testing.assert_array_equal(got['compiled']['settling_time_s'],
                                  got['python']['settling_time_s'])
    np.testing.assert_allclose(got['compiled']['overshoot'], got['python']['overshoot'],
                               rtol=1e-12, atol=0)


def _simulate(tmp_path, name, *args, numba=True):
    env = {k: v for k, v in os.environ.items() if k != engine.ENV}
    out = tmp_path / f'{name}.json'
    cmd = [str(REPO / 'scripts' / 'simulate.py'), '--nn', 'rbf', '--duration', '0.02',
           '--json', str(out), *args]
    cmd = [PY, *cmd] if numba else [PY, '-c', _NO_NUMBA, *cmd]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    return proc, out


@pytest.mark.graph
def test_simulate_says_its_engine_and_runs_without_numba(tmp_path):
    """Without numba: the Python engine, said in one line, the same metrics as the default
    engine; asking for the compiled one is a one-line usage error."""
    ref, ref_json = _simulate(tmp_path, 'default')
    assert ref.returncode == 0, ref.stderr
    assert ref.stderr.splitlines()[0] == engine.describe('compiled' if jit.AVAILABLE
                                                          else 'python')
    bare, bare_json = _simulate(tmp_path, 'bare', numba=False)
    assert bare.returncode == 0, bare.stderr
    assert bare.stderr.splitlines() == [
        "engine: python (numba is not importable (import of numba halted; None in "
        "sys.modules))"]
    assert json.loads(bare_json.read_text()) == json.loads(ref_json.read_text())
    bad, _ = _simulate(tmp_path, 'bad', '--engine', 'compiled', numba=False)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].endswith(
        '--engine: engine compiled needs numba: numba is not importable (import of numba '
        'halted; None in sys.modules)')
