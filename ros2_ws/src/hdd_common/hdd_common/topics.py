"""Topic names, message types and QoS settings of the servo graph: the one place they live.

The nodes use every name relative (:attr:`Topic.relative`), so a whole graph moves under a
namespace with ``--ros-args -r __ns:=/drive1`` (``run_graph.py --namespace``), as multi-robot
setups do; :attr:`Topic.name` is the name in the root namespace, the one bags record.

No rclpy import here, so the pure core, the bag tools and the docs generator can use them;
:mod:`hdd_ros.qos` turns the QoS settings into ``rclpy`` profiles.

Every per-sample topic has its own ``hdd_interfaces`` message (fields named with their units)
stamped ``header.stamp`` = t_k from :mod:`hdd_common.stamps`; :mod:`hdd_common.wire` encodes
them.
"""

from __future__ import annotations

from dataclasses import dataclass

NAMESPACE = '/hdd'

NODE_NAMES = ('plant', 'controller', 'nn', 'recorder')
"""The nodes of the graph; a parameter file section must name one of them (or ``/**``)."""


ROLES = ('plant', 'controller', 'nn', 'recorder')
"""Who publishes a topic: the node of that name (the plant's topics are pinned to the
plant's participant, a peer's to the publisher that answered the run's hello)."""


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: name, ROS type, whether the loop waits for it, who publishes it
    (one of :data:`ROLES`)."""

    name: str
    type: str
    lockstep: bool
    description: str
    publisher: str = 'plant'

    @property
    def relative(self) -> str:
        """The name the nodes use, relative (``hdd/measurement``, ``clock``): in the root
        namespace it resolves to :attr:`name`, under ``-r __ns:=/drive1`` to
        ``/drive1/hdd/measurement``; bags and counts keep :attr:`name`."""
        return self.name.lstrip('/')

    def __post_init__(self) -> None:
        if self.publisher not in ROLES:
            raise ValueError(f'topic {self.name}: publisher must be one of {", ".join(ROLES)}, '
                             f'got {self.publisher!r}')


IF = 'hdd_interfaces/msg'

MEASUREMENT = Topic(
    f'{NAMESPACE}/measurement', f'{IF}/Measurement', True,
    'plant -> controller, NN: y_um = y(k), d_um = d(k); hello probes of the start handshake')
U_LINEAR = Topic(
    f'{NAMESPACE}/u_linear', f'{IF}/Control', True,
    'controller -> plant: u_v = u_L(k), V', 'controller')
U_NN = Topic(
    f'{NAMESPACE}/u_nn', f'{IF}/Control', True,
    'NN -> plant: u_v = u_NL(k), V', 'nn')
NN_STATE = Topic(
    f'{NAMESPACE}/nn_state', f'{IF}/NnState', False,
    'NN: f_hat_v = f_hat(k), weights_v = w(k), the weights that produced u_NL(k)', 'nn')
PLANT_TRUTH = Topic(
    f'{NAMESPACE}/plant_truth', f'{IF}/PlantTruth', False,
    'plant: pivot_um, pivot_velocity_um_s at t_k and f_true_v, the mean true f_V over '
    '[t_k, t_k+1); published after the step is integrated')
CLOCK = Topic(
    '/clock', 'rosgraph_msgs/msg/Clock', False,
    'plant: simulated time t_k, every sample; for tools and use_sim_time nodes only')
RUN_END = Topic(
    f'{NAMESPACE}/run_end', f'{IF}/RunEnd', False,
    'plant: run id and number of samples of the finished run; every peer of that run exits '
    'on it (transient local)')

RECORDER_ACK = Topic(
    f'{NAMESPACE}/recorder_ack', f'{IF}/RecorderAck', True,
    'recorder -> plant: stamped t_k once every per-sample message of sample k is written; the '
    'plant waits for ack(k-1) before integrating step k, so nothing is dropped', 'recorder')

PLANT_DESCRIPTION = Topic(
    f'{NAMESPACE}/description/plant', f'{IF}/PlantDescription', False,
    'plant: run id, plant model, scenario and plant parameters, number of samples '
    '(transient local, before step 0)')
CONTROLLER_DESCRIPTION = Topic(
    f'{NAMESPACE}/description/controller', f'{IF}/ControllerDescription', False,
    'controller: the run it joined, its kind and parameters (transient local)', 'controller')
NN_DESCRIPTION = Topic(
    f'{NAMESPACE}/description/nn', f'{IF}/NnDescription', False,
    'NN: the run it joined and its whole RbfConfig (transient local)', 'nn')

PER_SAMPLE_TOPICS = (MEASUREMENT, U_LINEAR, U_NN, NN_STATE, PLANT_TRUTH, CLOCK)
DESCRIPTION_TOPICS = (PLANT_DESCRIPTION, CONTROLLER_DESCRIPTION, NN_DESCRIPTION)
LATCHED_TOPICS = (RUN_END, *DESCRIPTION_TOPICS)
"""Reliable, transient local: a node that subscribes late still gets the last message."""
ALL_TOPICS = (*PER_SAMPLE_TOPICS, RUN_END, RECORDER_ACK, *DESCRIPTION_TOPICS)
BY_NAME = {t.name: t for t in ALL_TOPICS}
"""Every topic of the graph by its root name."""
SAMPLE_ORDER = (MEASUREMENT, CLOCK, PLANT_TRUTH, U_LINEAR, U_NN, NN_STATE, RECORDER_ACK)
"""The per-sample topics (and the recorder's ack) in the order they are published within one
sample: the plant's, then the controller's, the NN's, the recorder's (a replay keeps it)."""

# Reliable keep-last with a depth far above the one message in flight per topic: lockstep
# never has more than one unanswered sample, so nothing is ever dropped, and keep-last never
# blocks a publisher the way keep-all can.
LOCKSTEP_QOS_DEPTH = 100

# Readers keep ten times more: a keep-last history is one per topic, shared by every writer,
# so a burst from a stray writer (a rogue, another graph) could otherwise push the pinned
# peer's sample out of the history before it is taken (seen: a loop stalled on a sample
# evicted by 100 messages of a rogue arriving within one sample period).
LOCKSTEP_READER_DEPTH = 1000


COUNT_KINDS = ('ignored', 'foreign', 'malformed')
"""What becomes of a message that is never used: ``ignored`` (of the run's own publisher, but
stale, repeated or beyond the run), ``foreign`` (of another publisher), ``malformed`` (does not
decode, or non-finite numbers, or an unknown ``frame_id``)."""


def per_sample_topics(nn: bool) -> tuple[Topic, ...]:
    """Per-sample topics a run produces: all of :data:`PER_SAMPLE_TOPICS` with the NN, without
    the NN's (``u_nn``, ``nn_state``) when the add-on is off."""
    if nn:
        return PER_SAMPLE_TOPICS
    return tuple(t for t in PER_SAMPLE_TOPICS if t.publisher != 'nn')
