"""Mapping files: where each estimator input lives in a bag, and how to convert it.

A mapping says, for every configured sensor, the steering input and the wheel-speed input w
(and optionally ground truth), which topic and field path to read, and how to turn the raw
number into the estimator's quantity::

    value = sign * (scale * raw + offset)

where ``sign`` is +1 for a REP-103 (ISO 8855: x forward, y left, z up) log and, for an SAE J670
log (x forward, y right, z down), -1 for the quantities whose sign flips with the y and z axes:
lateral acceleration, yaw rate, steering angle, lateral velocity, sideslip. ``scale`` and
``offset`` carry units and calibrations (deg -> rad, hand-wheel -> road-wheel angle, rad/s x
rolling radius -> m/s). See ``config/mapping_example.yaml`` for every key, and docs/replay.md
("Replaying a real log") for the timing rules.

Without a mapping file the suite's own topics are used (``interface.SENSOR_CHANNELS`` etc.),
which is what the simulator node, ``sim-to-bag`` and the live recorder write.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .. import interface as itf
from ..model.sensors import BodyPoint
from ..model.errors import SensorConfigError
from ..yamlio import as_finite, brief, label, names, read_yaml
from .errors import MappingError

FORMAT = 'vehicle_estimator/bag_mapping'
VERSION = 1
TOP_KEYS = ('format', 'version', 'description', 'convention', 'time', 'sensors', 'inputs', 'truth',
            'true_parameters')
TIME_KEYS = ('source', 'step_on', 'time_jump', 'inputs', 'latency')
#: the largest ``time.latency`` (s) taken for a delay between measuring and stamping
MAX_LATENCY = 1.0
#: ``time.inputs``: between two samples an input is interpolated (default) or held
INPUT_RULES = ('interpolate', 'hold')
SOURCE_KEYS = ('topic', 'field', 'scale', 'offset', 'convention', 'stamp')
SENSOR_KEYS = SOURCE_KEYS + ('position',)
POSITION_KEYS = ('axle', 'x', 'y', 'z')
#: the wheels w may be read from: the driven axle's pair (``model.driven_axle``)
AXLE_WHEELS = {'front': ('front_left', 'front_right'), 'rear': ('rear_left', 'rear_right')}
WHEEL_KEYS = AXLE_WHEELS['front'] + AXLE_WHEELS['rear']
W_KEYS = WHEEL_KEYS + ('fallback',)
CONVENTIONS = {'REP-103': 'REP-103', 'REP103': 'REP-103', 'ISO-8855': 'REP-103', 'ISO8855': 'REP-103',
               'ROS': 'REP-103', 'SAE': 'SAE', 'SAE-J670': 'SAE'}
TIME_SOURCES = ('header', 'log')
#: Sign of each quantity in an SAE log relative to REP-103 (the estimator's axes).
SAE_SIGN = {'accel_x': 1.0, 'accel_y': -1.0, 'gyro_x': 1.0, 'gyro_z': -1.0, 'speed': 1.0, 'steer': -1.0,
            'w': 1.0, 'u': 1.0, 'v': -1.0, 'p': 1.0, 'r': -1.0, 'roll': 1.0, 'sideslip': -1.0, 'load': 1.0,
            'parameter': 1.0}
#: quantity of each truth channel; ``sideslip`` is at the reference point O (atan2(v, u)),
#: ``sideslip_cog`` at the CoG (the estimate's ``sideslip_ref`` / ``sideslip_cog``)
TRUTH_QUANTITIES = {'u': 'u', 'v': 'v', 'p': 'p', 'r': 'r', 'roll': 'roll', 'sideslip': 'sideslip',
                    'sideslip_cog': 'sideslip',
                    'fz_front_left': 'load', 'fz_front_right': 'load', 'fz_rear_left': 'load',
                    'fz_rear_right': 'load'}
#: truth channels that may say where on the body they were measured (``position``)
TRUTH_AT_POINT = ('sideslip',)
DEFAULT_TIME_JUMP = 1.0
#: the longest topic, field or sensor name
MAX_NAME = 1000


@dataclass(frozen=True)
class Source:
    """One scalar channel of a bag: ``value = sign * (scale * raw + offset)``."""

    topic: str
    field: str
    scale: float = 1.0
    offset: float = 0.0
    convention: str = 'REP-103'
    stamp: str | None = None        # 'header' | 'log'; None: the mapping's time.source
    quantity: str = ''              # accel_y, steer, ... (decides the SAE sign)

    @property
    def sign(self) -> float:
        return SAE_SIGN.get(self.quantity, 1.0) if self.convention == 'SAE' else 1.0

    def value(self, raw: Any) -> Any:
        """The estimator's quantity of a raw number (or array)."""
        return self.sign * (self.scale * raw + self.offset)


