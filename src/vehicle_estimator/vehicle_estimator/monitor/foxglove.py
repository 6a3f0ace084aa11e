"""Foxglove live server (opt-in): what the monitor receives, and its verdict, as JSON channels over
the Foxglove WebSocket protocol (``foxglove.websocket.v1``), for the Foxglove app without a ROS
install (no foxglove_bridge needed). Uses the optional ``foxglove-sdk`` package
(``pip install foxglove-sdk``); the monitor, the dashboard and the nodes work without it.

Started by ``monitor --foxglove PORT`` or ``dashboard --foxglove PORT``; bound to 127.0.0.1 (or
another loopback address) only: :class:`FoxgloveBridge` refuses any other address. From another
machine use an SSH tunnel (``ssh -L 8765:127.0.0.1:8765 that-machine``). The server offers no
capabilities (clients cannot publish, call services or set parameters): it is read-only. Like any
websocket server on loopback it does not know which web page a browser connection comes from,
so any page open in a browser on this machine could read these channels while it runs.

Channels (topic: schema name), each message as the topic contract's plain dict
(``vehicle_estimator.interface``, field names as in ``src/estimator_msgs/msg``), so the
message paths of a layout are the same as over foxglove_bridge or in an MCAP bag:

- ``/estimator/state``: ``estimator_msgs/msg/VehicleState`` (without ``covariance``);
- ``/estimator/parameters``: ``estimator_msgs/msg/EstimatedParameters`` (value, std, lower, upper);
- ``/estimator/innovations``: ``estimator_msgs/msg/Innovations``;
- ``/estimator/tyre_loads``: ``estimator_msgs/msg/TyreLoads``;
- ``/diagnostics``: ``diagnostic_msgs/msg/DiagnosticArray``;
- ``/monitor/verdict``: ``vehicle_estimator/msg/MonitorVerdict``: the run state, the filter
  health, the consistency of the filter (mean NIS over ``nis_window`` against its chi-square band)
  and, per parameter, the settled / settling / not-excited verdict with its reason, value, 1-sigma,
  relative sigma, bounds and the 2-sigma band clipped to them. Published at each verdict
  evaluation (every ``evaluate_every`` s of measurement time) and, when no data come, every
  second of wall time (:meth:`FoxgloveBridge.tick`), so a client sees the run end.

Log times are the messages' header stamps (measurement time); a verdict takes the stamp of the
last estimate. JSON has no NaN or infinity: non-finite numbers are sent as ``null``.
"""
from __future__ import annotations

import ipaddress
import math
import re
import threading
import time
from collections.abc import Mapping
from typing import Any

from .. import interface as itf
from .model import Monitor, Snapshot

DEFAULT_PORT = 8765
VERDICT_TOPIC = '/monitor/verdict'
VERDICT_SCHEMA = 'vehicle_estimator/msg/MonitorVerdict'
#: topic -> ROS message type whose layout the channel's JSON messages follow
CHANNEL_TYPES = {
    itf.TOPIC_STATE: itf.MESSAGE_TYPES[itf.TOPIC_STATE],
    itf.TOPIC_PARAMETERS: itf.MESSAGE_TYPES[itf.TOPIC_PARAMETERS],
    itf.TOPIC_INNOVATIONS: itf.MESSAGE_TYPES[itf.TOPIC_INNOVATIONS],
    itf.TOPIC_TYRE_LOADS: itf.MESSAGE_TYPES[itf.TOPIC_TYRE_LOADS],
    itf.TOPIC_DIAGNOSTICS: itf.MESSAGE_TYPES[itf.TOPIC_DIAGNOSTICS],
}
DROPPED_FIELDS = {itf.TOPIC_STATE: ('covariance',)}


class FoxgloveUnavailable(RuntimeError):
    """foxglove-sdk is not installed."""


def loopback_address(host: str) -> str:
    """``host`` if it is a loopback address (``localhost``: 127.0.0.1); ValueError otherwise."""
    if host == 'localhost':
        return '127.0.0.1'
    try:
        ip = ipaddress.ip_address(host.strip('[]'))
    except ValueError:
        raise ValueError(f'the Foxglove server binds to a loopback address only (127.0.0.1), got {host!r}') from None
    if not ip.is_loopback:
        raise ValueError(f'the Foxglove server binds to a loopback address only (127.0.0.1), got {host!r}: '
                         'use an SSH tunnel to reach it from another machine')
    return str(ip)


