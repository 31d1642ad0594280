"""One scenario on the graph, end to end: the nodes' parameters (plant model, controller kind and
add-on kind from the registry), their parameter files, the run, and the trace from the wire
(the plant node writes it from the values it sent and received).

:func:`run_scenario` runs one :class:`~hdd_common.scenario.StepScenario` (Section 5: Peng
plant, PID) or :class:`~hdd_plant.spinstand.SpinStandScenario` (Section 6: spin-stand plant,
the Section 6 controller, a Table 2 NN set from its parameter file), or any registered plant
model's scenario, on a :class:`~hdd_bringup.graph.NodeGraph`.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hdd_bringup.graph import GraphError, GraphResult, NodeGraph, Placement, check_namespace
from hdd_bringup.processes import NODES
from hdd_common import registry
from hdd_common.describe import new_run_id
from hdd_common.params_yaml import write_params_file
from hdd_common.scenario import StepScenario
from hdd_common.trace import Trace, load_trace_npz
from hdd_lockstep import pairing
from hdd_nn.params_files import FILES as TABLE2_FILES
from hdd_plant.spinstand import SpinStandScenario

COMPOSED = 'composed'
"""The process name of the nodes of a composed run (``run_scenario(compose=True)``)."""

# --------------------------------------------------------------------------------------------
# One scenario on the graph
# --------------------------------------------------------------------------------------------

@dataclass
class GraphRun:
    """A finished graph run: the trace from the wire, the plant's summary, every process."""

    trace: Trace
    summary: dict
    result: GraphResult
    domain_id: int
    run_id: str


Scenario = StepScenario | SpinStandScenario
"""A run the graph can do: a Section 5 step or a Section 6 spin-stand scenario."""


def scenario_parameters(scenario: Scenario, *, substeps: int | None = None,
                        trace_path: str | Path = '', timeout_s: float = 10.0,
                        startup_timeout_s: float = 60.0, wait_for_recorder: bool = False,
                        record_weights: bool = False, run_id: str = '',
                        controller: str = '', run_token: str = '') -> dict[str, dict[str, Any]]:
    """Parameters of the plant, controller and NN nodes for one scenario.

    The plant is the registered model whose scenarios are of the scenario's type (every
    scenario field a parameter), the controller ``controller`` or the model's default kind with
    its default parameters: for a :class:`StepScenario` the Peng model and the paper's PID, as
    in :func:`hdd_studies.section5.loop.simulate`; for a :class:`SpinStandScenario` the spin
    stand and the Section 6 controller, as in :func:`hdd_studies.spinstand.loops.stepwise_run`.
    The NN section is present only when ``scenario.nn != 'off'``: ``kind`` the add-on kind
    ``scenario.nn`` names (itself or a named configuration of it) and ``config`` that name. The
    peers wait longer for the plant than the plant waits for them, so that a dead peer is
    reported by the plant (naming topic and step) before a peer gives up on the silent plant.
    With ``run_id`` the plant announces that id and the peers join that run only; with
    ``run_token`` every node is paired by it (:mod:`hdd_lockstep.pairing`).
    """
    use_nn = scenario.nn != 'off'
    peer_timeout_s = peer_timeout(timeout_s)
    part = registry.plant_for(scenario)
    run = {'use_nn': use_nn, 'timeout_s': timeout_s, 'startup_timeout_s': startup_timeout_s,
           'wait_for_recorder': wait_for_recorder, 'trace_path': str(trace_path),
           'record_weights': record_weights, 'run_id': run_id}
    pair = {'run_token': run_token} if run_token else {}
    run.update(pair)
    plant = {'plant_model': part.name,
             **{f: getattr(scenario, f) for f in part.scenario_fields()}, **run}
    if substeps is not None:
        plant['substeps'] = int(substeps)
    out = {'plant': plant,
           'controller': {'kind': controller or part.controller, 'ts_s': scenario.ts_s,
                          'timeout_s': peer_timeout_s, 'startup_timeout_s': startup_timeout_s,
                          'run_id': run_id, **pair}}
    if use_nn:
        kind = registry.config_owner(scenario.nn)
        if kind is None:  # an unknown name: the node refuses it in one line
            kind = registry.DEFAULTS['compensator']
        out['nn'] = {'kind': kind, 'config': '' if scenario.nn == kind else scenario.nn,
                     'ts_s': scenario.ts_s, 'timeout_s': peer_timeout_s,
                     'startup_timeout_s': startup_timeout_s, 'run_id': run_id, **pair}
    return out


