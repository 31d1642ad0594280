"""Replay a recorded run: republish it as ``ros2 bag play`` does, or drive a live NN node with
its measurements.

``scripts/replay.py BAG`` (console script ``replay_bag``) republishes on the environment's
``ROS_DOMAIN_ID`` with the environment's discovery settings, as ``ros2 bag play`` does;
``--private-domain`` republishes on a private ``ROS_DOMAIN_ID`` reserved the way
``run_graph.py`` reserves one (:func:`hdd_bringup.graph.reserve_domain_id`, localhost discovery,
:func:`graph_environment`), ``--domain-id N`` on domain N, used as it is, *without* a
reservation (it is the domain of someone else's graph or tools, which may hold the reservation
themselves). The drive (``--drive nn``) runs on a private reserved domain unless
``--domain-id`` is given.

The republish sends the bag's messages in sample order (measurement, /clock, plant_truth,
u_linear, u_nn, nn_state of each sample, the run end last) with their recorded stamps and a
``/clock`` message per sample at the recorded simulated time, on the graph's topics and QoS,
as the serialized bytes stored in the bag; ``--start-offset S`` starts at the first sample at
or after S s, ``--loop`` starts again at the end until interrupted, ``--topics`` chooses the
topics, ``--foxglove [[HOST:]PORT]`` also serves them over the Foxglove WebSocket protocol
(:mod:`hdd_bag.foxglove_view`). It first waits (``--wait-timeout``, default 30 s) until the
measurement topic has ``--wait-subscribers`` subscribers (default 1; with ``--foxglove`` a
Foxglove client subscribed to the measurements counts too) and every subscriber discovered on
a republished topic is matched with none added for 0.3 s, saying so in one line, and fails
with one line and exit 1 if none came: nothing is reported as replayed that nobody
received. Pacing:

* default, as fast as the subscribers take it: after every ``--window`` samples (default 10)
  each publisher waits until all its matched reliable subscriptions acknowledged what it sent
  (``Publisher.wait_for_all_acked``), so no more than a window is ever in flight and a
  subscriber with the graph's keep-last depth (:data:`~hdd_common.topics.LOCKSTEP_QOS_DEPTH`)
  loses nothing unless its application falls that many samples behind (DDS acknowledges
  reception, not the application's take). The replay process gives its writers a 1 ms
  heartbeat period (a Fast DDS default profile, unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is
  set already), since acknowledgements only come on heartbeats (default 3 s);
* ``--rate R``: sample k goes out at wall time (t_k - t_start) / R after the start (R = 1 is
  real time).

``scripts/replay.py BAG --drive nn --out NEW_BAG [--config NAME | --config-json JSON]`` is a
master of the lockstep protocol (:class:`hdd_lockstep.master.LockstepMaster`): it picks a run id,
announces a ``PlantDescription`` with ``plant_model 'replay'`` (its ``scenario_json`` names the
source bag and run), starts an ``nn_node`` with the recorded (or the given) RBF configuration
and that run id (or, with ``--use-running-node``, takes the one that joins), pins the NN's
outputs to the node whose hello answers came first, and checks that the NN description of the
run from that node's participant equals the requested configuration. Then, open loop,
measurement(k) exactly as recorded, wait for u_nn(k) and nn_state(k) of the pinned node (any
other publisher's messages are counted and never used), next sample; the run end last.
``NEW_BAG`` holds both descriptions, the measurements, /clock and the node's outputs (same
format as the recorder's; ``plant_model 'replay'``, ``hdd_servo.run.extra.replay_of``). With the
recorded configuration the recorded u_NL is reproduced exactly (tests check 1e-12). A drive
that fails before its first sample leaves no bag; one that fails later leaves a bag whose run
status is ``error`` (the message in ``extra.error``), which the analysis refuses.
"""

from __future__ import annotations

import contextlib
import math
import sys
from pathlib import Path

