"""Hosts emulated on one machine: each graph process in a Linux network namespace of its own.

:class:`NetnsHosts` builds, for one run, a small private network::

    <prefix>-br       a namespace holding the bridge br0 and one veth end per host (v-<host>)
    <prefix>-<host>   one namespace per host (plant, controller, nn, recorder): lo and eth0,
                      the other veth end, with an address of 198.18.0.0/24

The addresses come from the benchmarking range 198.18.0.0/15 (RFC 2544) and exist only inside
these namespaces: no veth end is ever in the root namespace (both ends are created inside the
run's namespaces), no namespace has a default route, and nothing is forwarded anywhere. The
only routes are the host's /24 and 224.0.0.0/4 on eth0 (multicast discovery on the bridge).

A :class:`NetnsHosts` is a :class:`hdd_bringup.graph.Placement`: give it to
:class:`~hdd_bringup.graph.NodeGraph` or :func:`~hdd_bringup.scenario_run.run_scenario`
(``placement=``) and every process named after a host is started as
``ip netns exec <ns> <argv>`` with the DDS environment of the chosen discovery mode
(:data:`DISCOVERY_MODES`):

* ``subnet``: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, participants find each other by RTPS
  multicast (SPDP on 239.255.0.1) over the bridge;
* ``static``: ``ROS_STATIC_PEERS`` set to the other hosts' addresses, and the bridge forwards
  no multicast (``mcast_flood off`` on every port, snooping off), so only unicast to the
  listed peers can discover anyone, as on a network without multicast (tried: without the
  peers nothing is discovered). The range stays ``SUBNET``: with ``LOCALHOST`` rmw_fastrtps
  (Jazzy) installs its own transports, shared memory included, ignoring
  ``FASTDDS_BUILTIN_TRANSPORTS``; with ``OFF`` it ignores the static peers too.

Both run DDS over UDPv4 only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``), as between real hosts.
The namespaces share ``/dev/shm``: with the default transports every process still opens a
shared-memory segment there (in a check here none mapped a peer's across namespaces, on
loopback each maps all its peers'), so the harness leaves nothing to chance.
:func:`shm_mappings` shows what a process has mapped there.

Cleanup. Every namespace of a run carries the run's prefix ``hddns<pid>x<n>`` (the creating
process's pid and a counter), so parallel runs never collide. :meth:`NetnsHosts.close`
(also on ``__exit__``, on failure and on KeyboardInterrupt) kills whatever still runs inside
those namespaces -- only processes the run started can be there -- and deletes them, which
destroys the bridge and every veth; it is idempotent. :func:`sweep_stale` removes the
namespaces of runs whose process is gone (a SIGKILLed orchestrator). Pure ``ip`` and
subprocess glue: no rclpy here.
"""

from __future__ import annotations

import contextlib
import ipaddress
import itertools
import os
import re
import shutil
import signal
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

NETWORK = ipaddress.ip_network('198.18.0.0/24')
"""The run's subnet, inside RFC 2544's 198.18.0.0/15; host i gets 198.18.0.(i + 1)."""
BENCHMARK_RANGE = ipaddress.ip_network('198.18.0.0/15')
HOSTS = ('plant', 'controller', 'nn', 'recorder')
"""Default hosts: one per node of the graph and one for the recorder."""
DISCOVERY_MODES = ('subnet', 'static')
PREFIX_RE = re.compile(r'^hddns(\d+)x(\d+)-')
BRIDGE = 'br0'
ETH = 'eth0'
_counter = itertools.count()
IP_TIMEOUT_S = 30.0


class NetnsError(RuntimeError):
    """An ``ip`` command failed, or the harness was misused; the message is one line."""


def _run(argv: Sequence[str], check: bool = True) -> subprocess.CompletedProcess:
    try:
        r = subprocess.run(list(argv), capture_output=True, text=True, timeout=IP_TIMEOUT_S,
                           stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"{' '.join(argv)}: {exc}") from None
    if check and r.returncode != 0:
        why = (r.stderr.strip() or r.stdout.strip()).splitlines()
        raise NetnsError(f"{' '.join(argv)}: {why[-1] if why else f'exit {r.returncode}'}")
    return r


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return _run(['ip', *args], check=check)


