"""The dashboard and the terminal monitor against a running simulator and EKF node (issue 7).

One module-wide live run on loopback in this module's ROS domain: ``dashboard --port 0`` and
``monitor --lines`` start first, then ``ekf_node`` and ``sim_node`` (CoG-identification scenario,
real time at 50 Hz); the simulator publishes only once the EKF node and both monitors have
matched its topics (``min_ground_truth_subscribers:=2``). Then

- headless Chromium (Debian's, fresh user-data-dir, DevTools on 127.0.0.1) opens the dashboard:
  every plot exists and is drawn, every series holds points, new points arrive in the browser's
  data sources without a reload, all requests went to the dashboard on 127.0.0.1; a screenshot
  goes to out/test-artifacts/monitor/dashboard.png;
- the terminal monitor's line output shows each adapted parameter with its verdict and the
  filter status;
- SIGTERM stops everything cleanly and the dashboard writes its report (--report).
No fixed sleeps: every wait is for a condition, with a deadline.
"""
import json
import pathlib
import re
import shutil
import sys
import time

import pytest

from vehicle_estimator.nodes import launch

from . import browser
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
    'param': ['value:b', 'lo:b', 'hi:b', 'value:h', 'lo:h', 'hi:h'],
    'state': [f'{c}:{s}' for s in STATES for c in ('value', 'lo', 'hi')],
    'truth': [f'value:{s}' for s in STATES] + [f'fz:{w}' for w in WHEELS],
    'load': [f'{c}:{w}' for w in WHEELS for c in ('value', 'lo', 'hi')],
    'innov': ['nis', 'upper', 'dof'] + [f'z:{s}' for s in SENSORS],
    'input:steer': ['value:steer'],
    'input:lateral_accel': ['value:lateral_accel'],
}
START_TIMEOUT = 60.0   # s: node start-up + discovery (~0.1 s or ~2.6 s) + first samples, on a loaded machine


def _exe(name):
    path = BIN / name
    if not path.exists():
        pytest.fail(f'{path} missing: run `make test` (it installs the console scripts into .venv/bin)')
    return str(path)


@pytest.fixture(scope='module')
def live(ros_env, tmp_path_factory):
    tmp = tmp_path_factory.mktemp('live')
    procs = {}
    try:
        procs['dashboard'] = LineProcess([_exe('dashboard'), '--port', '0', '--source-config',
                                          'config/source_vehicle.yaml', '--report', str(tmp / 'report.html')],
                                         ros_env, cwd=REPO)
        procs['monitor'] = LineProcess([_exe('monitor'), '--lines', '--interval', '1'], ros_env, cwd=REPO)
        line = procs['dashboard'].wait_for_line(r'dashboard: serving http://127\.0\.0\.1:\d+/', 30)
        assert line, f'dashboard did not start:\n{procs["dashboard"].output()}'
        url = re.search(r'http://127\.0\.0\.1:\d+/', line).group(0)
        procs['ekf'] = launch.NodeProcess('ekf_node', ros_env, ['--params-file', 'config/ekf_node.yaml'],
                                          log=tmp / 'ekf_node.log', cwd=REPO)
        procs['sim'] = launch.NodeProcess(
            'sim_node', ros_env, ['--params-file', 'config/sim_node.yaml', '-p', 'duration:=120.0',
                                  '-p', 'min_ground_truth_subscribers:=2', '-p', 'match_timeout:=0.0'],
            log=tmp / 'sim_node.log', cwd=REPO)
        # the run is on once the terminal monitor prints estimates (then the page opens on a running run)
        flowing = procs['monitor'].wait_for_line(r'^t=\s*\d+\.\d+ s  b ', START_TIMEOUT)
        assert flowing, (f'no estimates within {START_TIMEOUT} s:\nmonitor:\n{procs["monitor"].output()}\n'
                         f'sim_node:\n{procs["sim"].output()}\nekf_node:\n{procs["ekf"].output()}')
        yield {'url': url, 'procs': procs, 'tmp': tmp}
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


def test_dashboard_in_headless_chromium(live, chromium):
    dash = live['procs']['dashboard']
    page = chromium.page()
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
        expected_figures = {'param/b', 'param/h', 'nis', 'innov', 'input/steer', 'input/lateral_accel'} | \
            {f'state/{s}' for s in STATES} | {f'load/{w}' for w in WHEELS}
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

        # plausible values reached the page: the true speed of the scenario, the bounds of b
        assert 15.0 < later['truth']['last']['value:u'] < 20.0
        assert 0.05 <= later['param']['last']['value:b'] <= 2.4
        assert later['innov']['last']['dof'] == 4
        header = page.evaluate("Bokeh.documents[0].get_model_by_name('header').text")
        for name in ('b', 'h'):
            assert re.search(rf'data-param="{name}"[^>]*>(settled|settling|not-excited)', header), header
        assert 'filter health OK' in header and 'update rate' in header, header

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
