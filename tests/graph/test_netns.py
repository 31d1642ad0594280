"""The graph across emulated hosts: every node and the recorder in a network namespace of its
own (``hdd_bringup.netns``), DDS over UDPv4 on a private bridge.

Needs root (``ip netns``, ``ip link``); elsewhere the tests skip with one line saying why (the
two that need no root run anyway). Every test checks that its namespaces are gone afterwards.
No test asserts on time: the partitions are chosen against the timeouts (a 2 s outage under a
20 s plant timeout; an outage that outlasts a 2 s plant timeout), not measured.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import script_command, wait_for_log

from hdd_bag import bag as hbag
from hdd_bag.recorder_node import recorder_command
from hdd_bringup import netns
from hdd_bringup.graph import NodeGraph
from hdd_bringup.scenario_run import load_trace, scenario_parameters
from hdd_common.params_yaml import write_params_file
from hdd_common.scenario import StepScenario
from hdd_nn.rbf import named_config
from hdd_studies.section5.graph_study import run_recorded
from hdd_studies.section5.loop import simulate

COLUMNS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')
NODE_NAMES = ('plant', 'controller', 'nn', 'recorder')


@pytest.fixture(scope='module')
def netns_ok() -> None:
    why = netns.unavailable()
    if why is not None:
        pytest.skip(why)


@pytest.fixture
def hosts(netns_ok, request):
    """One run's namespaces (discovery mode from ``request.param``, default subnet); at
    teardown, nothing of them may be left."""
    net = netns.NetnsHosts(discovery=getattr(request, 'param', 'subnet'))
    with net:
        yield net
    assert net.leftovers() == [], net.leftovers()


def _fastdds_shm(pid: int) -> list[str]:
    return [m for m in netns.shm_mappings(pid)
            if Path(m).name.startswith(('fastrtps_', 'fast_datasharing'))]


def _same_trace(tr, ref, n: int | None = None) -> None:
    for c in COLUMNS:
        want = getattr(ref, c) if n is None else getattr(ref, c)[:n]
        np.testing.assert_array_equal(getattr(tr, c), want, err_msg=c)


def _start_recorded(graph, sc: StepScenario, *, timeout_s: float,
                    recorder_timeout_s: float) -> Path:
    """Recorder, plant, controller and NN of one run on ``graph``; returns the bag path."""
    params = scenario_parameters(sc, trace_path=graph.log_dir / 'trace.npz',
                                 timeout_s=timeout_s, wait_for_recorder=True, run_id='netns-run')
    pfile = write_params_file(graph.log_dir / 'params.yaml', params)
    bag = graph.log_dir / 'bag'
    graph.start('recorder', recorder_command(bag, sc, run_id='netns-run',
                                             timeout_s=recorder_timeout_s))
    for name in params:
        graph.start_node(name, params_files=[pfile])
    return bag


# --------------------------------------------------------------------------------------------
# The harness itself
# --------------------------------------------------------------------------------------------

def test_without_root_or_ip_the_reason_is_one_line(monkeypatch):
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    why = netns.unavailable()
    assert why is not None and '\n' not in why and 'root' in why
    monkeypatch.setattr(netns.shutil, 'which', lambda name: None)
    why = netns.unavailable()
    assert why is not None and '\n' not in why and 'ip and bridge commands' in why


@pytest.mark.graph
def test_hosts_are_private_and_removed_on_failure(netns_ok):
    net = netns.NetnsHosts()
    sleeper = None
    with pytest.raises(RuntimeError, match='fails inside'), net:
        names = {net.bridge_ns, *(h.namespace for h in net.hosts.values())}
        assert set(net.leftovers()) == names
        for h in net.hosts.values():
            routes = net.routes(h.name)
            assert not any(r.startswith('default') for r in routes), routes
            assert f'198.18.0.0/24 dev eth0 proto kernel scope link src {h.address}' in routes
        # nothing of the run in the root namespace: no address, no veth end
        root = subprocess.run(['ip', '-o', 'addr'], capture_output=True, text=True).stdout
        assert '198.18.' not in root
        links = subprocess.run(['ip', '-o', 'link'], capture_output=True, text=True).stdout
        assert not any(f' v-{h}' in links for h in net.hosts)
        # a process left running inside a namespace is killed with it
        sleeper = subprocess.Popen(net.wrap('nn', ['sleep', '600']))
        end = time.monotonic() + 10
        while sleeper.pid not in netns.pids_in(net.hosts['nn'].namespace):
            assert time.monotonic() < end
            time.sleep(0.01)
        raise RuntimeError('the run fails inside the block')
    assert net.leftovers() == []
    assert sleeper.wait(timeout=10) == -signal.SIGKILL
    assert net.close() == []  # idempotent
    with pytest.raises(netns.NetnsError, match="no host for process 'pong'"):
        net.wrap('pong', ['true'])


MULTICAST_PROBE = """
import socket, sys
group, port, me, role = '239.255.0.1', 7399, sys.argv[1], sys.argv[2]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
if role == 'send':
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(me))
    for _ in range(20):
        s.sendto(b'probe', (group, port))
        __import__('time').sleep(0.05)
