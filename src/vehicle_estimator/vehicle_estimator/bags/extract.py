"""Bag + mapping -> numeric channels on a common timeline (shared by replay and identify)."""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import cdr
from .bagfile import Bag, ReadResult
from .errors import FieldPathError, MappingError, MessageDecodeError
from .mapping import BagMapping, Source
from .timeline import Timeline, TopicTimes, build

#: Decoded values beyond this magnitude (in SI units, after scale and offset) cannot be physical:
#: they are treated as missing and counted (damaged data that still decodes, a wrong field).
IMPLAUSIBLE = 1e9


@dataclass
class Channels:
    """Decoded channels of a bag: per topic the message times, per channel the values."""

    topics: dict[str, TopicTimes]
    channels: dict[str, tuple[str, np.ndarray, str]]
    read: ReadResult
    messages: dict[str, int] = field(default_factory=dict)       # read per topic
    undecodable: dict[str, int] = field(default_factory=dict)
    implausible: dict[str, int] = field(default_factory=dict)    # per channel
    stamp_source: dict[str, str] = field(default_factory=dict)
    seconds_read: float = 0.0
    seconds_decode: float = 0.0
    warnings: list[str] = field(default_factory=list)
    types: dict[str, str] = field(default_factory=dict)

    def timeline(self, step_topic: str, T: float, input_timeout: float, time_jump: float,
                 interpolate: bool = True) -> Timeline:
        tl = build(self.topics, self.channels, step_topic, T, input_timeout, time_jump, interpolate)
        tl.warnings = self.warnings + tl.warnings
        return tl


def channel_rule(name: str) -> str:
    """How a channel is sampled at the steps (see timeline): inputs ``hold`` (held or
    interpolated, ``time.inputs``), the rest ``window``."""
    return 'hold' if name == 'steer' or name.startswith(('w.', 'w_free.')) else 'window'


def parameter_sources(topic: str, names: Sequence[str]) -> dict[str, Source]:
    return {f'param.{n}': Source(topic, f'parameters[{n}].value', quantity='parameter') for n in names}


@dataclass
class ChannelPlan:
    """What to read and how: per topic its channels (name -> Source), its decoder and time source.
    Shared by the batch reader (:func:`load_channels`) and the replay's streaming reader."""

    bag: Bag
    by_topic: dict[str, dict[str, Source]]
    decoders: dict[str, cdr.BatchDecoder]
    stamp_source: dict[str, str]
    warnings: list[str]
    needed: set[str]
    latency_ns: dict[str, int] = field(default_factory=dict)    # the mapping's time.latency

    def times(self, topic: str, stamps: np.ndarray | None, log_times: np.ndarray) -> np.ndarray:
        """The messages' times: their header stamps (None: the topic's time is the log time) less
        the topic's latency (``time.latency``: measured that much before they were stamped)."""
        st = stamps if stamps is not None else log_times
        lat = self.latency_ns.get(topic, 0)
        return st - lat if lat else st

    def columns(self, topic: str) -> dict[str, int]:
        return {r.path: j for j, r in enumerate(self.decoders[topic].resolved)}

    def channel_values(self, topic: str, values: np.ndarray, implausible: dict[str, int]) -> dict[str, np.ndarray]:
        """The channels of ``topic`` from decoded field columns: ``sign * (scale * raw + offset)``,
        values beyond IMPLAUSIBLE set to NaN (counted into ``implausible``). Element-wise, so a
        log decoded in pieces gives the same numbers as decoded at once."""
        col = self.columns(topic)
        out = {}
        for name, s in self.by_topic[topic].items():
            val = s.value(values[:, col[s.field]])
            wild = np.abs(val) > IMPLAUSIBLE
            if wild.any():
                implausible[name] = implausible.get(name, 0) + int(wild.sum())
                val = np.where(wild, np.nan, val)
            out[name] = val
        return out

    def final_warnings(self, counts: dict[str, int], bad: dict[str, int], first_bad: dict[str, str],
                       implausible: dict[str, int]) -> list[str]:
        """Warnings (and the error for a topic none of whose messages decode) once all is read."""
        out = []
        for topic, chans in self.by_topic.items():
            dec = self.decoders[topic]
            if counts[topic] and bad[topic] == counts[topic]:
                raise MessageDecodeError(f'{topic}: none of its {counts[topic]} messages decode as {dec.typename} '
                                         f'(first: {first_bad.get(topic)})')
            if bad[topic]:
                out.append(f'{topic}: {bad[topic]} of {counts[topic]} messages could not be decoded and were '
                           f'dropped (first: {first_bad.get(topic)})')
            for name, s in chans.items():
                if implausible.get(name):
                    out.append(f'{name} ({topic} {s.field}): {implausible[name]} value(s) beyond {IMPLAUSIBLE:g} '
                               f'treated as missing')
        return out


