"""What the monitor knows about a run, fed with plain-dict messages (ROS-free, thread-safe).

:class:`Monitor` takes the messages of the topic contract (``vehicle_estimator.interface``: the
same dicts the nodes, the bag tools and the replay build) through :meth:`Monitor.feed`, and keeps

- bounded plot histories (:class:`~.buffers.DecimatingBuffer`), one table per topic, so that a
  page gets one update per topic: ``param`` (columns ``t``, ``value:<name>``, ``std:<name>``,
  ``lower:<name>``, ``upper:<name>``: the bounds the message carries, NaN where unbounded),
  ``true_param`` (``value:<name>``), ``state`` (``value:<state>``, ``std:<state>``), ``truth``
  (``value:<state>``, ``fz:<wheel>``), ``load`` (``value:<wheel>``, ``std:<wheel>``), ``innov``
  (``nis``, ``dof``, ``inn:<sensor>``, ``std:<sensor>``), ``input:steer`` and
  ``input:lateral_accel`` (``value:steer``, ``value:lateral_accel``), ``verdict``
  (``code:<name>``: 0 not-excited, 1 settling, 2 settled). A table whose set of names changes
  (another parameter or sensor set) starts over;
- full-rate windows of the last seconds (parameters, inputs, NIS) for the verdict of
  :mod:`.rules`, evaluated every ``evaluate_every`` seconds of measurement time (so a replay of
  the same messages gives the same verdicts);
- the latest diagnostics, message counts, receive times (for silent topics) and rates;
- whether the run ended: every data topic it had heard (all but /diagnostics) silent for longer
  than ``topic_timeout`` (wall time). Then :class:`Snapshot` says so (``ended``: seconds without
  data) and keeps the filter health and timeouts as they were while data flowed
  (``health_running``), since a node whose inputs stopped reports them as ERROR/stale.

Times are header stamps in seconds since the first stamp seen (``t0``). The terminal view, the
dashboard and the HTML report read from it; the ROS layer (:mod:`.ros`) only converts messages.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import interface as itf
from .buffers import Cursor, DecimatingBuffer, TimeWindow
from .rules import NOT_EXCITED, SETTLED, SETTLING, Excitation, Verdict, excitation, judge
from .settings import MonitorSettings

STATE_KEYS = ('u', 'v', 'p', 'r', 'roll', 'sideslip')
WHEELS = ('front_left', 'front_right', 'rear_left', 'rear_right')
STATE_COLUMNS = ('t',) + tuple(c for k in STATE_KEYS for c in (f'value:{k}', f'std:{k}'))
TRUTH_COLUMNS = ('t',) + tuple(f'value:{k}' for k in STATE_KEYS) + tuple(f'fz:{w}' for w in WHEELS)
LOAD_COLUMNS = ('t',) + tuple(c for w in WHEELS for c in (f'value:{w}', f'std:{w}'))
VERDICT_CODE = {NOT_EXCITED: 0, SETTLING: 1, SETTLED: 2}
DIAG_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
#: Topics the monitor listens to, and which of them it expects to hear from.
TOPICS = (itf.TOPIC_PARAMETERS, itf.TOPIC_STATE, itf.TOPIC_TYRE_LOADS, itf.TOPIC_INNOVATIONS, itf.TOPIC_DIAGNOSTICS,
          itf.TOPIC_GROUND_TRUTH, itf.TOPIC_TRUE_PARAMETERS, itf.TOPIC_STEER, itf.TOPIC_ACCEL_FRONT,
          itf.TOPIC_ACCEL_REAR, itf.TOPIC_WHEEL_SPEEDS)
ESTIMATOR_TOPICS = (itf.TOPIC_PARAMETERS, itf.TOPIC_STATE, itf.TOPIC_TYRE_LOADS, itf.TOPIC_INNOVATIONS)
DIAGNOSTICS_TIMEOUT = 5.0   # s (wall): diagnostics come at ~1 Hz, so /diagnostics gets at least this


def _f(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


@dataclass
class ParameterRow:
    name: str
    value: float
    std: float
    change: float            # over the rule's window
    verdict: Verdict
    truth: float = math.nan
    lower: float = -math.inf
    upper: float = math.inf
    last_excited: str | None = None     # verdict at the last excited evaluation
    last_excited_t: float = math.nan


@dataclass
class NisSummary:
    mean: float = math.nan     # mean joint NIS over the window
    dof: float = math.nan      # mean degrees of freedom (the expected mean NIS)
    lower: float = math.nan    # chi-square band of the mean
    upper: float = math.nan
    samples: int = 0
    probability: float = 0.95  # two-sided probability of the band

    @property
    def inside(self) -> bool | None:
        if not self.samples or not math.isfinite(self.mean):
            return None
        return self.lower <= self.mean <= self.upper


@dataclass
class DiagnosticEntry:
    name: str
    level: int
    message: str
    values: dict[str, str]
    hardware_id: str = ''

    @property
    def level_name(self) -> str:
        return DIAG_LEVELS.get(self.level, str(self.level))


@dataclass
class Snapshot:
    t: float                                   # latest measurement time [s since t0]
    parameters: list[ParameterRow]
    adapting: bool | None
    rate: float                                # estimator updates per second of measurement time
    rate_wall: float                           # estimator messages per second of wall time
    nis: NisSummary
    excitation: Excitation
    diagnostics: list[DiagnosticEntry]
    silent: dict[str, float]                   # topic -> seconds since its last message (or inf)
    counts: dict[str, int]
    timeouts: list[str]                        # sensors reported timing out by the diagnostics
    health: str                                # OK / WARN / ERROR / STALE / unknown
    ended: float = math.nan                    # s (wall) since the last data message once the run ended
    health_running: str = 'unknown'            # health from the diagnostics received while data flowed
    timeouts_running: list[str] = field(default_factory=list)

    @property
    def run_ended(self) -> bool:
        return math.isfinite(self.ended)

    @property
    def state(self) -> str:
        """``waiting`` (no estimate yet), ``running`` or ``ended``."""
        return 'ended' if self.run_ended else ('running' if self.has_data else 'waiting')

    @property
    def has_data(self) -> bool:
        return bool(self.counts.get(itf.TOPIC_PARAMETERS) or self.counts.get(itf.TOPIC_STATE))


class Monitor:
    def __init__(self, settings: MonitorSettings | None = None, truth: Mapping[str, float] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings or MonitorSettings()
        self.truth: dict[str, float] = {**self.settings.truth, **dict(truth or {})}   # constant, given
        self.true_values: dict[str, float] = {}     # latest of /vehicle/true_parameters (perturbed runs)
        self.clock = clock
        self.lock = threading.RLock()
        self.t0_ns: int | None = None
        self.t_last = math.nan
        self.buffers: dict[str, DecimatingBuffer] = {}
        self.order: list[str] = []                      # buffer keys in creation order
        win = max([self.settings.rule.window] + [self.settings.rule_for(n).window for n in self.settings.parameters])
        self._input_window = win
        self.param_windows: dict[str, TimeWindow] = {}
        self.param_names: list[str] = []
        self.bounds: dict[str, tuple[float, float]] = {}
        self.lateral = TimeWindow(win)
        self.longitudinal = TimeWindow(win)
        self.steer = TimeWindow(win)
        self.speed = TimeWindow(win)
        self.nis_window = TimeWindow(self.settings.nis_window)
        self.stamps = TimeWindow(5.0)                   # estimator update stamps, for the rate
        self._wall = deque(maxlen=2000)                 # receive times of estimator state messages
        self._lateral_from_inputs = False
        self.verdicts: dict[str, Verdict] = {}
        self.last_excited: dict[str, tuple[str, float]] = {}
        self._next_eval = -math.inf
        self.adapting: bool | None = None
        self.diagnostics: dict[str, DiagnosticEntry] = {}
        self.received: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.last_data: float | None = None             # receive time of the latest data message
        self.diagnostics_running: dict[str, DiagnosticEntry] = {}   # the latest followed by more data
        self._diagnostics_pending: dict[str, DiagnosticEntry] | None = None
        self.evaluations = 0                            # verdict evaluations so far
        self.started = clock()
        self._listeners: list[Callable[[str, Mapping[str, Any]], None]] = []

    def add_listener(self, listener: Callable[[str, Mapping[str, Any]], None]) -> None:
        """Call ``listener(topic, msg)`` after each fed message (in the feeding thread, under the
        monitor's lock: it must be quick; e.g. :class:`~.foxglove.FoxgloveBridge`)."""
        self._listeners.append(listener)

    # -- input ---------------------------------------------------------------------------------
    def feed(self, topic: str, msg: Mapping[str, Any], received: float | None = None) -> None:
        """One message of ``topic`` as a plain dict (``interface`` layout)."""
        with self.lock:
            now = self.clock() if received is None else received
            self.received[topic] = now
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if topic == itf.TOPIC_DIAGNOSTICS:
                self._diagnostics(msg)
                self._diagnostics_pending = dict(self.diagnostics)
            else:
                self.last_data = now
                if self._diagnostics_pending is not None:     # data still flowed after those diagnostics
                    self.diagnostics_running, self._diagnostics_pending = self._diagnostics_pending, None
                handler = self._handlers.get(topic)
                t = self._time(msg) if handler is not None else None
                if t is None:
                    return
                handler(self, t, msg)
            for listener in self._listeners:
                listener(topic, msg)

    def feed_many(self, messages: Iterable[tuple[str, Mapping[str, Any]]]) -> None:
        for topic, msg in messages:
            self.feed(topic, msg)

    def _time(self, msg: Mapping[str, Any]) -> float | None:
        try:
            ns = itf.stamp_ns(msg['header'])
        except (KeyError, TypeError, ValueError):
            return None
        if self.t0_ns is None:
            self.t0_ns = ns
        t = (ns - self.t0_ns) * 1e-9
        if not math.isfinite(self.t_last) or t > self.t_last:
            self.t_last = t
        return t

    def _buf(self, key: str, columns: tuple[str, ...]) -> DecimatingBuffer:
        b = self.buffers.get(key)
        if b is None or b.columns != columns:
            if b is None:
                self.order.append(key)
            b = self.buffers[key] = DecimatingBuffer(columns, self.settings.history_points)
        return b

    def _parameters(self, t: float, msg: Mapping[str, Any]) -> None:
        self.adapting = bool(msg.get('adapting', True))
        self.stamps.append(t)
        cols, row = ['t'], [t]
        for p in msg.get('parameters', ()):
            name = str(p['name'])
            value, std = _f(p.get('value')), _f(p.get('std'))
            if name not in self.param_windows:
                self.param_windows[name] = TimeWindow(self.settings.rule_for(name).window)
                self.param_names.append(name)
            lo, hi = _f(p.get('lower', -math.inf)), _f(p.get('upper', math.inf))
            self.bounds[name] = (lo, hi)
            self.param_windows[name].append(t, value, std)
            cols += [f'value:{name}', f'std:{name}', f'lower:{name}', f'upper:{name}']
            row += [value, std, lo if math.isfinite(lo) else math.nan, hi if math.isfinite(hi) else math.nan]
        self._buf('param', tuple(cols)).append(row)
        if t >= self._next_eval:
            self._evaluate(t)
            self._next_eval = t + self.settings.evaluate_every

    def _evaluate(self, t: float) -> None:
        self.evaluations += 1
        cols, row = ['t'], [t]
        for name in self.param_names:
            s = self.settings.rule_for(name)
            rows = self.param_windows[name].arrays(3)
            if rows.shape[0] == 0:
                continue
            exc = self._excitation(t, s.window)
            prev = self.verdicts.get(name)
            v = judge(rows[:, 0], rows[:, 1], rows[:, 2], exc if exc.known else None, s,
                      prev.status if prev else None)
            self.verdicts[name] = v
            if v.status != NOT_EXCITED and v.samples:
                self.last_excited[name] = (v.status, t)
            cols.append(f'code:{name}')
            row.append(VERDICT_CODE[v.status])
        self._buf('verdict', tuple(cols)).append(row)

    def _excitation(self, t: float, window: float) -> Excitation:
        def pair(w: TimeWindow):
            a = w.arrays(2)
            return (a[:, 0], a[:, 1]) if a.shape[0] else None
        return excitation(t, window, lateral=pair(self.lateral), steer=pair(self.steer),
                          longitudinal=pair(self.longitudinal), speed=pair(self.speed))

    def _true_parameters(self, t: float, msg: Mapping[str, Any]) -> None:
        cols, row = ['t'], [t]
        for p in msg.get('parameters', ()):
            name, value = str(p['name']), _f(p.get('value'))
            self.true_values[name] = value
            cols.append(f'value:{name}')
            row.append(value)
        self._buf('true_param', tuple(cols)).append(row)

    def _state(self, t: float, msg: Mapping[str, Any]) -> None:
        self._wall.append(self.clock())
        self._buf('state', STATE_COLUMNS).append([t] + [x for k in STATE_KEYS
                                                         for x in (_f(msg.get(k)), _f(msg.get(f'{k}_std')))])
        if itf.TOPIC_WHEEL_SPEEDS not in self.counts:
            self.speed.append(t, _f(msg.get('u')))

    def _truth(self, t: float, msg: Mapping[str, Any]) -> None:
        self._buf('truth', TRUTH_COLUMNS).append([t] + [_f(msg.get(k)) for k in STATE_KEYS]
                                                 + [_f(msg.get(f'fz_{w}')) for w in WHEELS])

    def _loads(self, t: float, msg: Mapping[str, Any]) -> None:
        self._buf('load', LOAD_COLUMNS).append([t] + [x for w in WHEELS for x in (_f(msg.get(w)), _f(msg.get(f'{w}_std')))])

    def _innovations(self, t: float, msg: Mapping[str, Any]) -> None:
        nis, dof = _f(msg.get('nis')), _f(msg.get('dof'))
        if math.isfinite(nis) and dof > 0:
            self.nis_window.append(t, nis, dof)
        lateral = []
        cols, row = ['t', 'nis', 'dof'], [t, nis, dof]
        for ch in msg.get('sensors', ()):
            name = str(ch.get('sensor'))
            cols += [f'inn:{name}', f'std:{name}']
            row += [_f(ch.get('innovation')), _f(ch.get('std'))]
            if name.startswith('ay') and math.isfinite(_f(ch.get('measured'))):
                lateral.append(_f(ch.get('measured')))
        self._buf('innov', tuple(cols)).append(row)
        if lateral and not self._lateral_from_inputs:       # no accelerometer topic: the EKF's own inputs
            self.lateral.append(t, float(np.mean(lateral)))

    def _accel(self, t: float, msg: Mapping[str, Any]) -> None:
        lin = msg.get('linear_acceleration') or {}
        ay, ax = _f(lin.get('y')), _f(lin.get('x'))
        if not self._lateral_from_inputs:
            self._lateral_from_inputs = True
            self.lateral = TimeWindow(self._input_window)
        if math.isfinite(ay):
            self.lateral.append(t, ay)
        if math.isfinite(ax):
            self.longitudinal.append(t, ax)

    def _accel_front(self, t: float, msg: Mapping[str, Any]) -> None:
        self._accel(t, msg)
        lin = msg.get('linear_acceleration') or {}
        self._buf('input:lateral_accel', ('t', 'value:lateral_accel')).append((t, _f(lin.get('y'))))

    def _steer(self, t: float, msg: Mapping[str, Any]) -> None:
        angle = _f(msg.get('angle'))
        self.steer.append(t, angle)
        self._buf('input:steer', ('t', 'value:steer')).append((t, angle))

    def _wheels(self, t: float, msg: Mapping[str, Any]) -> None:
        w = itf.axle_wheel_speed(_f(msg.get('front_left')), _f(msg.get('front_right')))
        if math.isfinite(w):
            self.speed.append(t, w)

    _handlers: dict[str, Callable[[Monitor, float, Mapping[str, Any]], None]] = {
        itf.TOPIC_PARAMETERS: _parameters, itf.TOPIC_STATE: _state, itf.TOPIC_GROUND_TRUTH: _truth,
        itf.TOPIC_TRUE_PARAMETERS: _true_parameters,
        itf.TOPIC_TYRE_LOADS: _loads, itf.TOPIC_INNOVATIONS: _innovations,
        itf.TOPIC_ACCEL_FRONT: _accel_front, itf.TOPIC_ACCEL_REAR: _accel,
        itf.TOPIC_STEER: _steer, itf.TOPIC_WHEEL_SPEEDS: _wheels,
    }

    def _diagnostics(self, msg: Mapping[str, Any]) -> None:
        for st in msg.get('status', ()):
            level = st.get('level', 0)
            level = int.from_bytes(level, 'little') if isinstance(level, (bytes, bytearray)) else int(level)
            values = {str(kv.get('key')): str(kv.get('value')) for kv in st.get('values', ())}
            name = str(st.get('name', ''))
            self.diagnostics[name] = DiagnosticEntry(name, level, str(st.get('message', '')), values,
                                                     str(st.get('hardware_id', '')))

    # -- output --------------------------------------------------------------------------------
    def nis_summary(self) -> NisSummary:
        rows = self.nis_window.arrays(3)
        p = self.settings.nis_probability
        if rows.shape[0] == 0:
            return NisSummary(probability=p)
        from scipy.stats import chi2
        n = rows.shape[0]
        total_dof = float(np.sum(rows[:, 2]))
        lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], total_dof) / n
        return NisSummary(float(np.mean(rows[:, 1])), total_dof / n, float(lo), float(hi), n, p)

    def _rates(self) -> tuple[float, float]:
        st = self.stamps.arrays(1)
        rate = (st.shape[0] - 1) / (st[-1, 0] - st[0, 0]) if st.shape[0] >= 2 and st[-1, 0] > st[0, 0] else math.nan
        now = self.clock()
        recent = [r for r in self._wall if r >= now - 5.0]
        span = min(5.0, now - self.started)
        rate_wall = len(recent) / span if span > 0 and recent else 0.0
        return float(rate), float(rate_wall)

    def silent_topics(self, now: float | None = None) -> dict[str, float]:
        """Topics silent for longer than ``topic_timeout`` (wall time; /diagnostics: at least
        ``DIAGNOSTICS_TIMEOUT``): ones heard before, and the estimator's outputs even when never
        heard (inf)."""
        now = self.clock() if now is None else now
        out = {}
        for topic in TOPICS:
            last = self.received.get(topic)
            timeout = self.settings.topic_timeout
            if topic == itf.TOPIC_DIAGNOSTICS:
                timeout = max(timeout, DIAGNOSTICS_TIMEOUT)
            if last is None:
                if topic in ESTIMATOR_TOPICS and now - self.started > timeout:
                    out[topic] = math.inf
            elif now - last > timeout:
                out[topic] = now - last
        return out

    def run_ended(self, now: float | None = None) -> float:
        """Seconds (wall) since the last data message when every data topic heard (all but
        /diagnostics) has been silent for longer than ``topic_timeout``; NaN while running or before
        any data came."""
        now = self.clock() if now is None else now
        if self.last_data is None or now - self.last_data <= self.settings.topic_timeout:
            return math.nan
        return now - self.last_data

    def _timeouts_and_health(self, diagnostics: Mapping[str, DiagnosticEntry] | None = None) -> tuple[list[str], str]:
        timeouts: list[str] = []
        worst = -1
        for d in (self.diagnostics if diagnostics is None else diagnostics).values():
            worst = max(worst, d.level)
            for k, v in d.values.items():
                key, val = k.lower(), v.strip()
                if not ('timeout' in key or 'timed out' in key or 'timing out' in key or 'stale' in key):
                    continue
                if val.lower() in ('', 'false', 'none', '[]', '-', 'no'):
                    continue
                try:
                    float(val)          # a counter (e.g. sync_timeouts: 3), not a sensor
                    continue
                except ValueError:
                    pass
                if val.lower() in ('true', 'yes'):
                    items = [k]
                elif 'sensor' in key:               # ekf_node: sensor_timeouts, sensors_stale = topic lists
                    items = [x.strip() for x in val.split(',') if x.strip()]
                else:
                    items = [f'{k}: {v}']
                timeouts += [x for x in items if x not in timeouts]
        health = DIAG_LEVELS.get(worst, 'unknown') if worst >= 0 else 'unknown'
        return timeouts, health

    def snapshot(self) -> Snapshot:
        with self.lock:
            rows = []
            for name in self.param_names:
                a = self.param_windows[name].arrays(3)
                v = self.verdicts.get(name) or Verdict(SETTLING, 'no evaluation yet')
                value, std = (float(a[-1, 1]), float(a[-1, 2])) if a.shape[0] else (math.nan, math.nan)
                change = float(a[-1, 1] - a[0, 1]) if a.shape[0] else math.nan
                le = self.last_excited.get(name)
                lo, hi = self.bounds.get(name, (-math.inf, math.inf))
                truth = self.true_values.get(name, self.truth.get(name, math.nan))
                rows.append(ParameterRow(name, value, std, change, v, truth, lo, hi,
                                         le[0] if le else None, le[1] if le else math.nan))
            rate, rate_wall = self._rates()
            timeouts, health = self._timeouts_and_health()
            timeouts_running, health_running = self._timeouts_and_health(self.diagnostics_running)
            t = self.t_last if math.isfinite(self.t_last) else 0.0
            return Snapshot(t=t, parameters=rows, adapting=self.adapting, rate=rate, rate_wall=rate_wall,
                            nis=self.nis_summary(), excitation=self._excitation(t, self.settings.rule.window),
                            diagnostics=list(self.diagnostics.values()), silent=self.silent_topics(),
                            counts=dict(self.counts), timeouts=timeouts, health=health, ended=self.run_ended(),
                            health_running=health_running, timeouts_running=timeouts_running)

    def read(self, key: str, cursor: Cursor | None) -> tuple[dict[str, np.ndarray], Cursor, bool]:
        """New rows of one plotted series since ``cursor`` (see ``DecimatingBuffer.since``)."""
        with self.lock:
            buf = self.buffers[key]
            rows, new, reset = buf.since(cursor)
            return buf.columns_dict(rows), new, reset

    def keys(self) -> list[str]:
        with self.lock:
            return list(self.order)

    def series(self) -> dict[str, Any]:
        """Everything plotted, as plain arrays: the input of ``report.write_html`` (one dict per
        series, see :mod:`.report`)."""
        with self.lock:
            tables = {key: self.buffers[key].columns_dict() for key in self.order}
            out: dict[str, Any] = {'truth': dict(self.truth)}
            out.update(split_tables(tables))
            out['verdicts'] = {name: v.status for name, v in self.verdicts.items()}
            out['verdict_reasons'] = {name: v.reason for name, v in self.verdicts.items()}
            return out


