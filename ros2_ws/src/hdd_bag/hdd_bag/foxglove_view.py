"""A Foxglove WebSocket server of the graph's topics, with Foxglove's own SDK (``foxglove-sdk``).

One channel per topic of :data:`VIEW_TOPICS`: the topic's name, message encoding ``cdr``,
schema encoding ``ros2msg`` with the schema a bag's channel has (the ``.msg`` text of the
interface package and the definitions it uses, :func:`hdd_bag.schemas.msgdef`), so Foxglove
decodes the messages as it decodes a bag's. Messages are the serialized bytes as they are on
the wire, logged with their sample's simulated time as the log time; the server's time
(the Foxglove ``time`` capability) follows the measurements' stamps.

Nothing here waits for a client: :meth:`FoxgloveView.log` hands a message to the SDK and
returns; the SDK keeps at most ``backlog`` messages per client and drops the oldest when a
client is slower (a slow or absent client loses frames, never the caller's samples). Every
client message is untrusted: the SDK answers a malformed or unknown one with a status message
and goes on; :class:`FoxgloveView` counts them (``bad_client_messages``) and never raises
on them.

The SDK's server negotiates the WebSocket subprotocol ``foxglove.sdk.v1`` (the
``foxglove.websocket.v1`` message set under the SDK's name): a client offers it in
``Sec-WebSocket-Protocol``, as the Foxglove app does.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Iterable
from typing import Any

from hdd_bag.schemas import msgdef
from hdd_common import topics as tp

DEFAULT_HOST = '127.0.0.1'
DEFAULT_PORT = 8765
DEFAULT_BACKLOG = 16384
"""Messages the server keeps per client before it drops the oldest (the SDK's default is
1024; a 10 kHz loop makes some 60,000 messages a second)."""
TIME_PERIOD_S = 0.05
"""Wall time between two broadcasts of the server time (the SDK queues them on a client's
control channel, which disconnects a client that lets it fill)."""
SUBPROTOCOL = 'foxglove.sdk.v1'
VIEW_TOPICS = tuple(t for t in tp.ALL_TOPICS if t not in (tp.CLOCK, tp.RECORDER_ACK))
"""The topics served: the per-sample topics but ``/clock`` (the log time is the sim time),
the run end and the descriptions."""


class ViewError(RuntimeError):
    """The view cannot be served (one line; ``exit_code`` 2 for a bad value, 1 otherwise)."""

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def parse_endpoint(text: str | int | None) -> tuple[str, int]:
    """``(host, port)`` of ``--foxglove [[HOST:]PORT]`` (None: the defaults).

    Raises
    ------
    ViewError
        Not a port in 0..65535 (0: any free port), or an empty host (exit code 2).
    """
    if text is None:
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port = str(text).rpartition(':')
    if not sep:
        host = DEFAULT_HOST
    try:
        n = int(port)
    except ValueError:
        n = -1
    if not 0 <= n <= 65535 or not host:
        raise ViewError(f'expected [HOST:]PORT with a port in 0..65535, got {str(text)!r}', 2)
    return host, n


def endpoint_argument(text: str) -> tuple[str, int]:
    """:func:`parse_endpoint` as an argparse ``type`` (a bad value: one usage line)."""
    try:
        return parse_endpoint(text)
    except ViewError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _Listener:
    """The server's callbacks: counts subscriptions (under the view's lock)."""

    def __init__(self, view: FoxgloveView) -> None:
        self.view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.view.lock:
            self.view.subscriptions[channel.topic] = (
                self.view.subscriptions.get(channel.topic, 0) + 1)
            self.view.counts['subscribe'] += 1

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.view.lock:
            n = self.view.subscriptions.get(channel.topic, 0)
            self.view.subscriptions[channel.topic] = max(0, n - 1)
            self.view.counts['unsubscribe'] += 1


class _BadMessageCounter(logging.Handler):
    """Counts the SDK's log records of client messages it refused (and keeps them off the
    terminal: the view reports their number)."""

    def __init__(self, view: FoxgloveView) -> None:
        super().__init__(logging.WARNING)
        self.view = view

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith('foxglove.websocket.connected_client'):
            with self.view.lock:
                self.view.counts['bad_client_messages'] += 1


class FoxgloveView:
    """A Foxglove WebSocket server with one ``cdr``/``ros2msg`` channel per topic.

    Parameters
    ----------
    endpoint : (str, int)
        Host and port to bind (:func:`parse_endpoint`; port 0: any free port, see
        :attr:`port`).
    topics : iterable of Topic
        The channels (default :data:`VIEW_TOPICS`).
    backlog : int
        Messages kept per client before the oldest is dropped.
    name : str
        The server's name, shown by Foxglove.
    """

    def __init__(self, endpoint: tuple[str, int] = (DEFAULT_HOST, DEFAULT_PORT), *,
                 topics: Iterable[tp.Topic] = VIEW_TOPICS, backlog: int = DEFAULT_BACKLOG,
                 name: str = 'hdd-servo-ros') -> None:
        self.host, self._port = endpoint
        self.topics = tuple(topics)
        self.backlog = int(backlog)
        self.name = name
        self.lock = threading.Lock()
        self.subscriptions: dict[str, int] = {}
        self.counts = {'subscribe': 0, 'unsubscribe': 0, 'bad_client_messages': 0,
                       'logged': 0, 'unsubscribed': 0}
        self._channels: dict[str, Any] = {}
        self._server = None
        self._ctx = None
        self._handler: logging.Handler | None = None
        self._last_time_s = -float('inf')
        self._time_ns: int | None = None

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> FoxgloveView:
        """Create the channels and start the server.

        Raises
        ------
        ViewError
            The server cannot bind ``host:port`` (in use, no such address).
        """
        import foxglove
        from foxglove import Channel, Context, Schema
        from foxglove.websocket import Capability

        log = logging.getLogger('foxglove')
        self._handler = _BadMessageCounter(self)
        log.addHandler(self._handler)
        log.propagate = False  # counted, not printed
        ctx = self._ctx = Context()  # kept: the channels live as long as their context
        for t in self.topics:
            text, _ = msgdef(t.type)
            self._channels[t.name] = Channel(
                t.name, message_encoding='cdr', context=ctx,
                schema=Schema(name=t.type, encoding='ros2msg', data=text.encode('utf-8')))
        try:
            self._server = foxglove.start_server(
                name=self.name, host=self.host, port=self._port, context=ctx,
                capabilities=[Capability.Time], server_listener=_Listener(self),
                message_backlog_size=self.backlog)
        except Exception as exc:  # noqa: BLE001 - the SDK's bind error, whatever its type
            self._remove_handler()
            raise ViewError(f'cannot serve on {self.host}:{self._port} '
                            f'({" ".join(str(exc).split())})') from None
        return self

    def close(self) -> None:
        """Send the last time and stop the server (idempotent)."""
        if self._server is None:
            return
        if self._time_ns is not None:
            self._server.broadcast_time(self._time_ns)
        self._server.stop()
        self._server = None
        self._channels.clear()
        self._ctx = None
        self._remove_handler()

    def _remove_handler(self) -> None:
        if self._handler is not None:
            log = logging.getLogger('foxglove')
            log.removeHandler(self._handler)
            log.propagate = True
            self._handler = None

    def __enter__(self) -> FoxgloveView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- serving ----------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The port the server listens on (the one chosen for port 0)."""
        return self._server.port if self._server is not None else self._port

    @property
    def url(self) -> str:
        """``ws://HOST:PORT``: what to open in Foxglove."""
        return f'ws://{self.host}:{self.port}'

    def subscribed(self, topic: str | None = None) -> int:
        """Client subscriptions on ``topic`` (all topics: None)."""
        with self.lock:
            if topic is None:
                return sum(self.subscriptions.values())
            return self.subscriptions.get(topic, 0)

    def log(self, topic: str, data: bytes | memoryview, t_ns: int) -> bool:
        """Hand one serialized message to the server, log time ``t_ns`` (sim time, ns).

        Never waits for a client. Returns whether a client was subscribed to it (False:
        nobody takes it, or not a channel of the view).
        """
        ch = self._channels.get(topic)
        if ch is None or self._server is None or t_ns < 0:
            return False
        if topic == tp.MEASUREMENT.name:
            self._time_ns = t_ns
            now = time.monotonic()
            if now - self._last_time_s >= TIME_PERIOD_S:
                self._last_time_s = now
                self._server.broadcast_time(t_ns)
        if not ch.has_sinks():
            self.counts['unsubscribed'] += 1
            return False
        ch.log(bytes(data), log_time=int(t_ns))
        self.counts['logged'] += 1
        return True

    def summary(self) -> str:
        """One line: messages served, subscriptions and client messages refused."""
        c = self.counts
        return (f'foxglove: {c["logged"]} messages served at {self.url}, {c["subscribe"]} '
                f'subscriptions, {c["bad_client_messages"]} bad client messages ignored')
