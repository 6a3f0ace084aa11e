"""The Foxglove live server of the monitor (monitor/foxglove.py): bound to loopback only, it sends
the estimate, the parameters with sigma and bounds, and the verdict as JSON to a client speaking
the Foxglove WebSocket protocol. Fed by a Monitor with the fake run's messages; ROS-free."""
import math
import socket
import subprocess
import sys

import pytest

from vehicle_estimator import interface as itf
from vehicle_estimator.monitor import Monitor
from vehicle_estimator.monitor import foxglove as fx

from . import fake_run
from .fake_run import FakeClock, feed as _feed
from .foxglove_client import SUBPROTOCOL, Client


@pytest.mark.parametrize('host', ['0.0.0.0', '::', '192.168.1.20', '10.0.0.1', 'example.com', ''])
def test_refuses_a_bind_that_is_not_loopback(host):
    with pytest.raises(ValueError, match='loopback'):
        fx.FoxgloveBridge(Monitor(), port=0, host=host)


def test_loopback_names():
    assert fx.loopback_address('127.0.0.1') == '127.0.0.1'
    assert fx.loopback_address('localhost') == '127.0.0.1'
    assert fx.loopback_address('127.0.0.2') == '127.0.0.2'
    assert fx.loopback_address('::1') == '::1'


def test_json_has_no_nan():
    out = fx.jsonable({'a': math.nan, 'b': [math.inf, -math.inf, 1.5], 'level': b'\x02', 'c': (1, 2)})
    assert out == {'a': None, 'b': [None, None, 1.5], 'level': 2, 'c': [1, 2]}


def _external_address():
    """This machine's address on its default route (a UDP socket's connect sends nothing), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(('10.255.255.255', 9))
            ip = s.getsockname()[0]
        except OSError:
            return None
    return None if ip.startswith('127.') or ip == '0.0.0.0' else ip


@pytest.fixture
def served():
    pytest.importorskip('foxglove', reason='the optional package foxglove-sdk is not installed')
    clock = FakeClock()
    mon = Monitor(clock=clock)
    bridge = fx.FoxgloveBridge(mon, port=0)
    yield mon, bridge, clock
    bridge.close()


def test_a_client_on_loopback_receives_the_estimate_and_the_verdict(served):
    mon, bridge, clock = served
    assert bridge.url == f'ws://127.0.0.1:{bridge.port}' and bridge.port > 0
    other = _external_address()         # listening on loopback only: not on the machine's other address
    if other is not None:
        with pytest.raises(OSError):
            socket.create_connection((other, bridge.port), timeout=2).close()
    client = Client(bridge.url).connect(want_topics=[itf.TOPIC_PARAMETERS, fx.VERDICT_TOPIC, itf.TOPIC_STATE,
                                                     itf.TOPIC_INNOVATIONS])
    try:
        assert client.subprotocol == SUBPROTOCOL
        assert client.server_info['capabilities'] == []           # read-only: no publish, services, parameters
        ch = client.channels
        assert ch[itf.TOPIC_PARAMETERS]['schemaName'] == 'estimator_msgs/msg/EstimatedParameters'
        assert ch[itf.TOPIC_PARAMETERS]['encoding'] == 'json'
        assert ch[fx.VERDICT_TOPIC]['schemaName'] == fx.VERDICT_SCHEMA
        client.subscribe([itf.TOPIC_PARAMETERS, fx.VERDICT_TOPIC, itf.TOPIC_STATE, itf.TOPIC_INNOVATIONS])
        # (messages logged before the subscription reaches the server are not sent: feed until they
        # come, reading what each batch brings, so that a loaded machine does not fall behind)
        wanted = {itf.TOPIC_PARAMETERS, fx.VERDICT_TOPIC, itf.TOPIC_STATE}
        k, got = 0, []
        while not {t for t, _, _ in got} >= wanted and k < 5000:
            _feed(mon, k, k + 50, clock)
            k += 50
            got += client.messages(lambda out: {t for t, _, _ in got + out} >= wanted, patience=0.2)
        by_topic = {}
        for topic, ts, msg in got:
            by_topic.setdefault(topic, []).append((ts, msg))
        ts, params = by_topic[itf.TOPIC_PARAMETERS][0]
        stamp = itf.stamp_ns(params['header'])
        assert ts == stamp                                           # log time = measurement time
        sent = fake_run.messages((stamp - fake_run.START_NS) // 20_000_000)[itf.TOPIC_PARAMETERS]
        assert [p['name'] for p in params['parameters']] == ['h', 'b']
        for p, q in zip(params['parameters'], sent['parameters']):
            assert (p['value'], p['std'], p['lower'], p['upper']) == (q['value'], q['std'], q['lower'], q['upper'])
        _, state = by_topic[itf.TOPIC_STATE][0]
        assert state['pitch'] is None and 'covariance' not in state and math.isfinite(state['u'])
        _, verdict = by_topic[fx.VERDICT_TOPIC][-1]
        assert verdict['state'] == 'running'
        assert [p['name'] for p in verdict['parameters']] == ['h', 'b']
        for p in verdict['parameters']:
            assert p['verdict'] in ('settled', 'settling', 'not-excited') and p['reason']
            assert p['lower'] <= p['band_lower'] <= p['value'] <= p['band_upper'] <= p['upper']
        assert verdict['consistency']['verdict'] in ('consistent', 'inconsistent', 'unknown')
    finally:
        client.close()


def test_the_verdict_says_when_the_run_ended(served):
    mon, bridge, clock = served
    _feed(mon, 0, 600, clock)                                    # 12 s of data
    running = bridge.publish_verdict()
    assert running['state'] == 'running' and running['no_data_for'] is None
    clock.now += 3.0                                             # then nothing for 3 s but the node's ERROR
    mon.feed(itf.TOPIC_DIAGNOSTICS, {'header': itf.header(0), 'status': [{
        'level': 2, 'name': 'ekf_node: filter', 'message': 'stale: no sample processed for 2.9 s', 'hardware_id': '',
        'values': [{'key': 'sensor_timeouts', 'value': '/vehicle/steer, /vehicle/wheel_speeds'}]}]})
    assert mon.snapshot().health == 'ERROR'
    ended = bridge.publish_verdict()
    assert ended['state'] == 'ended' and ended['no_data_for'] == pytest.approx(3.0, abs=0.05)
    assert ended['state_text'] == 'run ended (no data for 3.0 s)'
    assert ended['health'] == 'OK'                               # as while data flowed, not the stale ERROR


def test_without_the_sdk_it_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, 'foxglove', None)          # import foxglove -> ImportError
    with pytest.raises(fx.FoxgloveUnavailable, match='pip install foxglove-sdk'):
        fx.FoxgloveBridge(Monitor(), port=0)


def test_the_monitor_does_not_import_the_sdk():
    code = ('import sys, vehicle_estimator.monitor.cli, vehicle_estimator.monitor.dashboard, '
            'vehicle_estimator.monitor.foxglove; assert "foxglove" not in sys.modules, "imported"')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
