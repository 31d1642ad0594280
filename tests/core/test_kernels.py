"""The compiled kernels against their Python references, sample for sample, and the engine
selection (the flag, the default, the cache directory)."""

from __future__ import annotations

import argparse
import io

import numpy as np
import pytest

from hdd_common import jit
from hdd_common.scenario import StepScenario
from hdd_controller.batch import BatchSos
from hdd_controller.linear import section6_controller
from hdd_nn.batch import BatchRbf
from hdd_nn.rbf import resolve_config
from hdd_plant.batch import BatchSpinStand
from hdd_plant.spinstand import SpinStandScenario
from hdd_studies import engine
from hdd_studies.section5.loop import simulate
from hdd_studies.spinstand.engine import run_batch
from hdd_studies.spinstand.loops import batched_runs, stepwise_run

needs_numba = pytest.mark.skipif(not jit.AVAILABLE, reason='numba is not installed')

# The numpy batch (the Python engine's) computes arctan/exp in other last bits than math's:
# it stays within this of the scalar reference, relative to a signal's peak.
REL = 1e-12
SIGNALS = ('y', 'u_linear', 'u_nn', 'f_hat', 'f_true', 'pivot')


def _demand(scenarios):
    return np.array([[s.demand_um(k) for k in range(s.n_steps)] for s in scenarios])


def _assert_close(got, ref, key):
    peak = max(float(np.max(np.abs(ref))), 1e-300)
    err = float(np.max(np.abs(got - ref))) / peak
    assert err <= REL, f'{key}: {err:.2e} of its peak {peak:.3g}'


@needs_numba
@pytest.mark.parametrize('disturbance,nn', [('full', 'rbf'), ('full', 'off'),
                                            ('friction', 'table2-all9'), ('bias', 'rbf'),
                                            ('none', 'rbf')])
def test_simulate_compiled_is_the_python_engine_bit_for_bit(disturbance, nn):
    """Section 5 steps (stick-slip and its located events included): every sample, every
    signal, equal to the last bit."""
    sc = StepScenario(amplitude_um=1.0, duration_s=0.05, disturbance=disturbance, nn=nn)
    ref = simulate(sc, engine='python')
    got = simulate(sc, engine='compiled')
    for key in ('t', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat', 'pivot',
                'pivot_velocity', 'weights'):
        np.testing.assert_array_equal(getattr(got, key), getattr(ref, key), err_msg=key)
    if disturbance in ('friction', 'full'):  # the pivot moved, then stuck again
        moved = np.flatnonzero(ref.pivot_velocity != 0.0)
        assert moved.size and np.any(ref.pivot_velocity[moved[0]:] == 0.0)


@needs_numba
@pytest.mark.parametrize('loop', ['section5', 'section6'])
def test_batched_kernels_equal_the_scalar_reference(loop, monkeypatch):
    """Every run of a compiled batch is the step-by-step core objects' (the reference) bit
    for bit: add-on on and off, disk disturbances on, sine and step demands."""
    sc = [SpinStandScenario(demand=d, frequency_hz=f, duration_s=0.02, nn=nn, seed=s,
                            ts_s=1e-4 if loop == 'section5' else 1.0 / 33000.0)
          for d, f, nn, s in (('sine', 55.0, 'table2-nodes235', 1), ('step', 30.0, 'off', 2),
                              ('sine', 713.0, 'table2-all9', 3))]
    monkeypatch.setenv(engine.ENV, 'compiled')  # the studies' default where numba is
    out = batched_runs(loop, [s.nn for s in sc], [s.seed for s in sc], _demand(sc),
                       record=SIGNALS)
    for i, s in enumerate(sc):
        tr = stepwise_run(loop, s)
        for key in SIGNALS:
            np.testing.assert_array_equal(out[key][i], getattr(tr, key), f'run {i} {key}')