def plan_channels(bag: Bag, mapping: BagMapping, parameters: Sequence[str] = (),
                  optional: Sequence[str] = ()) -> ChannelPlan:
    """Check every channel of ``mapping`` (plus true ``parameters`` when the mapping names a
    true-parameter topic) against the bag and set up its decoder. Channels whose name starts
    with one of ``optional`` are dropped (with a warning) when their topic is missing instead
    of failing."""
    sources = dict(mapping.channels())
    if mapping.true_parameters and parameters:
        sources.update(parameter_sources(mapping.true_parameters, parameters))
    warnings: list[str] = []
    present = bag.topics
    for name in list(sources):
        if any(name.startswith(p) for p in optional) and sources[name].topic not in present:
            warnings.append(f'{name}: topic {sources[name].topic} not in the bag; not used')
            del sources[name]
    needed = {s.topic for s in sources.values()} | ({mapping.step_on} if mapping.step_on else set())
    bag.require(needed)
    store = bag.typestore
    by_topic: dict[str, dict[str, Source]] = {}
    for name, s in sources.items():
        by_topic.setdefault(s.topic, {})[name] = s
    for topic in needed:
        by_topic.setdefault(topic, {})
    decoders: dict[str, cdr.BatchDecoder] = {}
    stamp_src: dict[str, str] = {}
    for topic, chans in by_topic.items():
        typ = present[topic].type
        if not typ or typ not in store.fielddefs:
            raise MessageDecodeError(f'{bag.path}: topic {topic} has no message definition for type {typ or "?"} '
                                     f'(not embedded in the bag and not installed)')
        wants = {mapping.stamp_of(s) for s in chans.values()} or {mapping.time_source}
        if len(wants) > 1:
            raise MappingError(f'{mapping.source}: channels of topic {topic} ask for different time sources '
                               f'({", ".join(sorted(wants))}); use one per topic')
        src = wants.pop()
        paths = []
        for name, s in chans.items():
            try:
                cdr.resolve(store, typ, s.field)
            except FieldPathError as exc:
                raise FieldPathError(f'{mapping.source}: {name} ({topic} {s.field!r}): {exc}') from None
            paths.append(s.field)
        uniq = list(dict.fromkeys(paths))
        use_header = src == 'header' and cdr.header_paths(store, typ) is not None
        if src == 'header' and not use_header:
            warnings.append(f'{topic}: type {typ} has no header; its log times are used')
        stamp_src[topic] = 'header' if use_header else 'log'
        decoders[topic] = cdr.BatchDecoder(store, typ, uniq, with_stamp=use_header)
    return ChannelPlan(bag, by_topic, decoders, stamp_src, warnings, needed,
                       {t: mapping.latency_ns(t) for t in by_topic if mapping.latency_ns(t)})


def load_channels(bag: Bag, mapping: BagMapping, parameters: Sequence[str] = (),
                  optional: Sequence[str] = ()) -> Channels:
    """Read and decode every channel of ``mapping`` (see :func:`plan_channels`), the whole bag
    at once (identification; the replay streams instead)."""
    plan = plan_channels(bag, mapping, parameters, optional)
    by_topic, decoders, stamp_src, needed = plan.by_topic, plan.decoders, plan.stamp_source, plan.needed
    warnings = list(plan.warnings)
    present = bag.topics

    # decode batch by batch as the bag is read: only numbers are kept, never all raw messages
    parts: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {t: [] for t in by_topic}
    counts = dict.fromkeys(by_topic, 0)
    bad = dict.fromkeys(by_topic, 0)
    first_bad: dict[str, str] = {}
    t_decode = 0.0

    def sink(batch) -> None:
        nonlocal t_decode
        t = time.perf_counter()
        for topic, tm in batch.items():
            if topic not in decoders or not len(tm):
                continue
            dec = decoders[topic]
            before = len(dec.failed)
            values, stamps, ok = dec.decode(tm.datas)
            counts[topic] += len(tm)
            nbad = int((~ok).sum())
            if nbad:
                bad[topic] += nbad
                first_bad.setdefault(topic, dec.failed[before][1] if len(dec.failed) > before else '?')
            st = plan.times(topic, stamps, tm.log_times)
            parts[topic].append((st[ok], tm.order[ok], values[ok]))
        t_decode += time.perf_counter() - t

    t0 = time.perf_counter()
    read = bag.read(needed, sink=sink)
    t_read = time.perf_counter() - t0 - t_decode
    t1 = time.perf_counter()
    topics: dict[str, TopicTimes] = {}
    channels: dict[str, tuple[str, np.ndarray, str]] = {}
    implausible: dict[str, int] = {}
    for topic in by_topic:
        dec = decoders[topic]
        p = parts[topic]
        st = np.concatenate([x[0] for x in p]) if p else np.zeros(0, np.int64)
        order = np.concatenate([x[1] for x in p]) if p else np.zeros(0, np.int64)
        values = np.vstack([x[2] for x in p]) if p else np.zeros((0, len(dec.resolved)))
        p.clear()
        topics[topic] = TopicTimes(st, order)
        for name, val in plan.channel_values(topic, values, implausible).items():
            channels[name] = (topic, val, channel_rule(name))
    warnings += plan.final_warnings(counts, bad, first_bad, implausible)   # raises when none decode
    t_decode += time.perf_counter() - t1
    warnings = list(bag.notes) + warnings
    if read.error is not None:
        warnings.append(str(read.error))
    return Channels(topics, channels, read, counts, bad, implausible, stamp_src, t_read, t_decode, warnings,
                    {t: present[t].type for t in by_topic})
