"""Reading a bag back: :func:`read_bag` (rosbags ``AnyReader``) and :func:`read_bag_mcap`
(the ``mcap`` reader with ``mcap-ros2-support``) give a :class:`RecordedRun`: configuration,
messages per topic and the run as a trace; :func:`check_run` checks it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hdd_bag.errors import BagReadError, one_line
from hdd_bag.frames import frame_id_of, msg_time_ns, per_sample_topics
from hdd_bag.metadata import (
    KEY_CONTROLLER,
    KEY_PLANT,
    KEY_RUN_ID,
    KEY_RUN_TOKEN,
    KEY_SCENARIO,
    REPLAY_MODEL,
    bag_metadata,
    config_from_custom,
    nn_config_from_dict,
)
from hdd_bag.storage import bag_files, check_bag, check_mcap_file
from hdd_common import registry
from hdd_common import topics as tp
from hdd_common.stamps import ns_to_step, step_to_ns


@dataclass
class RecordedRun:
    """A bag read back: configuration, the messages per topic, and the run as a trace.

    Attributes
    ----------
    path : Path
        The bag directory.
    scenario : StepScenario or SpinStandScenario or None
        The recorded scenario (None: the recorder never joined a run).
    nn_config_dict : dict or None
        The recorded NN configuration as stored (see :attr:`nn_config` for the object).
    run : dict
        The ``hdd_servo.run`` record (status, samples, counts, ...).
    messages : dict
        ``topic -> [(log_time_ns, msg), ...]`` in bag order; ``msg`` as the reader decoded it
        (fields named as in the ``.msg`` files: ``y_um``, ``u_v``, ``weights_v``, ...).
    msgtypes : dict
        ``topic -> type name`` from the bag's channels.
    reader : str
        ``'rosbags'`` or ``'mcap'``.
    custom_data : dict
        Every ``custom_data`` entry of the bag metadata (JSON texts).
    """

    path: Path
    scenario: Any
    nn_config_dict: dict | None
    run: dict
    messages: dict[str, list[tuple[int, Any]]]
    msgtypes: dict[str, str] = field(default_factory=dict)
    reader: str = 'rosbags'
    custom_data: dict[str, str] = field(default_factory=dict)
    _trace: Any = None

    def _custom(self, key: str) -> Any:
        text = self.custom_data.get(key)
        return json.loads(text) if text is not None else None

    @property
    def run_id(self) -> str | None:
        """The run id the plant (or the replay driver) announced."""
        return self._custom(KEY_RUN_ID)

    @property
    def run_token(self) -> str:
        """The run token the plant announced ('': a run paired without one)."""
        return self._custom(KEY_RUN_TOKEN) or ''

    @property
    def scenario_dict(self) -> dict | None:
        """``hdd_servo.scenario`` as stored (with ``plant_model``)."""
        return self._custom(KEY_SCENARIO)

    @property
    def plant_model(self) -> str | None:
        """The registered plant model, or :data:`REPLAY_MODEL` (None: no run)."""
        d = self.scenario_dict
        if d is None:
            return None
        return d.get('plant_model', registry.DEFAULTS['plant'])

    @property
    def plant(self) -> dict | None:
        """``hdd_servo.plant``: ``model`` and ``params``."""
        return self._custom(KEY_PLANT)

    @property
    def controller(self) -> dict | None:
        """``hdd_servo.controller``: the controller's description."""
        return self._custom(KEY_CONTROLLER)

    @property
    def nn_config(self):
        """The recorded add-on configuration, e.g. an :class:`hdd_nn.rbf.RbfConfig` (None: the
        add-on was off)."""
        return nn_config_from_dict(self.nn_config_dict)

    @property
    def nn_on(self) -> bool:
        """Whether the run had the NN add-on."""
        return self.nn_config_dict is not None

    @property
    def open_loop(self) -> bool:
        """An open-loop NN replay (``replay.py --drive nn``): its y is another run's."""
        return self.plant_model == REPLAY_MODEL

    @property
    def label(self) -> str:
        """Short human-readable name: amplitude, disturbance, NN mode."""
        s = self.scenario
        if s is None:
            return 'no run'
        return f'{s.amplitude_um:g} um, {s.disturbance}, nn={s.nn}'

    @property
    def trace(self):
        """The run as a :class:`hdd_common.trace.Trace` (see :func:`trace_from_messages`)."""
        if self._trace is None:
            if self.scenario is None:
                raise ValueError(f'bag {str(self.path)!r} holds no run')
            self._trace = trace_from_messages(self.messages, self.scenario.ts_s)
        return self._trace

    @property
    def complete_trace(self):
        """:attr:`trace` cut to the samples whose every per-sample message is in the bag
        (``run['samples']``): a run stopped mid-sample lacks the last sample's later
        messages (its u_L, f_V, ...), which are NaN in :attr:`trace`."""
        tr = self.trace
        done = self.run.get('samples')
        return tr.head(int(done)) if isinstance(done, int) and done >= 0 else tr

    def stamps_ns(self, topic: str) -> np.ndarray:
        """Stamps (``header.stamp``, or ``clock`` for ``/clock``) of a topic's messages."""
        return np.array([msg_time_ns(m) for _, m in self.messages.get(topic, [])],
                        dtype=np.int64)

    def log_times_ns(self, topic: str) -> np.ndarray:
        """Log times of a topic's messages."""
        return np.array([t for t, _ in self.messages.get(topic, [])], dtype=np.int64)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> RecordedRun:
    """Read a bag with rosbags' :class:`~rosbags.highlevel.AnyReader`.

    The types come from the definitions stored in the bag (nothing is registered).

    Parameters
    ----------
    path : path-like
        Bag directory.
    topics : iterable of str, optional
        Only these topics (default all).
    """
    from rosbags.highlevel import AnyReader
    p = Path(path)
    f = check_bag(p)  # every file checked; named in the error
    custom = dict(bag_metadata(p).get('custom_data') or {})
    scenario, nn, run = config_from_custom(custom, p)
    want = set(topics) if topics is not None else None
    msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    try:
        with AnyReader([p]) as r:
            conns = [c for c in r.connections if want is None or c.topic in want]
            for c in conns:
                types[c.topic] = c.msgtype
                msgs.setdefault(c.topic, [])
            if conns:  # an empty selection would mean "all" to rosbags
                for c, t_ns, raw in r.messages(connections=conns):
                    msgs[c.topic].append((t_ns, r.deserialize(raw, c.msgtype)))
    except Exception as exc:  # noqa: BLE001 - whatever rosbags raises on a damaged file
        raise BagReadError(f'{str(f)!r}: cannot read the bag ({one_line(exc)})') from None
    return RecordedRun(p, scenario, nn, run, msgs, types, 'rosbags', custom)


