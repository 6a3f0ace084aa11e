"""Live browser dashboard: a Bokeh server over a :class:`~.model.Monitor` (ROS-free).

Every open page is a Bokeh session with its own figures (:class:`~.plots.PlotSet`); a periodic
callback (``dashboard.update_period``, default 0.5 s) pushes the rows each topic's table gained
since the last push over the session's websocket (``ColumnDataSource.stream``: one message per
topic), or replaces a table after the monitor's buffer was compacted. Nothing is reloaded; what a page holds is bounded by
``history_points`` per series (see :mod:`.buffers`), so it stays responsive over long runs.

Bound to 127.0.0.1 by default. BokehJS is served by this server from the installed bokeh
package (``resources='server'``, forced even when ``BOKEH_RESOURCES`` says otherwise): the page
loads nothing from the internet.
"""
from __future__ import annotations

import logging
import os
import threading
from collections.abc import Callable

from .buffers import Cursor
from .model import Monitor
from .plots import PlotSet, header_html

log = logging.getLogger(__name__)


def make_document_factory(monitor: Monitor, update_period: float = 0.5, plot_height: int = 190,
                          columns: int = 3) -> Callable:
    """The Bokeh application function: builds one session's document and its update callback."""
    def build(doc) -> None:
        plots = PlotSet(plot_height=plot_height, columns=columns, truth=monitor.truth)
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
        origins = [f'{shown}:{self.port}', f'localhost:{self.port}', f'127.0.0.1:{self.port}'] + list(allow_origins or [])
        app = Application(FunctionHandler(make_document_factory(monitor, update_period, plot_height, columns)))
        self.io_loop = IOLoop.current()
        self._tornado = BokehTornado({'/': app}, extra_websocket_origins=origins,
                                     absolute_url=f'http://{shown}:{self.port}/')
        self._http = HTTPServer(self._tornado)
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
