"""The dashboard refuses requests that name another host (DNS rebinding) or come from another origin.

One DashboardServer on 127.0.0.1, port 0, over a small Monitor (a few seconds of the fake run), in
a thread of this process; raw HTTP requests (http.client) and websocket upgrades (a raw request on
a socket, and tornado's websocket client for a full Bokeh handshake) on loopback. A page opened
through a rebound name (Host ``evil.example:PORT``) is same-origin for the browser, so Tornado's
own origin check passes it (Origin equals Host, or ``Sec-Fetch-Site: same-origin``): the server
must refuse it by the Host header, on every route, without a session token in the answer.
"""
import asyncio
import http.client
import json
import os
import re
import socket
import threading

import pytest

from vehicle_estimator.monitor import Monitor
from vehicle_estimator.monitor.dashboard import DashboardServer

from . import fake_run

pytestmark = pytest.mark.filterwarnings('ignore::DeprecationWarning')

EXTRA = 'tunnel.example:8080'      # an allow_origins extra (e.g. an SSH tunnel's address)
TIMEOUT = 10.0                     # s, any single exchange


@pytest.fixture(scope='module')
def port():
    mon = Monitor()
    for k in range(200):
        for topic, msg in fake_run.messages(k).items():
            mon.feed(topic, msg)
    saved = os.environ.get('BOKEH_RESOURCES')
    ready, stop, box = threading.Event(), threading.Event(), {}

    def serve():
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            box['server'] = server = DashboardServer(mon, '127.0.0.1', 0, update_period=0.2, allow_origins=[EXTRA])
        except BaseException as exc:    # noqa: BLE001 (reported by the fixture)
            box['error'] = exc
            ready.set()
            return
        ready.set()
        try:
            server.run(stop)
        finally:
            server.close()
            loop.close()

    thread = threading.Thread(target=serve, name='dashboard', daemon=True)
    thread.start()
    assert ready.wait(TIMEOUT), 'the dashboard did not start'
    if 'error' in box:
        raise box['error']
    try:
        yield box['server'].port
    finally:
        stop.set()
        thread.join(TIMEOUT)
        if saved is None:
            os.environ.pop('BOKEH_RESOURCES', None)
        else:
            os.environ['BOKEH_RESOURCES'] = saved


def get(port, path='/', **headers):
    conn = http.client.HTTPConnection('127.0.0.1', port, timeout=TIMEOUT)
    try:
        conn.request('GET', path, headers={k.replace('_', '-'): v for k, v in headers.items()})
        resp = conn.getresponse()
        return resp.status, resp.getheader('Content-Type', ''), resp.read().decode('utf-8', 'replace')
    finally:
        conn.close()


def token_of(page):
    m = re.search(r'"token":\s*"([^"]+)"', page) or re.search(r'token&quot;:\s*&quot;([^&]+)&quot;', page)
    assert m, page[:2000]
    return m.group(1)


def upgrade(port, host, origin=None, token='x', extra=()):
    """A raw websocket upgrade of /ws; returns the status line's code and what came back."""
    lines = ['GET /ws HTTP/1.1', f'Host: {host}', 'Upgrade: websocket', 'Connection: Upgrade',
             'Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==', 'Sec-WebSocket-Version: 13',
             f'Sec-WebSocket-Protocol: bokeh, {token}', *extra]
    if origin is not None:
        lines.append(f'Origin: {origin}')
    with socket.create_connection(('127.0.0.1', port), timeout=TIMEOUT) as s:
        s.sendall(('\r\n'.join(lines) + '\r\n\r\n').encode())
        data = b''
        while b'\r\n\r\n' not in data:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
        head, _, body = data.partition(b'\r\n\r\n')
        if b'content-length' in head.lower():
            n = int(re.search(rb'(?i)content-length:\s*(\d+)', head).group(1))
            while len(body) < n:
                chunk = s.recv(65536)
                if not chunk:
                    break
                body += chunk
    status = int(head.split(b' ', 2)[1])
    return status, (head + b'\r\n\r\n' + body).decode('utf-8', 'replace')


def assert_refused(status, ctype, body, page):
    assert status == 403, (status, body[:500])
    assert ctype.startswith('text/plain'), ctype
    assert len(body) < 200, body
    assert 'token' not in body.lower() and 'bokeh' not in body.lower(), body
    assert token_of(page)[:20] not in body


@pytest.fixture(scope='module')
def page(port):
    status, ctype, body = get(port, Host=f'127.0.0.1:{port}')
    assert status == 200, body[:500]
    return body