@dataclass(frozen=True)
class WheelInput:
    """The observer's input w (m/s), the driven wheels' speed: read directly, or the mean of the
    measured wheels of one axle, front or rear (``interface.axle_wheel_speed``), with an optional
    fallback (vehicle speed: the wheels rolling freely) used at steps where the wheels give
    nothing."""

    direct: Source | None = None
    front_left: Source | None = None
    front_right: Source | None = None
    fallback: Source | None = None
    rear_left: Source | None = None
    rear_right: Source | None = None

    @property
    def axle(self) -> str | None:
        """The axle whose wheels are read (None: w itself or a vehicle speed)."""
        for axle, keys in AXLE_WHEELS.items():
            if any(getattr(self, k) is not None for k in keys):
                return axle
        return None

    def caveats(self, source: str) -> list[str]:
        """One wheel of the axle mapped, not both: their mean is what the model's slip takes."""
        if self.axle is None:
            return []
        given = [k for k in AXLE_WHEELS[self.axle] if getattr(self, k) is not None]
        if len(given) == 2:
            return []
        return [f"{source}: w from {given[0]} alone: in a turn the axle's two wheels differ by r t / 2 and an open "
                f"differential's driven ones by more; the model's slip is their mean: map both"]

    def sources(self, prefix: str = 'w') -> dict[str, Source]:
        out = {}
        for k in ('direct',) + WHEEL_KEYS + ('fallback',):
            s = getattr(self, k)
            if s is not None:
                out[f'{prefix}.{k}'] = s
        return out


@dataclass
class BagMapping:
    sensors: dict[str, Source]
    steer: Source
    w: WheelInput
    positions: dict[str, dict[str, Any]] = field(default_factory=dict)
    truth: dict[str, Source] = field(default_factory=dict)
    true_parameters: str | None = None
    step_on: str | None = None            # None: the topic of the first configured sensor
    time_source: str = 'header'
    time_jump: float = DEFAULT_TIME_JUMP
    source: str = '<default>'
    description: str = ''
    inputs: str = 'interpolate'           # time.inputs (INPUT_RULES)
    latency: dict[str, float] = field(default_factory=dict)    # time.latency: topic -> s
    #: where a truth channel was measured, if not at the reference point O (``sideslip`` only: an
    #: optical sensor's place); the replay compares it with the estimate there
    truth_positions: dict[str, BodyPoint] = field(default_factory=dict)
    #: the free axle's wheels (``inputs.w_free``): their slip while braking, measured, not inferred
    w_free: WheelInput | None = None

    def latency_ns(self, topic: str) -> int:
        """How much earlier than its time (stamp or log time) a message of ``topic`` was measured."""
        return int(round(self.latency.get(topic, 0.0) * 1e9))

    @property
    def interpolate(self) -> bool:
        return self.inputs == 'interpolate'

    def channels(self) -> dict[str, Source]:
        """Every channel by name: ``sensor.<name>``, ``steer``, ``w.<part>``, ``w_free.<wheel>``,
        ``truth.<name>``."""
        out = {f'sensor.{k}': v for k, v in self.sensors.items()}
        out['steer'] = self.steer
        out.update(self.w.sources())
        if self.w_free is not None:
            out.update(self.w_free.sources('w_free'))
        out.update({f'truth.{k}': v for k, v in self.truth.items()})
        return out

    def topics(self) -> set[str]:
        t = {s.topic for s in self.channels().values()}
        if self.true_parameters:
            t.add(self.true_parameters)
        if self.step_on:
            t.add(self.step_on)
        return t

    def stamp_of(self, s: Source) -> str:
        return s.stamp or self.time_source

    def for_sensors(self, names: tuple[str, ...], kinds: Mapping[str, str]) -> BagMapping:
        """This mapping checked against the configured sensors: every one must be mapped;
        quantities (for the SAE signs) set from their kinds."""
        missing = [n for n in names if n not in self.sensors]
        if missing:
            raise MappingError(f'{self.source}: no entry for configured sensor(s) {", ".join(missing)} under '
                               f'sensors; mapped: {", ".join(self.sensors) or "none"}')
        sensors = {n: replace(self.sensors[n], quantity=kinds[n]) for n in names}
        return replace(self, sensors=sensors, step_on=self.step_on or sensors[names[0]].topic,
                       positions={k: v for k, v in self.positions.items() if k in names})


