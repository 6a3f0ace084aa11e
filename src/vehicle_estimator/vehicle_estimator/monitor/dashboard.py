"""Live browser dashboard: a Bokeh server over a :class:`~.model.Monitor` (ROS-free).

Every open page is a Bokeh session with its own figures (:class:`~.plots.PlotSet`); a periodic
callback (``dashboard.update_period``, default 0.5 s) pushes the rows each topic's table gained
since the last push over the session's websocket (``ColumnDataSource.stream``: one message per
topic), or replaces a table after the monitor's buffer was compacted. Nothing is reloaded; what a page holds is bounded by
``history_points`` per series (see :mod:`.buffers`), so it stays responsive over long runs.

Bound to 127.0.0.1 by default. BokehJS is served by this server from the installed bokeh
package (``resources='server'``, forced even when ``BOKEH_RESOURCES`` says otherwise): the page
loads nothing from the internet.

Against DNS rebinding (a web page whose name the attacker re-points at 127.0.0.1 is same-origin
with the dashboard to the browser, and Tornado's websocket origin check passes a request whose
Origin equals its Host or that says ``Sec-Fetch-Site: same-origin``), every request on every route,
websocket upgrades included, is answered 403 before it reaches Bokeh unless its ``Host`` header and
its ``Origin`` header (when there is one) name an allowed ``host:port`` (:class:`HostGuard`): the
bind name, ``localhost``, ``127.0.0.1`` and ``[::1]`` with the server's port, and the
``allow_origins`` extras.
"""
from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable, Iterable
from urllib.parse import urlsplit

from tornado import httputil
from tornado.routing import Router
from tornado.web import Application as TornadoApplication
from tornado.web import RequestHandler

from .buffers import Cursor
from .model import Monitor
from .plots import PlotSet, header_html

log = logging.getLogger(__name__)


def make_document_factory(monitor: Monitor, update_period: float = 0.5, plot_height: int = 190,
                          columns: int = 3) -> Callable:
    """The Bokeh application function: builds one session's document and its update callback."""
    def build(doc) -> None:
        plots = PlotSet(plot_height=plot_height, columns=columns, truth=monitor.truth,
                        rsd_max=lambda name: monitor.settings.rule_for(name).rsd_max)
        cursors: dict[str, Cursor] = {}
        window = monitor.settings.rule.window

        def update() -> None:
            for key in monitor.keys():
                if key == 'verdict':
                    continue
                cols, cursor, reset = monitor.read(key, cursors.get(key))
                cursors[key] = cursor
                if reset:
                    plots.set(key, cols)
                else:
                    plots.stream(key, cols)
            plots.update_truth_lines()
            plots.header.text = header_html(monitor.snapshot(), window)

        update()
        doc.add_root(plots.layout)
        doc.title = 'vehicle-estimator dashboard'
        doc.add_periodic_callback(update, int(update_period * 1000))
    return build


class _Refused(RequestHandler):
    """Answers every request with 403 and a short plain-text reason (no page, no session token)."""
    SUPPORTED_METHODS = RequestHandler.SUPPORTED_METHODS + ('CONNECT', 'TRACE')

    def initialize(self, message: str) -> None:
        self.message = message

    def prepare(self) -> None:
        self.set_status(403)
        self.set_header('Content-Type', 'text/plain; charset=utf-8')
        self.set_header('Cache-Control', 'no-store')
        self.finish(self.message + '\n')

    def write_error(self, status_code: int, **kwargs) -> None:
        self.set_header('Content-Type', 'text/plain; charset=utf-8')
        self.finish(f'{status_code}\n')


