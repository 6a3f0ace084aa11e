"""The dashboard and the terminal monitor against a running simulator and EKF node (issue 7).

One module-wide live run on loopback in this module's ROS domain: ``dashboard --port 0`` and
``monitor --lines`` start first, then ``ekf_node`` and ``sim_node`` (CoG-identification scenario,
real time at 50 Hz); the simulator publishes only once the EKF node and both monitors have
matched its topics (``min_ground_truth_subscribers:=2``). Then

- headless Chromium (Debian's, fresh user-data-dir, DevTools on 127.0.0.1) opens the dashboard:
  every plot exists and is drawn, every series holds points, new points arrive in the browser's
  data sources without a reload, all requests went to the dashboard on 127.0.0.1; each parameter
  has its 1-sigma plot on a log axis, its bounds drawn (from the message's lower/upper) and its
  2-sigma band clipped to them; every sensor has its own innovation chart; no legend lies over a
  plot area; a screenshot goes to the test's tmp dir and out/test-artifacts/monitor/dashboard.png;
- the terminal monitor's line output shows each adapted parameter with its verdict and the
  filter status; its Foxglove server (``--foxglove 0``, when foxglove-sdk is installed) sends
  the live estimate and the verdict to a client on loopback;
- once sim_node stops, the monitor says "run ended (no data for N s)" instead of the EKF node's
  stale ERROR and the list of silent topics;
- SIGTERM stops everything cleanly and the dashboard writes its report (--report).
No fixed sleeps: every wait is for a condition, with a deadline.
"""
import importlib.util
import json
import pathlib
import re
import shutil
import sys
import time

import pytest
import yaml

from vehicle_estimator.nodes import launch

from . import browser
from .foxglove_client import Client as FoxgloveClient
from .procs import LineProcess

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning')]

REPO = pathlib.Path(__file__).resolve().parents[2]
BIN = pathlib.Path(sys.prefix) / 'bin'
ARTIFACTS = REPO / 'out' / 'test-artifacts' / 'monitor'
STATES = ('u', 'v', 'p', 'r', 'roll', 'sideslip')
WHEELS = ('front_left', 'front_right', 'rear_left', 'rear_right')
SENSORS = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')          # config/estimator.yaml
# the dashboard's tables (one per topic) and the plotted columns each must hold
EXPECTED = {
    'param': [f'{c}:{p}' for p in ('b', 'h') for c in ('value', 'lo', 'hi', 'std', 'rsdlim', 'lower', 'upper')],
    'state': [f'{c}:{s}' for s in STATES for c in ('value', 'lo', 'hi')],
    'truth': [f'value:{s}' for s in STATES] + [f'fz:{w}' for w in WHEELS],
    'load': [f'{c}:{w}' for w in WHEELS for c in ('value', 'lo', 'hi')],
    'innov': ['nis', 'upper', 'dof'] + [f'z:{s}' for s in SENSORS],
    'input:steer': ['value:steer'],
    'input:lateral_accel': ['value:lateral_accel'],
}
START_TIMEOUT = 60.0   # s: node start-up + discovery (~0.1 s or ~2.6 s) + first samples, on a loaded machine
BOUNDS = {'h': (0.0, 1.5), 'b': (0.05, 2.4)}                      # config/estimator.yaml adapt
FOXGLOVE = importlib.util.find_spec('foxglove') is not None         # the optional foxglove-sdk
UPDATE_PERIOD = 1.5    # s between the dashboard's pushes to the page (shipped: 0.5)


def _exe(name):
    path = BIN / name
    if not path.exists():
        pytest.fail(f'{path} missing: run `make test` (it installs the console scripts into .venv/bin)')
    return str(path)


