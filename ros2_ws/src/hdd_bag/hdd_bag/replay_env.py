"""Where a replay runs: its ROS domain (the environment's, a private reserved one, or a given
one) and environment, and its one error."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator


class ReplayError(RuntimeError):
    """The replay could not be done (one line for the user)."""



# --------------------------------------------------------------------------------------------
# the domain
# --------------------------------------------------------------------------------------------

@contextlib.contextmanager
def replay_domain(domain_id: int | None = None) -> Iterator[int]:
    """Run the ``with`` block on a ROS domain: a reserved private one (default) or
    ``domain_id`` (shared, not reserved). This process's environment is set as
    :func:`hdd_bringup.graph.ros_environment` sets a graph process's (localhost discovery) and
    restored afterwards; processes started inside inherit it."""
    from hdd_bringup.graph import reserve_domain_id

    with contextlib.ExitStack() as stack:
        did = domain_id if domain_id is not None else stack.enter_context(reserve_domain_id())
        with graph_environment(did):
            yield did


@contextlib.contextmanager
def graph_environment(domain_id: int) -> Iterator[None]:
    """This process's ROS environment as a graph process's on ``domain_id``
    (:func:`hdd_bringup.graph.ros_environment`: localhost discovery, ``ROS_LOCALHOST_ONLY``
    unset) for the ``with`` block, restored afterwards."""
    from hdd_bringup.graph import ros_environment

    env = ros_environment(domain_id)
    keys = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY',
            'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER')
    old = {k: os.environ.get(k) for k in keys}
    for k in keys:
        if k in env:
            os.environ[k] = env[k]
        else:
            os.environ.pop(k, None)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def environment_domain_id() -> int:
    """The environment's ``ROS_DOMAIN_ID`` (0 if unset, as ROS 2 takes it): where ``ros2 bag
    play`` publishes.

    Raises
    ------
    ValueError
        ``ROS_DOMAIN_ID`` is set to something other than a domain id (0..232).
    """
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    try:
        did = int(text) if text else 0
    except ValueError:
        did = -1
    if not 0 <= did <= 232:
        raise ValueError(f'ROS_DOMAIN_ID={text!r} in the environment is not a domain id '
                         '(0..232)')
    return did


def _domain() -> str:
    return os.environ.get('ROS_DOMAIN_ID', '0') or '0'
