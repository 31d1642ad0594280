"""Tests of hdd_nn.rbf: basis (8), estimate (5), weight law (6), configs and error handling."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from hdd_controller.linear import PidController, PidParams
from hdd_nn.rbf import (
    CONFIG_NAMES,
    PAPER_SIM_GAMMA,
    TABLE1_NODES,
    TABLE1_TS_S,
    TABLE1_WIDTH_DY_UM,
    TABLE1_WIDTH_Y_UM,
    NonFiniteError,
    RbfCompensator,
    RbfConfig,
    named_config,
    table1_config,
)

TWO_NODES = RbfConfig(
    centers_y_um=(0.0, 0.2), centers_dy_um=(0.0, -0.05), widths_y_um=(0.1, 0.3),
    widths_dy_um=(0.05, 0.1), gamma=(0.01, 0.02), sigma=0.001, name='two')


def reference(cfg: RbfConfig, y: np.ndarray, d: np.ndarray):
    """Direct vectorised (5), (6), (8): all samples at once, weights by a first-order filter.

    w(k+1) = (1 - sigma) w(k) + sign Gamma s(k) e(k) with w(0) = 0 is the filter
    1/(z - (1 - sigma)) applied to sign Gamma s e, column by column.
    """
    cy, cdy = np.array(cfg.centers_y_um), np.array(cfg.centers_dy_um)
    sy, sdy = np.array(cfg.widths_y_um), np.array(cfg.widths_dy_um)
    e = y - d
    dy = np.diff(y, prepend=y[0])  # y(-1) := y(0)
    s = (np.exp(-(e[:, None] - cy) ** 2 / sy ** 2)
         * np.exp(-(dy[:, None] - cdy) ** 2 / sdy ** 2))
    sign = 1.0 if cfg.law == 'descent' else -1.0
    drive = (np.array(cfg.gamma) * s) * (sign * e)[:, None]
    w = signal.lfilter([0.0, 1.0], [1.0, -(1.0 - cfg.sigma)], drive, axis=0)
    f_hat = np.sum(w * s, axis=1)
    return f_hat, w, s


def run(nn: RbfCompensator, y, d):
    nn.reset()
    out = np.array([nn.update(float(a), float(b)) for a, b in zip(y, d, strict=True)])
    return out[:, 0], out[:, 1]


# ------------------------------------------------------------------------------------------
# Basis (8) and Phi_k
# ------------------------------------------------------------------------------------------

def test_basis_hand_computed():
    nn = RbfCompensator(TWO_NODES)
    nn.update(0.1, 0.0)  # first sample: y(-1) := y(0), so dy = 0
    s1 = math.exp(-(0.1 ** 2) / 0.01) * math.exp(-(0.0 ** 2) / 0.0025)  # e^-1
    s2 = math.exp(-(0.1 ** 2) / 0.09) * math.exp(-(0.05 ** 2) / 0.01)  # e^-(1/9 + 1/4)
    np.testing.assert_allclose(nn.basis, [s1, s2], rtol=1e-15)
    np.testing.assert_allclose(nn.basis, [math.exp(-1.0), math.exp(-13.0 / 36.0)], rtol=1e-15)
    nn.update(0.15, 0.0)  # e = 0.15, dy = 0.05
    np.testing.assert_allclose(
        nn.basis, [math.exp(-2.25 - 1.0), math.exp(-0.0025 / 0.09 - 0.01 / 0.01)], rtol=1e-14)


def test_basis_is_centred_on_the_demand():
    # Remark 6: s depends on y - d, so the same error around another track gives the same s.
    a, b = RbfCompensator(TWO_NODES), RbfCompensator(TWO_NODES)
    for y in (0.1, 0.13, 0.08):
        a.update(y, 0.0)
        b.update(y + 7.0, 7.0)
        np.testing.assert_allclose(a.basis, b.basis, rtol=1e-12)


def test_first_output_is_zero_and_weights_start_at_zero():
    nn = RbfCompensator(TWO_NODES)
    np.testing.assert_array_equal(nn.weights_v, [0.0, 0.0])
    assert nn.update(0.3, 0.1) == (-0.0, 0.0)
    np.testing.assert_array_equal(nn.weights_v, [0.0, 0.0])  # w(0) produced the output
    u, f_hat = nn.update(0.25, 0.1)
    assert f_hat == pytest.approx(float(nn.weights_v @ nn.basis), rel=1e-15)
    assert u == -f_hat and f_hat != 0.0
    assert nn.k == 2


# ------------------------------------------------------------------------------------------
# Update vs the direct implementation
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('name', ['paper-sim', 'table2-all9', 'two'])
@pytest.mark.parametrize('law', ['descent', 'printed'])
@pytest.mark.parametrize('vectorised', [False, True])
def test_update_matches_direct_implementation(name, law, vectorised):
    cfg = TWO_NODES if name == 'two' else named_config(name)
    cfg = dataclasses.replace(cfg, law=law)
    rng = np.random.default_rng(5)
    n = 2000
    y = np.cumsum(rng.normal(scale=0.03, size=n))  # a random walk through the nodes
    d = np.repeat(rng.normal(scale=0.3, size=n // 200), 200)
    u, f_hat = run(RbfCompensator(cfg, vectorised=vectorised), y, d)
    f_ref, w_ref, s_ref = reference(cfg, y, d)
    scale = np.max(np.abs(f_ref))
    assert scale > 1e-3  # the test exercises adaptation
    np.testing.assert_allclose(f_hat, f_ref, rtol=1e-15, atol=1e-15 * scale)
    np.testing.assert_array_equal(u, -f_hat)


def test_attributes_are_last_weights_and_basis():
    cfg = named_config('table2-nodes235')
    rng = np.random.default_rng(8)
    y, d = rng.normal(scale=0.2, size=300), np.zeros(300)
    nn = RbfCompensator(cfg)
    run(nn, y, d)
    _, w_ref, s_ref = reference(cfg, y, d)
    # 300 steps of summation in another order: rounding at 1e-14 relative, no more
    np.testing.assert_allclose(nn.weights_v, w_ref[-1], rtol=1e-13)
    np.testing.assert_allclose(nn.basis, s_ref[-1], rtol=1e-15)
    w = nn.weights_v
    w[:] = 99.0  # a copy: the compensator is untouched
    assert not np.any(nn.weights_v == 99.0)


def test_reset_restarts_from_zero():
    nn = RbfCompensator(named_config('paper-sim'))
    y = np.random.default_rng(1).normal(scale=0.1, size=100)
    first = run(nn, y, np.zeros_like(y))
    second = run(nn, y, np.zeros_like(y))
    np.testing.assert_array_equal(first, second)


# ------------------------------------------------------------------------------------------
# Forgetting factor and the sign of (6)
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('sigma', [1e-6, 0.01, 0.3])
def test_forgetting_with_zero_error_decays_geometrically(sigma):
    cfg = dataclasses.replace(TWO_NODES, sigma=sigma)
    nn = RbfCompensator(cfg)
    w0 = np.array([0.4, -0.7])
    nn.reset(weights_v=w0)
    for k in range(60):
        nn.update(1.5, 1.5)  # e = 0: no adaptation, only forgetting
        np.testing.assert_allclose(nn.weights_v, (1.0 - sigma) ** k * w0, rtol=1e-13)


K_PLANT = 2.35e8  # um/s^2 per V, as in (9)
TS = 1e-4


def double_integrator_loop(law: str, f_v: float, n: int = 3000, nn_on: bool = True):
    """PD control (13) with ki = 0 of y'' = K (u + f_V), exact ZOH, constant matched f_V."""
    cfg = dataclasses.replace(named_config('paper-sim'), law=law,
                              gamma=(60 * TS, 60 * TS, 200 * TS))
    pd = PidController(PidParams(ki_v_per_um_s=0.0))
    nn = RbfCompensator(cfg)
    y = v = 0.0
    e, f_hat = np.empty(n), np.empty(n)
    for k in range(n):
        u_nl, f_hat[k] = nn.update(y, 0.0) if nn_on else (0.0, 0.0)
        u = pd.update(y, 0.0) + u_nl + f_v
        y, v = y + TS * v + 0.5 * K_PLANT * TS * TS * u, v + K_PLANT * TS * u
        e[k] = y
    return e, f_hat


@pytest.mark.parametrize('f_v', [0.003, -0.002])
def test_sign_descent_compensates_printed_diverges(f_v):
    # Without the NN the PD leaves e = f_V / kp. The descent law drives f_hat to f_V and the
    # error to ~0; the printed law (6) drives f_hat the other way and the error grows until the
    # Gaussians no longer see it.
    e_off, _ = double_integrator_loop('descent', f_v, nn_on=False)
    e_ss = f_v / 0.0605
    assert e_off[-1] == pytest.approx(e_ss, rel=1e-6)
    e_d, f_d = double_integrator_loop('descent', f_v)
    assert abs(e_d[-1]) < 1e-3 * abs(e_ss)
    assert f_d[-1] == pytest.approx(f_v, rel=1e-3)
    e_p, f_p = double_integrator_loop('printed', f_v)
    assert abs(e_p[-1]) > 5.0 * abs(e_ss)
    assert np.sign(e_p[-1]) == np.sign(f_v)
    assert np.max(-np.sign(f_v) * f_p) > 10.0 * abs(f_v)  # estimate of the wrong sign


# ------------------------------------------------------------------------------------------
# Non-finite values
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize('vectorised', [False, True])
@pytest.mark.parametrize('y, d', [(math.nan, 0.0), (math.inf, 0.0), (0.0, -math.inf),
                                  (0.1, math.nan)])
def test_non_finite_input_raises_and_keeps_state(y, d, vectorised):
    nn = RbfCompensator(TWO_NODES, vectorised=vectorised)
    twin = RbfCompensator(TWO_NODES, vectorised=vectorised)
    for v in (0.1, 0.12, 0.05):
        nn.update(v, 0.0)
        twin.update(v, 0.0)
    with pytest.raises(NonFiniteError, match='sample 3') as info:
        nn.update(y, d)
    assert ('nan' in str(info.value)) or ('inf' in str(info.value))
    assert isinstance(info.value, ArithmeticError)
    assert nn.update(0.07, 0.0) == twin.update(0.07, 0.0)


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')
@pytest.mark.parametrize('vectorised', [False, True])
def test_weight_blow_up_raises(vectorised):
    # Wide Gaussians (s ~ 1) see a huge finite error; Gamma s e overflows to inf in w(1).
    cfg = RbfConfig(centers_y_um=(0.0,), centers_dy_um=(0.0,), widths_y_um=(1e150,),
                    widths_dy_um=(1e150,), gamma=(1e200,), sigma=0.5)
    nn = RbfCompensator(cfg, vectorised=vectorised)
    with pytest.raises(NonFiniteError, match=r'sample 0: updated weights w\(1\).*inf'):
        nn.update(1e140, 0.0)
    np.testing.assert_array_equal(nn.weights_v, [0.0])
    assert nn.k == 0


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')
@pytest.mark.parametrize('vectorised', [False, True])
def test_non_finite_estimate_raises(vectorised):
    cfg = dataclasses.replace(TWO_NODES, sigma=1e-9)
    nn = RbfCompensator(cfg, vectorised=vectorised)
    nn.reset(weights_v=[1.7e308, 1.7e308])  # finite weights whose estimate overflows
    with pytest.raises(NonFiniteError, match='sample 0: f_hat is not finite: inf'):
        nn.update(0.0, 0.0)


# ------------------------------------------------------------------------------------------
# Configurations
# ------------------------------------------------------------------------------------------

def valid(**changes) -> dict:
    base = dict(centers_y_um=(0.0, 0.1), centers_dy_um=(0.0, 0.0), widths_y_um=(0.1, 0.1),
                widths_dy_um=(0.05, 0.05), gamma=(0.01, 0.01), sigma=0.01)
    base.update(changes)
    return base


@pytest.mark.parametrize('changes, message', [
    (dict(gamma=(0.01,)), 'gamma=1'),
    (dict(centers_dy_um=(0.0, 0.0, 0.0)), 'centers_dy_um=3'),
    (dict(centers_y_um=(), centers_dy_um=(), widths_y_um=(), widths_dy_um=(), gamma=()),
     'lengths >= 1'),
    (dict(widths_y_um=(0.1, 0.0)), r'widths_y_um\[1\] must be positive, got 0.0'),
    (dict(widths_dy_um=(-0.05, 0.05)), r'widths_dy_um\[0\] must be positive, got -0.05'),
    (dict(gamma=(0.01, -1e-3)), r'gamma\[1\] must be positive, got -0.001'),
    (dict(centers_y_um=(math.nan, 0.1)), r'centers_y_um\[0\] must be finite, got nan'),
    (dict(gamma=(math.inf, 0.1)), r'gamma\[0\] must be finite, got inf'),
    (dict(centers_y_um=0.1), 'sequence'),
    (dict(centers_y_um=('a', 0.1)), "'a'"),
    (dict(sigma=0.0), r'sigma must lie in \(0, 1\), got 0.0'),
    (dict(sigma=1.0), 'got 1.0'),
    (dict(sigma=math.nan), 'got nan'),
    (dict(law='gradient'), "'gradient'"),
    (dict(ts_s=0.0), 'ts_s'),
])
def test_invalid_config_raises(changes, message):
    with pytest.raises(ValueError, match=message):
        RbfConfig(**valid(**changes))


def test_config_converts_sequences_to_float_tuples():
    cfg = RbfConfig(**valid(centers_y_um=[0, 1], gamma=np.array([0.01, 0.02])))
    assert cfg.centers_y_um == (0.0, 1.0) and cfg.gamma == (0.01, 0.02)
    assert all(type(v) is float for v in cfg.centers_y_um + cfg.gamma)
    assert cfg.n_nodes == 2 and cfg.law == 'descent'
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sigma = 0.5


@pytest.mark.parametrize('name, nodes', [
    ('table2-node5', (5,)), ('table2-nodes235', (2, 3, 5)), ('table2-nodes145', (1, 4, 5)),
    ('table2-all9', tuple(range(1, 10))),
])
def test_table2_configs(name, nodes):
    cfg = named_config(name)
    assert cfg.name == name and cfg.n_nodes == len(nodes) and cfg.ts_s == TABLE1_TS_S
    assert cfg.centers_y_um == tuple(TABLE1_NODES[i][0] for i in nodes)
    assert cfg.centers_dy_um == tuple(TABLE1_NODES[i][1] for i in nodes)
    np.testing.assert_allclose(cfg.gamma, [TABLE1_NODES[i][2] / 33000 for i in nodes],
                               rtol=1e-15)
    assert cfg.sigma == pytest.approx(4 / 33000, rel=1e-15)
    assert set(cfg.widths_y_um) == {TABLE1_WIDTH_Y_UM}
    assert set(cfg.widths_dy_um) == {TABLE1_WIDTH_DY_UM}
    assert RbfCompensator(cfg).n_nodes == len(nodes)


def test_table1_as_printed():
    assert TABLE1_NODES[5] == (0.0, 0.0, 200.0)
    assert {TABLE1_NODES[i][2] for i in (2, 3, 7, 8)} == {60.0}
    assert {TABLE1_NODES[i][2] for i in (1, 4, 6, 9)} == {35.0}
    # The default width reading (DEFAULT_READING, docs/nn.md): the printed 20/sqrt(a), in um.
    assert TABLE1_WIDTH_Y_UM == pytest.approx(20 / math.sqrt(17), rel=1e-15)
    assert TABLE1_WIDTH_DY_UM == pytest.approx(20 / math.sqrt(5.17), rel=1e-15)


def test_paper_sim_config():
    cfg = named_config('paper-sim')
    assert cfg.centers_y_um == (-0.167, 0.167, 0.0)
    assert cfg.centers_dy_um == (-0.033, 0.033, 0.0)
    assert cfg.widths_y_um == (0.158,) * 3 and cfg.widths_dy_um == (0.0707,) * 3
    assert cfg.sigma == pytest.approx(1e-6, rel=1e-12)
    assert cfg.gamma == PAPER_SIM_GAMMA and cfg.ts_s == 1e-4 and cfg.law == 'descent'


def test_all_names_load_and_unknown_raises():
    for name in CONFIG_NAMES:
        assert named_config(name).name == name
    assert 'paper-sim' in CONFIG_NAMES
    with pytest.raises(ValueError, match="'table3'"):
        named_config('table3')


@pytest.mark.parametrize('nodes', [(), (0,), (10,), (5, 5)])
def test_table1_config_rejects_bad_node_sets(nodes):
    with pytest.raises(ValueError, match='node numbers'):
        table1_config(nodes)


def test_compensator_rejects_wrong_initial_weights_and_config_type():
    nn = RbfCompensator(TWO_NODES)
    with pytest.raises(ValueError, match='2 entries'):
        nn.reset(weights_v=[0.0])
    with pytest.raises(ValueError, match=r'weights_v\[1\] must be finite'):
        nn.reset(weights_v=[0.0, math.nan])
    with pytest.raises(TypeError):
        RbfCompensator({'gamma': (1.0,)})