else:
    s.bind(('', port))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                 socket.inet_aton(group) + socket.inet_aton(me))
    print('ready', flush=True)
    s.settimeout(2.0)
    try:
        print(s.recvfrom(16)[0].decode())
    except TimeoutError:
        print('nothing')
"""


@pytest.mark.graph
@pytest.mark.parametrize('mode, heard', [('subnet', 'probe'), ('static', 'nothing')])
def test_multicast_crosses_the_bridge_only_in_subnet_mode(netns_ok, mode, heard):
    """In 'static' mode only the static peers can discover anyone: no multicast gets through,
    even from a socket that names its interface (as Fast DDS's do)."""
    with netns.NetnsHosts(hosts=('a', 'b'), discovery=mode) as net:
        recv = subprocess.Popen(net.wrap('a', [sys.executable, '-c', MULTICAST_PROBE,
                                               net.address('a'), 'recv']),
                                stdout=subprocess.PIPE, text=True)
        try:
            assert recv.stdout.readline().strip() == 'ready'
            subprocess.run(net.wrap('b', [sys.executable, '-c', MULTICAST_PROBE,
                                          net.address('b'), 'send']), check=True, timeout=30)
            assert recv.communicate(timeout=30)[0].strip() == heard
        finally:
            if recv.poll() is None:
                recv.kill()
                recv.wait()
    assert net.leftovers() == []


@pytest.mark.graph
def test_sweep_removes_only_the_namespaces_of_dead_runs(netns_ok):
    dead = subprocess.Popen(['true'])
    dead.wait()  # its pid names a run whose orchestrator is gone (SIGKILLed, say)
    stale = f'hddns{dead.pid}x0-br'
    subprocess.run(['ip', 'netns', 'add', stale], check=True)
    try:
        with netns.NetnsHosts(hosts=('a',)) as live:
            assert stale in netns.sweep_stale()
            assert stale not in netns.list_namespaces()
            assert len(live.leftovers()) == 2  # this process is alive: its run stays
    finally:
        subprocess.run(['ip', 'netns', 'del', stale], capture_output=True)


# --------------------------------------------------------------------------------------------
# Bit-equal across hosts, recorded
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_nn_run_across_namespaces_equals_in_process_and_bag_is_complete(hosts, tmp_path):
    sc = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.04)  # 400 samples
    run = run_recorded(sc, tmp_path / 'bag', placement=hosts, record_weights=True,
                       log_dir=tmp_path / 'log')
    ref = simulate(sc)
    _same_trace(run.trace, ref)
    np.testing.assert_array_equal(run.trace.weights, ref.weights)
    assert run.summary['samples'] == 400
    for kind in ('ignored', 'foreign', 'malformed'):
        assert not any(run.summary[kind].values()), (kind, run.summary[kind])
    # each process really ran in its namespace, discovering by multicast, UDPv4 only
    for name in NODE_NAMES:
        p = run.result.processes[name]
        assert p.argv[:4] == ['ip', 'netns', 'exec', hosts.hosts[name].namespace], p.argv
    assert hosts.environment('plant') == {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4',
                                          'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    for reader in (hbag.read_bag, hbag.read_bag_mcap):
        rec = reader(tmp_path / 'bag')
        assert rec.run['status'] == 'complete' and rec.run['samples'] == 400
        assert hbag.check_run(rec) == []
        assert rec.scenario == sc and rec.nn_config == named_config('paper-sim')
        _same_trace(rec.trace, ref)


# --------------------------------------------------------------------------------------------
# Partitions
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
@pytest.mark.parametrize('hosts', ['static'], indirect=True)
def test_a_partition_shorter_than_the_timeout_is_survived(hosts, tmp_path):
    """Static peers (no multicast); the plant's link down for 2 s mid-run under a 20 s plant
    timeout (peers 40 s, recorder 40 s): the run completes, nothing lost or applied twice.

    The margin is wide because DDS repairs what the outage lost at the writers' next
    heartbeats (Fast DDS: every 3 s): the loop resumed 0.02 to 2.7 s after the link came back
    in measurements on a loaded machine (docs/deployment.md)."""
    sc = StepScenario(nn='paper-sim', duration_s=0.1)  # 1000 samples: well over 0.1 s
    with NodeGraph(log_dir=tmp_path / 'log', placement=hosts) as g:
        bag = _start_recorded(g, sc, timeout_s=20.0, recorder_timeout_s=40.0)
        wait_for_log(g, 'plant', 'step 0')
        # every participant exists and is matched: none maps Fast DDS shared memory
        for name in NODE_NAMES:
            assert _fastdds_shm(g.pid(name)) == [], name
        with hosts.partitioned('plant'):
            assert 'plant' in g.running()
            time.sleep(2.0)
            assert set(g.running()) == set(NODE_NAMES)  # stalled, not ended
        res = g.wait(timeout_s=180)
    assert res.ok, res.describe()
    tr, summary = load_trace(tmp_path / 'log' / 'trace.npz')
    _same_trace(tr, simulate(sc))
    assert summary['samples'] == sc.n_steps and summary['complete'] is True
    for kind in ('ignored', 'foreign', 'malformed'):
        assert not any(summary[kind].values()), (kind, summary[kind])
    for peer in ('controller', 'nn'):
        assert 'ignored 0, foreign 0 (hellos of other runs 0), malformed 0' in (
            res.processes[peer].stderr)
    rec = hbag.read_bag(bag)
    assert rec.run['status'] == 'complete' and rec.run['samples'] == sc.n_steps
    assert hbag.check_run(rec) == []
    for kind in ('ignored', 'foreign', 'malformed'):
        assert not any(rec.run[kind].values()), (kind, rec.run[kind])
    _same_trace(rec.trace, tr)


@pytest.mark.graph
def test_a_partition_longer_than_the_timeout_ends_every_node(hosts, tmp_path):
    """Multicast discovery; the plant's link goes down mid-run for good under a 2 s plant
    timeout (peers 7 s, recorder 4 s): each node ends by itself, the bag is finalised."""
    sc = StepScenario(nn='paper-sim', duration_s=100.0)  # far longer than the test
    with NodeGraph(log_dir=tmp_path / 'log', placement=hosts) as g:
        bag = _start_recorded(g, sc, timeout_s=2.0, recorder_timeout_s=4.0)
        wait_for_log(g, 'plant', 'step 0')
        # the plant, alone on its host, listens where the RTPS port formula says
        ss = subprocess.run(hosts.wrap('plant', ['ss', '-uln']), capture_output=True,
                            text=True, check=True).stdout
        listening = {int(ln.split()[3].rsplit(':', 1)[1]) for ln in ss.splitlines()[1:]}
        ports = netns.rtps_ports(g.domain_id, 0)
        assert {ports.spdp_multicast, ports.spdp_unicast, ports.user_unicast} <= listening, (
            ports, listening)
        time.sleep(0.2)
        hosts.set_link('plant', False)
        res = g.wait(timeout_s=120, until=list(NODE_NAMES))
    for name in NODE_NAMES:
        p = res.processes[name]
        assert p.returncode == 1 and not p.stopped, (name, p.returncode, p.tail())
    line = next(ln for ln in res.processes['plant'].stderr.splitlines() if 'error' in ln)
    # whichever inputs of the step were still on their way when the link went down
    m = re.fullmatch(r'plant: error: timeout: no message on (\S+(?:, \S+)*) for step (\d+) '
                     r'within 2 s \(wall\)', line)
    assert m, line
    assert set(m.group(1).split(', ')) <= {'/hdd/u_linear', '/hdd/u_nn', '/hdd/recorder_ack'}
    step = int(m.group(2))
    assert 0 < step < sc.n_steps
    for peer in ('controller', 'nn'):
        assert f'{peer}: error: no message on /hdd/measurement for 7 s (wall) after sample' in (
            res.processes[peer].stderr)
    tr, summary = load_trace(tmp_path / 'log' / 'trace.npz')
    assert summary['complete'] is False and tr.y.size == step
    ref = simulate(StepScenario(nn='paper-sim', duration_s=(step + 10) * sc.ts_s))
    _same_trace(tr, ref, step)
    for reader in (hbag.read_bag, hbag.read_bag_mcap):
        rec = reader(bag)
        assert rec.run['status'] == 'timeout', rec.run
        n = rec.run['samples']
        assert step - 1 <= n <= step and hbag.check_run(rec) == []
        for c in COLUMNS:
            np.testing.assert_array_equal(getattr(rec.trace, c)[:n], getattr(ref, c)[:n])


# --------------------------------------------------------------------------------------------
# run_graph.py --hosts netns: Ctrl-C leaves nothing behind
# --------------------------------------------------------------------------------------------

@pytest.mark.graph
def test_run_graph_interrupted_leaves_no_namespace_or_process(netns_ok, clean_env, tmp_path):
    log = tmp_path / 'log'
    proc = subprocess.Popen(script_command('run_graph.py', '--hosts', 'netns', '--nn', 'off',
                                           '--duration', '1000', '--log-dir', str(log)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=clean_env)
    prefix = f'hddns{proc.pid}x'
    try:
        end = time.monotonic() + 120
        while 'step 0' not in ((log / 'plant.err').read_text(errors='replace')
                               if (log / 'plant.err').exists() else ''):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, 'no step 0 within 120 s'
            time.sleep(0.05)
        ours = [ns for ns in netns.list_namespaces() if ns.startswith(prefix)]
        assert len(ours) == 5  # bridge, plant, controller, nn, recorder (empty without --bag)
        pids = [pid for ns in ours for pid in netns.pids_in(ns)]
        assert len(pids) == 2  # plant and controller
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert 'interrupted' in err.strip().splitlines()[-1]
    assert [ns for ns in netns.list_namespaces() if ns.startswith(prefix)] == []
    for pid in pids:
        assert not Path(f'/proc/{pid}').exists() or 'Z' in Path(
            f'/proc/{pid}/stat').read_text().split()[2], pid


def test_rtps_ports_follow_the_formula():
    p = netns.rtps_ports(42, 3)
    assert (p.spdp_multicast, p.user_multicast, p.spdp_unicast, p.user_unicast) == (
        17900, 17901, 17916, 17917)
    assert netns.rtps_ports(232).user_unicast == 65411
    for bad in ((233, 0), (-1, 0), (0, 120)):
        with pytest.raises(ValueError, match='must lie in'):
            netns.rtps_ports(*bad)


@pytest.mark.graph
def test_run_graph_killed_leaves_namespaces_that_cleanup_removes(netns_ok, clean_env,
                                                                 tmp_path):
    """SIGKILL of run_graph.py --hosts netns: its nodes die with it, its namespaces stay
    until ``run_graph.py --cleanup`` (or the next netns run) removes them."""
    log = tmp_path / 'log'
    proc = subprocess.Popen(script_command('run_graph.py', '--hosts', 'netns', '--nn', 'off',
                                           '--duration', '1000', '--log-dir', str(log)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=clean_env, start_new_session=True)
    prefix = f'hddns{proc.pid}x'
    try:
        end = time.monotonic() + 120
        while 'step 0' not in ((log / 'plant.err').read_text(errors='replace')
                               if (log / 'plant.err').exists() else ''):
            assert proc.poll() is None
            assert time.monotonic() < end, 'no step 0 within 120 s'
            time.sleep(0.05)
        ours = [ns for ns in netns.list_namespaces() if ns.startswith(prefix)]
        pids = [pid for ns in ours for pid in netns.pids_in(ns)]
        assert len(ours) == 5 and pids
        proc.kill()
        proc.wait(timeout=60)
        end = time.monotonic() + 60  # the nodes die with their parent
        while any(Path(f'/proc/{pid}').exists() and 'Z' not in Path(
                f'/proc/{pid}/stat').read_text().split()[2] for pid in pids):
            assert time.monotonic() < end, 'a node outlived its killed orchestrator'
            time.sleep(0.05)
        assert [ns for ns in netns.list_namespaces() if ns.startswith(prefix)] == ours
        r = subprocess.run(script_command('run_graph.py', '--cleanup'), env=clean_env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert f'removed {len(ours)} network namespace(s)' in r.stdout, r.stdout
    finally:
        if proc.poll() is None:
            proc.kill()
        netns.remove(prefix)
    assert [ns for ns in netns.list_namespaces() if ns.startswith(prefix)] == []