from hdd_bag import bag as hbag
from hdd_bag.drive import drive_nn  # noqa: F401 - re-exported: the replay's API
from hdd_bag.drive_config import (  # noqa: F401 - re-exported: the replay's API
    DriveResult,
    compare_with_source,
    config_difference,
    drive_config,
    nn_node_command,
    nn_node_parameters,
)
from hdd_bag.foxglove_view import FoxgloveView, ViewError, parse_endpoint
from hdd_bag.play import (  # noqa: F401 - re-exported: the replay's API
    DEFAULT_TOPICS,
    SAMPLE_ORDER,
    raw_messages,
    republish,
    sample_schedule,
    start_sample,
    use_fast_heartbeat,
    wait_for_subscribers,
)
from hdd_bag.replay_env import (  # noqa: F401 - re-exported: the replay's API
    ReplayError,
    environment_domain_id,
    graph_environment,
    replay_domain,
)
from hdd_common import registry
from hdd_common import topics as tp
from hdd_common.cli import OneLineParser
from hdd_common.exits import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK

# --------------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------------

def parser() -> OneLineParser:
    """The command line of ``replay.py``."""
    p = OneLineParser(prog='replay.py', description=(
        'Republish a recorded run in sample order with /clock, as ros2 bag play plays a bag: '
        "on the environment's ROS_DOMAIN_ID, or with --private-domain on a private, reserved "
        'ROS_DOMAIN_ID (printed). Or drive a live NN node with its measurements (open loop) '
        'and record the outputs, on a private, reserved ROS_DOMAIN_ID. --domain-id N uses N '
        'for either.'))
    p.add_argument('bag', type=Path, metavar='BAG', help='recorded bag directory')
    p.add_argument('--domain-id', type=int, metavar='N', default=None,
                   help='share ROS_DOMAIN_ID N (0..232) with other processes instead of a '
                        'private domain; N is then used as it is, not reserved (the '
                        "reservation, the domain_coordinator port, is its owner's)")
    p.add_argument('--private-domain', action='store_true',
                   help='republish on a private, reserved ROS_DOMAIN_ID instead of the '
                        "environment's (nobody else hears it; for a test or a --foxglove view)")
    p.add_argument('--loop', action='store_true',
                   help='republish again from the start when the end is reached, until '
                        'interrupted (as ros2 bag play --loop)')
    p.add_argument('--start-offset', type=float, metavar='S', default=0.0,
                   help='start S seconds of simulated time into the run (as ros2 bag play '
                        '--start-offset; default 0)')
    p.add_argument('--foxglove', nargs='?', const='8765', metavar='[HOST:]PORT', default=None,
                   help='also serve the republished topics over the Foxglove WebSocket '
                        'protocol (default 127.0.0.1:8765; docs/foxglove.md); a Foxglove '
                        'client subscribed to the measurements counts as a subscriber')
    p.add_argument('--rate', type=float, metavar='R', default=None,
                   help='real-time factor (1 = real time); default: as fast as the '
                        'subscribers acknowledge')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', default=None,
                   help=f'topics to republish (default: {" ".join(DEFAULT_TOPICS)})')
    p.add_argument('--window', type=int, default=10, metavar='N',
                   help='without --rate: samples between acknowledgement waits (default 10, '
                        f'at most {tp.LOCKSTEP_QOS_DEPTH // 2})')
    p.add_argument('--wait-subscribers', type=int, default=1, metavar='N',
                   help='republish once the measurement topic has N subscribers (default 1; '
                        '0: publish even if nobody listens)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='seconds to wait for the subscribers; none by then: one line, exit 1 '
                        '(default 30)')
    p.add_argument('--drive', choices=('nn',), default=None,
                   help="'nn': feed the measurements to an NN node, lockstep, open loop")
    p.add_argument('--out', type=Path, metavar='NEW_BAG',
                   help='with --drive: bag for the node outputs (must not exist)')
    p.add_argument('--config', metavar='NAME', default=None,
                   help='with --drive: an add-on kind or named configuration (as --nn of '
                        'simulate.py) instead of the recorded one')
    p.add_argument('--config-json', metavar='JSON', default=None,
                   help="with --drive: add-on configuration fields (and 'kind') as a JSON "
                        'object or file, over the recorded (or --config) one')
    p.add_argument('--law', choices=('descent', 'printed'), default=None,
                   help='with --drive: weight-law direction override')
    p.add_argument('--use-running-node', action='store_true',
                   help='with --drive: use the nn_node that joins the run (do not start one); '
                        'its announced configuration must be the requested one')
    p.add_argument('--timeout', type=float, default=30.0, metavar='S',
                   help='wall seconds to wait for the NN node / each acknowledgement or '
                        'sample (default 30)')
    return p