def read_bag_mcap(path: str | Path, topics: Iterable[str] | None = None) -> RecordedRun:
    """Read a bag with the ``mcap`` reader and the ``mcap-ros2-support`` decoder.

    Independent of rosbags: the configuration comes from the MCAP ``rosbag2`` metadata
    record (``serialized_metadata``), the messages are decoded from the embedded ``ros2msg``
    schemas.
    """
    p = Path(path)
    if p.is_dir() or not p.exists():
        files = bag_files(p)
    else:
        files, p = [check_mcap_file(p)], p.parent
    msgs: dict[str, list] = {}
    types: dict[str, str] = {}
    custom: dict[str, str] = {}
    want = list(topics) if topics is not None else None
    for f in files:  # in order: a split bag's files follow each other in log time
        try:
            custom = _read_mcap(f, want, msgs, types)
        except Exception as exc:  # noqa: BLE001 - whatever the reader raises on a damaged file
            raise BagReadError(f'{str(f)!r}: cannot read the bag ({one_line(exc)})') from None
    # the last file's rosbag2 record is the bag's final metadata
    scenario, nn, run = config_from_custom(custom, files[-1])
    return RecordedRun(p, scenario, nn, run, msgs, types, 'mcap', custom)


def _read_mcap(f: Path, want: list[str] | None, msgs: dict[str, list],
               types: dict[str, str]) -> dict[str, str]:
    """Add one MCAP file's messages to ``msgs`` (and its types); return the ``custom_data``
    of its ``rosbag2`` record."""
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    custom: dict[str, str] = {}
    with open(f, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for rec in reader.iter_metadata():
            if rec.name == 'rosbag2':
                info = yaml.safe_load(rec.metadata['serialized_metadata'])
                custom = dict(info.get('custom_data') or {})
        summary = reader.get_summary()
        if summary is not None:
            for ch in summary.channels.values():
                if want is None or ch.topic in want:
                    types[ch.topic] = summary.schemas[ch.schema_id].name
                    msgs.setdefault(ch.topic, [])
        if want is None or want:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=want, log_time_order=True):
                msgs.setdefault(channel.topic, []).append((message.log_time, decoded))
    return custom


def _by_step(items: list[tuple[int, Any]], ts_s: float) -> dict[int, Any]:
    return {ns_to_step(msg_time_ns(m), ts_s): m for _, m in items}