# -- parsing ------------------------------------------------------------------------------------
def _keys(section: Any, valid: tuple[str, ...], where: str) -> Mapping[str, Any]:
    if not isinstance(section, Mapping):
        raise MappingError(f'{where}: expected a mapping with keys {", ".join(valid)}, got {_tn(section)}')
    bad = [k for k in section if k not in valid]
    if bad:
        raise MappingError(f'{where}: unknown key(s) {names(bad)}; valid keys: {", ".join(valid)}')
    return section


def _tn(x: Any) -> str:
    return f'{type(x).__name__} {brief(x)}' if not isinstance(x, (dict, list)) else type(x).__name__


def _num(v: Any, where: str) -> float:
    x = as_finite(v)
    if not math.isfinite(x):
        raise MappingError(f'{where}: expected a finite number, got {_tn(v)}')
    return x


def _convention(v: Any, where: str) -> str:
    key = str(v).upper().replace(' ', '-').replace('_', '-') if isinstance(v, str) and len(v) <= 40 else ''
    if key not in CONVENTIONS:
        raise MappingError(f'{where}: unknown sign convention {brief(v)}; valid: REP-103 (= ISO-8855: x forward, '
                           f'y left, z up) or SAE (J670: x forward, y right, z down)')
    return CONVENTIONS[key]


def _source(entry: Any, where: str, convention: str, quantity: str, valid=SOURCE_KEYS) -> Source:
    e = _keys(entry, valid, where)
    for k in ('topic', 'field'):
        if k not in e:
            raise MappingError(f'{where}: missing key {k!r} (every entry needs topic and field)')
        if not isinstance(e[k], str) or not e[k].strip():
            raise MappingError(f'{where}.{k}: expected a non-empty string, got {_tn(e[k])}')
        if len(e[k]) > MAX_NAME:
            raise MappingError(f'{where}.{k}: longer than {MAX_NAME} characters: {brief(e[k])}')
    topic = e['topic'].strip()
    if not topic.startswith('/'):
        topic = '/' + topic
    stamp = e.get('stamp')
    if stamp is not None and stamp not in TIME_SOURCES:
        raise MappingError(f'{where}.stamp: expected one of {", ".join(TIME_SOURCES)}, got {brief(stamp)}')
    scale = _num(e.get('scale', 1.0), f'{where}.scale')
    if scale == 0:
        raise MappingError(f'{where}.scale: must not be 0')
    return Source(topic, e['field'].strip(), scale, _num(e.get('offset', 0.0), f'{where}.offset'),
                  _convention(e['convention'], f'{where}.convention') if 'convention' in e else convention,
                  stamp, quantity)