def main(argv: list[str] | None = None) -> int:
    """``replay.py BAG [--rate R] | BAG --drive nn --out NEW_BAG [...]``; the exit code."""
    p = parser()
    args = p.parse_args(argv)
    try:  # unfinished, missing, empty, truncated: one line, exit 2, before anything starts
        hbag.check_bag(args.bag)
    except hbag.BagReadError as exc:
        p.error(str(exc))
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        p.error(f'--rate must be positive and finite, got {args.rate!r}')
    for flag in ('timeout', 'wait_timeout'):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v > 0):
            p.error(f'--{flag.replace("_", "-")} must be positive and finite, got {v!r}')
    if not 1 <= args.window <= tp.LOCKSTEP_QOS_DEPTH // 2:
        p.error(f'--window must lie in 1..{tp.LOCKSTEP_QOS_DEPTH // 2}, got {args.window}')
    if args.wait_subscribers < 0:
        p.error(f'--wait-subscribers must be >= 0, got {args.wait_subscribers}')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        p.error(f'--domain-id must lie in [0, 232], got {args.domain_id}')
    try:
        rec = hbag.read_bag(args.bag, topics=())
    except hbag.BagReadError as exc:  # unfinished, missing, empty, truncated
        p.error(str(exc))
    except (ValueError, KeyError) as exc:
        p.error(f'{str(args.bag)!r}: {exc}')
    if rec.scenario is None:
        p.error(f'{str(args.bag)!r}: the bag holds no run (status '
                f'{rec.run.get("status")!r})')
    if args.drive is None:
        for flag in ('out', 'config', 'config_json', 'law'):
            if getattr(args, flag) is not None:
                p.error(f'--{flag.replace("_", "-")} needs --drive nn')
        if args.use_running_node:
            p.error('--use-running-node needs --drive nn')
        topics = args.topics or list(DEFAULT_TOPICS)
        bad = [t for t in topics if t not in hbag.TOPICS_BY_NAME]
        if bad:
            p.error(f'--topics: not a topic of the graph: {bad[0]!r}')
        domain = _republish_domain(p, args)
        try:
            start_sample(rec.scenario.n_steps, rec.scenario.ts_s, args.start_offset)
            endpoint = None if args.foxglove is None else parse_endpoint(args.foxglove)
        except (ValueError, ViewError) as exc:
            p.error(f'--foxglove: {exc}' if isinstance(exc, ViewError) else str(exc))
    else:
        for flag in ('private_domain', 'loop', 'foxglove'):
            if getattr(args, flag) not in (None, False):
                p.error(f'--{flag.replace("_", "-")}: only when republishing (not with '
                        '--drive)')
        if args.start_offset != 0.0:
            p.error('--start-offset: only when republishing (not with --drive)')
        if args.out is None:
            p.error('--drive nn needs --out NEW_BAG')
        try:
            hbag.check_new_bag_path(args.out)
        except hbag.BagPathError as exc:
            p.error(f'--out: {exc}')
        if args.config is not None:
            names = registry.compensator_names()
            if args.config not in names:
                p.error(f'--config must be one of {", ".join(names)}, got {args.config!r}')
        try:
            cfg = drive_config(rec.nn_config_dict, args.config, args.config_json, args.law)
        except ValueError as exc:
            p.error(str(exc))
    try:
        if args.drive is None:
            with domain as (did, how):
                return _republish_cli(args, rec, topics, f'ROS_DOMAIN_ID {did} ({how})',
                                      endpoint)
        with replay_domain(args.domain_id) as did:
            where = (f'ROS_DOMAIN_ID {did} ' + ('(shared)' if args.domain_id is not None
                                                else '(private)'))
            return _drive_cli(args, rec, cfg, where)
    except ReplayError as exc:
        sys.stderr.write(f'replay.py: error: {exc}\n')
        return EXIT_FAILURE
    except KeyboardInterrupt:
        sys.stderr.write('replay.py: interrupted\n')
        return EXIT_INTERRUPTED
    except Exception as exc:
        from rclpy.executors import ExternalShutdownException
        if isinstance(exc, ExternalShutdownException):
            sys.stderr.write('replay.py: interrupted\n')
            return EXIT_INTERRUPTED
        raise