def trace_from_messages(messages: dict[str, list[tuple[int, Any]]], ts_s: float):
    """Assemble a :class:`hdd_common.trace.Trace` from a run's messages.

    Messages are either a reader's decoded objects or :mod:`hdd_common.wire` frames (the
    field names are the same). One row per recorded measurement, k = 0 .. n-1; a value whose
    message is not in the bag (the last sample of a run stopped mid-step, or u_L of an
    open-loop replay) is NaN. ``weights`` are ``nn_state``'s ``weights_v`` (shape (n, 0)
    without the add-on); ``u_nn``/``f_hat`` are 0 without it, as in the in-process loop.
    """
    from hdd_common.trace import Trace

    meas = _by_step(messages.get(tp.MEASUREMENT.name, []), ts_s)
    n = len(meas)
    if sorted(meas) != list(range(n)):
        raise ValueError(f'measurement samples are not 0..{n - 1}')
    ul = _by_step(messages.get(tp.U_LINEAR.name, []), ts_s)
    unn = _by_step(messages.get(tp.U_NN.name, []), ts_s)
    st = _by_step(messages.get(tp.NN_STATE.name, []), ts_s)
    truth = _by_step(messages.get(tp.PLANT_TRUTH.name, []), ts_s)
    nn_on = tp.U_NN.name in messages or tp.NN_STATE.name in messages
    n_w = max((len(m.weights_v) for m in st.values()), default=0)
    tr = Trace.empty(n, n_w)
    nan = math.nan
    tr.t[:] = [step_to_ns(k, ts_s) * 1e-9 for k in range(n)]  # as hdd_studies.section5.loop
    for k in range(n):
        m = meas[k]
        tr.y[k], tr.d[k] = float(m.y_um), float(m.d_um)
        tr.u_linear[k] = float(ul[k].u_v) if k in ul else nan
        if nn_on:
            tr.u_nn[k] = float(unn[k].u_v) if k in unn else nan
            if k in st:
                tr.f_hat[k] = float(st[k].f_hat_v)
                tr.weights[k] = np.asarray(st[k].weights_v, dtype=float)
            else:
                tr.f_hat[k] = nan
                tr.weights[k] = nan
        if k in truth:
            g = truth[k]
            tr.pivot[k] = float(g.pivot_um)
            tr.pivot_velocity[k] = float(g.pivot_velocity_um_s)
            tr.f_true[k] = float(g.f_true_v)
        else:
            tr.pivot[k] = tr.pivot_velocity[k] = tr.f_true[k] = nan
    return tr


def read_trace(path: str | Path):
    """``(trace, scenario, run)`` of a bag (rosbags reader)."""
    r = read_bag(path)
    return r.trace, r.scenario, r.run


def check_run(rec: RecordedRun) -> list[str]:
    """Consistency problems of a recorded run (empty list: none).

    Checks that every per-sample topic of the run has exactly one message per sample, in
    sample order k = 0, 1, ..., with log time equal to the stamp; that no handshake message
    was recorded; that each topic holds at least the ``samples`` the recorder counted complete
    and at most one message per measurement (a run stopped mid-sample lacks only the last
    samples' later messages); that the descriptions in the bag are of the bag's run; and that
    a run marked ``complete`` holds the announced number of samples on every topic and the
    run end of its run.
    """
    if rec.scenario is None:
        return [] if rec.run.get('samples', 0) == 0 else ['samples recorded without a run']
    problems = []
    ts_s = rec.scenario.ts_s
    names = rec.run.get('topics') or [t.name for t in per_sample_topics(rec.nn_on)]
    n = len(rec.messages.get(tp.MEASUREMENT.name, []))
    done = int(rec.run.get('samples', 0))
    for name in names:
        items = rec.messages.get(name, [])
        ks = [ns_to_step(msg_time_ns(m), ts_s) for _, m in items]
        if ks != list(range(len(ks))):
            problems.append(f'{name}: samples not 0..{len(ks) - 1} in order')
        if not (done <= len(ks) <= n):
            problems.append(f'{name}: {len(ks)} messages; {done} complete samples, '
                            f'{n} measurements')
        for t, m in items:
            if t != msg_time_ns(m):
                problems.append(f'{name}: log time {t} != stamp {msg_time_ns(m)}')
                break
            if frame_id_of(m):
                problems.append(f'{name}: a message with frame_id {frame_id_of(m)!r} recorded')
                break
    for t in tp.DESCRIPTION_TOPICS:
        for _, m in rec.messages.get(t.name, []):
            if m.run_id != rec.run_id:
                problems.append(f'{t.name}: description of run {m.run_id!r}, the bag is of '
                                f'{rec.run_id!r}')
    acks = rec.messages.get(tp.RECORDER_ACK.name)
    if acks is not None and len(acks) != done:
        problems.append(f'{tp.RECORDER_ACK.name}: {len(acks)} acks for {done} complete samples')
    if rec.run.get('status') == 'complete':
        want = int(rec.run.get('expected_samples', n))
        if n != want:
            problems.append(f'complete run with {n} samples, {want} announced')
        for name in names:
            c = len(rec.messages.get(name, []))
            if c != n:
                problems.append(f'{name}: {c} messages in a complete run of {n} samples')
        ends = rec.messages.get(tp.RUN_END.name, [])
        if (len(ends) != 1 or int(ends[0][1].samples) != n
                or ends[0][1].run_id != rec.run_id):
            problems.append('run end missing or wrong: '
                            f'{[(m.run_id, int(m.samples)) for _, m in ends]}')
    return problems