def unavailable() -> str | None:
    """Why the harness cannot run here (one line), or None if it can.

    It needs the ``ip`` command (iproute2), root (``ip netns add``, ``ip link``) and a kernel
    with network namespaces, veth and bridges; a probe namespace is created and deleted.
    """
    if shutil.which('ip') is None or shutil.which('bridge') is None:
        return 'network-namespace hosts need the ip and bridge commands (iproute2), not found'
    if os.geteuid() != 0:
        return 'network-namespace hosts need root (ip netns add, ip link), not running as root'
    probe = f'hddns{os.getpid()}x{next(_counter)}-probe'
    try:
        _ip('netns', 'add', probe)
        _ip('-n', probe, 'link', 'add', 'v0', 'type', 'veth', 'peer', 'name', 'v1')
        _ip('-n', probe, 'link', 'add', BRIDGE, 'type', 'bridge')
    except NetnsError as exc:
        return f'network-namespace hosts unavailable: {exc}'
    finally:
        _ip('netns', 'del', probe, check=False)
    return None


def list_namespaces() -> list[str]:
    """Names of every network namespace (``ip netns list``)."""
    r = _ip('netns', 'list', check=False)
    return [ln.split()[0] for ln in r.stdout.splitlines() if ln.strip()]


def namespaces_of(prefix: str) -> list[str]:
    """The namespaces whose name starts with ``prefix + '-'``."""
    return [ns for ns in list_namespaces() if ns.startswith(prefix + '-')]


def pids_in(namespace: str) -> list[int]:
    """Process ids running in ``namespace`` (``ip netns pids``)."""
    r = _ip('netns', 'pids', namespace, check=False)
    return [int(t) for t in r.stdout.split() if t.isdigit()]


def remove(prefix: str) -> list[str]:
    """Kill what runs in the namespaces of ``prefix`` and delete them; idempotent.

    Only namespaces named ``<prefix>-...`` are touched. Returns the names deleted.
    """
    gone = []
    for ns in namespaces_of(prefix):
        for pid in pids_in(ns):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        if _ip('netns', 'del', ns, check=False).returncode == 0:
            gone.append(ns)
    return gone


def sweep_stale() -> list[str]:
    """Delete the namespaces of harness runs whose creating process no longer exists.

    A run's namespaces are named ``hddns<pid>x<n>-...``; one whose pid is alive (the run
    itself, or -- after pid reuse -- another process) is left alone.
    """
    gone = []
    prefixes = {m.group(0)[:-1] for ns in list_namespaces() if (m := PREFIX_RE.match(ns))}
    for prefix in sorted(prefixes):
        if not creator_alive(int(PREFIX_RE.match(prefix + '-').group(1))):
            gone += remove(prefix)
    return gone


