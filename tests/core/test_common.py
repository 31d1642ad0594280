"""Unit tests of hdd_common: stamps, scenario validation, step metrics."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hdd_common.metrics import step_metrics, step_metrics_rows
from hdd_common.scenario import StepScenario
from hdd_common.stamps import ns_to_step, sec_nanosec_to_step, step_to_ns, step_to_sec_nanosec


@pytest.mark.parametrize('ts_s', [1e-4, 1 / 33000, 1 / 10000, 3.7e-5])
def test_stamp_round_trip_has_no_drift(ts_s):
    ks = np.arange(0, 10_000_000, 9973)
    for k in ks:
        k = int(k)
        assert ns_to_step(step_to_ns(k, ts_s), ts_s) == k
        sec, nsec = step_to_sec_nanosec(k, ts_s)
        assert 0 <= nsec < 1_000_000_000
        assert sec_nanosec_to_step(sec, nsec, ts_s) == k
    # t_k from k directly: identical to the rounded product, unlike an accumulated sum.
    acc = 0.0
    for _ in range(100_000):
        acc += ts_s
    assert step_to_ns(100_000, ts_s) == round(100_000 * ts_s * 1e9)
    assert abs(step_to_ns(100_000, ts_s) - acc * 1e9) < 1e3


@pytest.mark.parametrize('kwargs, needle', [
    ({'amplitude_um': 0.0}, 'amplitude_um'),
    ({'amplitude_um': math.nan}, 'amplitude_um'),
    ({'disturbance': 'wind'}, "'wind'"),
    ({'ts_s': -1e-4}, 'ts_s'),
    ({'ts_s': 0.0}, 'ts_s'),
    ({'duration_s': 1e-5}, 'duration_s'),
    ({'step_time_s': 1.0}, 'step_time_s'),
])
def test_scenario_rejects_bad_values(kwargs, needle):
    with pytest.raises(ValueError, match=needle.replace('(', r'\(')):
        StepScenario(**kwargs)


def test_scenario_demand_and_steps():
    sc = StepScenario(amplitude_um=0.5, duration_s=0.06, ts_s=1e-4, step_time_s=1e-3)
    assert sc.n_steps == 600
    assert sc.step_index == 10
    assert sc.demand_um(9) == 0.0
    assert sc.demand_um(10) == 0.5


def _second_order_step(zeta, wn, t):
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))


def test_step_metrics_on_analytic_second_order():
    zeta, wn = 0.3, 2 * math.pi * 200.0
    t = np.arange(0, 0.1, 1e-6)
    y = np.where(t >= 0.01, _second_order_step(zeta, wn, np.maximum(t - 0.01, 0.0)), 0.0)
    m = step_metrics(t, 2.0 * y, 2.0, 0.01)
    assert_allclose(m['overshoot'], math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)),
                    rtol=1e-4)
    # Settling: the last time the envelope-bounded response leaves the 2 % band.
    err = np.abs(y - 1.0)
    after = t >= 0.01
    last = t[after][np.nonzero(err[after] > 0.02)[0][-1] + 1] - 0.01
    assert_allclose(m['settling_time_s'], last, atol=1e-9)
    assert abs(m['steady_state_error_um']) < 1e-9
    assert m['steps'] == t.size


def test_step_metrics_never_settled_and_negative_steps():
    t = np.linspace(0, 1, 101)
    y = np.where(t > 0.5, 0.5, 0.0)
    assert math.isinf(step_metrics(t, y, 1.0, 0.1)['settling_time_s'])
    m = step_metrics(t, -np.where(t >= 0.1, 1.1, 0.0), -1.0, 0.1)
    assert_allclose(m['overshoot'], 0.1, rtol=1e-12)
    assert m['settling_time_s'] == float(t[t >= 0.1][0] - 0.1) or m['settling_time_s'] >= 0


def _loop_metrics(t, y, a, t0, band=0.02):
    """Settling time and overshoot sample by sample, in plain Python (the definition)."""
    idx = [k for k in range(t.size) if t[k] >= t0 - 1e-12]
    last_out = None
    for j, k in enumerate(idx):
        if abs(y[k] - a) > band * abs(a):
            last_out = j
    if last_out is None:
        settle = 0.0
    elif last_out == len(idx) - 1:
        settle = math.inf
    else:
        settle = t[idx[last_out + 1]] - t0
    peak = max(math.copysign(1.0, a) * y[k] for k in idx) if not any(
        math.isnan(y[k]) for k in idx) else math.nan
    return settle, max(0.0, (peak - abs(a)) / abs(a))


@pytest.mark.parametrize('a', [1.0, -0.5, 2.0])
def test_step_metrics_rows_are_the_metrics_of_each_row(a):
    rng = np.random.default_rng(7)
    t = np.arange(200) * 1e-4
    t0 = 20 * 1e-4
    base = np.where(t >= t0, a * (1.0 - np.exp(-(t - t0) / 2e-3)), 0.0)
    rows = [base, base * 1.3, np.where(t >= t0, a, 0.0),
            base + 0.05 * a * rng.standard_normal(200), np.where(t >= t0, a * 1.01, 0.0),
            base * np.where(t > 0.015, 2.0, 1.0)]
    nan_row = base.copy()
    nan_row[100] = math.nan
    rows.append(nan_row)
    y = np.stack(rows)
    got = step_metrics_rows(t, y, a, t0)
    assert np.isinf(got['settling_time_s'][3:5]).tolist() == [True, False]  # noise, 1 %
    for i, row in enumerate(y):
        want = _loop_metrics(t, row, a, t0)
        np.testing.assert_equal((got['settling_time_s'][i], got['overshoot'][i]), want)
        m = step_metrics(t, row, a, t0)
        np.testing.assert_equal((m['settling_time_s'], m['overshoot']), want)


def test_step_metrics_rejects_mismatched_input():
    with pytest.raises(ValueError, match='equal'):
        step_metrics(np.zeros(3), np.zeros(4), 1.0, 0.0)


class _RunError(RuntimeError):
    pass


class _CodedError(RuntimeError):
    exit_code = 2


@pytest.mark.parametrize('raised, kw, code, line', [
    (_RunError('node died'), {}, 1, 'prog.py: error: node died'),
    (_CodedError('bad port'), {'prefix': '--foxglove: '}, 2,
     'prog.py: error: --foxglove: bad port'),
    (KeyboardInterrupt(), {'interrupted': 'interrupted; every node process was stopped'}, 130,
     'prog.py: interrupted; every node process was stopped'),
])
def test_exit_on_failure_is_one_line_and_the_exit_code(capsys, raised, kw, code, line):
    from hdd_common.cli import exit_on_failure

    with pytest.raises(SystemExit) as exc, exit_on_failure(
            'prog.py', (_RunError, _CodedError), **kw):
        raise raised
    assert exc.value.code == code
    assert capsys.readouterr().err == line + '\n'


def test_exit_on_failure_passes_what_it_does_not_handle(capsys):
    from hdd_common.cli import exit_on_failure

    with pytest.raises(KeyboardInterrupt), exit_on_failure('prog.py', (_RunError,)):
        raise KeyboardInterrupt
    with pytest.raises(ValueError), exit_on_failure('prog.py', (_RunError,), interrupted='x'):
        raise ValueError('not a run-time failure')
    with exit_on_failure('prog.py', (_RunError,)):
        pass
    assert capsys.readouterr().err == ''
    with pytest.raises(SystemExit) as exc, exit_on_failure(
            'prog.py', (_RunError, KeyboardInterrupt), prefix='--hosts netns: '):
        raise KeyboardInterrupt  # listed as a failure: exit 1, its message 'interrupted'
    assert exc.value.code == 1
    assert capsys.readouterr().err == 'prog.py: error: --hosts netns: interrupted\n'