def split_tables(tables: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, Any]:
    """The monitor's per-topic tables as the report's per-series dicts."""
    out: dict[str, Any] = {g: {} for g in ('parameters', 'parameters_truth', 'states', 'states_truth', 'tyre_loads',
                                           'tyre_loads_truth', 'innovations', 'inputs', 'verdict_history')}
    for key, cols in tables.items():
        t = cols['t']
        names = [c.split(':', 1)[1] for c in cols if c.startswith('value:')]
        if key in ('param', 'state', 'load'):
            group = {'param': 'parameters', 'state': 'states', 'load': 'tyre_loads'}[key]
            for n in names:
                out[group][n] = {'t': t, 'value': cols[f'value:{n}'], 'std': cols[f'std:{n}']}
                for b in ('lower', 'upper'):
                    if f'{b}:{n}' in cols:
                        out[group][n][b] = cols[f'{b}:{n}']
        elif key == 'true_param':
            for n in names:
                out['parameters_truth'][n] = {'t': t, 'value': cols[f'value:{n}']}
        elif key == 'truth':
            for n in names:
                out['states_truth'][n] = {'t': t, 'value': cols[f'value:{n}']}
            for c in cols:
                if c.startswith('fz:'):
                    out['tyre_loads_truth'][c[3:]] = {'t': t, 'value': cols[c]}
        elif key == 'innov':
            out['nis'] = {'t': t, 'nis': cols['nis'], 'dof': cols['dof']}
            for c in cols:
                if c.startswith('inn:'):
                    s = c[4:]
                    out['innovations'][s] = {'t': t, 'innovation': cols[c], 'std': cols[f'std:{s}']}
        elif key.startswith('input:'):
            for n in names:
                out['inputs'][n] = {'t': t, 'value': cols[f'value:{n}']}
        elif key == 'verdict':
            for c in cols:
                if c.startswith('code:'):
                    out['verdict_history'][c[5:]] = {'t': t, 'code': cols[c]}
    return out


def series_from_messages(messages: Iterable[tuple[str, Mapping[str, Any]]], settings: MonitorSettings | None = None,
                         truth: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Feed ``(topic, message dict)`` pairs (e.g. a replay's outputs plus the bag's inputs and
    ground truth, in stamp order) through a :class:`Monitor` and return its ``series()``."""
    mon = Monitor(settings, truth)
    mon.feed_many(messages)
    return mon.series()


__all__ = ['Monitor', 'ParameterRow', 'NisSummary', 'DiagnosticEntry', 'Snapshot', 'series_from_messages',
           'STATE_KEYS', 'WHEELS', 'TOPICS', 'VERDICT_CODE']
