"""The graph's messages as the bag code sees them: topics by name, wire frames, stamps.

A frame is a message decoded by :mod:`hdd_common.wire` (the graph's one codec); the readers'
decoded objects have the same field names, so :func:`msg_time_ns` and :func:`frame_id_of`
take either.
"""

from __future__ import annotations

from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.stamps import NS_PER_S

TOPICS_BY_NAME = tp.BY_NAME
per_sample_topics = tp.per_sample_topics  # the bag's record of the run's topics
TYPES = {t.type for t in tp.ALL_TOPICS}


def decode(topic_name: str, data: bytes | memoryview):
    """The :mod:`hdd_common.wire` frame of a serialized message of a graph topic.

    Raises
    ------
    hdd_common.wire.WireError
        ``data`` is not a well-formed message of the topic's type.
    KeyError
        Not a topic of the graph.
    """
    return wire.codec(TOPICS_BY_NAME[topic_name].type).decode(data)


def frame_time_ns(f) -> int:
    """Stamp of a wire frame (``header.stamp``; ``clock`` for ``/clock``), ns."""
    return int(f.sec) * NS_PER_S + int(f.nanosec)


def msg_time_ns(m) -> int:
    """Stamp of a decoded message: a reader's object or a wire frame."""
    st = m.header.stamp if hasattr(m, 'header') else m.clock if hasattr(m, 'clock') else m
    return int(st.sec) * NS_PER_S + int(st.nanosec)


def frame_id_of(m) -> str:
    """``header.frame_id`` of a decoded message or wire frame ('' without a header)."""
    h = getattr(m, 'header', None)
    return h.frame_id if h is not None else getattr(m, 'frame_id', '')