def _point(entry: Any, where: str) -> BodyPoint:
    """A ``position`` {axle, x, y, z} (m; REP-103 whatever the log's convention, as the sensors')."""
    pos = _keys(entry, POSITION_KEYS, where)
    if 'axle' in pos and (not isinstance(pos['axle'], str) or len(pos['axle']) > MAX_NAME):
        raise MappingError(f'{where}.axle: expected front, rear or cog, got {_tn(pos["axle"])}')
    try:
        return BodyPoint.from_mapping({k: (v if k == 'axle' else _num(v, f'{where}.{k}')) for k, v in pos.items()})
    except SensorConfigError as exc:
        raise MappingError(f'{where}: {exc}') from None


def _wheel(entry: Any, where: str, convention: str) -> WheelInput:
    if not isinstance(entry, Mapping):
        raise MappingError(f'{where}: expected a mapping, got {_tn(entry)}')
    if 'from' in entry:
        e = dict(entry)
        what = e.pop('from')
        if what != 'vehicle_speed':
            raise MappingError(f'{where}.from: unknown derivation {brief(what)}; valid: vehicle_speed')
        return WheelInput(fallback=_source(e, where, convention, 'w'))
    if 'topic' in entry:
        return WheelInput(direct=_source(entry, where, convention, 'w'))
    e = _keys(entry, W_KEYS, where)
    if any(k in e for k in AXLE_WHEELS['front']) and any(k in e for k in AXLE_WHEELS['rear']):
        raise MappingError(f"{where}: give one axle's wheels, the driven one's: front_left/front_right, or "
                           f"rear_left/rear_right for a configuration with model.driven_axle: rear; not wheels of both")
    parts = {k: _source(e[k], f'{where}.{k}', convention, 'w') for k in WHEEL_KEYS if k in e}
    fb = None
    if 'fallback' in e:
        f = e['fallback']
        if not isinstance(f, Mapping):
            raise MappingError(f'{where}.fallback: expected a mapping, got {_tn(f)}')
        f = dict(f)
        what = f.pop('from', 'vehicle_speed')
        if what != 'vehicle_speed':
            raise MappingError(f'{where}.fallback.from: unknown derivation {brief(what)}; valid: vehicle_speed')
        fb = _source(f, f'{where}.fallback', convention, 'w')
    if not parts and fb is None:
        raise MappingError(f"{where}: give topic/field (w itself), the driven axle's wheels (front_left and/or "
                           f"front_right, or rear_left and/or rear_right), or from: vehicle_speed with topic/field")
    return WheelInput(None, parts.get('front_left'), parts.get('front_right'), fb, parts.get('rear_left'),
                      parts.get('rear_right'))


def _free_wheels(entry: Any, where: str, convention: str) -> WheelInput:
    """``inputs.w_free``: the wheels of the axle the configuration does not drive, one or both."""
    e = _keys(entry, WHEEL_KEYS, where)
    axles = {a for a, keys in AXLE_WHEELS.items() if any(k in e for k in keys)}
    if len(axles) != 1:
        raise MappingError(f"{where}: give the free axle's wheels: rear_left/rear_right (front drive) or "
                           f"front_left/front_right (model.driven_axle: rear)")
    return WheelInput(**{k: _source(e[k], f'{where}.{k}', convention, 'w') for k in WHEEL_KEYS if k in e})