def jsonable(x: Any) -> Any:
    """``x`` with non-finite floats as None, bytes (a ROS ``byte``) as int, tuples as lists."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (bytes, bytearray)):
        return int.from_bytes(x, 'little') if len(x) <= 8 else list(x)
    if hasattr(x, 'item') and not isinstance(x, (int, str, bool)):     # numpy scalars
        return jsonable(x.item())
    return x


# -- JSON schemas from the message definitions ---------------------------------------------------
_PRIMITIVES = {'float64': 'number', 'float32': 'number', 'int8': 'integer', 'int16': 'integer', 'int32': 'integer',
               'int64': 'integer', 'uint8': 'integer', 'uint16': 'integer', 'uint32': 'integer',
               'uint64': 'integer', 'byte': 'integer', 'char': 'integer', 'bool': 'boolean', 'string': 'string'}
_FIELD = re.compile(r'^\s*([A-Za-z][\w/]*)(\[\d*\])?\s+([a-z]\w*)\s*(#.*)?$')
_STD = {
    'std_msgs/msg/Header': 'builtin_interfaces/msg/Time stamp\nstring frame_id\n',
    'builtin_interfaces/msg/Time': 'int32 sec\nuint32 nanosec\n',
    'diagnostic_msgs/msg/DiagnosticArray': 'std_msgs/Header header\nDiagnosticStatus[] status\n',
    'diagnostic_msgs/msg/DiagnosticStatus': 'byte level\nstring name\nstring message\nstring hardware_id\n'
                                            'KeyValue[] values\n',
    'diagnostic_msgs/msg/KeyValue': 'string key\nstring value\n',
}


def message_definition(type_name: str) -> str:
    """The .msg text of ``type_name`` (estimator_msgs from the installed package or the source tree;
    the few standard types the channels use, built in)."""
    if type_name in _STD:
        return _STD[type_name]
    from ..bags.typestores import estimator_msg_texts
    texts = estimator_msg_texts()
    if type_name not in texts:
        raise KeyError(f'no message definition for {type_name}')
    return texts[type_name]


def message_fields(type_name: str) -> list[tuple[str, str, bool]]:
    """``(field, full type, is_array)`` of a message type, constants and comments left out."""
    pkg = type_name.split('/')[0]
    out = []
    for line in message_definition(type_name).splitlines():
        m = _FIELD.match(line)
        if not m or '=' in line.split('#')[0]:
            continue
        base, array, name = m.group(1), m.group(2), m.group(3)
        if base not in _PRIMITIVES:
            parts = base.split('/')
            base = {1: f'{pkg}/msg/{base}', 2: f'{parts[0]}/msg/{parts[-1]}'}.get(len(parts), base)
        out.append((name, base, array is not None))
    return out


def json_schema(type_name: str, drop: tuple[str, ...] = ()) -> dict[str, Any]:
    """A JSON schema (object) of ``type_name``'s fields; numbers may be null (non-finite)."""
    def node(t: str) -> dict[str, Any]:
        if t in _PRIMITIVES:
            kind = _PRIMITIVES[t]
            return {'type': [kind, 'null']} if kind == 'number' else {'type': kind}
        return {'type': 'object', 'properties': {n: (({'type': 'array', 'items': node(ft)}) if arr else node(ft))
                                                 for n, ft, arr in message_fields(t)}}
    schema = node(type_name)
    for name in drop:
        schema['properties'].pop(name, None)
    schema['title'] = type_name
    return schema


def verdict_schema() -> dict[str, Any]:
    num = {'type': ['number', 'null']}
    return {'title': VERDICT_SCHEMA, 'type': 'object', 'properties': {
        'header': json_schema('std_msgs/msg/Header'),
        't': num, 'state': {'type': 'string', 'enum': ['waiting', 'running', 'ended']},
        'state_text': {'type': 'string'}, 'no_data_for': num,
        'health': {'type': 'string'}, 'update_rate': num, 'adapting': {'type': ['boolean', 'null']},
        'consistency': {'type': 'object', 'properties': {
            'mean_nis': num, 'dof': num, 'lower': num, 'upper': num, 'probability': num,
            'samples': {'type': 'integer'}, 'inside': {'type': ['boolean', 'null']},
            'verdict': {'type': 'string', 'enum': ['consistent', 'inconsistent', 'unknown']}}},
        'parameters': {'type': 'array', 'items': {'type': 'object', 'properties': {
            'name': {'type': 'string'}, 'verdict': {'type': 'string'}, 'code': {'type': 'integer'},
            'reason': {'type': 'string'}, 'value': num, 'std': num, 'rsd': num, 'drift': num, 'drift_limit': num,
            'lower': num, 'upper': num, 'band_lower': num, 'band_upper': num, 'truth': num,
            'excitation': num}}}}}