@needs_numba
def test_compiled_batch_equals_the_python_batch_through_stick_slip_and_weight_means():
    """d = 0 and no windage (the pivot sticks and breaks away); group-mean weights and
    progress calls as the Python engine gives them."""
    sc = [SpinStandScenario(demand=d, amplitude_um=a, duration_s=0.02, windage=False, seed=s,
                            nn='table2-node5', frequency_hz=30.0)
          for d, a, s in (('none', 0.0, 1), ('sine', 0.02, 2), ('step', 0.05, 3))]
    out, calls = {}, {}
    for eng in engine.ENGINES:
        plant = BatchSpinStand([s.plant_params() for s in sc], sc[0].n_steps)
        calls[eng] = []
        out[eng] = run_batch(plant, BatchSos(section6_controller(), 3),
                             BatchRbf([resolve_config('table2-node5')] * 3), _demand(sc),
                             record=('y', 'pivot', 'weights'), weight_groups=[0, 1, 0],
                             progress=lambda k, n, eng=eng: calls[eng].append(k), engine=eng)
    assert calls['compiled'] == calls['python']
    assert sorted(out['compiled']) == sorted(out['python'])
    for key, ref in out['python'].items():
        _assert_close(out['compiled'][key], ref, key)


@needs_numba
def test_the_python_engine_runs_where_the_kernels_cannot():
    """A plant already stepped: the compiled engine would start from reset, so the Python
    engine continues from the plant's state (and its sample limit is kept)."""
    plant = BatchSpinStand([SpinStandScenario().plant_params()], 5)
    run_batch(plant, BatchSos(section6_controller(), 1), None, np.zeros((1, 3)),
              engine='compiled')
    assert plant.k == 0  # the kernels ran on copies
    plant.step(np.zeros(1))
    with pytest.raises(IndexError):
        run_batch(plant, BatchSos(section6_controller(), 1), None, np.zeros((1, 5)),
                  engine='compiled')


def test_engine_names_default_and_one_line(monkeypatch):
    monkeypatch.delenv(engine.ENV, raising=False)
    assert engine.default_engine() == ('compiled' if jit.AVAILABLE else 'python')
    monkeypatch.setenv(engine.ENV, 'python')
    assert engine.resolve(None) == 'python'
    with pytest.raises(ValueError, match="'fast'"):
        engine.resolve('fast')
    monkeypatch.setattr(jit, 'AVAILABLE', False)
    monkeypatch.setattr(jit, 'UNAVAILABLE_REASON', 'numba is not importable (test)')
    monkeypatch.setenv(engine.ENV, 'compiled')
    assert engine.default_engine() == 'python'
    assert engine.describe('python') == 'engine: python (numba is not importable (test))'
    p = argparse.ArgumentParser(prog='x')
    engine.add_engine_argument(p)
    with pytest.raises(SystemExit) as exc:
        engine.engine_from_args(p, p.parse_args(['--engine', 'compiled']))
    assert exc.value.code == 2
    line = io.StringIO()
    assert engine.engine_from_args(p, p.parse_args([]), stream=line) == 'python'
    assert line.getvalue().count('\n') == 1 and 'numba is not importable' in line.getvalue()


@needs_numba
def test_cache_directory_falls_back_when_the_given_one_cannot_be_written(monkeypatch,
                                                                         tmp_path):
    blocker = tmp_path / 'a-file'
    blocker.write_text('')
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(blocker / 'cache'))  # below a file: no mkdir
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'xdg'))
    got = jit._cache_dir()
    assert got is not None and got.startswith(str(tmp_path / 'xdg'))
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(blocker / 'cache'))
    monkeypatch.setenv('XDG_CACHE_HOME', str(blocker / 'xdg'))
    monkeypatch.setattr(jit.tempfile, 'gettempdir', lambda: str(blocker / 'tmp'))
    assert jit._cache_dir() is None


