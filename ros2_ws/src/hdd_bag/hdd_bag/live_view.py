"""The live view of a running graph: its topics, taken from its ROS domain, served over the
Foxglove WebSocket protocol (:class:`hdd_bag.foxglove_view.FoxgloveView`).

:class:`GraphView` subscribes the view's topics on a domain with raw subscriptions in a thread
of its own (its own rclpy context, no signal handlers) and hands each message to the server
with its stamp as the log time (hello probes and answers are left out). The per-sample topics
are subscribed **best effort**: a reliable writer never waits for a best-effort reader, so the
lockstep loop never waits for the view, and a view that falls behind loses messages, never
the loop's samples. The run end and the descriptions (transient local, one message each) are
subscribed as the graph offers them, so a view started late still gets them.

:func:`graph_view` is what ``run_graph.py --foxglove [[HOST:]PORT]`` runs: the server and the
subscriber on the run's domain (a reserved one if none is given) for the ``with`` block.
"""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Iterator

from hdd_bag.foxglove_view import FoxgloveView, ViewError, parse_endpoint
from hdd_bag.frames import decode, frame_time_ns
from hdd_common import topics as tp
from hdd_common import wire

VIEW_DEPTH = 1000
"""History of the view's best-effort readers (messages not yet taken)."""


class GraphView:
    """Serves what the graph publishes on ``domain_id`` through ``view``.

    Parameters
    ----------
    view : FoxgloveView
        A started server.
    domain_id : int
        The graph's ROS domain.
    namespace : str
        The graph's namespace ('' : the root); the view's subscriptions are made in it.
    """

    def __init__(self, view: FoxgloveView, domain_id: int, namespace: str = '') -> None:
        self.view = view
        self.domain_id = int(domain_id)
        self.namespace = namespace
        self.received: dict[str, int] = {}
        self.malformed = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ctx = None

    def start(self) -> GraphView:
        """Create the subscriptions and start taking messages."""
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from hdd_ros.qos import message_type, qos_for

        self._ctx = Context()
        rclpy.init(context=self._ctx, domain_id=self.domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        node = Node('foxglove_view', context=self._ctx, start_parameter_services=False,
                    namespace=self.namespace or None)
        self._subs = {}
        for t in self.view.topics:
            if t in tp.LATCHED_TOPICS:
                qos = qos_for(t, reader=True)
            else:
                qos = QoSProfile(depth=VIEW_DEPTH,
                                 reliability=QoSReliabilityPolicy.BEST_EFFORT,
                                 durability=QoSDurabilityPolicy.VOLATILE)
            self._subs[t.name] = node.create_subscription(
                message_type(t), t.relative, lambda data, name=t.name: self._on(name, data),
                qos, raw=True)
        ex = SingleThreadedExecutor(context=self._ctx)
        ex.add_node(node)

        def spin() -> None:
            try:
                while not self._stop.is_set():
                    ex.spin_once(timeout_sec=0.05)
            finally:
                ex.shutdown()
                node.destroy_node()

        self._thread = threading.Thread(target=spin, name='foxglove_view', daemon=True)
        self._thread.start()
        return self

    def matched(self, topic: tp.Topic) -> bool:
        """Whether a publisher of ``topic`` has been discovered (the view will receive what
        it publishes from now on; a view that joins a running graph misses what came
        before)."""
        sub = self._subs.get(topic.name)
        return sub is not None and sub.get_publisher_count() > 0

    def _on(self, name: str, data: bytes) -> None:
        try:
            f = decode(name, data)
        except (wire.WireError, KeyError):
            self.malformed += 1
            return
        if getattr(f, 'frame_id', ''):  # a hello probe or answer, not a sample
            return
        self.received[name] = self.received.get(name, 0) + 1
        self.view.log(name, data, frame_time_ns(f))

    def close(self) -> None:
        """Stop taking messages and shut the context down (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        if self._ctx is not None:
            self._ctx.try_shutdown()
            self._ctx = None

    def __enter__(self) -> GraphView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def graph_view(endpoint: str | tuple[str, int] | None, domain_id: int | None = None,
               hosts: str = 'local', out=None, namespace: str = '') -> Iterator[GraphView]:
    """Serve a graph's topics over the Foxglove WebSocket protocol for the ``with`` block.

    Parameters
    ----------
    endpoint : str or (str, int) or None
        ``[HOST:]PORT`` (:func:`hdd_bag.foxglove_view.parse_endpoint`; default
        127.0.0.1:8765).
    domain_id : int, optional
        The graph's domain; None: reserve one (give the graph the id this yields).
    hosts : str
        ``'local'`` only: nodes in other network namespaces are out of this process's reach.
    out : file, optional
        Where the two lines (serving, and the summary at the end) go (default stdout).
    namespace : str
        The graph's namespace ('' : the root).

    Yields
    ------
    GraphView
        The subscriber (``domain_id``: the domain it listens on; ``view``: the server).

    Raises
    ------
    ViewError
        A bad endpoint or ``hosts`` (exit code 2), a server that cannot bind (1).
    """
    from hdd_bag.replay import graph_environment
    from hdd_bringup.graph import reserve_domain_id

    if hosts != 'local':
        raise ViewError(f'only with --hosts local (the nodes of --hosts {hosts} are in other '
                        'network namespaces)', 2)
    host_port = endpoint if isinstance(endpoint, tuple) else parse_endpoint(endpoint)
    out = out or sys.stdout
    with contextlib.ExitStack() as stack:
        did = domain_id if domain_id is not None else stack.enter_context(reserve_domain_id())
        stack.enter_context(graph_environment(did))
        view = stack.enter_context(FoxgloveView(host_port))
        bridge = stack.enter_context(GraphView(view, did, namespace))
        print(f'foxglove: serving the run on {view.url} (ROS_DOMAIN_ID {did}); open it in '
              'Foxglove with docs/foxglove/layout.json', file=out, flush=True)
        yield bridge
        bridge.close()
        print(view.summary(), file=out, flush=True)

