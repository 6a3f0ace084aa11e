"""The monitor's ROS-free parts: the Monitor fed with plain-dict messages, bounded histories,
the terminal view (rich and plain lines) and the self-contained HTML report."""
import io
import math
import re

import numpy as np
import pytest

from vehicle_estimator import interface as itf
from vehicle_estimator.monitor import Monitor, MonitorSettings, series_from_messages, verdict_history
from vehicle_estimator.monitor.buffers import DecimatingBuffer, TimeWindow
from vehicle_estimator.monitor.rules import SETTLED, SETTLING

from . import fake_run


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def _feed(mon, k0, k1, clock=None, **kw):
    for k in range(k0, k1):
        if clock is not None:
            clock.now += fake_run.T
        for topic, msg in fake_run.messages(k, **kw).items():
            mon.feed(topic, msg)


@pytest.fixture(scope='module')
def run30():
    clock = FakeClock()
    mon = Monitor(clock=clock)
    _feed(mon, 0, 1501, clock)
    return mon, clock


def test_snapshot_of_a_run(run30):
    mon, _ = run30
    s = mon.snapshot()
    assert s.t == pytest.approx(30.0)
    assert [r.name for r in s.parameters] == ['h', 'b']
    b = s.parameters[1]
    assert b.value == pytest.approx(1.1, abs=0.05) and b.std == pytest.approx(0.08, abs=0.01)
    assert b.verdict.status == SETTLED, b.verdict
    assert b.change == pytest.approx(-0.9 * (math.exp(-30 / 4) - math.exp(-20 / 4)), abs=0.05)
    assert s.rate == pytest.approx(50.0, rel=1e-6)
    assert s.rate_wall == pytest.approx(50.0, rel=0.05)
    assert s.nis.samples in (500, 501) and s.nis.dof == 4.0 and s.nis.inside, s.nis
    assert s.nis.lower < 4.0 < s.nis.upper
    assert s.health == 'OK' and s.timeouts == [] and s.silent == {}
    assert s.excitation.lateral_rms > 2.0 and s.excitation.speed_mean == pytest.approx(18.0)
    assert s.adapting is True


def test_live_verdict_equals_the_offline_rule_on_the_same_history():
    mon = Monitor()
    rows = {'t': [], 'value': [], 'std': []}
    lat, steer, speed = [], [], []
    for k in range(1501):
        msgs = fake_run.messages(k)
        for topic, msg in msgs.items():
            mon.feed(topic, msg)
        p = {q['name']: q for q in msgs[itf.TOPIC_PARAMETERS]['parameters']}['h']
        t = k * fake_run.T
        rows['t'].append(t)
        rows['value'].append(p['value'])
        rows['std'].append(p['std'])
        lat += [(t, msgs[itf.TOPIC_ACCEL_FRONT]['linear_acceleration']['y']),
                (t, msgs[itf.TOPIC_ACCEL_REAR]['linear_acceleration']['y'])]
        steer.append((t, msgs[itf.TOPIC_STEER]['angle']))
        speed.append((t, 18.0))
    inputs = {'lateral': tuple(np.array(lat).T), 'steer': tuple(np.array(steer).T), 'speed': tuple(np.array(speed).T)}
    hist = verdict_history(rows['t'], rows['value'], rows['std'], inputs=inputs)
    offline = hist[-1][1]
    live = mon.verdicts['h']
    # (the live monitor's times come from the ns stamps: equal up to rounding)
    assert live.status == offline.status
    assert (live.rsd, live.drift, live.value) == pytest.approx((offline.rsd, offline.drift, offline.value), rel=1e-2)
    live_codes = mon.buffers['verdict'].columns_dict()['code:h']
    code = {'not-excited': 0, 'settling': 1, 'settled': 2}
    assert list(live_codes) == [code[v.status] for _, v in hist]


