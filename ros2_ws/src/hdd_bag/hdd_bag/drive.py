"""A live add-on node driven open loop with a bag's measurements (``scripts/replay.py BAG
--drive nn``; :mod:`hdd_bag.replay`): the master of a lockstep run whose y is the bag's."""

from __future__ import annotations

import json
import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hdd_bag import bag as hbag
from hdd_bag.drive_config import (
    DriveResult,
    compare_with_source,
    config_difference,
    drive_source,
    nn_node_command,
)
from hdd_bag.play import _init
from hdd_bag.replay_env import ReplayError, _domain
from hdd_bringup.processes import die_with, stop_groups
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.describe import (
    new_run_id,
    run_description,
)
from hdd_common.stamps import step_to_sec_nanosec
from hdd_lockstep import pairing


def drive_nn(path: str | Path, out: str | Path, config: dict, *,
             start_node: bool = True, timeout_s: float = 30.0,
             progress: Callable[[str], None] | None = None) -> DriveResult:
    """Feed a bag's measurements to a live NN node, open loop, and record its outputs.

    Runs on this process's ROS domain (see :func:`replay_domain`).

    Parameters
    ----------
    path : path-like
        Source bag (any run: its measurements are what the node gets).
    out : path-like
        New bag for the descriptions, measurements, /clock and the node's u_nn, nn_state
        and the run end.
    config : dict
        RBF configuration (see :func:`drive_config`); the NN description of the run must
        announce exactly it.
    start_node : bool
        Start an ``nn_node`` process with ``config`` and the run's id (stopped at the end);
        False: use the one that joins the run.
    timeout_s : float
        Wall limit for the handshake and for each sample's outputs.

    Returns
    -------
    DriveResult

    Raises
    ------
    ReplayError
        The drive failed (one line); a bag is left only if it failed after the handshake,
        with run status ``error``.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.logging import LoggingSeverity
    from rclpy.node import Node

    from hdd_ros.qos import create_publisher, create_subscription
    from hdd_ros.waiter import InputWaiter

    source = drive_source(path)
    src, meas, description = source.run, source.measurements, source.description
    out = hbag.check_new_bag_path(out)
    n, ts_s = len(meas), src.scenario.ts_s
    run_id = new_run_id()
    # The node the drive starts is paired by a fresh token; a running one by the shell's.
    token = pairing.new_token() if start_node else pairing.default_token()
    proc = None
    ctx = _init()
    node = master = desc_waiter = writer = None
    status = 'error'
    error = ''
    got_u: list[float] = []
    got_f: list[float] = []
    try:
        node = Node('replay_driver', context=ctx, start_parameter_services=False)
        # the replay reports on stdout; its node logs warnings (another master on the
        # domain) and nothing else
        node.get_logger().set_level(LoggingSeverity.WARN)
        deadline = time.monotonic() + timeout_s
        known: dict[int, bytes] = {}
        if start_node:
            # A name of its own, so that its publishers are known before the handshake: the
            # outputs are pinned to them; no other node's message is ever used.
            node_name = f'replay_nn_{run_id[:8]}'
            proc = subprocess.Popen(
                [*nn_node_command(config, ts_s, run_id=run_id, timeout_s=timeout_s,
                                  startup_timeout_s=timeout_s, run_token=token),
                 '-r', f'__node:={node_name}'],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                start_new_session=True, preexec_fn=die_with(os.getpid()))
            known = _own_publishers(node, node_name, proc, deadline)
        master = _drive_master(node, run_id, description, known, token)
        pub_clock = create_publisher(node, tp.CLOCK)
        desc_waiter = InputWaiter(node, [(tp.NN_DESCRIPTION,
                                          create_subscription(node, tp.NN_DESCRIPTION))])
        pin, nn_desc = _handshake(master, desc_waiter, proc, run_id, config, deadline,
                                  timeout_s)
        # the run starts: from here on a failure leaves a bag that says so
        plant_buf = wire.PLANT_DESCRIPTION.encode(0, 0, run_id, *description, frame_id=token)
        plant_f = wire.PLANT_DESCRIPTION.decode(plant_buf)
        writer = hbag.RunBagWriter(
            out, run_description(plant_f, None, nn_desc[0]),
            expected_topics=(tp.MEASUREMENT, tp.U_NN, tp.NN_STATE, tp.CLOCK),
            recorder='hdd_bag.replay --drive nn')
        writer.extra = {'replay_of': str(path), 'source_run_id': src.run_id, 'drive': 'nn',
                        'node': 'started' if start_node else 'running',
                        'nn_participant': pin.hex()}
        writer.open()
        for t in (tp.PLANT_DESCRIPTION, tp.NN_DESCRIPTION, tp.MEASUREMENT, tp.CLOCK, tp.U_NN,
                  tp.NN_STATE, tp.RUN_END):
            writer.add_topic(t)
        writer.write_raw(tp.PLANT_DESCRIPTION.name, plant_buf, plant_f)
        writer.write_raw(tp.NN_DESCRIPTION.name, nn_desc[1], nn_desc[0])
        _drive_loop(master, pub_clock, writer, source, timeout_s, progress, got_u, got_f)
        last = step_to_sec_nanosec(n - 1, ts_s)
        master.announce_end(n, last, timeout_s)
        writer.write_raw(tp.RUN_END.name, wire.RUN_END.encode(*last, run_id, n))
        status = 'complete'
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 'interrupted'
        raise
    except ReplayError as exc:
        error = str(exc)
        raise
    except Exception as exc:
        error = f'{type(exc).__name__}: {exc}'
        raise
    finally:
        du, dfh = compare_with_source(src, np.array(got_u), np.array(got_f))
        counts = master.waiter.counts() if master is not None else {}
        if writer is not None and writer.is_open:
            for kind, per in counts.items():
                getattr(writer, kind).update({k: v for k, v in per.items() if v})
            writer.extra.update(max_abs_du_v=du, max_abs_dfhat_v=dfh)
            if error:
                writer.extra['error'] = error
            writer.close(status)
        if desc_waiter is not None:
            desc_waiter.destroy()
        if master is not None:
            master.waiter.destroy()
        if node is not None:
            node.destroy_node()
        ctx.try_shutdown()
        rc = _stop_node(proc, timeout_s if status == 'complete' else 1.0)
    return DriveResult(Path(out), writer.complete_samples, status, du, dfh, rc, run_id, counts)


def _handshake(master, desc_waiter, proc: subprocess.Popen | None, run_id: str, config: dict,
               deadline: float, timeout_s: float) -> tuple[bytes, tuple]:
    """The start handshake, in short rounds to notice a node that exited, then the node's
    description checked against ``config``; its participant and ``(frame, bytes)``."""
    from hdd_ros.node import NodeError
    from hdd_ros.take import participant
    from hdd_ros.waiter import LockstepTimeoutError

    while True:
        try:
            master.handshake(min(1.0, max(0.05, deadline - time.monotonic())))
            break
        except LockstepTimeoutError:
            if proc is not None and proc.poll() is not None:
                raise _node_failed(proc) from None
            if time.monotonic() >= deadline:
                raise ReplayError(f'no NN node answered run {run_id} within '
                                  f'{timeout_s:g} s on ROS_DOMAIN_ID {_domain()}'
                                  ) from None
        except NodeError as exc:
            raise ReplayError(str(exc)) from None
    waiter = master.waiter
    pin = participant(waiter.pins[0])
    if participant(waiter.pins[1]) != pin:
        raise ReplayError(f'u_nn and nn_state of run {run_id} come from two participants '
                          f'({pin.hex()}, {participant(waiter.pins[1]).hex()})')
    nn_desc = _nn_description(desc_waiter, run_id, pin, deadline)
    if nn_desc is None:
        raise ReplayError(f'no NN description of run {run_id} from participant '
                          f'{pin.hex()} within {timeout_s:g} s')
    announced = json.loads(nn_desc[0].config_json)
    diff = config_difference(announced, config)
    if diff is not None:
        raise ReplayError(f'the NN node of run {run_id} (participant {pin.hex()}) '
                          f'announces {diff[0]} {diff[1]!r}, requested {diff[2]!r}')
    return pin, nn_desc


def _drive_loop(master, pub_clock, writer, source, timeout_s: float,
                progress: Callable[[str], None] | None, got_u: list, got_f: list) -> None:
    """Lockstep, open loop: measurement(k) as recorded, then wait for u_nn(k) and
    nn_state(k) of the pinned node; everything into ``writer``, the outputs also into
    ``got_u``/``got_f``."""
    from hdd_ros.waiter import LockstepTimeoutError

    waiter = master.waiter
    ts_s, n = source.run.scenario.ts_s, len(source.measurements)
    for k, (data, f) in enumerate(source.measurements):
        stamp = step_to_sec_nanosec(k, ts_s)
        clock = wire.CLOCK.encode(*stamp)
        master.pub_meas.publish(data)
        pub_clock.publish(clock)
        master.check_mid_run(k)
        writer.write_raw(tp.MEASUREMENT.name, data, f)
        writer.write_raw(tp.CLOCK.name, clock)
        try:
            got = waiter.wait_stamped({0: stamp, 1: stamp}, timeout_s, k)
        except LockstepTimeoutError as exc:
            raise ReplayError(str(exc)) from None
        u, st = got[0], got[1]
        writer.write_raw(tp.U_NN.name, wire.CONTROL.encode(*stamp, u.u_v), u)
        writer.write_raw(tp.NN_STATE.name,
                         wire.NN_STATE.encode(*stamp, st.f_hat_v, list(st.weights_v)), st)
        got_u.append(u.u_v)
        got_f.append(st.f_hat_v)
        if progress is not None and (k + 1) % 1000 == 0:
            progress(f'{k + 1}/{n} samples')


def _drive_master(node, run_id: str, description: tuple, known: dict[int, bytes],
                  token: str = ''):
    """The drive's :class:`hdd_lockstep.master.LockstepMaster`, with the inputs of ``known``
    (index -> GID of the node the drive started) pinned before the handshake.

    For those inputs another publisher answering the run is not a collision but a foreign
    message, counted and never used: the drive knows which node is its own (a free foreign
    NN node on a shared domain joins the first run it sees, this one too). Inputs not in
    ``known`` (``--use-running-node``) keep the master's rule: the first answer pins, a
    second publisher answering the run is a collision.
    """
    from hdd_lockstep.master import LockstepMaster

    return LockstepMaster(node, [tp.U_NN, tp.NN_STATE], run_id=run_id, description=description,
                          pinned=known, token=token)


def _node_failed(proc: subprocess.Popen) -> ReplayError:
    tail = proc.stderr.read().strip().splitlines()[-1:]
    return ReplayError(f'nn_node exited with {proc.returncode} before the run'
                       + (f': {tail[0]}' if tail else ''))


def _own_publishers(node, node_name: str, proc: subprocess.Popen,
                    deadline: float) -> dict[int, bytes]:
    """GIDs of the u_nn and nn_state publishers of the node named ``node_name`` (subscription
    indices 0 and 1 of the driver's waiter), from the ROS graph."""
    gids: dict[int, bytes] = {}
    while len(gids) < 2:
        for i, t in enumerate((tp.U_NN, tp.NN_STATE)):
            for info in node.get_publishers_info_by_topic(t.name):
                if info.node_name == node_name:
                    gids[i] = bytes(bytearray(info.endpoint_gid))
        if len(gids) == 2:
            break
        if proc.poll() is not None:
            raise _node_failed(proc)
        if time.monotonic() >= deadline:
            raise ReplayError(f'the nn_node started for the drive ({node_name}) did not '
                              f'appear on ROS_DOMAIN_ID {_domain()} in time')
        time.sleep(0.02)
    return gids


def _nn_description(waiter, run_id: str, part: bytes, deadline: float):
    """``(frame, bytes)`` of the NN description of ``run_id`` from participant ``part``."""
    from hdd_ros.take import participant

    while True:
        while (r := waiter.take_raw(0)) is not None:
            buf, gid = r
            try:
                f = wire.NN_DESCRIPTION.decode(buf)
            except wire.WireError:
                continue
            if f.run_id == run_id and participant(gid) == part:
                return f, buf
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        waiter.wait(min(left, 0.1))


def _stop_node(proc: subprocess.Popen | None, grace_s: float) -> int | None:
    """Let the NN node end by itself within ``grace_s``, else stop it; its exit code."""
    if proc is None:
        return None
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        stop_groups([proc], grace_s=10.0)
    proc.stderr.close()
    return proc.wait()
