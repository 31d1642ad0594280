"""The two loops of the study, their NN configurations, and step-by-step reference runs.

* ``'section6'``: :class:`~hdd_plant.spinstand.SpinStandPlant` with the 10th-order controller
  of Section 6 at 33 kHz; configurations 'linear' and the four Table 2 sets.
* ``'section5'``: the Peng plant :class:`~hdd_plant.model.VcmPlant` with the PID (13) at
  10 kHz; configurations 'linear', 'paper-sim' (the three nodes of (14)) and 1-, 3- and 9-node
  sets laid out like Table 1, scaled to this loop's operating range
  (:func:`hdd_nn.rbf.s5_config`).
  VcmPlant has no disturbance inputs, so the disk disturbances of the spin stand are applied
  around it: run-out and noise added to the measured y, windage added to the applied input as
  w / K (it then also enters Peng's input-coupled friction terms).

:func:`stepwise_run` runs one scenario with the core objects one sample at a time (the
in-process side of the ROS-graph spot check); :func:`batched_runs` runs many at once with
:mod:`hdd_studies.spinstand.engine`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hdd_common import registry
from hdd_common.protocols import Compensator
from hdd_common.trace import Trace
from hdd_controller.batch import BatchPid, BatchSos
from hdd_controller.linear import (
    SECTION6_ZPK,
    PidController,
    PidParams,
    SosController,
    section6_controller,
)
from hdd_nn.rbf import (
    PAPER_SIM_TS_S,
    S5_CONFIGS,
    TABLE2_NODE_SETS,
    RbfConfig,
)
from hdd_plant.batch import BatchSpinStand
from hdd_plant.flex import GR_SECTIONS
from hdd_plant.model import GAIN_UM_S2_PER_V, PlantParams, VcmPlant
from hdd_plant.spinstand import (
    SPINSTAND_DELAY_S,
    SPINSTAND_GAIN_UM_S2_PER_V,
    SPINSTAND_SECTIONS,
    SPINSTAND_TS_S,
    SpinDisk,
    SpinStandParams,
    SpinStandPlant,
    SpinStandScenario,
    zoh_frequency_response,
    zoh_model,
)
from hdd_studies.spinstand.engine import BatchPeng, run_batch

__all__ = ['LOOPS', 'LoopSpec', 'batched_runs', 'stepwise_run']

@dataclass(frozen=True)
class LoopSpec:
    """One loop of the study.

    Parameters
    ----------
    name : str
        'section6' or 'section5'.
    ts_s : float
        Sample period, s.
    configs : tuple of str
        Configuration names, the linear loop first.
    labels : tuple of str
        Human-readable labels (Table 2 wording), same order.
    """

    name: str
    ts_s: float
    configs: tuple[str, ...]
    labels: tuple[str, ...]

    def controller(self, sensor_um_per_unit: float = 1.0):
        """A fresh linear controller of this loop.

        ``sensor_um_per_unit`` != 1 (Section 6 only) reads the printed controller as acting on a
        sensor signal of that many um per unit (2: the LDV's 2 um/V of Figs. 8-10): its gain in
        V/um is divided by it (the plant gain is multiplied by it, see :meth:`disk_params`,
        so L is unchanged).
        """
        if self.name == 'section6':
            if sensor_um_per_unit == 1.0:
                return section6_controller(self.ts_s)
            z, p, k = SECTION6_ZPK
            return SosController.from_zpk(z, p, k / sensor_um_per_unit, self.ts_s)
        if sensor_um_per_unit != 1.0:
            raise ValueError('sensor_um_per_unit applies to the section6 loop only')
        return PidController(PidParams(ts_s=self.ts_s))

    def plant_model(self):
        """Exact sampled linear model (friction and bias off) of the plant, for margins."""
        if self.name == 'section6':
            p = SpinStandParams(ts_s=self.ts_s)
            return zoh_model(p.gain_um_s2_per_v, SPINSTAND_SECTIONS, p.delay_s, self.ts_s)
        return zoh_model(GAIN_UM_S2_PER_V, GR_SECTIONS, 0.0, self.ts_s)

    def loop_response(self, f_hz) -> np.ndarray:
        """Open loop L = P C at ``f_hz`` (linear plant), complex."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        model, ctrl = _linear_parts(self)
        return zoh_frequency_response(model, f, self.ts_s) * ctrl.frequency_response(f)

    def disk_params(self, seed: int, *, rro: bool = True, windage: bool = True,
                    noise: bool = True, disturbance: str = 'full',
                    pivot_scaling: str = 'torque',
                    sensor_um_per_unit: float = 1.0, measurement: str = 'pes',
                    track_bias: bool = False, drift: bool = False) -> SpinStandParams:
        """Disk/plant parameters of one run of this loop (ts and switches)."""
        return SpinStandParams(ts_s=self.ts_s, seed=seed, rro=rro, windage=windage,
                               noise=noise, disturbance=disturbance,
                               pivot_scaling=pivot_scaling, measurement=measurement,
                               track_bias=track_bias, drift=drift,
                               gain_um_s2_per_v=SPINSTAND_GAIN_UM_S2_PER_V
                               * sensor_um_per_unit,
                               delay_s=SPINSTAND_DELAY_S if self.name == 'section6'
                               else 0.0)


@functools.lru_cache(maxsize=8)
def _linear_parts(spec: LoopSpec) -> tuple:
    """(plant model, controller) behind :meth:`LoopSpec.loop_response`, built once per loop
    (an expm and a zpk2sos each: margins' root finding calls loop_response hundreds of times).
    """
    return spec.plant_model(), spec.controller()


LOOPS: dict[str, LoopSpec] = {
    'section6': LoopSpec(
        'section6', SPINSTAND_TS_S,
        ('linear', *TABLE2_NODE_SETS),
        ('linear only', '1 node (5)', '3 nodes (2,3,5)', '3 nodes (1,4,5)', '9 nodes (1-9)')),
    'section5': LoopSpec(
        'section5', PAPER_SIM_TS_S,
        ('linear', 'paper-sim', *S5_CONFIGS),
        ('linear only', '3 nodes of (14)', '1 node (5)', '3 nodes (1,4,5)', '9 nodes (1-9)')),
}
"""The two loops by name."""


# --------------------------------------------------------------------------------------------
# Step by step (reference) and batched runs
# --------------------------------------------------------------------------------------------

def stepwise_run(loop: str, scenario: SpinStandScenario,
                 nn: RbfConfig | None = None, compensator: Compensator | None = None) -> Trace:
    """One scenario with the core objects, one sample at a time (the reference engine).

    For 'section6' this is the in-process side of the ROS-graph spot check: plant
    :class:`SpinStandPlant` (``scenario.plant_params()``), controller
    :func:`~hdd_controller.linear.section6_controller`, add-on
    :class:`~hdd_nn.rbf.RbfCompensator`, in the order of docs/design.md.

    Parameters
    ----------
    loop : str
        'section6' or 'section5'.
    scenario : SpinStandScenario
        Demand, switches, seed; its ``ts_s`` must be the loop's.
    nn : RbfConfig, optional
        Add-on (overrides ``scenario.nn``; None and scenario.nn 'off' -> linear only).
    compensator : Compensator, optional
        The add-on object itself (overrides ``nn`` and ``scenario.nn``).

    Returns
    -------
    Trace
        ``scenario.n_steps`` samples; for 'section6' ``pivot`` and ``pivot_velocity`` are the
        plant's pivot state at t_k and ``f_true`` its bias + friction (windage excluded).
    """
    spec = LOOPS[loop]
    if not math.isclose(scenario.ts_s, spec.ts_s, rel_tol=1e-12):
        raise ValueError(f'scenario ts_s {scenario.ts_s!r} is not the {loop} loop\'s '
                         f'{spec.ts_s!r}')
    ctrl = spec.controller()
    if compensator is not None:
        add_on = compensator
    else:
        cfg = nn if nn is not None else registry.resolve_config(scenario.nn)
        add_on = registry.build_compensator(cfg) if cfg is not None else None
    n = scenario.n_steps
    disk = None
    if loop == 'section6':
        plant = SpinStandPlant(scenario.plant_params())
    else:
        plant = VcmPlant(PlantParams(ts_s=spec.ts_s, disturbance=scenario.disturbance))
        disk = SpinDisk(spec.disk_params(scenario.seed, rro=scenario.rro,
                                         windage=scenario.windage, noise=scenario.noise))
    tr = Trace.empty(n, len(add_on.weights_v) if add_on is not None else 0)
    plant.reset()
    ctrl.reset()
    if add_on is not None:
        add_on.reset()
    y_add = 0.0
    if disk is not None:
        disk.reset()
        y_add = disk.rro_um(0) + disk.noise_um()
    for k in range(n):
        tr.pivot[k] = plant.pivot_um
        tr.pivot_velocity[k] = plant.pivot_velocity_um_s
        y = plant.y_um
        if disk is not None:
            y = y + y_add
        d = scenario.demand_um(k)
        u_l = ctrl.update(y, d)
        if add_on is not None:
            u_nl, f_hat = add_on.update(y, d)
            tr.weights[k] = add_on.weights_v
        else:
            u_nl = f_hat = 0.0
        u = u_l + u_nl
        if disk is not None:
            u = u + disk.windage_um_s2() / GAIN_UM_S2_PER_V
        plant.step(u)
        if disk is not None:
            y_add = disk.rro_um(k + 1) + disk.noise_um()
        tr.t[k] = k * spec.ts_s
        tr.y[k], tr.d[k], tr.u_linear[k], tr.u_nn[k] = y, d, u_l, u_nl
        tr.f_true[k], tr.f_hat[k] = plant.f_true_v, f_hat
    return tr


def batched_runs(loop: str, configs: Sequence[str | RbfConfig | None],
                 seeds: Sequence[int], demand_um: np.ndarray, *,
                 record: Sequence[str] = ('y', 'd'), disturbance: str = 'full',
                 rro: bool = True, windage: bool = True, noise: bool = True,
                 pivot_scaling: str = 'torque',
                 sensor_um_per_unit: float | Sequence[float] = 1.0,
                 measurement: str = 'pes', track_bias: bool = False, drift: bool = False,
                 weight_groups: Sequence[int] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 nn_batch: Any = None) -> dict[str, np.ndarray]:
    """Many runs of one loop at once with the batched engine.

    Parameters
    ----------
    loop : str
        'section6' or 'section5'.
    configs : sequence, length n_runs
        Per run: a configuration name (:func:`nn_config`), an RbfConfig, or None.
    seeds : sequence of int, length n_runs
        Disturbance seed of every run.
    demand_um : ndarray, shape (n_runs, n_steps)
        d(k), um.
    record : sequence of str
        Signals to return (see :func:`hdd_studies.spinstand.engine.run_batch`).
    disturbance : str
        Bias/friction switch of the plant.
    rro, windage, noise : bool
        Disk disturbance switches (all runs).
    pivot_scaling : str
        Bias/friction scaling of the spin stand ('torque' or 'volt', see
        :func:`hdd_plant.spinstand.peng_law`; the Section 5 loop is Peng's plant itself).
    sensor_um_per_unit : float or sequence of float (length n_runs)
        Reading of the Section 6 controller's input unit (:meth:`LoopSpec.controller`), for
        all runs or per run (runs of several readings in one batch).
    measurement : str
        'pes' or 'ldv' (:data:`hdd_plant.spinstand.MEASUREMENTS`; Section 5 loop: 'pes' only).
    track_bias, drift : bool
        Quasi-static track bias and low-frequency torque drift (Section 6 loop only).
    weight_groups : sequence of int, optional
        Per-run group for the group-mean weights 'weights_mean' (see
        :func:`hdd_studies.spinstand.engine.run_batch`).
    progress : callable, optional
        ``progress(k, n_steps)``.
    nn_batch : batched add-on, optional
        A batched add-on of ``n_runs`` runs (``update(y, d)``, ``n_nodes``, ``w_out``, as
        :class:`hdd_nn.batch.BatchRbf`) used instead of ``configs``' add-ons.

    Returns
    -------
    dict of str -> ndarray, shape (n_runs, n_steps)
    """
    spec = LOOPS[loop]
    n_runs, n_steps = demand_um.shape
    if len(configs) != n_runs or len(seeds) != n_runs:
        raise ValueError(f'need {n_runs} configs and seeds, got {len(configs)} and '
                         f'{len(seeds)}')
    if nn_batch is not None:
        nn = nn_batch
    else:
        cfgs = [registry.resolve_config(c) if isinstance(c, str) else c for c in configs]
        nn = registry.batch_compensators(cfgs)
    units = ([float(sensor_um_per_unit)] * n_runs
             if isinstance(sensor_um_per_unit, (int, float)) else
             [float(x) for x in sensor_um_per_unit])
    if len(units) != n_runs:
        raise ValueError(f'need {n_runs} sensor_um_per_unit values, got {len(units)}')
    dparams = [spec.disk_params(int(s), rro=rro, windage=windage, noise=noise,
                                disturbance=disturbance, pivot_scaling=pivot_scaling,
                                sensor_um_per_unit=su,
                                measurement=measurement, track_bias=track_bias, drift=drift)
               for s, su in zip(seeds, units, strict=True)]
    if loop != 'section6' and (measurement != 'pes' or track_bias or drift):
        raise ValueError('measurement, track_bias and drift apply to the section6 loop only')
    y_add = u_add = None
    if loop == 'section6':
        plant = BatchSpinStand(dparams, n_steps)
        by_unit = {su: spec.controller(su) for su in dict.fromkeys(units)}
        ctrl = BatchSos(by_unit[units[0]] if len(by_unit) == 1
                        else [by_unit[su] for su in units], n_runs)
    else:
        plant = BatchPeng(PlantParams(ts_s=spec.ts_s, disturbance=disturbance), n_runs)
        ctrl = BatchPid(spec.controller(), n_runs)
        if rro or windage or noise:
            y_add = np.empty((n_runs, n_steps))
            u_add = np.empty((n_runs, n_steps))
            for i, p in enumerate(dparams):
                disk = SpinDisk(p)
                r, w, nz = disk.sequences(n_steps)
                y_add[i] = r + nz
                u_add[i] = w / GAIN_UM_S2_PER_V
    return run_batch(plant, ctrl, nn, demand_um, record=record, y_add_um=y_add,
                     u_add_v=u_add, weight_groups=weight_groups, progress=progress)
