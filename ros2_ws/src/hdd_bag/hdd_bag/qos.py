"""The QoS a bag stores per topic (``offered_qos_profiles``), as rosbag2 Jazzy stores it.

In ``metadata.yaml`` (and the MCAP ``rosbag2`` record, which is the same YAML) of a version-9
bag each topic's ``offered_qos_profiles`` is a YAML *sequence* of QoS maps (rosbag2's
``rosbag2_storage`` YAML code refuses anything else); in the MCAP channel metadata of the
ros2 profile it is the YAML *text* of that sequence. Each map: ``history`` (``keep_last``,
``keep_all``, ``unknown``, ...), ``depth``, ``reliability``, ``durability``, ``deadline`` /
``lifespan`` / ``liveliness_lease_duration`` (``sec``, ``nsec``), ``liveliness``,
``avoid_ros_namespace_conventions``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hdd_bag.metadata import dump_yaml
from hdd_common import topics as tp
from hdd_common.stamps import NS_PER_S

QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
"""The keys of one QoS map of version 9, in rosbag2's order."""

def bag_qos(*, reliable: bool = True, transient_local: bool = False,
            depth: int = tp.LOCKSTEP_QOS_DEPTH, keep_all: bool = False):
    """A rosbags :class:`~rosbags.interfaces.Qos` for ``offered_qos_profiles``."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    # rosbag2 writes the default ("infinite") durations as the RMW's maximum, 2**63 - 1 ns.
    inf = QosTime(9223372036, 854775807)
    return Qos(
        history=QosHistory.KEEP_ALL if keep_all else QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=(QosDurability.TRANSIENT_LOCAL if transient_local
                    else QosDurability.VOLATILE),
        deadline=inf,
        lifespan=inf,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=inf,
        avoid_ros_namespace_conventions=False,
    )


def qos_from_rclpy(profile):
    """rosbags :class:`~rosbags.interfaces.Qos` of an ``rclpy.qos.QoSProfile``.

    The enum values of rclpy and rosbags coincide (both mirror ``rmw_qos_*_policy_e``); a
    duration of 0 (the RMW default, i.e. infinite) is written as rosbag2 writes it,
    2**63 - 1 ns.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def dur(d) -> QosTime:
        ns = int(getattr(d, 'nanoseconds', d))
        if ns <= 0 or ns >= 2**63 - 1:
            ns = 2**63 - 1
        return QosTime(*divmod(ns, NS_PER_S))

    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=dur(profile.deadline),
        lifespan=dur(profile.lifespan),
        # the RMW resolves the system default to automatic; write what it uses
        liveliness=QosLiveliness(int(profile.liveliness) or QosLiveliness.AUTOMATIC.value),
        liveliness_lease_duration=dur(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def default_offered_qos(topic: tp.Topic):
    """The QoS the graph's publishers offer on ``topic`` (reliable keep-last; the run end
    and the descriptions transient local depth 1), used when the live QoS is not known."""
    latched = topic in tp.LATCHED_TOPICS
    return bag_qos(transient_local=latched, depth=1 if latched else tp.LOCKSTEP_QOS_DEPTH)


def qos_profiles(qos: Sequence | str) -> list[dict[str, Any]]:
    """``offered_qos_profiles`` of ``metadata.yaml`` (version 9): a list of QoS maps.

    Parameters
    ----------
    qos : sequence of rosbags ``Qos``, or str
        The profiles, or their YAML text (e.g. an MCAP channel's metadata).

    Raises
    ------
    ValueError
        A text that is not a YAML sequence of QoS maps with the keys of :data:`QOS_KEYS`.
    """
    if isinstance(qos, str):
        return parse_qos(qos)
    from rosbags.rosbag2.metadata import dump_qos_v9
    return [dict(p) for p in dump_qos_v9(list(qos))]


def parse_qos(text: str) -> list[dict[str, Any]]:
    """The QoS maps of an ``offered_qos_profiles`` text (see :func:`qos_profiles`)."""
    import yaml
    try:
        seq = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not YAML ({" ".join(str(exc).split())})'
                         ) from None
    if seq is None:
        return []
    if not (isinstance(seq, list)
            and all(isinstance(p, dict) and set(QOS_KEYS) <= set(p) for p in seq)):
        raise ValueError(f'offered_qos_profiles is not a sequence of QoS maps with the keys '
                         f'{", ".join(QOS_KEYS)}: {text[:80]!r}')
    return seq


def dump_qos(qos: Sequence | str) -> str:
    """``offered_qos_profiles`` text of an MCAP channel (the YAML of :func:`qos_profiles`);
    a text (e.g. copied from another bag) is kept as it is."""
    if isinstance(qos, str):
        return qos
    return dump_yaml(qos_profiles(qos)).strip()