def from_dict(data: Any, source: str = '<dict>') -> BagMapping:
    top = _keys(data, TOP_KEYS, source)
    if top.get('format', FORMAT) != FORMAT:
        raise MappingError(f'{source}: format is {brief(top.get("format"))}, expected {FORMAT!r}')
    if top.get('version', VERSION) != VERSION:
        raise MappingError(f'{source}: version {brief(top.get("version"))} not supported (expected {VERSION})')
    conv = _convention(top.get('convention', 'REP-103'), f'{source}: convention')
    time = _keys(top.get('time') or {}, TIME_KEYS, f'{source}: time')
    tsrc = time.get('source', 'header')
    if tsrc not in TIME_SOURCES:
        raise MappingError(f'{source}: time.source: expected one of {", ".join(TIME_SOURCES)}, got {brief(tsrc)}')
    step_on = time.get('step_on')
    if step_on is not None and (not isinstance(step_on, str) or not step_on.strip() or len(step_on) > MAX_NAME):
        raise MappingError(f'{source}: time.step_on: expected a topic name, got {_tn(step_on)}')
    jump = _num(time.get('time_jump', DEFAULT_TIME_JUMP), f'{source}: time.time_jump')
    if jump <= 0:
        raise MappingError(f'{source}: time.time_jump must be positive, got {jump}')
    rule = time.get('inputs', INPUT_RULES[0])
    if rule not in INPUT_RULES:
        raise MappingError(f'{source}: time.inputs: expected one of {", ".join(INPUT_RULES)}, got {brief(rule)}')
    latency = _latency(time.get('latency') or {}, f'{source}: time.latency')

    sensors_sec = top.get('sensors')
    if not isinstance(sensors_sec, Mapping) or not sensors_sec:
        raise MappingError(f'{source}: sensors: expected a mapping of sensor name -> topic/field entry '
                           f'(the names of the estimator configuration, e.g. ay_front)')
    sensors, positions = {}, {}
    for name, entry in sensors_sec.items():
        where = f'{source}: sensors.{label(name)}'
        if not isinstance(name, str) or len(name) > MAX_NAME:
            raise MappingError(f'{where}: expected a sensor name of at most {MAX_NAME} characters')
        e = _keys(entry, SENSOR_KEYS, where)
        if 'position' in e:
            pos = _keys(e['position'], POSITION_KEYS, f'{where}.position')
            if 'axle' in pos and (not isinstance(pos['axle'], str) or len(pos['axle']) > MAX_NAME):
                raise MappingError(f'{where}.position.axle: expected front, rear or cog, got {_tn(pos["axle"])}')
            positions[str(name)] = {k: (v if k == 'axle' else _num(v, f'{where}.position.{k}')) for k, v in pos.items()}
        sensors[str(name)] = _source({k: v for k, v in e.items() if k != 'position'}, where, conv, '')

    inputs = _keys(top.get('inputs'), ('steer', 'w', 'w_free'), f'{source}: inputs')
    for k in ('steer', 'w'):
        if k not in inputs:
            raise MappingError(f'{source}: inputs: missing {k!r} (inputs need steer and w)')
    steer = _source(inputs['steer'], f'{source}: inputs.steer', conv, 'steer')
    w = _wheel(inputs['w'], f'{source}: inputs.w', conv)
    w_free = _free_wheels(inputs['w_free'], f'{source}: inputs.w_free', conv) if 'w_free' in inputs else None
    if w_free is not None and w_free.axle == w.axle:
        raise MappingError(f"{source}: inputs.w_free: the {w_free.axle} wheels are w's; w_free is the other axle's")

    truth, truth_positions = {}, {}
    truth_sec = top.get('truth') or {}
    if not isinstance(truth_sec, Mapping):
        raise MappingError(f'{source}: truth: expected a mapping of {", ".join(TRUTH_QUANTITIES)} -> entry')
    for name, entry in truth_sec.items():
        if name not in TRUTH_QUANTITIES:
            raise MappingError(f'{source}: truth.{label(name)}: unknown quantity; valid: {", ".join(TRUTH_QUANTITIES)}')
        where = f'{source}: truth.{name}'
        if isinstance(entry, Mapping) and 'position' in entry:
            if name not in TRUTH_AT_POINT:
                raise MappingError(f'{where}.position: only {", ".join(f"truth.{k}" for k in TRUTH_AT_POINT)} '
                                   f'takes a position (an optical sensor\'s place)')
            truth_positions[name] = _point(entry['position'], f'{where}.position')
            entry = {k: v for k, v in entry.items() if k != 'position'}
        truth[name] = _source(entry, where, conv, TRUTH_QUANTITIES[name])
    tp = top.get('true_parameters')
    if tp is not None and (not isinstance(tp, str) or not tp.startswith('/') or len(tp) > MAX_NAME):
        raise MappingError(f'{source}: true_parameters: expected a topic name (estimator_msgs/EstimatedParameters), '
                           f'got {_tn(tp)}')
    out = BagMapping(sensors, steer, w, positions, truth, tp, step_on.strip() if step_on else None, tsrc, jump,
                     source, _description(top.get('description', '')), rule, latency, truth_positions, w_free)
    unknown = sorted(set(latency) - out.topics())
    if unknown:
        raise MappingError(f'{source}: time.latency: {", ".join(map(label, unknown))} is not a topic of this mapping; '
                           f'its topics: {", ".join(sorted(out.topics()))}')
    return out


