"""The live view: a run's topics over the Foxglove WebSocket protocol (Foxglove's SDK).

A client written here with the ``websockets`` package speaks the protocol (``serverInfo``,
``advertise``, ``subscribe``, binary message data ``0x01``: subscription id, log time,
payload), decodes the measurement channel with the graph's codec and checks each message
against the in-process run; the run's trace with a viewer attached -- a reading one, one that
reads nothing, one that sends garbage -- is the in-process one bit for bit.
"""

from __future__ import annotations

import json
import os
import re
import signal
import threading
import time

import numpy as np
import pytest
from helpers import PY, REPO, start, stop
from helpers.foxglove_client import Client

from hdd_bag.foxglove_view import (
    VIEW_TOPICS,
    FoxgloveView,
    ViewError,
    parse_endpoint,
)
from hdd_bag.live_view import graph_view
from hdd_bag.schemas import msgdef
from hdd_bringup.graph import NodeGraph
from hdd_bringup.scenario_run import load_trace, run_scenario, scenario_parameters
from hdd_common import topics as tp
from hdd_common import wire
from hdd_common.params_yaml import write_params_file
from hdd_common.scenario import StepScenario
from hdd_common.stamps import step_to_ns
from hdd_common.trace import read_trace_csv
from hdd_studies.section5.loop import simulate

SCENARIO = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.06)  # 600 samples
COLUMNS = ('step', 't', 'y', 'd', 'u_linear', 'u_nn', 'f_true', 'f_hat')