def creator_alive(pid: int) -> bool:
    """Whether the process that named namespaces ``hddns<pid>x...`` may still use them (a
    process ``pid`` exists, whoever owns it)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True


def shm_mappings(pid: int) -> list[str]:
    """The files under ``/dev/shm`` that process ``pid`` has mapped (Fast DDS's shared-memory
    transport maps its segments and port files there); empty if it maps none or is gone."""
    try:
        maps = Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return []
    return sorted({ln.split(maxsplit=5)[5] for ln in maps.splitlines()
                   if len(ln.split(maxsplit=5)) == 6 and '/dev/shm/' in ln})


@dataclass(frozen=True)
class HostSpec:
    """Where one host of a run lives: its namespace, veth end on the bridge and address."""

    name: str
    namespace: str
    bridge_port: str
    address: str

    def __post_init__(self) -> None:
        if not re.fullmatch(r'[a-z][a-z0-9_]{0,12}', self.name):
            raise ValueError(f'host name must be 1-13 lower-case letters, digits or _, '
                             f'got {self.name!r}')
        if ipaddress.ip_address(self.address) not in BENCHMARK_RANGE:
            raise ValueError(f'host address must lie in {BENCHMARK_RANGE}, got {self.address}')


class NetnsHosts:
    """One run's private network of namespaces; a context manager and a graph placement.

    Parameters
    ----------
    hosts : sequence of str
        Host names (each process of the graph named like a host runs in its namespace).
    discovery : {'subnet', 'static'}
        Multicast discovery on the bridge, or static unicast peers on a bridge that forwards
        no multicast.
    prefix : str, optional
        Namespace prefix (default ``hddns<pid>x<n>``, unique per process and run).

    Examples
    --------
    >>> with NetnsHosts() as net:                                      # doctest: +SKIP
    ...     run = run_scenario(StepScenario(nn='paper-sim'), placement=net)
    """

    def __init__(self, hosts: Sequence[str] = HOSTS, discovery: str = 'subnet',
                 prefix: str | None = None) -> None:
        if discovery not in DISCOVERY_MODES:
            raise ValueError(f"discovery must be one of {', '.join(DISCOVERY_MODES)}, "
                             f'got {discovery!r}')
        if len(set(hosts)) != len(hosts) or not 1 <= len(hosts) <= 200:
            raise ValueError(f'hosts must be 1 to 200 distinct names, got {list(hosts)}')
        self.prefix = prefix or f'hddns{os.getpid()}x{next(_counter)}'
        if not re.fullmatch(r'[A-Za-z0-9_]{1,40}', self.prefix):
            raise ValueError(f'prefix must be 1-40 letters, digits or _, got {self.prefix!r}')
        self.discovery = discovery
        self.bridge_ns = f'{self.prefix}-br'
        self.hosts: dict[str, HostSpec] = {
            h: HostSpec(h, f'{self.prefix}-{h}', f'v-{h}', str(NETWORK[i + 1]))
            for i, h in enumerate(hosts)}
        self._up = False

    # -- life cycle ---------------------------------------------------------------------------

    def __enter__(self) -> NetnsHosts:
        try:
            self.create()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def create(self) -> None:
        """Create the namespaces, the bridge and the links, every one up."""
        if namespaces_of(self.prefix):
            raise NetnsError(f'namespaces of {self.prefix} exist already')
        self._up = True
        br = self.bridge_ns
        _ip('netns', 'add', br)
        _ip('-n', br, 'link', 'add', BRIDGE, 'type', 'bridge', 'mcast_snooping', '0')
        _ip('-n', br, 'link', 'set', BRIDGE, 'up')
        for h in self.hosts.values():
            _ip('netns', 'add', h.namespace)
            _ip('-n', br, 'link', 'add', h.bridge_port, 'type', 'veth', 'peer', 'name', ETH,
                'netns', h.namespace)
            _ip('-n', br, 'link', 'set', h.bridge_port, 'master', BRIDGE, 'up')
            ns = h.namespace
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'addr', 'add', f'{h.address}/{NETWORK.prefixlen}', 'dev', ETH)
            _ip('-n', ns, 'link', 'set', ETH, 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', ETH)
            if self.discovery == 'static':
                # A switch that forwards no multicast. (Host-side measures do not do it: a
                # socket naming its interface, as Fast DDS's do, sends multicast out of it
                # whatever the routes or the interface's multicast flag say.)
                _run(['bridge', '-n', br, 'link', 'set', 'dev', h.bridge_port,
                      'mcast_flood', 'off'])

    def close(self) -> list[str]:
        """Kill what still runs in the run's namespaces and delete them all; idempotent."""
        self._up = False
        return remove(self.prefix)

    def leftovers(self) -> list[str]:
        """The run's namespaces that still exist (empty after :meth:`close`)."""
        return namespaces_of(self.prefix)

    # -- the graph's placement ------------------------------------------------------------------

    def wrap(self, name: str, argv: Sequence[str]) -> list[str]:
        """``ip netns exec <ns of name> argv`` (it execs: the pid is the process's own)."""
        return ['ip', 'netns', 'exec', self._host(name).namespace, *argv]

    def environment(self, name: str) -> dict[str, str]:
        """The DDS environment of the process ``name``: UDPv4 only, the discovery mode."""
        host = self._host(name)
        # SUBNET in both modes: with LOCALHOST rmw_fastrtps installs its own transports
        # (shared memory included, FASTDDS_BUILTIN_TRANSPORTS ignored), with OFF it drops the
        # static peers too. In 'static' mode the bridge drops multicast: only the peers work.
        env = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
        if self.discovery == 'static':
            env['ROS_STATIC_PEERS'] = ';'.join(h.address for h in self.hosts.values()
                                               if h is not host)
        return env

    def _host(self, name: str) -> HostSpec:
        try:
            return self.hosts[name]
        except KeyError:
            raise NetnsError(f"no host for process {name!r} (hosts: "
                             f"{', '.join(self.hosts)})") from None

    # -- partitions -----------------------------------------------------------------------------

    def set_link(self, name: str, up: bool) -> None:
        """Take host ``name``'s link down or up at the bridge (the cable pulled or put back)."""
        _ip('-n', self.bridge_ns, 'link', 'set', self._host(name).bridge_port,
            'up' if up else 'down')

    @contextlib.contextmanager
    def partitioned(self, name: str):
        """Host ``name`` cut off from the bridge for the ``with`` block."""
        self.set_link(name, False)
        try:
            yield
        finally:
            self.set_link(name, True)

    def address(self, name: str) -> str:
        """The address of host ``name``."""
        return self._host(name).address

    def routes(self, name: str) -> list[str]:
        """The routes of host ``name``'s namespace (``ip route``, all tables of IPv4)."""
        r = _ip('-n', self._host(name).namespace, 'route', 'show', 'table', 'all')
        return [ln.strip() for ln in r.stdout.splitlines() if ln.strip()]



