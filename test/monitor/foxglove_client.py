"""A minimal Foxglove WebSocket client (tornado) for the tests: connects with the SDK's subprotocol,
reads the server info and the channel advertisements, subscribes to topics and decodes the
binary message frames (opcode 1: subscription id uint32, log time uint64, payload; little endian)."""
import asyncio
import json
import struct

SUBPROTOCOL = 'foxglove.sdk.v1'       # what foxglove-sdk 0.30 accepts (foxglove.websocket.v1 is refused)


class Client:
    def __init__(self, url, timeout=10.0):
        self.url = url
        self.timeout = timeout
        self.loop = asyncio.new_event_loop()
        self.ws = None
        self.server_info = None
        self.channels = {}              # topic -> advertised channel
        self.subscriptions = {}         # subscription id -> topic
        self.received = []              # every decoded message so far (for failure reports)
        self.frames = 0                 # frames read

    def _run(self, coro):
        return self.loop.run_until_complete(asyncio.wait_for(coro, self.timeout))

    def connect(self, want_topics=()):
        """Connect; wait for serverInfo and until every topic of ``want_topics`` is advertised."""
        from tornado.websocket import websocket_connect

        async def go():
            self.ws = await websocket_connect(self.url, subprotocols=[SUBPROTOCOL])
            while self.server_info is None or not set(want_topics) <= set(self.channels):
                raw = await self.ws.read_message()
                self.frames += 1
                if raw is None:
                    raise ConnectionError('closed by the server')
                if isinstance(raw, bytes):
                    continue
                msg = json.loads(raw)
                if msg.get('op') == 'serverInfo':
                    self.server_info = msg
                elif msg.get('op') == 'advertise':
                    self.channels.update({c['topic']: c for c in msg['channels']})
        self._run(go())
        return self

    @property
    def subprotocol(self):
        return self.ws.selected_subprotocol

    def subscribe(self, topics):
        subs = []
        for topic in topics:
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = topic
            subs.append({'id': sid, 'channelId': self.channels[topic]['id']})
        async def go():
            await self.ws.write_message(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
        self._run(go())

    def messages(self, until, limit=10_000, patience=None):
        """Decoded ``(topic, log_time_ns, message)`` until ``until(list so far)`` is true (or, with
        ``patience``, until no frame has come for that many seconds)."""
        out = []

        async def go():
            while not until(out) and len(out) < limit:
                try:
                    raw = await asyncio.wait_for(self.ws.read_message(), patience)
                except asyncio.TimeoutError:
                    return
                self.frames += 1
                if raw is None:
                    raise ConnectionError('closed by the server')
                if isinstance(raw, bytes) and raw[0] == 1:
                    _, sid, ts = struct.unpack_from('<BIQ', raw)
                    out.append((self.subscriptions[sid], ts, json.loads(raw[13:])))
                    self.received.append(out[-1][:2])
        self._run(go())
        return out

    def describe(self):
        return (f'{self.url}: server info {self.server_info}, advertised {sorted(self.channels)}, '
                f'subscribed {self.subscriptions}, {self.frames} frames, received {self.received[-10:]}')

    def close(self):
        if self.ws is not None:
            self.ws.close()
        self.loop.close()
