"""The type store: the ``hdd_interfaces`` messages registered on rosbags' Jazzy typestore,
and each type's ``ros2msg`` schema text and RIHS01 hash as a bag's channels carry them."""

from __future__ import annotations

from hdd_common import wire

_TYPESTORE = None
_SEPARATOR = '=' * 80 + '\n'


def typestore():
    """The rosbags Jazzy typestore with the ``hdd_interfaces`` messages registered (from
    :func:`hdd_common.wire.msg_definitions`; created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict = {}
        for name, text in wire.msg_definitions().items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def msgdef(ros_type: str) -> tuple[str, str]:
    """``(ros2msg schema text, RIHS01 hash)`` of a type as written into the bag.

    The schema is the type's own ``.msg`` text, comments included, followed by the
    definitions it uses in rosbags' (and rosbag2's) concatenated form.
    """
    store = typestore()
    text, _ = store.generate_msgdef(ros_type, ros_version=2)
    own = wire.msg_definitions().get(ros_type)
    if own is not None:
        head, sep, rest = text.partition(_SEPARATOR)
        text = own.rstrip('\n') + '\n' + (sep + rest if sep else '')
    return text, store.hash_rihs01(ros_type)