@needs_numba
def test_the_loop_sum_of_g_r_stays_within_rounding_of_blas():
    """``blas=False`` sums the G_r product in another order: last bits only, in a stable
    loop (Section 5, NN on, stick-slip)."""
    from hdd_controller.batch import BatchPid
    from hdd_controller.linear import PidController, PidParams
    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams
    from hdd_studies.kernels import batch_plan, run_batch_compiled

    demand = np.zeros((3, 400))
    demand[:, 10:] = [[0.02], [0.5], [1.0]]
    out = {}
    for blas in (True, False):
        plan = batch_plan(BatchVcmPlant(PlantParams(), 3),
                          BatchPid(PidController(PidParams()), 3),
                          BatchRbf([resolve_config('paper-sim')] * 3), 400)
        out[blas] = run_batch_compiled(plan, demand, ('y', 'u_nn'), None, None, None, None,
                                       blas=blas)
    for key in ('y', 'u_nn'):
        _assert_close(out[False][key], out[True][key], key)


@needs_numba
@pytest.mark.parametrize('shape', [(11, 14), (11, 32), (13, 20), (1, 1), (3, 1100)])
def test_the_kernels_dgemv_is_numpy_dot_bit_for_bit(shape):
    """The G_r product's direct BLAS call (numpy.dot's dgemv without numba's checks, or
    numpy.dot itself past the constant table) gives numpy's sums to the last bit, and the
    direct call is the one in use."""
    from hdd_plant.kernels import _product_blas

    assert jit.DGEMV is not None  # scipy's capsule was found and registered
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    mat = rng.standard_normal(shape) * np.logspace(-8, 8, shape[1])
    z = rng.standard_normal(shape[1])
    work = np.full(shape[0], np.nan)
    _product_blas(mat, z, work)
    np.testing.assert_array_equal(work, np.dot(mat, z))


@needs_numba
@pytest.mark.graph
def test_a_process_forked_after_a_parallel_kernel_runs_kernels():
    """The spin-stand study forks its second process; GNU OpenMP would end such a child."""
    import os

    def batch():
        demand = np.ones((2, 30))
        plant = BatchSpinStand([SpinStandScenario().plant_params()] * 2, 30)
        return run_batch(plant, BatchSos(section6_controller(), 2), None, demand,
                         engine='compiled')['y']

    ref = batch()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: the same batch, its bytes back through the pipe
        os.close(r)
        try:
            os.write(w, batch().tobytes())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r, 'rb') as f:
        got = f.read()
    _, status = os.waitpid(pid, 0)
    assert status == 0
    assert np.frombuffer(got).reshape(ref.shape).tolist() == ref.tolist()


@needs_numba
def test_a_population_of_drives_is_each_drive_s_scalar_run(monkeypatch):
    """Per-run PlantParams (gain, bias and friction levels, mode scales): every run of the
    compiled batch is its drive's VcmPlant, PID and RBF stepped one sample at a time."""
    from hdd_controller.batch import BatchPid
    from hdd_controller.linear import PidController, PidParams
    from hdd_nn.rbf import RbfCompensator
    from hdd_plant.batch import BatchVcmPlant
    from hdd_plant.model import PlantParams, VcmPlant

    drives = [PlantParams(), PlantParams(gain_um_s2_per_v=2.2e8, bias_scale=1.3,
                                         friction_scale=0.7),
              PlantParams(friction_scale=1.5, mode_frequency_scales=(1.05,) * 5,
                          mode_damping_scales=(0.9,) * 5)]
    n_steps = 300
    demand = np.zeros((3, n_steps))
    demand[:, 10:] = 1.0
    cfg = resolve_config('paper-sim')
    out = run_batch(BatchVcmPlant(drives), BatchPid(PidController(PidParams()), 3),
                    BatchRbf([cfg] * 3), demand, record=('y', 'u_nn'), engine='compiled')
    for i, p in enumerate(drives):
        plant, ctrl, nn = VcmPlant(p), PidController(PidParams()), RbfCompensator(cfg)
        ys, unls = [], []
        for k in range(n_steps):
            y = plant.y_um
            u_nl, _ = nn.update(y, demand[i, k])
            plant.step(ctrl.update(y, demand[i, k]) + u_nl)
            ys.append(y)
            unls.append(u_nl)
        np.testing.assert_array_equal(out['y'][i], ys, err_msg=f'drive {i}')
        np.testing.assert_array_equal(out['u_nn'][i], unls, err_msg=f'drive {i}')