def table2_params_file(name: str) -> Path:
    """The NN node's parameter file of a Table 2 set (``spinstand_<set>.yaml``).

    Looked up where ``ros2 run`` users find it, the installed ``share/hdd_nn/config`` of a
    colcon build (``AMENT_PREFIX_PATH``), else in the source tree of an editable install.

    Raises
    ------
    KeyError
        ``name`` is not a Table 2 set.
    GraphError
        The file is in neither place.
    """
    fname = TABLE2_FILES[name]
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('hdd_nn')) / 'config')
    except (ImportError, LookupError, OSError, ValueError):
        pass  # no install space: an editable install
    import hdd_nn
    dirs.append(Path(hdd_nn.__file__).resolve().parents[1] / 'config')
    for d in dirs:
        if (d / fname).is_file():
            return d / fname
    raise GraphError(f"NN parameter file {fname} not found in {', '.join(map(str, dirs))}")


def node_params_files(scenario: Scenario, params_file: Path, *,
                      table2_file: bool = True) -> dict[str, list[Path]]:
    """``--params-file`` arguments of each node of :func:`scenario_parameters`, in order.

    Every node reads the run's ``params_file``; for a spin-stand scenario with a Table 2 set
    the NN node reads that set's parameter file first (the shared file, read last, holds only
    the configuration name, ts_s and timeouts, so the set's fields come from its file). Not
    with ``table2_file`` false (a graph under a namespace: the shipped files name the root
    node); the configuration name presets the very same numbers.
    """
    files = {'plant': [params_file], 'controller': [params_file]}
    if scenario.nn != 'off':
        files['nn'] = [params_file]
        if (table2_file and isinstance(scenario, SpinStandScenario)
                and scenario.nn in TABLE2_FILES):
            files['nn'] = [table2_params_file(scenario.nn), params_file]
    return files


def peer_timeout(plant_timeout_s: float) -> float:
    """The peers' ``timeout_s`` for a plant ``timeout_s``: comfortably longer."""
    return max(2.0 * plant_timeout_s, plant_timeout_s + 5.0)


def load_trace(path: str | Path) -> tuple[Trace, dict]:
    """The :class:`Trace` and summary the plant node wrote to an ``.npz`` trace file."""
    return load_trace_npz(path)


def _composed(compose: bool | tuple[str, ...], params: Mapping[str, Any]) -> list[str]:
    """The nodes of this run (``params``' keys, in order) that ``compose`` puts in one
    process: all of them for True, none for False, else the named ones that run."""
    if isinstance(compose, bool):
        return list(params) if compose else []
    return [name for name in params if name in compose]