# --------------------------------------------------------------------------------------------
# The DDS ports a firewall must let through (docs/deployment.md)
# --------------------------------------------------------------------------------------------

RTPS_PB, RTPS_DG, RTPS_PG = 7400, 250, 2
RTPS_D0, RTPS_D1, RTPS_D2, RTPS_D3 = 0, 10, 1, 11
MAX_UDP_DOMAIN_ID = 232
"""The largest domain id whose ports stay below 65536 (ROS 2's limit for UDP)."""


@dataclass(frozen=True)
class RtpsPorts:
    """The UDP ports of one RTPS participant (DDSI-RTPS 2.2, 9.6.1.1, default constants).

    ``spdp_multicast`` (discovery, group 239.255.0.1) and ``user_multicast`` are shared by
    every participant of the domain; ``spdp_unicast`` and ``user_unicast`` belong to the
    participant with id ``participant_id`` (0 for the first process of a host, 1 for the
    second, ...).
    """

    domain_id: int
    participant_id: int
    spdp_multicast: int
    user_multicast: int
    spdp_unicast: int
    user_unicast: int

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= MAX_UDP_DOMAIN_ID:
            raise ValueError(f'domain_id must lie in [0, {MAX_UDP_DOMAIN_ID}], '
                             f'got {self.domain_id}')
        if not 0 <= self.participant_id < (RTPS_DG - RTPS_D3) // RTPS_PG:
            raise ValueError(f'participant_id must lie in [0, {(RTPS_DG - RTPS_D3) // 2}), '
                             f'got {self.participant_id}')


def rtps_ports(domain_id: int, participant_id: int = 0) -> RtpsPorts:
    """The ports of participant ``participant_id`` on domain ``domain_id``::

        spdp_multicast = 7400 + 250 d          user_multicast = 7401 + 250 d
        spdp_unicast   = 7410 + 250 d + 2 p    user_unicast   = 7411 + 250 d + 2 p
    """
    base = RTPS_PB + RTPS_DG * domain_id
    return RtpsPorts(domain_id, participant_id, base + RTPS_D0, base + RTPS_D2,
                     base + RTPS_D1 + RTPS_PG * participant_id,
                     base + RTPS_D3 + RTPS_PG * participant_id)
