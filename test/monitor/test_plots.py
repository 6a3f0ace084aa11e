"""The dashboard's figures without a browser (monitor/plots.py) and the "run ended" state of the
monitor (model, terminal lines, header): the 2-sigma band clipped to the bounds, the bounds drawn,
each parameter's 1-sigma on a log axis, one innovation figure per sensor, legends outside the plot
area. Fed with the fake run's messages; ROS-free."""
import math

import numpy as np
import pytest

from vehicle_estimator import interface as itf
from vehicle_estimator.monitor import Monitor, MonitorSettings
from vehicle_estimator.monitor.plots import PlotSet, header_html, source_columns
from vehicle_estimator.monitor.terminal import lines

from . import fake_run
from .fake_run import FakeClock, feed as _feed


@pytest.fixture(scope='module')
def plotted():
    mon = Monitor()
    _feed(mon, 0, 500)
    plots = PlotSet(truth={'b': 1.1}, rsd_max=lambda name: {'b': 0.15, 'h': 0.2}[name])
    for key in mon.keys():
        if key != 'verdict':
            plots.set(key, mon.read(key, None)[0])
    return mon, plots


def test_band_is_clipped_to_the_bounds():
    # h near its lower bound 0 with a large sigma: the band must not go below 0 (nor above 1.5)
    t = np.arange(5) * 0.02
    cols = {'t': t, 'value:h': np.array([0.05, 0.1, 0.7, 1.45, 0.3]), 'std:h': np.array([0.3, 0.3, 0.1, 0.2, 0.01]),
            'lower:h': np.zeros(5), 'upper:h': np.full(5, 1.5),
            'value:m': np.full(5, 800.0), 'std:m': np.full(5, 50.0), 'lower:m': np.full(5, np.nan),
            'upper:m': np.full(5, np.inf)}
    out = source_columns('param', cols)
    assert list(out['lo:h']) == pytest.approx([0.0, 0.0, 0.5, 1.05, 0.28])
    assert list(out['hi:h']) == pytest.approx([0.65, 0.7, 0.9, 1.5, 0.32])
    assert list(out['lower:h']) == [0.0] * 5 and list(out['upper:h']) == [1.5] * 5
    # an unbounded parameter: the band is the plain 2 sigma, its bounds NaN (nothing drawn)
    assert list(out['lo:m']) == [700.0] * 5 and list(out['hi:m']) == [900.0] * 5
    assert np.isnan(out['lower:m']).all() and np.isnan(out['upper:m']).all()
    # the 1-sigma and the settled threshold of the rule
    assert list(out['std:h']) == [0.3, 0.3, 0.1, 0.2, 0.01]
    assert list(out['rsdlim:h']) == pytest.approx(list(0.15 * np.array([0.05, 0.1, 0.7, 1.45, 0.3])))
    # other tables keep dropping std (the band is enough)
    assert 'std:u' not in source_columns('state', {'t': t, 'value:u': np.ones(5), 'std:u': np.ones(5)})


def test_fake_run_bands_stay_within_the_bounds(plotted):
    mon, plots = plotted
    data = plots.sources['param'].data
    raw_lo = data['value:b'] - 2 * data['std:b']
    assert raw_lo.min() < 0.05 - 0.5, 'the fake run should push the unclipped band of b far below its bound'
    for name, (lo, hi) in {'h': (0.0, 1.5), 'b': (0.05, 2.4)}.items():
        assert data[f'lo:{name}'].min() >= lo and data[f'hi:{name}'].max() <= hi
        assert data[f'lo:{name}'] == pytest.approx(np.maximum(data[f'value:{name}'] - 2 * data[f'std:{name}'], lo))
        assert (data[f'lower:{name}'] == lo).all() and (data[f'upper:{name}'] == hi).all()


def _renderers(fig):
    return {r.name: r for r in fig.renderers if r.name}


def test_parameter_figures_draw_bounds_and_sigma_on_a_log_axis(plotted):
    from bokeh.models import Legend, LogScale
    _, plots = plotted
    names = [n for n in plots.figures if n.startswith(('param/', 'sigma/'))]
    assert names == ['param/h', 'sigma/h', 'param/b', 'sigma/b']     # side by side, in message order
    grid = plots._grids['param'].children
    assert [[c.name for c in row.children] for row in grid] == [['figure:param/h', 'figure:sigma/h'],
                                                               ['figure:param/b', 'figure:sigma/b']]
    for n in ('h', 'b'):
        est, sig = plots.figures[f'param/{n}'], plots.figures[f'sigma/{n}']
        r = _renderers(est)
        assert {f'bound:{n}:lower', f'bound:{n}:upper'} <= set(r)
        assert r[f'bound:{n}:lower'].glyph.y == f'lower:{n}'
        assert isinstance(sig.y_scale, LogScale) and not isinstance(est.y_scale, LogScale)
        assert _renderers(sig)[f'sigma:{n}'].glyph.y == f'std:{n}'
        # legends to the right of the plot area, none inside it
        for fig in (est, sig):
            assert not [a for a in fig.center if isinstance(a, Legend)]
            legends = [a for a in fig.right if isinstance(a, Legend)]
            assert len(legends) == 1
        labels = [item.label.value for item in [a for a in est.right if isinstance(a, Legend)][0].items]
        assert set(labels) == ({'estimate', 'bounds', 'truth'} if n == 'b' else {'estimate', 'bounds'}), labels
        sig_labels = {item.label.value for item in [a for a in sig.right if isinstance(a, Legend)][0].items}
        assert sig_labels == {'1-sigma', f'settled below: {15 if n == "b" else 20:g} % of |estimate|'}