def run_scenario(scenario: Scenario, *, substeps: int | None = None,
                 timeout_s: float = 10.0, startup_timeout_s: float = 60.0,
                 wall_timeout_s: float | None = None, domain_id: int | None = None,
                 log_dir: str | Path | None = None,
                 extra: Sequence[tuple[str, Sequence[str]]] = (),
                 wait_for_recorder: bool = False, record_weights: bool = False,
                 executables: Mapping[str, str | Path] | None = None,
                 run_id: str | None = None, placement: Placement | None = None,
                 controller: str = '', run_token: str | None = None,
                 namespace: str = '', compose: bool | Collection[str] = False) -> GraphRun:
    """Run one scenario on the three-process graph and return the trace from the wire.

    Parameters
    ----------
    scenario : StepScenario or SpinStandScenario
        The run (Section 5 or the spin stand, see :func:`scenario_parameters`);
        ``scenario.nn == 'off'`` runs without the NN node.
    substeps : int, optional
        Plant integration sub-steps (the plant's default if None).
    timeout_s, startup_timeout_s : float
        The nodes' wall-clock timeouts (per input of a sample; for the start handshake).
    wall_timeout_s : float, optional
        Limit for the whole run (default: generous, from the scenario length).
    domain_id : int, optional
        ROS domain (default: a reserved private one).
    log_dir : path, optional
        Keep the processes' output there.
    extra : sequence of (name, argv)
        Further processes started before the nodes, e.g. a recorder (then pass
        ``wait_for_recorder=True``) or a test's fault injector; they must exit 0 by themselves.
    wait_for_recorder : bool
        Make the plant wait for a recorder's acknowledgements.
    record_weights : bool
        Collect the NN weights (``/hdd/nn_state``) into the trace too (``trace.weights``);
        by default f_hat is -u_NL and ``trace.weights`` is empty, which saves one message
        delivery per sample.
    executables : mapping, optional
        Node name -> executable path (e.g. colcon-installed ones) instead of ``python -m``.
    run_id : str, optional
        The run's id (default: a fresh UUID): the plant announces it and the controller and
        NN join that run only; give a recorder in ``extra`` the same id.
    placement : Placement, optional
        Where each process runs (see :class:`NodeGraph`), e.g. one network namespace each.
    controller : str
        The controller kind (default: the plant model's, see :func:`scenario_parameters`).
    run_token : str, optional
        The run token every node is paired by (default: a fresh one,
        :func:`hdd_lockstep.pairing.new_token`); the processes of ``extra`` get it as the
        environment variable :data:`hdd_lockstep.pairing.TOKEN_ENV`, their ``run_token``
        default. ``''`` pairs the run without a token (as nodes started by hand).
    namespace : str
        Run the whole graph under this namespace (``/drive1``; the processes of ``extra``
        must be given it themselves, e.g. ``recorder_command(namespace=...)``).
    compose : bool or collection of str
        Run the nodes in one process (:mod:`hdd_bringup.compose`, named :data:`COMPOSED`),
        each with its own context, parameters and topics; the processes of ``extra`` (a
        recorder) stay processes of their own. Names (``('plant', 'controller')``): compose
        those nodes of the run, the others run as processes. Not with ``executables`` or
        ``placement`` (both place single nodes). ``result`` still reports every node by its
        name.

    Raises
    ------
    GraphError
        If any process failed; ``exc.result`` has every exit code and the output.
    KeyboardInterrupt
        After stopping every process.
    """
    if compose is not False and not isinstance(compose, bool):
        compose = tuple(compose)
        if not compose or any(n not in NODES for n in compose):
            raise GraphError(f'compose={compose!r}: name nodes among {", ".join(NODES)}')
    if compose and (executables or placement is not None):
        raise GraphError('a composed graph runs its nodes in one process: no per-node '
                         'executables or placement')
    if wall_timeout_s is None:
        wall_timeout_s = startup_timeout_s + 120.0 + scenario.n_steps * 0.01
    token = pairing.new_token() if run_token is None else pairing.check_token(run_token)
    if namespace:
        check_namespace(namespace)
    env = {**os.environ, pairing.TOKEN_ENV: token}
    with NodeGraph(domain_id=domain_id, log_dir=log_dir, placement=placement, env=env) as g:
        trace_path = g.log_dir / 'trace.npz'
        params = scenario_parameters(scenario, substeps=substeps, trace_path=trace_path,
                                     timeout_s=timeout_s, startup_timeout_s=startup_timeout_s,
                                     wait_for_recorder=wait_for_recorder,
                                     record_weights=record_weights,
                                     run_id=run_id or new_run_id(), controller=controller,
                                     run_token=token)
        pfile = write_params_file(g.log_dir / 'params.yaml', params,
                                  any_namespace=bool(namespace))
        files = node_params_files(scenario, pfile, table2_file=not namespace)
        (g.log_dir / 'domain_id').write_text(f'{g.domain_id}\n')
        for name, argv in extra:
            g.start(name, argv)
        members = _composed(compose, params)
        if members:
            g.start_composed(COMPOSED, {name: {'params_files': files[name],
                                               'namespace': namespace} for name in members})
        for name in params:
            if name not in members:
                g.start_node(name, params_files=files[name],
                             executable_path=(executables or {}).get(name),
                             namespace=namespace)
        result = g.wait(timeout_s=wall_timeout_s)
        if not result.ok:
            raise GraphError('graph run failed:\n' + result.describe(), result)
        trace, summary = load_trace(trace_path)
        return GraphRun(trace, summary, result, g.domain_id, params['plant']['run_id'])