def _wait(cond, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, 'condition not reached in time'
        time.sleep(0.02)


def _assert_same_trace(tr, ref) -> None:
    for c in COLUMNS:
        np.testing.assert_array_equal(getattr(tr, c), getattr(ref, c), err_msg=c)


@pytest.fixture(scope='module')
def reference():
    return simulate(SCENARIO)


def test_endpoints():
    assert parse_endpoint(None) == ('127.0.0.1', 8765)
    assert parse_endpoint('9000') == ('127.0.0.1', 9000)
    assert parse_endpoint('0.0.0.0:0') == ('0.0.0.0', 0)
    for bad in ('x', '70000', ':1', '-1'):
        with pytest.raises(ViewError) as e:
            parse_endpoint(bad)
        assert e.value.exit_code == 2 and repr(bad) in str(e.value)


def test_channels_carry_the_interface_schemas():
    with FoxgloveView(('127.0.0.1', 0)) as view:
        c = Client(view.url, [tp.MEASUREMENT.name])
        c.close()
    assert c.server_info['capabilities'] == ['time']
    assert {t.name for t in VIEW_TOPICS} == set(c.channels)
    for t in VIEW_TOPICS:
        ch = c.channels[t.name]
        assert (ch['encoding'], ch['schemaEncoding'], ch['schemaName']) == (
            'cdr', 'ros2msg', t.type)
        assert ch['schema'] == msgdef(t.type)[0]


def test_a_second_server_on_a_used_port_fails_with_one_line():
    with FoxgloveView(('127.0.0.1', 0)) as view:
        port = view.port
        with pytest.raises(ViewError) as e:
            FoxgloveView(('127.0.0.1', port)).start()
    assert f'cannot serve on 127.0.0.1:{port}' in str(e.value)
    assert '\n' not in str(e.value) and e.value.exit_code == 1


LONG = StepScenario(amplitude_um=0.5, nn='paper-sim', duration_s=0.5)  # 5000 samples


@pytest.mark.graph
def test_a_client_decodes_the_measurements_of_a_graph_run(ros_domain, tmp_path):
    """A view that joins a graph sees what is published once it has discovered the
    publishers: the loop is held from step 0 (its controller stopped, the plant waits for
    u_linear, its DDS threads run on) until the view has found the plant and the NN, then the
    client decodes the measurements, each the in-process run's at its sim time."""
    ref = simulate(LONG)
    with graph_view(('127.0.0.1', 0), ros_domain) as live, \
            NodeGraph(domain_id=ros_domain, log_dir=tmp_path / 'graph') as g:
        view = live.view
        client = Client(view.url, [tp.MEASUREMENT.name, tp.NN_STATE.name])
        _wait(lambda: view.subscribed(tp.MEASUREMENT.name) == 1)
        params = scenario_parameters(LONG, trace_path=tmp_path / 't.npz', timeout_s=60.0,
                                     record_weights=True, run_id='view-run',
                                     run_token='view')
        pfile = write_params_file(g.log_dir / 'params.yaml', params)
        for name in params:
            g.start_node(name, params_files=[pfile])
        err = g.log_dir / 'plant.err'
        _wait(lambda: err.exists() and 'step 0' in err.read_text(errors='replace'), 120.0)
        os.killpg(g.pid('controller'), signal.SIGSTOP)
        try:
            _wait(lambda: live.matched(tp.MEASUREMENT) and live.matched(tp.NN_STATE), 120.0)
        finally:
            os.killpg(g.pid('controller'), signal.SIGCONT)
        res = g.wait(timeout_s=300)
        assert res.ok, res.describe()
        _wait(lambda: len(client.messages(tp.MEASUREMENT.name)) >= 100)
        client.close()
    _assert_same_trace(load_trace(tmp_path / 't.npz')[0], ref)
    got = client.messages(tp.MEASUREMENT.name)
    assert len(got) >= 100
    for t_ns, payload in got:
        f = wire.MEASUREMENT.decode(payload)
        k = round(t_ns / step_to_ns(1, LONG.ts_s))
        assert t_ns == step_to_ns(k, LONG.ts_s) == f.sec * 10**9 + f.nanosec  # sim time
        assert (f.y_um, f.d_um) == (ref.y[k], ref.d[k])
    states = client.messages(tp.NN_STATE.name)
    assert states and all(len(wire.NN_STATE.decode(d).weights_v) == 3 for _, d in states)


@pytest.mark.graph
def test_a_stalled_and_a_hostile_viewer_leave_the_run_unchanged(ros_domain, reference):
    """A client that subscribes to everything and reads nothing, and one that sends
    malformed messages all through the run: both are the server's problem, never the
    loop's; the refused messages are counted."""
    garbage = ['not json', json.dumps({'op': 'nonsense'}), b'\x05\xff\xff',
               json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': 999}]}),
               json.dumps({'op': 'subscribe', 'subscriptions': [{'id': 'x'}]}),
               json.dumps({'op': 'unsubscribe', 'subscriptionIds': [12345]}), b'', '{' * 5000]
    stop_flag = threading.Event()
    with graph_view(('127.0.0.1', 0), ros_domain) as live:
        did, view = live.domain_id, live.view
        stalled = Client(view.url, [t.name for t in VIEW_TOPICS], read=False)
        hostile = Client(view.url, [tp.U_NN.name])
        _wait(lambda: view.subscribed() == len(VIEW_TOPICS) + 1)

        def attack() -> None:
            i = 0
            while not stop_flag.is_set():
                hostile.ws.send(garbage[i % len(garbage)])
                i += 1
                time.sleep(0.005)

        th = threading.Thread(target=attack, daemon=True)
        th.start()
        try:
            run = run_scenario(SCENARIO, domain_id=did, record_weights=True)
        finally:
            stop_flag.set()
            th.join(timeout=10)
        _wait(lambda: view.counts['bad_client_messages'] >= len(garbage) - 2)
        _wait(lambda: len(hostile.status) >= 1)
        stalled.close()
        hostile.close()
    _assert_same_trace(run.trace, reference)
    np.testing.assert_array_equal(run.trace.weights, reference.weights)
    assert all(s['level'] == 2 for s in hostile.status)


@pytest.mark.graph
def test_run_graph_serves_the_run_and_its_trace_is_unchanged(tmp_path, reference):
    trace = tmp_path / 'run.csv'
    proc = start([PY, 'scripts/run_graph.py', '--amplitude', '0.5', '--nn', 'paper-sim',
                  '--duration', '0.06', '--trace', str(trace), '--foxglove', '127.0.0.1:0'])
    rc, out, err = stop(proc, 240)
    assert rc == 0, err
    m = re.search(r'foxglove: serving the run on ws://127\.0\.0\.1:(\d+) \(ROS_DOMAIN_ID (\d+)',
                  out)
    assert m and f'ROS_DOMAIN_ID={m.group(2)}' in out
    assert re.search(r'foxglove: \d+ messages served at ws://127\.0\.0\.1:\d+', out)
    tr = read_trace_csv(trace)
    for c in ('y', 'd', 'u_linear', 'u_nn'):
        np.testing.assert_array_equal(getattr(tr, c), getattr(reference, c), err_msg=c)


@pytest.mark.parametrize('flags, text', [
    (['--foxglove', 'nope'], "--foxglove: expected [HOST:]PORT with a port in 0..65535, got "
                             "'nope'"),
    (['--foxglove', '8765', '--hosts', 'netns'], '--foxglove: only with --hosts local'),
])
@pytest.mark.graph
def test_run_graph_bad_foxglove_values(flags, text):
    rc, _, err = stop(start([PY, 'scripts/run_graph.py', *flags]), 120)
    assert rc == 2 and text in err and len(err.strip().splitlines()) == 1, err


def test_the_shipped_layout_plots_fields_of_the_served_channels():
    """``docs/foxglove/layout.json`` is :func:`layout`, its panels are the leaves of its
    split tree, and every plotted path names a numeric field of a served channel's message
    (so it shows on the live view and on a bag alike)."""
    from hdd_bag.foxglove_layout import layout, layout_json

    repo = REPO
    assert (repo / 'docs' / 'foxglove' / 'layout.json').read_text() == layout_json()
    lay = layout()

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])

    assert sorted(leaves(lay['layout'])) == sorted(lay['configById'])
    served = {t.name: t.type for t in VIEW_TOPICS}
    fields = {}
    for name, text in wire.msg_definitions().items():
        fields[name] = {line.split()[1]: line.split()[0] for line in text.splitlines()
                        if line.strip() and not line.startswith('#') and len(line.split()) > 1}
    plotted = set()
    for panel in lay['configById'].values():
        for s in panel['paths']:
            topic, _, field = s['value'].partition('.')
            name = re.sub(r'\[\d+\]$', '', field)
            assert fields[served[topic]][name].startswith('float64'), s['value']
            plotted.add(f'{topic}.{name}')
    assert plotted == {'/hdd/measurement.y_um', '/hdd/measurement.d_um', '/hdd/u_linear.u_v',
                       '/hdd/u_nn.u_v', '/hdd/nn_state.f_hat_v', '/hdd/plant_truth.f_true_v',
                       '/hdd/nn_state.weights_v'}