class HostGuard(Router):
    """Routes a request to ``app`` only if its ``Host`` and ``Origin`` headers name an allowed host.

    ``allowed``: ``host:port`` entries, matched case-insensitively with Bokeh's rules
    (:func:`bokeh.server.util.check_allowlist`: no port means ``:80``; ``*`` patterns). A request
    without a ``Host`` header, or whose ``Origin`` (or old ``Sec-WebSocket-Origin``) is not an
    allowed ``http(s)://host:port`` (``null`` included), gets 403 from :class:`_Refused`; this sits
    in front of the whole application, so it holds for every route (pages, static files,
    websocket, 404s). Serve it with ``HTTPServer(HostGuard(app, allowed))``.
    """

    def __init__(self, app: TornadoApplication, allowed: Iterable[str]) -> None:
        self.app = app
        self.allowed = tuple(a.lower() for a in allowed)

    def allows(self, hostport: str | None) -> bool:
        from bokeh.server.util import check_allowlist
        return bool(hostport) and check_allowlist(hostport.strip().lower(), self.allowed)

    def refusal(self, request: httputil.HTTPServerRequest) -> str | None:
        """Why ``request`` is refused, or None."""
        if not self.allows(request.headers.get('Host')):
            return 'Host not allowed'
        for name in ('Origin', 'Sec-WebSocket-Origin'):
            origin = request.headers.get(name)
            if origin is not None:
                parts = urlsplit(origin.strip())
                if parts.scheme not in ('http', 'https') or not self.allows(parts.netloc):
                    return 'Origin not allowed'
        return None

    def find_handler(self, request: httputil.HTTPServerRequest, **kwargs) -> httputil.HTTPMessageDelegate:
        why = self.refusal(request)
        if why is None:
            return self.app.find_handler(request, **kwargs)
        log.warning('dashboard: refused %s %s from %s: %s (Host %r, Origin %r)', request.method, request.path,
                    request.remote_ip, why, request.headers.get('Host'), request.headers.get('Origin'))
        return self.app.get_handler_delegate(request, _Refused, {'message': f'403 Forbidden: {why}'})


class DashboardServer:
    """A Bokeh server on ``host:port`` (port 0: any free port; see :attr:`url`)."""

    def __init__(self, monitor: Monitor, host: str = '127.0.0.1', port: int = 5006, update_period: float = 0.5,
                 plot_height: int = 190, columns: int = 3, allow_origins: list[str] | None = None) -> None:
        os.environ['BOKEH_RESOURCES'] = 'server'    # BokehJS from this server, never a CDN
        from bokeh.application import Application
        from bokeh.application.handlers.function import FunctionHandler
        from bokeh.server.server import BaseServer
        from bokeh.server.tornado import BokehTornado
        from bokeh.server.util import bind_sockets
        from tornado.httpserver import HTTPServer
        from tornado.ioloop import IOLoop

        self.monitor = monitor
        self.host = host
        sockets, self.port = bind_sockets(host, port)
        shown = f'[{host}]' if ':' in host else host
        origins = list(dict.fromkeys([f'{shown}:{self.port}', f'localhost:{self.port}', f'127.0.0.1:{self.port}',
                                      f'[::1]:{self.port}'] + list(allow_origins or [])))
        #: ``host:port`` names a request's Host and Origin headers must match (see :class:`HostGuard`)
        self.allowed_hosts = tuple(origins)
        app = Application(FunctionHandler(make_document_factory(monitor, update_period, plot_height, columns)))
        self.io_loop = IOLoop.current()
        self._tornado = BokehTornado({'/': app}, extra_websocket_origins=origins,
                                     absolute_url=f'http://{shown}:{self.port}/')
        self._http = HTTPServer(HostGuard(self._tornado, origins))
        self._http.start(1)
        self._http.add_sockets(sockets)
        self._server = BaseServer(self.io_loop, self._tornado, self._http)
        self.url = f'http://{shown}:{self.port}/'

    def start(self) -> None:
        self._server.start()

    def run(self, stop: threading.Event | None = None) -> None:
        """Serve until :meth:`stop` (or ``stop`` is set; checked every 0.2 s)."""
        self.start()
        if stop is not None:
            from tornado.ioloop import PeriodicCallback

            def check() -> None:
                if stop.is_set():
                    self.io_loop.stop()
            PeriodicCallback(check, 200).start()
        self.io_loop.start()

    def stop(self) -> None:
        """Stop serving (safe from any thread)."""
        self.io_loop.add_callback(self.io_loop.stop)

    def close(self) -> None:
        try:
            self._server.stop()
        except Exception:       # noqa: BLE001 (already stopped)
            log.debug('dashboard: stop failed', exc_info=True)