def test_silent_topics_and_diagnostics():
    clock = FakeClock()
    mon = Monitor(clock=clock)
    _feed(mon, 0, 100, clock)
    clock.now += 5.0                                    # nothing for 5 s (wall time)
    silent = mon.silent_topics()
    assert set(silent) == set(fake_run.messages(0)) - {itf.TOPIC_GYRO}    # (the monitor does not read the gyro)
    assert all(4.9 < a < 5.1 for topic, a in silent.items() if topic != itf.TOPIC_DIAGNOSTICS)
    mon.feed(itf.TOPIC_DIAGNOSTICS, {'header': itf.header(0), 'status': [
        {'level': b'\x01', 'name': 'ekf_node: filter', 'message': 'no data on /vehicle/steer', 'hardware_id': '',
         'values': [{'key': 'sensor_timeouts', 'value': '/vehicle/steer'}, {'key': 'sync_timeouts', 'value': '3'},
                    {'key': 'sensors_stale', 'value': '/vehicle/steer, /vehicle/gyro'},
                    {'key': 'timeout: gps', 'value': '0.8 s'}, {'key': 'rejected', 'value': '3'}]}]})
    s = mon.snapshot()
    assert s.health == 'WARN'
    # (sync_timeouts is a counter; a topic listed under two keys counts once)
    assert s.timeouts == ['/vehicle/steer', '/vehicle/gyro', 'timeout: gps: 0.8 s']
    never = Monitor(clock=clock)
    clock.now += 2.0
    assert set(never.silent_topics()) == {itf.TOPIC_PARAMETERS, itf.TOPIC_STATE, itf.TOPIC_TYRE_LOADS,
                                          itf.TOPIC_INNOVATIONS}


def test_excitation_falls_back_to_the_innovations_measured_values():
    mon = Monitor()
    for k in range(600):
        msgs = fake_run.messages(k)
        for topic in (itf.TOPIC_PARAMETERS, itf.TOPIC_STATE, itf.TOPIC_INNOVATIONS):
            mon.feed(topic, msgs[topic])
    s = mon.snapshot()
    assert s.excitation.lateral_rms > 2.0 and math.isnan(s.excitation.steer_rms)
    assert s.excitation.speed_mean == pytest.approx(18.0, abs=0.2)      # from the estimated u


def test_straight_driving_is_not_excited():
    mon = Monitor()
    _feed(mon, 0, 1000, excited=False)
    assert {v.status for v in mon.verdicts.values()} == {'not-excited'}


def test_decimating_buffer_stays_bounded_over_30_minutes_at_50_hz():
    buf = DecimatingBuffer(('t', 'x'), capacity=2000)
    n = 30 * 60 * 50
    cursor, seen, resets = None, 0, 0
    for k in range(n):
        buf.append((k * 0.02, math.sin(k * 0.001)))
        if k % 500 == 0:                                 # a reader every 10 s
            rows, cursor, reset = buf.since(cursor)
            resets += reset
            seen = rows.shape[0] if reset else seen + rows.shape[0]
            assert seen == len(buf)
    assert buf.stride == 64 and 1000 <= len(buf) <= 2000
    a = buf.array()
    assert a[0, 0] == 0.0 and np.all(np.diff(a[:, 0]) > 0)
    assert np.allclose(np.diff(a[:, 0]), 64 * 0.02)          # evenly decimated over the whole run
    assert n * 0.02 - a[-1, 0] < 64 * 0.02
    assert resets == 7                                      # first read + 6 compactions
    rows, cursor2, reset = buf.since(cursor)
    assert not reset


def test_time_window_trims_and_restarts_on_a_time_jump():
    w = TimeWindow(1.0)
    for k in range(200):
        w.append(k * 0.02, k)
    a = w.arrays(2)
    assert a[0, 0] >= 2.98 - 1.0 and a[-1, 0] == pytest.approx(3.98)
    w.append(0.5, 1)
    assert len(w) == 1


def test_history_points_bound_the_plotted_series():
    mon = Monitor(MonitorSettings(history_points=100))
    _feed(mon, 0, 1000)
    assert all(len(b) <= 100 for b in mon.buffers.values())
    assert mon.keys() == ['input:steer', 'input:lateral_accel', 'truth', 'state', 'param', 'verdict', 'load',
                          'innov']      # one table per topic, in the order of the first messages
    assert mon.buffers['param'].columns == ('t', 'value:h', 'std:h', 'lower:h', 'upper:h',
                                            'value:b', 'std:b', 'lower:b', 'upper:b')
    assert mon.buffers['innov'].columns[:5] == ('t', 'nis', 'dof', 'inn:ax_front', 'std:ax_front')


