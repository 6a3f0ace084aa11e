"""Headless Chromium (Debian's /usr/bin/chromium) driven over the DevTools protocol, for the
dashboard's browser test. Loopback only: the DevTools port is bound to 127.0.0.1 and the host
resolver maps every name but localhost and 127.0.0.1 to nothing, so the page cannot reach anything else."""
import base64
import json
import os
import pathlib
import shutil
import subprocess
import time

CHROMIUM = '/usr/bin/chromium'
FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--no-first-run',
         '--disable-component-update', '--disable-sync', '--disable-extensions', '--disable-default-apps',
         '--no-default-browser-check', '--mute-audio', '--hide-scrollbars',
         '--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost, EXCLUDE 127.0.0.1')


def available():
    return os.access(CHROMIUM, os.X_OK)


class Chromium:
    """One headless browser with a fresh user-data-dir; :meth:`page` opens a tab."""

    def __init__(self, user_data_dir, width=1400, height=1800, timeout=30.0):
        self.user_data_dir = pathlib.Path(user_data_dir)
        self.user_data_dir.mkdir(parents=True, exist_ok=True)
        self.log = open(self.user_data_dir.parent / 'chromium.log', 'w')
        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f'--user-data-dir={self.user_data_dir}', f'--window-size={width},{height}',
             '--remote-debugging-address=127.0.0.1', '--remote-debugging-port=0', 'about:blank'],
            stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT)
        port_file = self.user_data_dir / 'DevToolsActivePort'
        deadline = time.monotonic() + timeout
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None:
                raise RuntimeError(f'chromium exited with {self.proc.returncode}: {self.output()}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'chromium did not open its DevTools port within {timeout} s: {self.output()}')
            time.sleep(0.05)
        self.port = int(port_file.read_text().split()[0])

    def output(self):
        self.log.flush()
        return (self.user_data_dir.parent / 'chromium.log').read_text(errors='replace')[-3000:]

    def page(self, timeout=60.0):
        """A new tab; ``timeout``: s for each DevTools call (a busy page answers slowly)."""
        import urllib.request
        req = urllib.request.Request(f'http://127.0.0.1:{self.port}/json/new?about:blank', method='PUT')
        with urllib.request.urlopen(req, timeout=10) as r:
            info = json.loads(r.read())
        return Page(info['webSocketDebuggerUrl'], timeout=timeout)

    def close(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.log.close()
        shutil.rmtree(self.user_data_dir, ignore_errors=True)


class Page:
    """A DevTools session on one tab (synchronous, over tornado's websocket client)."""

    def __init__(self, ws_url, timeout=60.0):
        from tornado.ioloop import IOLoop
        from tornado.websocket import websocket_connect
        self.loop = IOLoop(make_current=False)
        self.timeout = timeout
        self.ws = self.loop.run_sync(lambda: websocket_connect(ws_url, max_message_size=256 * 1024 * 1024),
                                     timeout=timeout)
        self.next_id = 0
        self.events = []

    def call(self, method, timeout=None, **params):
        self.next_id += 1
        msg_id = self.next_id

        async def go():
            await self.ws.write_message(json.dumps({'id': msg_id, 'method': method, 'params': params}))
            while True:
                raw = await self.ws.read_message()
                if raw is None:
                    raise RuntimeError('DevTools connection closed')
                msg = json.loads(raw)
                if msg.get('id') == msg_id:
                    if 'error' in msg:
                        raise RuntimeError(f'{method}: {msg["error"]}')
                    return msg.get('result', {})
                if 'method' in msg:
                    self.events.append(msg)
        return self.loop.run_sync(go, timeout=timeout or self.timeout)

    def evaluate(self, expression, timeout=None):
        r = self.call('Runtime.evaluate', timeout=timeout, expression=expression, returnByValue=True,
                      awaitPromise=True)
        if 'exceptionDetails' in r:
            raise RuntimeError(f'{expression!r}: {r["exceptionDetails"]}')
        return r['result'].get('value')

    def wait_for(self, expression, timeout=30.0, poll=0.1):
        """Evaluate ``expression`` until it is truthy; returns its value (None on timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                return None
            self.pump(poll)

    def pump(self, seconds):
        """Collect events for ``seconds`` (the page keeps running meanwhile)."""
        async def go():
            import asyncio
            end = time.monotonic() + seconds
            while True:
                left = end - time.monotonic()
                if left <= 0:
                    return
                try:
                    raw = await asyncio.wait_for(self.ws.read_message(), left)
                except asyncio.TimeoutError:
                    return
                if raw is None:
                    return
                msg = json.loads(raw)
                if 'method' in msg:
                    self.events.append(msg)
        self.loop.run_sync(go, timeout=seconds + 5)

    def screenshot(self, path):
        r = self.call('Page.captureScreenshot', format='png', captureBeyondViewport=True)
        pathlib.Path(path).write_bytes(base64.b64decode(r['data']))
        return path

    def requested_urls(self):
        return [e['params']['request']['url'] for e in self.events if e['method'] == 'Network.requestWillBeSent'] + \
               [e['params']['url'] for e in self.events if e['method'] == 'Network.webSocketCreated']

    def close(self):
        self.ws.close()
        self.loop.close()