def _latency(data: Any, where: str) -> dict[str, float]:
    """``time.latency``: topic -> seconds between measuring a message and its time, 0 to MAX_LATENCY."""
    if not isinstance(data, Mapping):
        raise MappingError(f'{where}: expected a mapping of topic -> seconds (e.g. /vehicle/steering_report: 0.03)')
    out = {}
    for topic, value in data.items():
        if not isinstance(topic, str) or not topic.startswith('/') or len(topic) > MAX_NAME:
            raise MappingError(f'{where}: expected topic names, got {_tn(topic)}')
        sec = _num(value, f'{where}.{topic}')
        if not 0.0 <= sec <= MAX_LATENCY:
            raise MappingError(f'{where}.{topic}: {sec:g} s is outside 0-{MAX_LATENCY:g} s')
        out[topic] = sec
    return out


def _description(text: Any) -> str:
    return text if isinstance(text, str) and len(text) <= 10_000 else brief(text, 10_000)


def load(path: str | os.PathLike) -> BagMapping:
    p = Path(path)
    return from_dict(read_yaml(p, 'mapping file', MappingError), str(p))


def default(bag_topics: set[str] | None = None, sensor_names: tuple[str, ...] | None = None,
            driven_axle: str = 'front', free_wheels: bool = False) -> BagMapping:
    """The suite's own topics (simulator, live nodes, sim-to-bag), w from the wheels of
    ``driven_axle`` and, with ``free_wheels``, w_free from the other axle's. Ground truth and
    true parameters are included when the bag has them (``bag_topics``)."""
    names = tuple(sensor_names) if sensor_names is not None else tuple(itf.SENSOR_CHANNELS)
    unknown = [n for n in names if n not in itf.SENSOR_CHANNELS]
    if unknown:
        raise MappingError(f'sensor(s) {", ".join(unknown)} have no standard topic; give a mapping file '
                           f'(--mapping, see config/mapping_example.yaml); standard: {", ".join(itf.SENSOR_CHANNELS)}')
    sensors = {n: Source(itf.SENSOR_CHANNELS[n].topic, itf.SENSOR_CHANNELS[n].field) for n in names}
    steer = Source(itf.STEER_CHANNEL.topic, itf.STEER_CHANNEL.field, quantity='steer')
    def wheels(axle: str) -> WheelInput:
        return WheelInput(**{k: Source(itf.WHEEL_CHANNELS[k].topic, k, quantity='w') for k in AXLE_WHEELS[axle]})
    w_free = wheels('rear' if driven_axle == 'front' else 'front') if free_wheels else None
    truth = {}
    if bag_topics is None or itf.TOPIC_GROUND_TRUTH in bag_topics:
        truth = {k: Source(itf.TOPIC_GROUND_TRUTH, k, quantity=q) for k, q in TRUTH_QUANTITIES.items()
                 if k != 'sideslip_cog'}             # the ground truth message has the sideslip at O
    tp = itf.TOPIC_TRUE_PARAMETERS if bag_topics is None or itf.TOPIC_TRUE_PARAMETERS in bag_topics else None
    return BagMapping(sensors, steer, wheels(driven_axle), {}, truth, tp, None, 'header', DEFAULT_TIME_JUMP,
                      '<default mapping>', w_free=w_free)