def _republish_domain(p, args) -> contextlib.AbstractContextManager:
    """Where a republish runs, as a context yielding ``(domain id, how)``: the environment's
    ``ROS_DOMAIN_ID`` and discovery as they are (as ``ros2 bag play``), ``--domain-id N``
    (shared, localhost discovery) or ``--private-domain`` (reserved)."""
    if args.private_domain and args.domain_id is not None:
        p.error('--private-domain and --domain-id exclude each other')

    @contextlib.contextmanager
    def chosen():
        if args.private_domain or args.domain_id is not None:
            with replay_domain(args.domain_id) as did:
                yield did, 'private' if args.private_domain else 'shared'
        else:
            yield did_env, 'environment'

    did_env = None
    if not (args.private_domain or args.domain_id is not None):
        try:
            did_env = environment_domain_id()
        except ValueError as exc:
            p.error(str(exc))
    return chosen()


def _republish_cli(args, rec: hbag.RecordedRun, topics: list[str], where: str,
                   endpoint: tuple[str, int] | None) -> int:
    print(f'replay: republishing {args.bag} ({rec.label}) on {where}', flush=True)
    with contextlib.ExitStack() as stack:
        view = None
        if endpoint is not None:
            n_msgs = rec.scenario.n_steps * len(topics) + 16
            try:
                view = stack.enter_context(FoxgloveView(endpoint, backlog=n_msgs))
            except ViewError as exc:
                raise ReplayError(f'--foxglove: {exc}') from None
            print(f'replay: serving on {view.url} for Foxglove (docs/foxglove/layout.json)',
                  flush=True)
        if args.wait_subscribers:
            measured = tp.MEASUREMENT.name if tp.MEASUREMENT.name in topics else topics[0]
            print(f'replay: waiting up to {args.wait_timeout:g} s for '
                  f'{args.wait_subscribers} subscriber(s) on {measured} ({where})'
                  + (f' or a Foxglove client at {view.url}' if view is not None else '')
                  + '; --wait-subscribers 0 publishes without waiting', flush=True)
        profile = use_fast_heartbeat()
        try:
            n, matched = republish(args.bag, rate=args.rate, topics=topics,
                                   wait_subscribers=args.wait_subscribers,
                                   wait_timeout_s=args.wait_timeout, timeout_s=args.timeout,
                                   window=args.window, start_offset_s=args.start_offset,
                                   loop=args.loop, view=view,
                                   progress=lambda s: print(f'replay: {s}', flush=True))
        finally:
            if profile is not None:
                profile.unlink(missing_ok=True)
        print(f'replay: {n} samples of {args.bag} ({rec.label}) republished'
              + (f' to {matched} subscriber(s)' if args.wait_subscribers else ''))
        if view is not None:
            print(f'replay: {view.summary()}')
    return EXIT_OK


def _drive_cli(args, rec: hbag.RecordedRun, cfg: dict, where: str) -> int:
    print(f'replay: driving nn {registry.config_label(cfg)} open loop with {args.bag} '
          f'({rec.label}) on {where}', flush=True)
    res = drive_nn(args.bag, args.out, cfg, start_node=not args.use_running_node,
                   timeout_s=args.timeout,
                   progress=lambda s: print(f'replay: {s}', flush=True))
    line = f'replay: run {res.run_id}: {res.samples} samples, outputs in {res.out_bag}'
    if res.max_abs_du_v is not None:
        line += (f'; max |u_NL - recorded u_NL| = {res.max_abs_du_v:.3g} V, '
                 f'max |f_hat - recorded f_hat| = {res.max_abs_dfhat_v:.3g} V')
    print(line)
    foreign = sum(res.counts.get('foreign', {}).values())
    if foreign:
        print(f'replay: {foreign} message(s) of other publishers ignored')
    if res.node_returncode not in (None, 0):
        print(f'replay: warning: nn_node exited with {res.node_returncode}', file=sys.stderr)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
