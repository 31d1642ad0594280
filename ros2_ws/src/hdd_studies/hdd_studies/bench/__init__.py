"""Speed of the distributed loop against its floor (a benchmark, not a test).

Measures, in one run and interleaved (so a change of machine load hits all of them alike):

* ``pingpong_rtt_us``: the raw two-process rclpy round trip with the loop's QoS, message type
  and wait primitive (a ``Measurement`` out, a ``Control`` back, hand-driven wait sets, the
  wire codec and publisher-GID takes, as in the nodes): the floor for one lockstep step;
* ``pingpong_executor_rtt_us``: the same round trip through ``SingleThreadedExecutor``
  (message objects, callbacks), for comparison;
* ``graph_step_us``: the plant/controller/NN graph's wall time per sample with the NN on
  (measured by the plant from step 0 to the last step, without start-up and handshake);
* ``composed_graph_step_us``: the same graph with the three nodes in one process
  (:mod:`hdd_bringup.compose`; each its own node, context and topics), target at most half
  ``graph_step_us``;
* the step breakdown: ``graph_one_peer_step_us`` (the graph without the NN: plant and
  controller only) and ``recorded_graph_step_us`` (with the recorder in the lockstep, every
  step also waiting for its acknowledgement of the previous sample), ``graph_plant_cpu_us``
  and ``composed_plant_cpu_us`` (CPU time of the plant's loop thread per sample, from its
  summary's ``step_cpu_us``: the plant's own share of a step, the rest is waiting);
* ``inprocess_step_us``: :func:`hdd_studies.section5.loop.simulate` per sample, same scenario;
* ``--hosts netns`` (root): also ``netns_pingpong_rtt_us`` and ``netns_graph_step_us``, the
  same two measurements with every process in a network namespace of its own (one veth-bridge
  hop, DDS over UDPv4 only; ``hdd_bringup.netns``), interleaved with the loopback ones;
* ``--soak [N]`` (alone): N samples (default 10^6) through the graph with the streamed trace
  and the NN weights; ``soak_rss_growth_mb`` per node from 10 % to 100 % of the run (target
  under 5 MB each) and ``soak_trace_equals_inprocess``;
* ``map_section5_s``: the Section 5 cells of a 40 x 40 design map (1,600 runs of a 1 um step,
  600 samples each, :func:`hdd_studies.design.maps.section5_performance`), goal under 30 s;
  ``batched_peng_run_samples_per_s`` (and ``scalar_peng_run_samples_per_s``, one VcmPlant per
  run as BatchPeng did before hdd_plant.batch): the Peng plant open loop, 1,600 runs
  (``--design-only`` runs just these);
* ``spinstand_study_s``: wall time of the full spin-stand study of ``scripts/spinstand.py``
  (both loops, the Section 6 loop under every reading, all configurations, sweeps, spectra,
  step averages, describing-function runs; figures excluded), once, after the loop figures
  (``--no-spinstand`` skips it);
* ``montecarlo_runs_per_s``: drive x compensator runs per second of the Monte Carlo study
  (Section 5, 600-sample steps, the default compensators, :mod:`hdd_studies.montecarlo`) on
  embedded Dask clusters of 1 and 2 workers, and ``montecarlo_speedup`` between them
  (``--montecarlo-only`` runs just these).

The studies' loops run on the default engine (:mod:`hdd_studies.engine`: the compiled numba
kernels where numba is installed) and, in the same run, on the Python engine:
``inprocess_step_us`` / ``inprocess_python_step_us`` (interleaved),
``batched_run_samples_per_s`` / ``batched_python_run_samples_per_s`` (the closed Section 5
loop, NN on, 400 runs of 2000 samples), ``map_section5_s`` / ``map_section5_python_s``,
``spinstand_study_s`` / ``spinstand_study_python_s``; ``engine`` names the default, and
``compile_s`` the kernels' cost in a new process (``first``: an empty cache, ``cached``: the
cache the first wrote, ``python_engine``: the same run without kernels). The compiled engine's
targets: 1,000,000 samples/s in-process, 10,000,000 run-samples/s batched, the map under
0.5 s, the study under 15 s.

Every loop figure is the median over ``--repeats`` runs. Targets (2-core machine):
graph_step_us at most 1.25 x pingpong_rtt_us, composed_graph_step_us at most 0.5 x
graph_step_us, at least 3000 samples/s for the graph, at least 50,000 samples/s in-process,
and the spin-stand study in under 120 s.

Modules: :mod:`hdd_bringup.pingpong` (the ping-pong peers, below this package),
:mod:`~hdd_studies.bench.figures` (the loop and design-tool figures),
:mod:`~hdd_studies.bench.soak` (the memory of every node over a long run) and
:mod:`~hdd_studies.bench.cli` (the command line of ``scripts/bench.py``: one run of the
benchmark, its targets and its JSON).
"""