def verdict_message(snapshot: Snapshot, stamp_ns: int | None) -> dict[str, Any]:
    """The ``/monitor/verdict`` message of one snapshot (plain dict, JSON-ready)."""
    from .model import VERDICT_CODE
    from .terminal import run_state_text

    n = snapshot.nis
    params = []
    for r in snapshot.parameters:
        v = r.verdict
        lo, hi = r.value - 2 * r.std, r.value + 2 * r.std
        params.append({'name': r.name, 'verdict': v.status, 'code': VERDICT_CODE[v.status], 'reason': v.reason,
                       'value': r.value, 'std': r.std, 'rsd': v.rsd, 'drift': v.drift, 'drift_limit': v.drift_limit,
                       'lower': r.lower, 'upper': r.upper,
                       'band_lower': max(lo, r.lower) if math.isfinite(lo) else lo,
                       'band_upper': min(hi, r.upper) if math.isfinite(hi) else hi,
                       'truth': r.truth, 'excitation': v.excitation})
    ns = int(stamp_ns) if stamp_ns is not None else time.time_ns()
    return jsonable({
        'header': {'stamp': {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}, 'frame_id': ''},
        't': snapshot.t, 'state': snapshot.state, 'state_text': run_state_text(snapshot),
        'no_data_for': snapshot.ended,
        'health': snapshot.health_running if snapshot.run_ended else snapshot.health,
        'update_rate': snapshot.rate, 'adapting': snapshot.adapting,
        'consistency': {'mean_nis': n.mean, 'dof': n.dof, 'lower': n.lower, 'upper': n.upper,
                        'probability': n.probability, 'samples': n.samples, 'inside': n.inside,
                        'verdict': {True: 'consistent', False: 'inconsistent', None: 'unknown'}[n.inside]},
        'parameters': params})


class FoxgloveBridge:
    """A Foxglove WebSocket server on ``host:port`` (port 0: any free port, see :attr:`port`) fed
    by ``monitor`` (registered as its listener). Stop it with :meth:`close`."""

    def __init__(self, monitor: Monitor, port: int = DEFAULT_PORT, host: str = '127.0.0.1',
                 name: str = 'vehicle-estimator monitor') -> None:
        address = loopback_address(host)            # before anything starts
        try:
            import foxglove
        except ImportError:
            raise FoxgloveUnavailable('the Foxglove server needs the optional package foxglove-sdk '
                                      '(.venv/bin/pip install foxglove-sdk)') from None
        self.monitor = monitor
        self.host = address
        self.context = foxglove.Context()            # this server's channels only
        self.channels = {topic: foxglove.Channel(topic, schema=json_schema(t, DROPPED_FIELDS.get(topic, ())),
                                                 context=self.context)
                         for topic, t in CHANNEL_TYPES.items()}
        self.channels[VERDICT_TOPIC] = foxglove.Channel(VERDICT_TOPIC, schema=verdict_schema(), context=self.context)
        self.server = foxglove.start_server(name=name, host=address, port=int(port), context=self.context,
                                            capabilities=[])
        self.port = int(self.server.port)
        self.url = f'ws://{address if ":" not in address else f"[{address}]"}:{self.port}'
        self._lock = threading.Lock()
        self._evaluations = monitor.evaluations
        self._stamp_ns: int | None = None
        self._last_verdict = -math.inf               # wall time of the last verdict sent
        self.sent = 0
        monitor.add_listener(self._on_message)

    def _on_message(self, topic: str, msg: Mapping[str, Any]) -> None:
        channel = self.channels.get(topic)
        stamp = None
        try:
            stamp = itf.stamp_ns(msg['header'])
        except (KeyError, TypeError, ValueError):
            pass
        if channel is not None:
            drop = DROPPED_FIELDS.get(topic, ())
            data = jsonable({k: v for k, v in msg.items() if k not in drop})
            channel.log(data, log_time=stamp if stamp is not None and stamp >= 0 else None)
            self.sent += 1
        if topic == itf.TOPIC_PARAMETERS:
            self._stamp_ns = stamp
            if self.monitor.evaluations != self._evaluations:
                self._evaluations = self.monitor.evaluations
                self.publish_verdict()

    def publish_verdict(self) -> dict[str, Any]:
        """Send the verdict now (from the monitor's current snapshot); returns the message."""
        msg = verdict_message(self.monitor.snapshot(), self._stamp_ns)
        with self._lock:
            ns = self._stamp_ns
            self.channels[VERDICT_TOPIC].log(msg, log_time=ns if ns is not None and ns >= 0 else None)
            self._last_verdict = time.monotonic()
            self.sent += 1
        return msg

    def tick(self) -> None:
        """Call about once a second (wall time): sends the verdict when none went out for a second,
        i.e. while no estimates arrive (the run has not started or has ended)."""
        if time.monotonic() - self._last_verdict >= 1.0:
            self.publish_verdict()

    def run(self, stop: threading.Event, period: float = 1.0) -> threading.Thread:
        """:meth:`tick` every ``period`` s in a daemon thread until ``stop`` is set."""
        def loop() -> None:
            while not stop.wait(period):
                self.tick()
        thread = threading.Thread(target=loop, name='foxglove-tick', daemon=True)
        thread.start()
        return thread

    def close(self) -> None:
        self.server.stop()


__all__ = ['FoxgloveBridge', 'FoxgloveUnavailable', 'loopback_address', 'jsonable', 'json_schema',
           'message_fields', 'verdict_message', 'CHANNEL_TYPES', 'VERDICT_TOPIC', 'DEFAULT_PORT']