def test_a_table_starts_over_when_its_names_change():
    from vehicle_estimator.monitor.buffers import Cursor
    mon = Monitor()
    _feed(mon, 0, 100)
    _, cursor, reset = mon.read('param', None)
    assert reset
    msg = fake_run.messages(100)[itf.TOPIC_PARAMETERS]
    msg['parameters'].append({'name': 'm', 'value': 830.0, 'std': 50.0, 'lower': 0.0, 'upper': math.inf})
    mon.feed(itf.TOPIC_PARAMETERS, msg)
    cols, cursor2, reset = mon.read('param', cursor)
    assert reset and list(cols) == ['t', 'value:h', 'std:h', 'lower:h', 'upper:h', 'value:b', 'std:b', 'lower:b',
                                    'upper:b', 'value:m', 'std:m', 'lower:m', 'upper:m']
    assert len(cols['t']) == 1 and isinstance(cursor2, Cursor)
    assert cols['lower:m'][0] == 0.0 and math.isnan(cols['upper:m'][0])      # +inf: unbounded, stored as NaN
    assert mon.snapshot().parameters[-1].name == 'm'


def test_terminal_lines_and_rich_view(run30):
    from vehicle_estimator.monitor.terminal import TerminalView, lines, renderable
    mon, _ = run30
    s = mon.snapshot()
    out = lines(s, 10.0)
    b = next(line for line in out if ' b ' in line)
    assert re.search(r't=\s+30\.00 s  b\s+1\.\d+ \+-\s*0\.1\d+ \(2 sigma\)  change/10s\s+[+-]\d\.\d+  settled: rsd', b), b
    assert any('mean NIS' in line and 'inside' in line for line in out)
    assert any('sensors timing out: none' in line for line in out)
    # plain lines when not a TTY
    buf = io.StringIO()
    view = TerminalView(mon, stream=buf)
    assert not view.live
    view.print_lines()
    assert 'settled' in buf.getvalue() and '\x1b[' not in buf.getvalue()
    # the rich table on a (forced) terminal
    from rich.console import Console
    con = Console(file=io.StringIO(), force_terminal=True, width=160)
    con.print(renderable(s, 10.0))
    text = con.file.getvalue()
    assert 'parameter adaptation' in text and 'settled' in text and '\x1b[' in text
    assert lines(Monitor().snapshot(), 10.0)[0].startswith('waiting for estimator messages')


def test_report_is_self_contained(tmp_path, run30):
    from vehicle_estimator.monitor.report import write_html
    mon, _ = run30
    path = write_html(mon.series(), tmp_path / 'r' / 'report.html', title='test <run>')
    html = path.read_text()
    assert 'series:param:b' in html and 'series:innov:nis' in html and 'series:truth:v' in html
    assert 'series:truth:fz_front_left' in html and 'series:input:steer' in html
    assert 'test &lt;run&gt;' in html
    assert not re.search(r'<(script|link)[^>]+(src|href)=["\']?(https?:)?//', html), 'loads something from outside'
    assert 'cdn.bokeh.org' not in html
    assert 'Bokeh' in html and len(html) < 8_000_000


def test_report_from_plain_arrays_computes_the_verdicts(tmp_path):
    from vehicle_estimator.monitor.report import verdicts_of, write_html
    from . import histories as H
    t, v, s, inputs = H.drifting()
    t2, v2, s2, _ = H.converging()
    series = {'parameters': {'drifting': {'t': t, 'value': v, 'std': s}, 'b': {'t': t2, 'value': v2, 'std': s2}},
              'truth': {'b': 1.1},
              'inputs': {'steer': {'t': inputs['steer'][0], 'value': inputs['steer'][1]},
                         'lateral_accel': {'t': inputs['lateral'][0], 'value': inputs['lateral'][1]}},
              'nis': {'t': t, 'nis': np.full(t.size, 4.0), 'dof': 4}}
    verdicts = verdicts_of(series)
    assert verdicts['drifting'][0] == SETTLING and 'drift' in verdicts['drifting'][1]
    assert verdicts['b'][0] == SETTLED
    html = write_html(series, tmp_path / 'plain.html', max_points=500).read_text()
    assert 'series:param:drifting' in html and '(true 1.1)' in html and '&gt;settling&lt;' in html


def test_series_from_messages_matches_the_live_monitor():
    pairs = [(topic, msg) for k in range(300) for topic, msg in fake_run.messages(k).items()]
    series = series_from_messages(pairs)
    assert set(series['parameters']) == {'b', 'h'}
    assert len(series['parameters']['b']['t']) == 300
    assert series['verdicts'].keys() == {'b', 'h'}
