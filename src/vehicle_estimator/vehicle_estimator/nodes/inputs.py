"""What ``ekf_node`` reads and how (ROS-free): the replay's mapping (``bags.mapping``: topic,
field, scale, offset, sign convention, wheel speeds, fallback) and its timing rules
(``bags.stream.LiveTimeline``), so that a live run and the replay of its log give the same steps.

Without a mapping file the suite's own topics are read (``bags.mapping.default``), renamed by the
node's ``topics.*`` parameters, with extra sensors from ``channels`` entries ``NAME=TOPIC:FIELD``.
A field path is read from the rclpy message as the replay reads it from the bag
(``linear_acceleration.y``, ``velocity[0]``, ``status[name].value``).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from .. import interface as I
from ..bags import mapping as mp
from ..bags.cdr import parse_path
from ..bags.errors import FieldPathError
from ..bags.extract import IMPLAUSIBLE, channel_rule


@dataclass(frozen=True)
class TopicInput:
    """One subscribed topic: its channels (name -> Source) and where its time comes from."""

    topic: str
    channels: dict[str, mp.Source]
    stamp: str                          # header | log (the receive time)
    type: str | None = None             # known before the graph says (the suite's topics)


def parse_channel(entry: str) -> tuple[str, str, str]:
    """``NAME=TOPIC:FIELD`` (e.g. ``ay_mid=/imu/mid:linear_acceleration.y``) -> (name, topic, field)."""
    name, sep, rest = entry.partition('=')
    topic, sep2, fieldpath = rest.rpartition(':')
    if not (sep and sep2 and name.strip() and topic.strip() and fieldpath.strip()):
        raise ValueError(f'parameter channels: entry {entry!r} must read NAME=TOPIC:FIELD, '
                         f'e.g. ay_mid=/vehicle/accel/mid:linear_acceleration.y')
    return name.strip(), topic.strip(), fieldpath.strip()


def node_mapping(mapping_file: str, remap: Mapping[str, str], channels: Sequence[str], time_jump: float,
                 sensor_names: Sequence[str], kinds: Mapping[str, str],
                 driven_axle: str = 'front', free_wheels: bool = False) -> tuple[mp.BagMapping, dict[str, str]]:
    """The node's mapping, checked against the configured sensors, and the types known ahead
    (topic -> type: the suite's topics and those of ``channels``; a mapping file's come from the
    graph). ``remap``: standard topic -> the node's topic parameter; ``driven_axle``: whose
    wheels the suite's topics give w from; ``free_wheels``: w_free from the other axle's."""
    if mapping_file:
        bm = mp.load(mapping_file)
        return bm.for_sensors(tuple(sensor_names), kinds), {}
    names = [n for n in sensor_names if n in I.SENSOR_CHANNELS]
    bm = mp.default(bag_topics=set(), sensor_names=tuple(names), driven_axle=driven_axle, free_wheels=free_wheels)
    ren = {k: v for k, v in remap.items()}

    def moved(s: mp.Source | None) -> mp.Source | None:
        return None if s is None else replace(s, topic=ren.get(s.topic, s.topic))
    sensors = {n: moved(s) for n, s in bm.sensors.items()}
    types = {ren.get(t, t): I.MESSAGE_TYPES[t] for t in I.INPUT_TOPICS}
    for entry in channels:
        name, topic, path = parse_channel(entry)
        sensors[name] = mp.Source(topic, path)
        types.setdefault(topic, '')     # '' : the channel_type parameter
    def wheels(wi: mp.WheelInput | None) -> mp.WheelInput | None:
        return None if wi is None else mp.WheelInput(**{k: moved(getattr(wi, k)) for k in ('direct', 'fallback')
                                                        + mp.WHEEL_KEYS})
    bm = replace(bm, sensors=sensors, steer=moved(bm.steer), w=wheels(bm.w), w_free=wheels(bm.w_free),
                 time_jump=time_jump)
    return bm.for_sensors(tuple(sensor_names), kinds), types


def topic_inputs(bm: mp.BagMapping, types: Mapping[str, str]) -> list[TopicInput]:
    """Per topic its input channels (sensors, steer, w; no truth), step topic first."""
    by_topic: dict[str, dict[str, mp.Source]] = {bm.step_on: {}} if bm.step_on else {}
    for name, s in bm.channels().items():
        if not name.startswith('truth.'):
            by_topic.setdefault(s.topic, {})[name] = s
    out = []
    for topic, chans in by_topic.items():
        wants = {bm.stamp_of(s) for s in chans.values()} or {bm.time_source}
        if len(wants) > 1:
            raise mp.MappingError(f'{bm.source}: channels of topic {topic} ask for different time sources '
                                  f'({", ".join(sorted(wants))}); use one per topic')
        out.append(TopicInput(topic, chans, wants.pop(), types.get(topic)))
    return out


def timeline_channels(inputs: Sequence[TopicInput]) -> dict[str, tuple[str, str]]:
    """``LiveTimeline``'s channels: name -> (topic, rule)."""
    return {name: (ti.topic, channel_rule(name)) for ti in inputs for name in ti.channels}


def field_reader(path: str) -> Callable[[Any], float]:
    """A function reading the number at ``path`` from a message object; NaN where it cannot
    (an index beyond a sequence, a name not in it, a non-number)."""
    steps = parse_path(path)

    def read(msg: Any) -> float:
        obj = msg
        try:
            for st in steps:
                if isinstance(st, str):
                    obj = getattr(obj, st)
                elif isinstance(st, int):
                    obj = obj[st]
                else:
                    obj = next(e for e in obj if any(getattr(e, f) == st[0] for f in _string_fields(e)))
            return float(obj)
        except (AttributeError, IndexError, KeyError, StopIteration, TypeError, ValueError):
            return math.nan
    return read


def _string_fields(msg: Any) -> list[str]:
    return [f for f, t in msg.get_fields_and_field_types().items() if t.startswith('string')]


def check_field(cls: type, path: str) -> None:
    """Raise FieldPathError when the field names of ``path`` are not in the message class
    (indices into sequences are only known with a message: they read NaN when beyond)."""
    fields = cls.get_fields_and_field_types()
    where = cls.__name__
    for st in parse_path(path):
        if not isinstance(st, str):
            return
        if st not in fields:
            raise FieldPathError(f'no field {st!r} in {where}; '
                                 f'its fields: {", ".join(f"{k} ({v})" for k, v in fields.items())}')
        sub = getattr(cls(), st)
        if not hasattr(sub, 'get_fields_and_field_types'):
            return
        cls, where, fields = type(sub), f'{where}.{st}', sub.get_fields_and_field_types()


def convert(source: mp.Source, raw: float) -> float:
    """``sign * (scale * raw + offset)``, NaN beyond ``bags.extract.IMPLAUSIBLE`` (as the replay)."""
    v = source.value(raw)
    return v if abs(v) <= IMPLAUSIBLE else math.nan
