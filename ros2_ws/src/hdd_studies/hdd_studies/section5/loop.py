"""The in-process servo loop: plant, linear controller and RBF add-on, sample by sample.

This is the reference the distributed graph is checked against: the nodes call the very same
core objects in the very same order (see ``docs/design.md``):

1. y(k) from the plant, d(k) from the scenario;
2. u_L(k) = -C(z)(y - d) from the controller, u_NL(k) and f_hat(k) from the NN add-on;
3. the plant integrates u(k) = u_L(k) + u_NL(k) over [t_k, t_k+1).

Two engines run it (:mod:`hdd_studies.engine`): the Python objects themselves, and the compiled
kernels (:func:`hdd_studies.kernels.simulate_compiled`), which equal them bit for bit and run
wherever the plant, controller and add-on have kernels (else the Python engine runs).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from hdd_common import registry
from hdd_common.metrics import step_metrics
from hdd_common.protocols import Compensator, Controller
from hdd_common.scenario import StepScenario
from hdd_common.stamps import NS_PER_S, step_to_ns
from hdd_common.trace import (  # noqa: F401 - re-exported: the loop's trace format
    TRACE_COLUMNS,
    Trace,
    read_trace_csv,
    write_trace_csv,
)
from hdd_studies.engine import resolve


def simulate(scenario: StepScenario, *, substeps: int | None = None,
             nn_config: Any = None, controller: Controller | None = None,
             compensator: Compensator | None = None, engine: str | None = None) -> Trace:
    """Run one scenario in this process.

    Parameters
    ----------
    scenario : StepScenario
        Step height, disturbance switch, NN mode, duration and sample period.
    substeps : int, optional
        Plant integration sub-steps per sample (the plant's default if None).
    nn_config : add-on configuration, optional
        Overrides the configuration named by ``scenario.nn`` (an ``RbfConfig`` or another
        registered kind's, :mod:`hdd_common.registry`).
    controller : Controller, optional
        The linear controller (the plant model's default kind with its default parameters if
        None: the paper's PID).
    compensator : Compensator, optional
        The add-on object itself (overrides ``nn_config`` and ``scenario.nn``).
    engine : str, optional
        'python' or 'compiled' (:mod:`hdd_studies.engine`; None: the process default). The
        compiled engine runs the objects' kernels where they all have one, and gives the same
        trace bit for bit; on a non-finite value it hands over to the Python engine, which
        raises the objects' own error.

    Returns
    -------
    Trace
        ``scenario.n_steps`` samples.
    """
    # The same factories as the plant and controller nodes: graph and loop agree bit for bit.
    values = dataclasses.asdict(scenario)
    if substeps is not None:
        values['substeps'] = substeps
    part = registry.plant_for(scenario)
    _, plant = part.build(values, nn=scenario.nn)
    ctrl = (controller if controller is not None
            else registry.controller(part.controller).build({'ts_s': scenario.ts_s}))
    if compensator is not None:
        nn = compensator
    else:
        cfg = nn_config if nn_config is not None else registry.resolve_config(scenario.nn)
        nn = registry.build_compensator(cfg) if cfg is not None else None
    n = scenario.n_steps
    if resolve(engine) == 'compiled':
        tr = _simulate_compiled(scenario, plant, ctrl, nn)
        if tr is not None:
            return tr
    tr = Trace.empty(n, len(nn.weights_v) if nn is not None else 0)
    # Python lists are faster than numpy item assignment on this hot path.
    ys, ds, uls, unls, fts, fhs, piv, vel, ws = ([] for _ in range(9))
    demand = scenario.demand_um
    plant.reset()
    ctrl.reset()
    if nn is not None:
        nn.reset()
    for k in range(n):
        y = plant.y_um
        d = demand(k)
        piv.append(plant.pivot_um)
        vel.append(plant.pivot_velocity_um_s)
        u_l = ctrl.update(y, d)
        if nn is not None:
            u_nl, f_hat = nn.update(y, d)
            ws.append(nn.weights_v)
        else:
            u_nl = f_hat = 0.0
        plant.step(u_l + u_nl)
        ys.append(y)
        ds.append(d)
        uls.append(u_l)
        unls.append(u_nl)
        fts.append(plant.f_true_v)
        fhs.append(f_hat)
    tr.t[:] = [step_to_ns(k, scenario.ts_s) * 1e-9 for k in range(n)]
    tr.y[:], tr.d[:], tr.u_linear[:], tr.u_nn[:] = ys, ds, uls, unls
    tr.f_true[:], tr.f_hat[:], tr.pivot[:], tr.pivot_velocity[:] = fts, fhs, piv, vel
    if ws:
        tr.weights[:] = np.asarray(ws)
    return tr


def _times_s(n: int, ts_s: float) -> np.ndarray:
    """``step_to_ns(k, ts_s) * 1e-9`` for k < n, vectorised (the same roundings)."""
    return np.rint(np.arange(n, dtype=float) * ts_s * NS_PER_S).astype(np.int64) * 1e-9


def _demand(scenario, n: int) -> np.ndarray:
    """d(k) for k < n, um: ``scenario.demand_um(k)`` (at about 0.3 us a call, a third of a
    compiled sample), vectorised for the step of :class:`StepScenario` (the same values)."""
    if type(scenario) is StepScenario:
        return np.where(np.arange(n) >= scenario.step_index, float(scenario.amplitude_um), 0.0)
    return np.fromiter(map(scenario.demand_um, range(n)), dtype=float, count=n)


def _simulate_compiled(scenario, plant, ctrl, nn) -> Trace | None:
    """The run on the kernels; None where a part has no kernel or a value is not finite."""
    from hdd_studies.kernels import simulate_compiled, single_plan

    n = scenario.n_steps
    plan = single_plan(plant, ctrl, nn, n)
    if isinstance(plan, str):
        return None
    n_nodes = len(nn.weights_v) if nn is not None else 0
    out, weights, done = simulate_compiled(plan, _demand(scenario, n), n_nodes)
    if done < n:
        return None
    # The trace's columns are the kernel's rows (views, no copy of eight columns).
    return Trace(np.arange(n, dtype=np.int64), _times_s(n, scenario.ts_s), *out[:6],
                 weights=weights, pivot=out[6], pivot_velocity=out[7])


def trace_metrics(trace: Trace, scenario: StepScenario) -> dict[str, float | int]:
    """Step metrics of a run (see :func:`hdd_common.metrics.step_metrics`)."""
    return step_metrics(trace.t, trace.y, scenario.amplitude_um,
                        scenario.step_index * scenario.ts_s)