def test_one_innovation_figure_per_sensor(plotted):
    from bokeh.models import BoxAnnotation, Legend
    _, plots = plotted
    for s in fake_run.SENSORS:
        fig = plots.figures[f'innov/{s}']
        r = _renderers(fig)
        assert list(r) == [f'innovation:{s}'] and r[f'innovation:{s}'].glyph.y == f'z:{s}'
        boxes = [a for a in fig.center if isinstance(a, BoxAnnotation)]
        assert len(boxes) == 1 and (boxes[0].bottom, boxes[0].top) == (-2, 2)
    assert 'innov' not in plots.figures and 'nis' in plots.figures
    cells = [c.name for row in plots._grids['innov'].children for c in row.children]
    assert cells == [f'figure:innov/{s}' for s in fake_run.SENSORS] + ['figure:nis']      # NIS last
    for name, fig in plots.figures.items():          # no legend over any plot area
        assert not [a for a in fig.center if isinstance(a, Legend)], name


def test_run_ended_instead_of_error():
    clock = FakeClock()
    mon = Monitor(MonitorSettings(topic_timeout=1.0), clock=clock)
    _feed(mon, 0, 500, clock)
    s = mon.snapshot()
    assert s.state == 'running' and not s.run_ended
    assert 'data-state="running"' in header_html(s, 10.0)
    # the run stops; the EKF node goes on reporting its inputs stale (ERROR) and lists them
    clock.now += 0.5
    assert mon.snapshot().state == 'running'              # within topic_timeout
    clock.now += 4.0
    mon.feed(itf.TOPIC_DIAGNOSTICS, {'header': itf.header(0), 'status': [{
        'level': 2, 'name': 'ekf_node: filter', 'message': 'stale: no sample processed for 4.4 s', 'hardware_id': '',
        'values': [{'key': 'sensor_timeouts', 'value': ', '.join(itf.INPUT_TOPICS)}]}]}, received=clock.now)
    s = mon.snapshot()
    assert s.state == 'ended' and s.ended == pytest.approx(4.5, abs=0.05)
    assert s.health == 'ERROR' and s.health_running == 'OK' and s.timeouts_running == []
    out = lines(s, 10.0)
    status = [line for line in out if 'run ended' in line]
    assert len(status) == 1 and 'run ended (no data for 4.5 s); filter health while running OK' in status[0], out
    text = '\n'.join(out)
    assert 'ERROR' not in text and 'silent topics' not in text and '/vehicle/steer' not in text, text
    head = header_html(s, 10.0)
    assert 'data-state="ended"' in head and 'run ended (no data for 4.5 s)' in head
    assert 'ERROR' not in head and 'silent topics' not in head
    # data again (a bag played once more): running, and the ERROR seen meanwhile is not hidden
    _feed(mon, 501, 510, clock)                          # (k = 500 would bring an OK diagnostic)
    s = mon.snapshot()
    assert s.state == 'running' and s.health == 'ERROR' and 'filter health ERROR' in '\n'.join(lines(s, 10.0))


def test_a_warning_while_running_stays_visible_after_the_end():
    clock = FakeClock()
    mon = Monitor(clock=clock)
    _feed(mon, 0, 100, clock)
    mon.feed(itf.TOPIC_DIAGNOSTICS, {'header': itf.header(0), 'status': [{
        'level': 1, 'name': 'ekf_node: filter', 'message': 'no data on /vehicle/steer', 'hardware_id': '',
        'values': [{'key': 'sensor_timeouts', 'value': '/vehicle/steer'}]}]})
    _feed(mon, 101, 110, clock)                          # (data went on after that diagnostic)
    clock.now += 5.0
    s = mon.snapshot()
    assert s.run_ended and s.health_running == 'WARN' and s.timeouts_running == ['/vehicle/steer']
    assert any('sensors timing out while running: /vehicle/steer' in line for line in lines(s, 10.0))
    assert math.isnan(Monitor().snapshot().ended) and Monitor().snapshot().state == 'waiting'
