"""Taking serialized messages together with the publisher's GID (rcl's own take).

rclpy 7.1's ``take_message`` reports timestamps and sequence numbers but not the publisher's
GID, which pinning an input to the peer that joined the run needs; ``rcl_take_serialized_message``
fills the whole ``rmw_message_info_t``.
"""

from __future__ import annotations

import ctypes
import os
import sys

__all__ = ['GID_SIZE', 'RawTaker', 'participant', 'publisher_gid']


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcl_serialized_message_t
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


GID_SIZE = 16
"""``RMW_GID_STORAGE_SIZE`` of Jazzy; the first 12 bytes name the DDS participant."""


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


def _cdll(name: str) -> ctypes.CDLL:
    # rclpy has loaded the library already; dlopen by soname returns that very instance.
    try:
        return ctypes.CDLL(name)
    except OSError:
        return ctypes.CDLL(os.path.join(sys.prefix, 'lib', name))


_RCL = None
_GID_OF = None


def _rcl():
    global _RCL
    if _RCL is None:
        rcl, rcutils = _cdll('librcl.so'), _cdll('librcutils.so')
        take = rcl.rcl_take_serialized_message
        take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                         ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        take.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array),
                                                     ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        _RCL = (take, rcutils)
    return _RCL


class RawTaker:
    """Takes one serialized message and the GID of the publisher that sent it.

    rclpy 7.1's ``take_message`` reports timestamps and sequence numbers but not the
    publisher's GID, which pinning an input to the peer that joined the run needs; rcl's own
    ``rcl_take_serialized_message`` fills the whole ``rmw_message_info_t``. One reusable buffer
    per taker; the call costs a few microseconds, like rclpy's own take.
    """

    def __init__(self) -> None:
        self._take, self._rcutils = _rcl()
        self._buf = _Uint8Array()
        alloc = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 512,
                                                  ctypes.byref(alloc)) != 0:
            raise MemoryError('rcutils_uint8_array_init failed')
        self._info = _MessageInfo()
        self._buf_ref = ctypes.byref(self._buf)
        self._info_ref = ctypes.byref(self._info)
        self._gid_at = ctypes.addressof(self._info.publisher_gid.data)

    def take(self, subscription_pointer: int) -> tuple[bytes, bytes] | None:
        """``(serialized message, publisher GID)`` or None if there is no message.

        Parameters
        ----------
        subscription_pointer : int
            ``Subscription.handle.pointer`` (the ``rcl_subscription_t`` address).
        """
        rc = self._take(subscription_pointer, self._buf_ref, self._info_ref, None)
        if rc == _RCL_RET_OK:
            return (ctypes.string_at(self._buf.buffer, self._buf.buffer_length),
                    ctypes.string_at(self._gid_at, GID_SIZE))
        if rc == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        raise RuntimeError(f'rcl_take_serialized_message failed with code {rc}')

    def __del__(self) -> None:
        try:
            self._rcutils.rcutils_uint8_array_fini(self._buf_ref)
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def publisher_gid(publisher) -> bytes:
    """The GID of ``publisher`` (an rclpy ``Publisher``): the one a subscription's take reports
    for its messages (``rmw_get_gid_for_publisher``)."""
    global _GID_OF
    if _GID_OF is None:
        rcl = rmw = _cdll('librcl.so')  # rmw's symbols through rcl's own dependencies
        handle_of = rcl.rcl_publisher_get_rmw_handle
        handle_of.argtypes, handle_of.restype = [ctypes.c_void_p], ctypes.c_void_p
        gid_of = rmw.rmw_get_gid_for_publisher
        gid_of.argtypes, gid_of.restype = [ctypes.c_void_p, ctypes.POINTER(_Gid)], ctypes.c_int
        _GID_OF = (handle_of, gid_of)
    handle_of, gid_of = _GID_OF
    rmw_publisher = handle_of(publisher.handle.pointer)
    gid = _Gid()
    if not rmw_publisher or gid_of(rmw_publisher, ctypes.byref(gid)) != _RCL_RET_OK:
        raise RuntimeError(f'no GID for the publisher of {publisher.topic_name}')
    return bytes(gid.data)


def participant(gid: bytes) -> bytes:
    """The DDS participant (GUID prefix) of an endpoint GID: every topic of one node shares it."""
    return gid[:12]