@pytest.fixture(scope='module')
def live(ros_env, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('live')
    # the shipped settings, but pushing new points every 1.5 s instead of 0.5 s: a page redraws all
    # its figures at each push, and headless Chromium's software rendering on a loaded 2-core machine
    # then answers DevTools calls in ~10 s instead of ~3 s
    settings = yaml.safe_load((REPO / 'config' / 'monitor.yaml').read_text())
    settings['dashboard']['update_period'] = UPDATE_PERIOD
    (tmp / 'monitor.yaml').write_text(yaml.safe_dump(settings))
    procs = {}
    try:
        procs['dashboard'] = LineProcess([_exe('dashboard'), '--port', '0', '--config', str(tmp / 'monitor.yaml'),
                                          '--source-config',
                                          'config/source_vehicle.yaml', '--report', str(tmp / 'report.html')],
                                         ros_env, cwd=REPO)
        procs['monitor'] = LineProcess([_exe('monitor'), '--lines', '--interval', '1']
                                       + (['--foxglove', '0'] if FOXGLOVE else []), ros_env, cwd=REPO)
        line = procs['dashboard'].wait_for_line(r'dashboard: serving http://127\.0\.0\.1:\d+/', 30)
        assert line, f'dashboard did not start:\n{procs["dashboard"].output()}'
        url = re.search(r'http://127\.0\.0\.1:\d+/', line).group(0)
        foxglove_url = None
        if FOXGLOVE:
            line = procs['monitor'].wait_for_line(r'^monitor: Foxglove server on ws://127\.0\.0\.1:\d+ ', 30)
            assert line, f'the Foxglove server did not start:\n{procs["monitor"].output()}'
            foxglove_url = re.search(r'ws://127\.0\.0\.1:\d+', line).group(0)
        procs['ekf'] = launch.NodeProcess('ekf_node', ros_env, ['--params-file', 'config/ekf_node.yaml'],
                                          log=tmp / 'ekf_node.log', cwd=REPO)
        procs['sim'] = launch.NodeProcess(
            'sim_node', ros_env, ['--params-file', 'config/sim_node.yaml', '-p', 'duration:=300.0',
                                  '-p', 'min_ground_truth_subscribers:=2', '-p', 'match_timeout:=0.0'],
            log=tmp / 'sim_node.log', cwd=REPO)
        # the run is on once the terminal monitor prints estimates (then the page opens on a running run)
        flowing = procs['monitor'].wait_for_line(r'^t=\s*\d+\.\d+ s  b ', START_TIMEOUT)
        assert flowing, (f'no estimates within {START_TIMEOUT} s:\nmonitor:\n{procs["monitor"].output()}\n'
                         f'sim_node:\n{procs["sim"].output()}\nekf_node:\n{procs["ekf"].output()}')
        yield {'url': url, 'procs': procs, 'tmp': tmp, 'foxglove': foxglove_url}
    finally:
        for name in ('sim', 'ekf', 'dashboard', 'monitor'):
            if name in procs:
                procs[name].stop()


@pytest.fixture
def chromium(tmp_path):
    if not browser.available():
        pytest.skip(f'{browser.CHROMIUM} is missing and `make test` could not install it (`make browser` needs '
                    'root and apt-get, as on CI): the browser test of the dashboard did not run')
    b = browser.Chromium(tmp_path / 'chromium-profile')
    yield b
    b.close()


SERIES_JS = """(() => {
  const d = window.Bokeh && Bokeh.documents && Bokeh.documents[0];
  if (!d) return null;
  const out = {};
  for (const m of d._all_models.values())
    if (m.name && m.name.startsWith('series:')) {
      const t = m.data.t, n = t.length, last = {};
      for (const [c, v] of Object.entries(m.data)) last[c] = n ? v[n - 1] : null;
      out[m.name.slice(7)] = {n: n, t_last: n ? t[n - 1] : null, last: last};
    }
  return out;
})()"""

PLOTS_JS = """(() => {
  const d = Bokeh.documents[0];
  const names = [];
  for (const m of d._all_models.values())
    if (m.name && m.name.startsWith('figure:')) names.push(m.name.slice(7));
  const canvases = [];
  const walk = (root) => {
    for (const c of root.querySelectorAll('canvas')) canvases.push([c.width, c.height]);
    for (const el of root.querySelectorAll('*')) if (el.shadowRoot) walk(el.shadowRoot);
  };
  walk(document);
  return {figures: names.sort(), canvases: canvases};
})()"""


def test_foxglove_server_sends_the_live_estimate_and_verdict(live):
    if not FOXGLOVE:
        pytest.skip('the optional package foxglove-sdk is not installed: monitor --foxglove not tested')
    client = FoxgloveClient(live['foxglove'], timeout=START_TIMEOUT)
    try:
        client.connect(want_topics=['/estimator/parameters', '/monitor/verdict', '/estimator/state'])
        client.subscribe(['/estimator/parameters', '/monitor/verdict', '/estimator/state'])
        # the node's health is WARN until its first samples are through ('waiting for inputs'): wait
        # for a verdict that says OK, as a user watching the run would
        got = client.messages(lambda out: {t for t, _, _ in out} >= {'/estimator/parameters', '/monitor/verdict',
                                                                     '/estimator/state'}
                              and out[-1][0] == '/monitor/verdict' and out[-1][2].get('health') == 'OK')
    except (TimeoutError, ConnectionError) as exc:
        pytest.fail(f'{exc!r}: {client.describe()}\nmonitor:\n{live["procs"]["monitor"].output()}')
    finally:
        client.close()
    last = {t: (ts, m) for t, ts, m in got}
    ts, params = last['/estimator/parameters']
    assert ts == params['header']['stamp']['sec'] * 10**9 + params['header']['stamp']['nanosec']
    assert {p['name']: (p['lower'], p['upper']) for p in params['parameters']} == BOUNDS
    assert all(p['std'] > 0 for p in params['parameters'])
    _, verdict = last['/monitor/verdict']
    assert verdict['state'] == 'running' and verdict['health'] == 'OK', verdict
    assert {p['name'] for p in verdict['parameters']} == set(BOUNDS)
    assert all(p['verdict'] in ('settled', 'settling', 'not-excited') for p in verdict['parameters'])
    assert 15.0 < last['/estimator/state'][1]['u'] < 20.0


FIGURES_JS = """(() => {
  const d = Bokeh.documents[0], out = {};
  for (const m of d._all_models.values())
    if (m.name && m.name.startsWith('figure:')) {
      const kinds = (side) => m[side].map(a => a.type);
      out[m.name.slice(7)] = {
        y_scale: m.y_scale.type, center: kinds('center'), right: kinds('right'),
        legend: m.right.filter(a => a.type.endsWith('Legend')).flatMap(a => a.items.map(i => i.label.value)),
        renderers: m.renderers.filter(r => r.name).map(r => [r.name, r.glyph.y.field]),
        boxes: m.center.filter(a => a.type.endsWith('BoxAnnotation')).map(a => [a.bottom, a.top])};
    }
  return out;
})()"""

BAND_JS = """((names) => {  // every point of each parameter's band against its bounds
  const d = Bokeh.documents[0];
  const src = [...d._all_models.values()].find(m => m.name === 'series:param');
  const out = {};
  for (const n of names) {
    const v = src.data['value:' + n], s = src.data['std:' + n], lo = src.data['lo:' + n], hi = src.data['hi:' + n];
    const lower = src.data['lower:' + n], upper = src.data['upper:' + n];
    let needs = 0, clipped = 0, below = 0, above = 0, bounds = new Set();
    for (let i = 0; i < v.length; i++) {
      if (v[i] - 2 * s[i] < lower[i]) { needs++; clipped += (Math.abs(lo[i] - lower[i]) < 1e-12); }
      if (lo[i] < lower[i] - 1e-12) below++;
      if (hi[i] > upper[i] + 1e-12) above++;
      bounds.add(lower[i] + ':' + upper[i]);
    }
    out[n] = {n: v.length, needs: needs, clipped: clipped, below: below, above: above, bounds: [...bounds],
              t_first: src.data.t[0],
              sigma_min: Math.min(...s), sigma_max: Math.max(...s)};
  }
  return out;
})"""


def test_dashboard_in_headless_chromium(live, chromium):
    dash = live['procs']['dashboard']
    page = chromium.page(timeout=120.0)
    try:
        page.call('Network.enable')
        page.call('Page.enable')
        page.call('Page.navigate', url=live['url'])
        want = json.dumps(EXPECTED)
        ready = page.wait_for(f"(() => {{ const s = {SERIES_JS}; const w = {want}; return s && Object.entries(w).every("
                              f"([k, cols]) => s[k] && s[k].n > 0 && cols.every(c => c in s[k].last)) ? s : null; }})()",
                              timeout=START_TIMEOUT)
        if not ready:
            got = page.evaluate(SERIES_JS)
            pytest.fail(f'not every series got points within {START_TIMEOUT} s: {got}\ndashboard:\n{dash.output()}\n'
                        f'sim_node:\n{live["procs"]["sim"].output()}\nekf_node:\n{live["procs"]["ekf"].output()}')
        first = page.evaluate(SERIES_JS)
        page.evaluate('window.__same_page = true')          # gone if the page reloaded

        # the plots exist and are drawn
        plots = page.evaluate(PLOTS_JS)
        expected_figures = {'param/b', 'param/h', 'sigma/b', 'sigma/h', 'nis', 'input/steer', 'input/lateral_accel'} | \
            {f'state/{s}' for s in STATES} | {f'load/{w}' for w in WHEELS} | {f'innov/{s}' for s in SENSORS}
        assert set(plots['figures']) == expected_figures, plots['figures']
        drawn = [c for c in plots['canvases'] if c[0] > 100 and c[1] > 100]
        assert len(drawn) >= len(expected_figures), plots['canvases']

        # new points arrive in the browser (no reload): every series grows and moves on in time
        def grown():
            now = page.evaluate(SERIES_JS)
            ok = all(now[k]['n'] > first[k]['n'] and now[k]['t_last'] >= first[k]['t_last'] + 1.0 for k in EXPECTED)
            return now if ok else None
        deadline = time.monotonic() + 30.0
        later = grown()
        while later is None and time.monotonic() < deadline:
            page.pump(0.25)
            later = grown()
        assert later is not None, f'no new points in the browser:\nbefore {first}\nafter {page.evaluate(SERIES_JS)}'
        assert page.evaluate('window.__same_page === true'), 'the page reloaded'

        # (one evaluation for all that follows: the busy page answers each in seconds on a loaded machine)
        checks = page.evaluate(f"({{figs: {FIGURES_JS}, band: {BAND_JS}({json.dumps(list(BOUNDS))}), "
                               "header: Bokeh.documents[0].get_model_by_name('header').text})")
        # each parameter: its 1-sigma on a log axis, its bounds drawn, its band clipped to them
        figs = checks['figs']
        for name, (lower, upper) in BOUNDS.items():
            est, sig = figs[f'param/{name}'], figs[f'sigma/{name}']
            assert sig['y_scale'].endswith('LogScale') and est['y_scale'].endswith('LinearScale'), (est, sig)
            assert [f'sigma:{name}', f'std:{name}'] in sig['renderers'], sig
            assert {'1-sigma', 'settled below: 15 % of |estimate|'} == set(sig['legend']), sig
            assert [f'bound:{name}:lower', f'lower:{name}'] in est['renderers'], est
            assert [f'bound:{name}:upper', f'upper:{name}'] in est['renderers'], est
            assert {'estimate', 'bounds', 'truth'} == set(est['legend']), est
        band = checks['band']
        for name, (lower, upper) in BOUNDS.items():
            b = band[name]
            assert b['bounds'] == [f'{lower:g}:{upper:g}'], b          # from /estimator/parameters lower/upper
            assert b['below'] == 0 and b['above'] == 0, b              # the band never leaves the bounds
            assert b['sigma_max'] / b['sigma_min'] > 2, b               # sigma shrank: the log plot shows it
            assert b['clipped'] == b['needs'], b                       # clipped exactly where 2 sigma crosses
        # b starts at 0.2 with 1-sigma 0.5: its unclipped band reaches -0.8, below its bound 0.05, for the
        # first ~0.9 s (h's never reaches 0); the page has them unless it missed the run's first second
        if band['b']['t_first'] < 0.5:
            assert band['b']['needs'] > 0, band
        # one innovation chart per sensor, normalised, with its +-2 band; no legend over any plot area
        for sensor in SENSORS:
            f = figs[f'innov/{sensor}']
            assert f['renderers'] == [[f'innovation:{sensor}', f'z:{sensor}']] and f['boxes'] == [[-2, 2]], f
        for name, f in figs.items():
            assert not [k for k in f['center'] if k.endswith('Legend')], (name, f['center'])
            if name.startswith(('param/', 'sigma/', 'state/', 'load/')):
                assert [k for k in f['right'] if k.endswith('Legend')], (name, f['right'])

        # plausible values reached the page: the true speed of the scenario, the bounds of b
        assert 15.0 < later['truth']['last']['value:u'] < 20.0
        assert 0.05 <= later['param']['last']['value:b'] <= 2.4
        assert later['innov']['last']['dof'] == 4
        header = checks['header']
        for name in ('b', 'h'):
            assert re.search(rf'data-param="{name}"[^>]*>(settled|settling|not-excited)', header), header
        assert 'filter health OK' in header and 'update rate' in header, header
        assert 'class="run-state" data-state="running"' in header, header

        # everything came from the dashboard on loopback
        urls = page.requested_urls()
        base = live['url']
        ws = base.replace('http://', 'ws://')
        outside = [u for u in urls if not (u.startswith(base) or u.startswith(ws) or u.startswith('data:'))]
        assert not outside, outside
        assert any(u.startswith(ws) for u in urls), urls           # the live updates' websocket
        assert any('/static/js/bokeh' in u for u in urls), urls     # BokehJS from this server

        shot = page.screenshot(live['tmp'] / 'dashboard.png')
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, ARTIFACTS / 'dashboard.png')
        assert (ARTIFACTS / 'dashboard.png').stat().st_size > 50_000
    finally:
        page.close()


