"""Which nodes form one run: run ids, run tokens and what a peer must prove (no rclpy).

A run is paired in one of two ways (``docs/topics.md``, "Pairing"):

* **by a run token** (``run_token``, every node's parameter; default the environment variable
  :data:`TOKEN_ENV`): the plant probes with ``hello/<run id>/<token>``, a peer with a token
  joins only a plant whose probe and description carry that token and answers with it, and a
  plant with a token pins only answers that carry it; everything else is foreign, counted
  and never applied. Orchestrators (``run_graph.py``, the studies, replay, the tests) always
  pass a fresh one (:func:`new_token`).
* **without a token** (nodes started by hand): a peer joins the first tokenless run whose
  probe it sees, and the plant pins the first answer per input; a second answer for a role
  from another publisher, at any time before the run ends (the plant keeps probing during the
  run so that a late peer answers too), is a collision: the plant stops the run, names both
  publishers and the topic, and exits 1.

The token is a pairing label, not a secret: it is in every description and in the bag.
"""

from __future__ import annotations

import os
import re
import secrets
from typing import Any

from hdd_common.params import ParameterError

__all__ = ['TOKEN_ENV', 'check_token', 'check_token_param', 'default_token', 'description_token',
           'new_token', 'token_matches']

TOKEN_ENV = 'HDD_SERVO_RUN_TOKEN'
"""Environment variable that gives every node of a shell its ``run_token`` default."""

_TOKEN = re.compile(r'^[A-Za-z0-9._-]{1,64}$')


def check_token(token: str) -> str:
    """``token`` if it is '' or 1-64 characters of letters, digits and ``._-``.

    Raises
    ------
    ValueError
        Naming the value.
    """
    if not isinstance(token, str) or (token and not _TOKEN.match(token)):
        raise ValueError(f'run_token must be empty or 1-64 letters, digits, ".", "_" or "-", '
                         f'got {token!r}')
    return token


def default_token() -> str:
    """The ``run_token`` default of a node: :data:`TOKEN_ENV`, else '' (checked)."""
    return os.environ.get(TOKEN_ENV, '')


def new_token() -> str:
    """A fresh run token (16 hex digits from :mod:`secrets`)."""
    return secrets.token_hex(8)


def token_matches(mine: str, theirs: str) -> bool:
    """Whether a hello or description carrying ``theirs`` belongs to a run paired by
    ``mine`` (both empty: a by-hand run)."""
    return mine == theirs


def description_token(frame: Any) -> str:
    """The run token a description frame carries in its ``header.frame_id`` ('' for none,
    or for a ``frame_id`` that is no token: a description is untrusted input).

    Every description of a run paired by a token carries it there, so that its JSON fields
    stay exactly the configuration they describe.
    """
    token = getattr(frame, 'frame_id', '')
    try:
        return check_token(token)
    except ValueError:
        return ''


def check_token_param(token: str, name: str = 'run_token') -> str:
    """A ``run_token`` parameter value, checked (:func:`hdd_lockstep.pairing.check_token`)."""
    try:
        return check_token(token)
    except ValueError as exc:
        raise ParameterError(f'parameter {name}={token!r}: {exc}') from None


