"""Writing a run into a bag: :class:`RunBagWriter` (what the recorder, replay's drive and
recover write through) and :func:`write_trace_bag` (an in-process run as the same kind of bag).

Log time of every message is the simulated time of its sample: ``header.stamp`` (t_{n-1} for
the run end, 0 for the descriptions), the ``clock`` field for ``/clock``. Nothing here imports
rclpy; the recorder node feeds the serialized bytes of its subscriptions to
:class:`RunBagWriter`, which reads stamps with :mod:`hdd_common.wire`, the graph's one codec.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from hdd_bag.errors import BagPathError, SampleOrderError
from hdd_bag.frames import TOPICS_BY_NAME, decode, frame_time_ns, per_sample_topics
from hdd_bag.metadata import (
    BAG_FORMAT,
    COUNT_KINDS,
    KEY_CONTROLLER,
    KEY_FORMAT,
    KEY_NN_CONFIG,
    KEY_PLANT,
    KEY_RUN,
    KEY_RUN_ID,
    KEY_RUN_TOKEN,
    KEY_SCENARIO,
    RUN_STATUSES,
    bag_scenario,
)
from hdd_bag.qos import default_offered_qos
from hdd_bag.schemas import msgdef
from hdd_bag.storage import (
    COMPRESSIONS,
    DEFAULT_CHUNK_DURATION_S,
    DEFAULT_CHUNK_SIZE_BYTES,
    MIN_SPLIT_SIZE_BYTES,
    McapBagStorage,
)
from hdd_common import registry, wire
from hdd_common import topics as tp
from hdd_common.describe import (
    RunDescription,
    config_to_json,
    controller_description,
    nn_description,
    plant_description,
    run_description,
)
from hdd_common.stamps import NS_PER_S, ns_to_step, step_to_ns


def check_split(max_bag_size_bytes: Any, max_bag_duration_s: Any) -> None:
    """Check the split bounds of a bag (0: no split).

    Raises
    ------
    ValueError
        One line naming the value: a size that is not 0 or an integer of at least
        :data:`MIN_SPLIT_SIZE_BYTES`, a duration that is not 0 or positive and finite.
    """
    if not (isinstance(max_bag_size_bytes, int) and not isinstance(max_bag_size_bytes, bool)
            and (max_bag_size_bytes == 0 or max_bag_size_bytes >= MIN_SPLIT_SIZE_BYTES)):
        raise ValueError(f'max_bag_size_bytes must be 0 (no split) or an integer of at least '
                         f'{MIN_SPLIT_SIZE_BYTES}, got {max_bag_size_bytes!r}')
    if not (isinstance(max_bag_duration_s, int | float) and math.isfinite(max_bag_duration_s)
            and max_bag_duration_s >= 0):
        raise ValueError(f'max_bag_duration_s must be 0 (no split) or positive and finite, '
                         f'got {max_bag_duration_s!r}')


def check_new_bag_path(path: str | Path) -> Path:
    """Return ``path`` as a Path if a new bag can be created there, else raise.

    Raises
    ------
    BagPathError
        With a one-line message naming the path, if it exists (a bag is never overwritten)
        or its parent directory does not exist.
    """
    p = Path(path)
    if p.exists() or p.is_symlink():
        raise BagPathError(f'bag path {str(p)!r} exists already; refusing to overwrite it')
    parent = p.absolute().parent
    if not parent.is_dir():
        raise BagPathError(f'bag path {str(p)!r}: directory {str(parent)!r} does not exist')
    return p


class RunBagWriter:
    """Writes one run into a new rosbag2 MCAP bag and tracks which samples are complete.

    Parameters
    ----------
    path : path-like
        Bag directory to create (must not exist, see :func:`check_new_bag_path`).
    description : RunDescription, optional
        The run as its nodes announced it (:func:`hdd_common.describe.run_description`):
        gives t_k <-> k, the expected number of samples and the metadata. None: a bag of no
        run (a recorder that never joined one); every ``hdd_servo`` record is then ``null``.
    expected_topics : sequence of Topic, optional
        Per-sample topics of the run; a sample is complete once each has delivered its
        message (default :func:`per_sample_topics` of ``description.use_nn``).
    recorder : str
        Who writes the bag (stored in ``hdd_servo.run``).
    chunk_duration_s : float
        Bound on the simulated time one MCAP chunk spans (default
        :data:`DEFAULT_CHUNK_DURATION_S`, 100 ms).
    chunk_size_bytes : int
        Bound on a chunk's uncompressed size (default :data:`DEFAULT_CHUNK_SIZE_BYTES`,
        1 MiB; exceeded by at most one sample's messages).
    compression : str
        ``'none'`` or ``'zstd'`` (chunk compression, which rosbag2 and Foxglove read).
    max_bag_size_bytes : int
        Split the bag into ``NAME_0.mcap``, ``NAME_1.mcap``, ... once a file holds this many
        bytes (0: no split; else at least :data:`MIN_SPLIT_SIZE_BYTES`), as rosbag2's
        ``--max-bag-size``; see :class:`McapBagStorage`.
    max_bag_duration_s : float
        Split once a file spans this much simulated time (0: no split), as rosbag2's
        ``--max-bag-duration``.

    Attributes
    ----------
    ignored, foreign, malformed : dict of str to int
        Per topic, messages the writer's user did not write (stale, out of order or
        duplicated; from another publisher; undecodable or non-finite); stored in
        ``hdd_servo.run``.

    Notes
    -----
    Use :meth:`open` (or ``with``) before writing; :meth:`close` writes the MCAP summary
    (statistics, chunk and metadata indexes) and ``metadata.yaml``. A chunk is written to the
    file when it closes (:class:`McapBagStorage`): at a sample boundary once it spans
    ``chunk_duration_s`` or holds ``chunk_size_bytes``, and on :meth:`flush`. A writer killed
    with SIGKILL leaves an unfinished file that loses only its open chunk;
    :func:`recover_bag` rebuilds a finalised bag from the rest.
    """

    def __init__(self, path: str | Path, description: RunDescription | None = None, *,
                 expected_topics: Sequence[tp.Topic] | None = None,
                 recorder: str = 'hdd_bag.bag',
                 chunk_duration_s: float = DEFAULT_CHUNK_DURATION_S,
                 chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
                 compression: str = 'none', max_bag_size_bytes: int = 0,
                 max_bag_duration_s: float = 0.0) -> None:
        if description is not None and not isinstance(description, RunDescription):
            raise TypeError('description must be a hdd_common.describe.RunDescription (see '
                            f'describe_run), got {type(description).__name__}')
        self.path = check_new_bag_path(path)
        self.description = description
        nn = bool(description and description.use_nn)
        self.expected = tuple(expected_topics if expected_topics is not None
                              else per_sample_topics(nn) if description is not None else ())
        self._expected_names = frozenset(t.name for t in self.expected)
        self.ts_s = description.ts_s if description is not None else math.nan
        self.n_samples = description.n_samples if description is not None else 0
        self.recorder = recorder
        if not (math.isfinite(chunk_duration_s) and chunk_duration_s > 0):
            raise ValueError(f'chunk_duration_s must be positive, got {chunk_duration_s!r}')
        if not (isinstance(chunk_size_bytes, int) and chunk_size_bytes > 0):
            raise ValueError(f'chunk_size_bytes must be a positive integer, got '
                             f'{chunk_size_bytes!r}')
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {", ".join(COMPRESSIONS)}, got '
                             f'{compression!r}')
        check_split(max_bag_size_bytes, max_bag_duration_s)
        self.chunk_duration_ns = max(1, round(chunk_duration_s * NS_PER_S))
        self.chunk_size_bytes = chunk_size_bytes
        self.compression = compression
        self.max_bag_size_bytes = int(max_bag_size_bytes)
        self.max_bag_duration_ns = round(max_bag_duration_s * NS_PER_S)
        self.extra: dict[str, Any] = {}
        self._writer = None
        self._conns: dict[str, Any] = {}
        self._seen: dict[int, set[str]] = {}
        self._next_k: dict[str, int] = {}
        self.complete_samples = 0
        self.run_end_samples: int | None = None
        self.counts: dict[str, int] = {}
        self.ignored: dict[str, int] = {}
        self.foreign: dict[str, int] = {}
        self.malformed: dict[str, int] = {}
        self.closed = False

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> RunBagWriter:
        """Create the bag directory and its MCAP file."""
        self.path = check_new_bag_path(self.path)
        self._writer = McapBagStorage(self.path, chunk_duration_ns=self.chunk_duration_ns,
                                      chunk_size_bytes=self.chunk_size_bytes,
                                      compression=self.compression,
                                      max_bag_size_bytes=self.max_bag_size_bytes,
                                      max_bag_duration_ns=self.max_bag_duration_ns,
                                      progress=self.progress_record,
                                      split_custom_data=self._split_custom_data)
        self._set_custom_data(self.run_record('interrupted'))
        return self

    def progress_record(self) -> dict[str, str]:
        """The :data:`PROGRESS_RECORD` metadata: the counts so far."""
        return {k: json.dumps(getattr(self, k), sort_keys=True) for k in COUNT_KINDS}

    def _split_custom_data(self, file_name: str) -> dict[str, str]:
        # a file that is not the last: the run so far, as if it had stopped here
        run = self.run_record('interrupted')
        run['extra'] = {**self.extra, 'split_file': file_name, 'continued': True}
        return self._set_custom_data(run)

    def _set_custom_data(self, run: dict) -> dict[str, str]:
        d = self.description
        custom = {
            KEY_FORMAT: BAG_FORMAT,
            KEY_RUN_ID: json.dumps(d.run_id if d else None),
            KEY_RUN_TOKEN: json.dumps(d.run_token if d else ''),
            KEY_SCENARIO: config_to_json(bag_scenario(d) if d else None),
            KEY_PLANT: config_to_json({'model': d.plant_model, 'params': d.plant_params}
                                      if d else None),
            KEY_CONTROLLER: config_to_json(d.controller if d else None),
            KEY_NN_CONFIG: config_to_json(d.nn_config if d else None),
            KEY_RUN: config_to_json(run),
        }
        for k, v in custom.items():
            self._writer.set_custom_data(k, v)
        return custom

    def flush(self) -> None:
        """Close the open chunk and write it to the file now (e.g. after the descriptions,
        so that they and the channels survive a SIGKILL before the first chunk fills)."""
        if self.is_open:
            self._writer.flush()

    @property
    def storage(self) -> McapBagStorage | None:
        """The MCAP storage (chunk counts, sizes); None before :meth:`open`."""
        return self._writer

    def __enter__(self) -> RunBagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.closed:
            self.close('error' if exc_type is not None else None)

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing."""
        return self._writer is not None and not self.closed

    def status(self) -> str:
        """``complete`` once the run end arrived and every sample is in, else ``interrupted``."""
        if (self.run_end_samples is not None
                and self.complete_samples >= self.run_end_samples):
            return 'complete'
        return 'interrupted'

    def count(self, kind: str, topic_name: str, n: int = 1) -> None:
        """Count a message that was not written (``kind`` one of :data:`COUNT_KINDS`)."""
        d = getattr(self, kind)
        d[topic_name] = d.get(topic_name, 0) + n

    def run_record(self, status: str) -> dict:
        """The ``hdd_servo.run`` record for ``status``."""
        return {
            'status': status,
            'samples': self.complete_samples,
            'expected_samples': self.n_samples,
            'run_end_samples': self.run_end_samples,
            'topics': [t.name for t in self.expected],
            'counts': self.counts,
            'ignored': self.ignored,
            'foreign': self.foreign,
            'malformed': self.malformed,
            'recorder': self.recorder,
            'extra': self.extra,
        }

    def close(self, status: str | None = None) -> None:
        """Finalise the bag: record the configuration and how the run ended, write the MCAP
        summary and ``metadata.yaml``. Idempotent.

        Parameters
        ----------
        status : str, optional
            One of :data:`RUN_STATUSES` (default :meth:`status`).
        """
        if self.closed or self._writer is None:
            return
        status = status or self.status()
        if status not in RUN_STATUSES:
            raise ValueError(f'status must be one of {", ".join(RUN_STATUSES)}, got {status!r}')
        self._set_custom_data(self.run_record(status))
        self.closed = True
        self._writer.close()

    # -- connections ------------------------------------------------------------------------
    def has_topic(self, name: str) -> bool:
        """Whether ``name`` is registered (has a channel) in the bag."""
        return name in self._conns

    def add_topic(self, topic: tp.Topic | str, qos: Iterable = ()) -> None:
        """Register ``topic`` with its publishers' offered QoS profiles (rosbags ``Qos``, or
        one ``offered_qos_profiles`` text copied from another bag).

        Called implicitly with :func:`default_offered_qos` by :meth:`write_raw` when the
        topic is not registered yet. A second call for the same topic is ignored.
        """
        topic = TOPICS_BY_NAME[topic] if isinstance(topic, str) else topic
        if topic.name in self._conns:
            return
        qos = list(qos) or [default_offered_qos(topic)]
        text, rihs01 = msgdef(topic.type)
        self._conns[topic.name] = self._writer.add_connection(
            topic.name, topic.type, msgdef=text, rihs01=rihs01,
            offered_qos_profiles=qos[0] if isinstance(qos[0], str) else qos)
        self.counts.setdefault(topic.name, 0)

    # -- writing ----------------------------------------------------------------------------
    def sample_of(self, topic_name: str, frame) -> int | None:
        """Sample index of a per-sample frame of this run (None for other topics)."""
        if topic_name not in self._expected_names:
            return None
        return ns_to_step(frame_time_ns(frame), self.ts_s)

    def accepts(self, topic_name: str, frame) -> bool:
        """Whether a per-sample frame is the next sample of its topic (other topics: True)."""
        k = self.sample_of(topic_name, frame)
        return k is None or (k == self._next_k.get(topic_name, 0) and k < self.n_samples
                             and frame_time_ns(frame) == step_to_ns(k, self.ts_s))

    def write_raw(self, topic_name: str, data: bytes | memoryview, frame=None) -> list[int]:
        """Write one serialized (CDR) message of the run.

        Parameters
        ----------
        topic_name : str
            One of the graph's topics (:data:`hdd_common.topics.ALL_TOPICS`).
        data : bytes
            The message as CDR, encapsulation header included (what raw subscriptions
            deliver).
        frame : tuple, optional
            ``data`` decoded by :mod:`hdd_common.wire` (decoded here if not given).

        Returns
        -------
        list of int
            Sample indices that became complete with this message, in increasing order;
            empty for handshake messages (``frame_id 'hello/<run id>'``), which are not
            written.

        Raises
        ------
        ValueError
            An unknown topic, or a ``frame_id`` that is neither empty nor a hello.
        hdd_common.wire.WireError
            ``data`` does not decode.
        SampleOrderError
            A per-sample message that is not the next sample of its topic (a repeated,
            stale or skipped sample, a stamp off the sample grid, or one beyond the run):
            nothing may be lost or duplicated. It is not written.
        """
        if topic_name not in TOPICS_BY_NAME:
            raise ValueError(f'not a topic of the graph: {topic_name!r}')
        if frame is None:
            frame = decode(topic_name, data)
        fid = getattr(frame, 'frame_id', '')
        if fid:
            if wire.hello_run_id(fid) is not None:
                return []
            # A description's frame_id is its run token, a run end's the reason it came early.
            if TOPICS_BY_NAME[topic_name] not in tp.LATCHED_TOPICS:
                raise ValueError(f'{topic_name}: unknown frame_id {fid!r}')
        t_ns = frame_time_ns(frame)
        k = self.sample_of(topic_name, frame)
        if k is not None:
            want = self._next_k.get(topic_name, 0)
            if k != want or k >= self.n_samples or t_ns != step_to_ns(k, self.ts_s):
                raise SampleOrderError(f'{topic_name}: got sample {k} (t = {t_ns} ns), '
                                       f'expected sample {want} of {self.n_samples}')
            self._next_k[topic_name] = k + 1
        if topic_name not in self._conns:
            self.add_topic(topic_name)
        self._writer.write(self._conns[topic_name], t_ns, bytes(data))
        self.counts[topic_name] = self.counts.get(topic_name, 0) + 1
        if topic_name == tp.RUN_END.name:
            self.run_end_samples = int(frame.samples)
        if k is None:
            return []
        seen = self._seen.setdefault(k, set())
        seen.add(topic_name)
        done = []
        while self._seen.get(self.complete_samples) is not None and \
                len(self._seen[self.complete_samples]) == len(self._expected_names):
            del self._seen[self.complete_samples]
            done.append(self.complete_samples)
            self.complete_samples += 1
        return done

    def write_values(self, topic_name: str, sec: int, nanosec: int, *values: Any) -> list[int]:
        """Encode a message with :mod:`hdd_common.wire` and :meth:`write_raw` it."""
        c = wire.codec(TOPICS_BY_NAME[topic_name].type)
        return self.write_raw(topic_name, c.encode(sec, nanosec, *values))