def test_terminal_monitor_lines(live):
    mon = live['procs']['monitor']
    rows = {}
    for name in ('b', 'h'):
        rows[name] = mon.wait_for_line(
            rf'^t=\s*\d+\.\d+ s  {name}\s+-?\d+\.\d+ \+-\s*\d+\.\d+ \(2 sigma\)  change/10s\s+\S+  '
            r'(settled|settling|not-excited)', START_TIMEOUT)
        assert rows[name], f'no line for {name}:\n{mon.output()}'
    status = mon.wait_for_line(r'filter health OK; update rate (4[5-9]|5[0-5])\.\d Hz', START_TIMEOUT)
    assert status, mon.output()
    assert mon.wait_for_line(r'mean NIS \d+\.\d+ \(dof 4\.0; 95 % band', 10), mon.output()
    assert mon.wait_for_line(r'excitation over 10 s: RMS a_y \d', 10), mon.output()
    assert mon.wait_for_line(r'sensors timing out: none; silent topics: none', 10), mon.output()


def test_run_ended_instead_of_error(live):
    """sim_node stops; the EKF node runs on and reports its inputs stale (ERROR after its
    stale_timeout, 2 s); the monitor says the run ended instead."""
    procs = live['procs']
    mon = procs['monitor']
    start = len(mon.lines)
    assert procs['sim'].stop() == 0, procs['sim'].output()
    line = mon.wait_for_line(r'run ended \(no data for ([5-9]|\d\d+)\.\d s\)', 30, start=start)
    assert line, mon.output()
    assert re.search(r'run ended \(no data for \d+\.\d s\); filter health while running OK', line), line
    i = mon.lines.index(line, start)
    assert mon.wait_for_line('sensors timing out while running: none', 10, start=i), mon.output()
    block = mon.lines[i - 2:i + 4]          # one update: the two parameters, then the status lines
    assert {x.split(' s  ', 1)[1].split()[0] for x in block[:2]} == {'b', 'h'}, block
    assert block[-1].endswith('sensors timing out while running: none'), block
    assert not [x for x in block if 'ERROR' in x or 'silent topics' in x], block


def test_everything_stops_cleanly_and_the_report_is_written(live):
    procs = live['procs']
    assert procs['sim'].stop() == 0, procs['sim'].output()
    assert procs['ekf'].stop() == 0, procs['ekf'].output()
    dash, mon = procs['dashboard'], procs['monitor']
    assert dash.stop() == 0, dash.output()
    assert mon.stop() == 0, mon.output()
    assert dash.wait_for_line(r'^dashboard: stopped$', 5), dash.output()
    report = live['tmp'] / 'report.html'
    assert dash.wait_for_line(rf'^report: {re.escape(str(report))}$', 5), dash.output()
    html = report.read_text()
    assert 'series:param:b' in html and 'series:truth:v' in html and '(true 1.1)' in html
    assert not re.search(r'<(script|link)[^>]+(src|href)=["\']?(https?:)?//', html)
    shutil.copy(report, ARTIFACTS / 'report.html') if ARTIFACTS.exists() else None
