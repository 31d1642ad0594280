"""The life of a child process of the project: which nodes a graph starts (:data:`NODES`),
started in a session of its own that dies with its parent, stopped by one escalation (SIGINT,
SIGTERM, SIGKILL to its group), and how it ended (:class:`ProcessResult`).

Used by :class:`hdd_bringup.graph.NodeGraph` and by the replay's NN node, so that every
process the project starts is also stopped the same way (see ``docs/design.md``).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

NODES: dict[str, tuple[str, str]] = {
    'plant': ('hdd_plant', 'plant_node'),
    'controller': ('hdd_controller', 'controller_node'),
    'nn': ('hdd_nn', 'nn_node'),
}
"""Node name (the key of its parameter file section) -> (package, executable)."""

_PR_SET_PDEATHSIG = 1

ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
"""The signals of a stop, in order: as Ctrl-C, as ``kill``, then no choice."""

KILL_WAIT_S = 30.0
"""How long to wait for the kernel to reap a SIGKILLed group."""


class Child(Protocol):
    """What a stop needs of a process: its pid (= its process group) and a poll."""

    @property
    def pid(self) -> int: ...

    def poll(self) -> int | None: ...


def die_with(parent: int) -> Callable[[], None]:
    """``preexec_fn`` of a child: SIGTERM it when ``parent`` dies.

    A child runs in a session of its own (so a Ctrl-C reaches it only through its parent);
    without this, a SIGKILLed parent would leave it running to the end of its run. SIGTERM
    lets a node end as on Ctrl-C (the recorder finalises its bag). Linux only; elsewhere a
    no-op.
    """
    def arm() -> None:
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            return
        if os.getppid() != parent:  # the parent died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)
    return arm


def stop_groups(children: Sequence[Child], grace_s: float,
                on_signal: Callable[[Child], None] | None = None) -> None:
    """Stop every child still running: :data:`ESCALATION` to its process group, waiting
    ``grace_s`` after SIGINT and after SIGTERM (and :data:`KILL_WAIT_S` after SIGKILL).

    Only children not yet reaped are signalled: a reaped pid may belong to someone else.
    ``on_signal(child)`` is called before each signal a child gets.
    """
    alive = [c for c in children if c.poll() is None]
    for sig in ESCALATION:
        if not alive:
            return
        for c in alive:
            if on_signal is not None:
                on_signal(c)
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(c.pid, sig)
        end = time.monotonic() + (grace_s if sig != signal.SIGKILL else KILL_WAIT_S)
        while alive and time.monotonic() < end:
            time.sleep(0.01)
            alive = [c for c in alive if c.poll() is None]


@dataclass
class ProcessResult:
    """How one process of the graph ended."""

    name: str
    argv: list[str]
    returncode: int | None
    stdout: str
    stderr: str
    stopped: bool
    """True if the orchestrator stopped it (it did not exit by itself)."""
    helper: bool = False
    ended_s: float = math.inf
    """``time.monotonic()`` when the orchestrator saw it gone (inf: never seen running out)."""

    @property
    def ok(self) -> bool:
        """Exited 0 by itself (or, for a helper, was stopped at the end)."""
        if self.stopped:
            return self.helper
        return self.returncode == 0

    def tail(self, n: int = 5) -> str:
        """The last ``n`` lines of stderr (and stdout if stderr is empty)."""
        text = self.stderr.strip() or self.stdout.strip()
        return '\n'.join(text.splitlines()[-n:])