def describe_run(scenario: Any, nn_config: Any = None, *, run_id: str = 'in-process',
                 controller: tuple[str, Any, dict] | None = None, substeps: int | None = None,
                 plant_model: str | None = None) -> tuple[list[tuple[str, bytes]],
                                                          RunDescription]:
    """The description messages an in-process run's nodes would have announced.

    Parameters
    ----------
    scenario : StepScenario or SpinStandScenario
        The run.
    nn_config : RbfConfig, optional
        The add-on (None: off).
    run_id : str
        The run id to announce.
    controller : (kind, core, params), optional
        As :func:`hdd_common.describe.controller_description` takes it (default: the plant
        model's controller kind with its default parameters: the paper's PID for a
        ``StepScenario``, the Section 6 controller for a spin stand).
    substeps : int, optional
        The plant's sub-steps (its default if None).

    Returns
    -------
    messages : list of (topic, bytes)
        Plant, controller and (with the add-on) NN description, serialized.
    description : RunDescription
        What :func:`hdd_common.describe.run_description` makes of them.
    """
    part = registry.plant_for(scenario)
    model = plant_model or part.name
    values = dataclasses.asdict(scenario)
    if substeps is not None:
        values['substeps'] = substeps
    pparams = part.build(values, nn=scenario.nn)[1].params
    if controller is None:
        ctrl_part = registry.controller(part.controller)
        params = {'ts_s': scenario.ts_s, **ctrl_part.defaults()}
        controller = (ctrl_part.name, ctrl_part.build(params), params)
    nn_on = nn_config is not None
    plant_scenario = dataclasses.replace(scenario, nn='on' if nn_on else 'off')
    pd = plant_description(model, plant_scenario, pparams, use_nn=nn_on,
                           wait_for_recorder=False)
    msgs = [(tp.PLANT_DESCRIPTION.name, wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *pd)),
            (tp.CONTROLLER_DESCRIPTION.name, wire.CONTROLLER_DESCRIPTION.encode(
                0, 0, run_id, *controller_description(*controller)))]
    if nn_on:
        msgs.append((tp.NN_DESCRIPTION.name,
                     wire.NN_DESCRIPTION.encode(0, 0, run_id, *nn_description(nn_config))))
    frames = {name: decode(name, data) for name, data in msgs}
    desc = run_description(frames[tp.PLANT_DESCRIPTION.name],
                           frames[tp.CONTROLLER_DESCRIPTION.name],
                           frames.get(tp.NN_DESCRIPTION.name))
    return msgs, desc