def test_page_served_on_loopback_names(port, page):
    assert 'vehicle-estimator dashboard' in page
    token_of(page)
    status, ctype, body = get(port, Host=f'localhost:{port}', Origin=f'http://127.0.0.1:{port}')
    assert status == 200, body[:300]
    assert ctype.startswith('text/html') and 'vehicle-estimator dashboard' in body
    token_of(body)
    # the other allowed names, on a cheap route (a page costs a Bokeh session, ~1 s)
    for host in (f'LOCALHOST:{port}', f'[::1]:{port}', EXTRA):
        status, ctype, body = get(port, '/favicon.ico', Host=host, Origin=f'http://{host}')
        assert status == 200 and ctype.startswith('image/'), (host, status, ctype, body[:300])


@pytest.mark.parametrize('host', ['evil.example:{port}', 'evil.example', '127.0.0.1:1', 'localhost',
                                  '127.0.0.1.evil.example:{port}', 'tunnel.example:8081'])
def test_other_host_refused(port, page, host):
    assert_refused(*get(port, Host=host.format(port=port)), page)


@pytest.mark.parametrize('path', ['/', '/static/js/bokeh.min.js', '/autoload.js', '/metadata', '/no-such-page'])
def test_other_host_refused_on_every_route(port, page, path):
    status, _, body = get(port, path, Host=f'evil.example:{port}', Origin=f'http://evil.example:{port}',
                          Sec_Fetch_Site='same-origin')
    assert status == 403, (path, status, body[:300])
    assert len(body) < 200 and 'token' not in body.lower(), body
    if path == '/static/js/bokeh.min.js':      # the route exists: served to an allowed Host
        assert get(port, path, Host=f'127.0.0.1:{port}')[0] == 200


@pytest.mark.parametrize('origin', ['http://evil.example:{port}', 'null', 'http://127.0.0.1:{port}.evil.example'])
def test_other_origin_refused_on_http(port, page, origin):
    assert_refused(*get(port, Host=f'127.0.0.1:{port}', Origin=origin.format(port=port)), page)


@pytest.mark.parametrize('host, origin, extra', [
    ('evil.example:{port}', 'http://evil.example:{port}', ()),          # rebound name: Origin equals Host
    ('evil.example:{port}', 'http://evil.example:{port}', ('Sec-Fetch-Site: same-origin',)),
    ('evil.example:{port}', None, ()),
    ('127.0.0.1:{port}', 'http://evil.example:{port}', ()),             # another site to the loopback name
    ('127.0.0.1:{port}', 'http://evil.example:{port}', ('Sec-Fetch-Site: cross-site',)),
])
def test_websocket_refused(port, page, host, origin, extra):
    status, reply = upgrade(port, host.format(port=port), origin and origin.format(port=port), token_of(page), extra)
    assert status == 403, reply[:500]
    assert token_of(page)[:20] not in reply and 'ACK' not in reply


@pytest.mark.parametrize('origin', ['http://127.0.0.1:{port}', 'http://localhost:{port}', f'http://{EXTRA}'])
def test_websocket_allowed_origin(port, page, origin):
    status, reply = upgrade(port, f'127.0.0.1:{port}', origin.format(port=port), token_of(page))
    assert status == 101, reply[:500]


def test_websocket_session_with_allowed_origin(port, page):
    """The full Bokeh handshake from an allowed origin: the server's ACK, then the document on request."""
    from tornado.httpclient import HTTPRequest
    from tornado.websocket import websocket_connect

    # a fresh page: a session token is good for one connection
    status, _, fresh = get(port, Host=f'localhost:{port}')
    assert status == 200

    async def talk():
        req = HTTPRequest(f'ws://127.0.0.1:{port}/ws', headers={'Origin': f'http://localhost:{port}'})
        ws = await asyncio.wait_for(websocket_connect(req, subprotocols=['bokeh', token_of(fresh)]), TIMEOUT)
        try:
            header = json.loads(await asyncio.wait_for(ws.read_message(), TIMEOUT))
            assert header['msgtype'] == 'ACK', header
            for _ in range(2):                          # ACK: metadata, content
                await asyncio.wait_for(ws.read_message(), TIMEOUT)
            msg = {'msgid': '1', 'msgtype': 'PULL-DOC-REQ'}
            for frame in (msg, {}, {}):
                await ws.write_message(json.dumps(frame))
            header = json.loads(await asyncio.wait_for(ws.read_message(), TIMEOUT))
            assert header['msgtype'] == 'PULL-DOC-REPLY', header
            await asyncio.wait_for(ws.read_message(), TIMEOUT)
            content = await asyncio.wait_for(ws.read_message(), TIMEOUT)
            assert 'vehicle-estimator dashboard' in content
        finally:
            ws.close()
    # a private loop: asyncio.run() would leave this (main) thread without a current event loop,
    # which later tests in this process rely on (browser.Page.close)
    loop = asyncio.new_event_loop()
    try:
        loop.run_until_complete(talk())
    finally:
        loop.close()
