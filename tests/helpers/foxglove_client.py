"""A Foxglove WebSocket client for the tests, written with the ``websockets`` package (not
the server's SDK): ``serverInfo``, ``advertise``, ``subscribe``, binary message data ``0x01``
(subscription id, log time, payload)."""

from __future__ import annotations

import json
import struct
import threading

from websockets.sync.client import connect

from hdd_bag.foxglove_view import SUBPROTOCOL


class Client:
    """A Foxglove WebSocket client: connects, reads the advertisements, subscribes to topics
    and collects ``(topic, log time, payload)`` in a thread (or, ``read=False``, never reads
    after subscribing: a stalled viewer)."""

    def __init__(self, url: str, topics: list[str], read: bool = True) -> None:
        self.ws = connect(url, subprotocols=[SUBPROTOCOL, 'foxglove.websocket.v1'],
                          compression=None, open_timeout=30)
        assert self.ws.subprotocol == SUBPROTOCOL
        self.server_info = json.loads(self.ws.recv(timeout=30))
        assert self.server_info['op'] == 'serverInfo'
        self.channels: dict[str, dict] = {}
        while not set(topics) <= set(self.channels):
            msg = json.loads(self.ws.recv(timeout=30))
            if msg['op'] == 'advertise':
                self.channels.update({c['topic']: c for c in msg['channels']})
        self.topic_of = {}
        subs = []
        for i, name in enumerate(topics):
            subs.append({'id': i + 1, 'channelId': self.channels[name]['id']})
            self.topic_of[i + 1] = name
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        self.got: list[tuple[str, int, bytes]] = []
        self.status: list[dict] = []
        self.lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True) if read else None
        if self._thread is not None:
            self._thread.start()

    def _read(self) -> None:
        while True:
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - the connection closed
                return
            with self.lock:
                if isinstance(m, bytes) and m[0] == 0x01:
                    sub, t_ns = struct.unpack_from('<IQ', m, 1)
                    self.got.append((self.topic_of[sub], t_ns, m[13:]))
                elif isinstance(m, str):
                    msg = json.loads(m)
                    if msg.get('op') == 'status':
                        self.status.append(msg)

    def messages(self, topic: str) -> list[tuple[int, bytes]]:
        with self.lock:
            return [(t, d) for name, t, d in self.got if name == topic]

    def close(self) -> None:
        self.ws.close()
        if self._thread is not None:
            self._thread.join(timeout=10)