def write_trace_bag(path: str | Path, trace, scenario: Any, nn_config: Any = None,
                    recorder: str = 'hdd_bag.bag.write_trace_bag', *,
                    run_id: str = 'in-process', controller=None,
                    substeps: int | None = None, **storage: Any) -> Path:
    """Write an in-process :class:`hdd_common.trace.Trace` as a bag of the graph's topics.

    The bag has the same topics, types, stamps, descriptions and configuration records as one
    recorded from the graph (without the recorder's acknowledgements), so the analysis and
    replay tools take either.

    Parameters
    ----------
    path : path-like
        New bag directory.
    trace : Trace
        The run; ``weights`` gives ``nn_state`` when the add-on is on.
    scenario : StepScenario or SpinStandScenario
        Its scenario.
    nn_config : RbfConfig, optional
        The add-on's configuration (None: off; then ``u_nn``/``nn_state`` are not written).
    run_id, controller, substeps
        See :func:`describe_run`.
    **storage
        ``chunk_duration_s``, ``chunk_size_bytes``, ``compression``, ``max_bag_size_bytes``,
        ``max_bag_duration_s`` of :class:`RunBagWriter`.

    Returns
    -------
    Path
        The bag directory.
    """
    msgs, desc = describe_run(scenario, nn_config, run_id=run_id, controller=controller,
                              substeps=substeps)
    nn = nn_config is not None
    ts_s = scenario.ts_s
    n = int(trace.step.size)
    enc_m, enc_c, enc_n = wire.MEASUREMENT.encode, wire.CONTROL.encode, wire.NN_STATE.encode
    enc_t, enc_k = wire.PLANT_TRUTH.encode, wire.CLOCK.encode
    with RunBagWriter(path, dataclasses.replace(desc, n_samples=n), recorder=recorder,
                      **storage) as bw:
        for name, data in msgs:
            bw.write_raw(name, data)
        for k in range(n):
            s = divmod(step_to_ns(k, ts_s), NS_PER_S)
            bw.write_raw(tp.MEASUREMENT.name, enc_m(*s, float(trace.y[k]), float(trace.d[k])))
            bw.write_raw(tp.CLOCK.name, enc_k(*s))
            bw.write_raw(tp.U_LINEAR.name, enc_c(*s, float(trace.u_linear[k])))
            if nn:
                w = [float(x) for x in trace.weights[k]] if trace.weights.size else []
                bw.write_raw(tp.U_NN.name, enc_c(*s, float(trace.u_nn[k])))
                bw.write_raw(tp.NN_STATE.name, enc_n(*s, float(trace.f_hat[k]), w))
            piv = float(trace.pivot[k]) if trace.pivot is not None else math.nan
            vel = (float(trace.pivot_velocity[k]) if trace.pivot_velocity is not None
                   else math.nan)
            bw.write_raw(tp.PLANT_TRUTH.name, enc_t(*s, piv, vel, float(trace.f_true[k])))
        last = divmod(step_to_ns(max(n - 1, 0), ts_s), NS_PER_S)
        bw.write_raw(tp.RUN_END.name, wire.RUN_END.encode(*last, desc.run_id, n))
    return Path(path)
