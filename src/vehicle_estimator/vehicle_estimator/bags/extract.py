"""Bag + mapping -> numeric channels on a common timeline (shared by replay and identify)."""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import cdr
from .bagfile import Bag, ReadResult
from .errors import BagDataError, FieldPathError, MappingError, MessageDecodeError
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

    def timeline(self, step_topic: str, T: float, input_timeout: float, time_jump: float) -> Timeline:
        tl = build(self.topics, self.channels, step_topic, T, input_timeout, time_jump)
        tl.warnings = self.warnings + tl.warnings
        return tl


def _rule(name: str) -> str:
    """How a channel is sampled at the steps (see timeline): inputs hold, the rest window."""
    return 'hold' if name == 'steer' or name.startswith('w.') else 'window'


def parameter_sources(topic: str, names: Sequence[str]) -> dict[str, Source]:
    return {f'param.{n}': Source(topic, f'parameters[{n}].value', quantity='parameter') for n in names}


def load_channels(bag: Bag, mapping: BagMapping, parameters: Sequence[str] = (),
                  optional: Sequence[str] = ()) -> Channels:
    """Read and decode every channel of ``mapping`` (plus true ``parameters`` when the mapping
    names a true-parameter topic). Channels whose name starts with one of ``optional`` are
    dropped (with a warning) when their topic is missing instead of failing."""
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

    t0 = time.perf_counter()
    read = bag.read(needed)
    t1 = time.perf_counter()
    topics: dict[str, TopicTimes] = {}
    channels: dict[str, tuple[str, np.ndarray, str]] = {}
    counts, bad, implausible = {}, {}, {}
    for topic, chans in by_topic.items():
        tm = read.topics.get(topic)
        dec = decoders[topic]
        if tm is None or not len(tm):
            topics[topic] = TopicTimes(np.zeros(0, np.int64), np.zeros(0, np.int64))
            for name, s in chans.items():
                channels[name] = (topic, np.zeros(0), _rule(name))
            counts[topic] = 0
            continue
        values, stamps, ok = dec.decode(tm.datas)
        cdr.raise_if_all_failed(dec, topic, len(tm))
        counts[topic] = len(tm)
        bad[topic] = int((~ok).sum())
        if bad[topic]:
            warnings.append(f'{topic}: {bad[topic]} of {len(tm)} messages could not be decoded and were dropped '
                            f'(first: {dec.failed[0][1]})')
        st = stamps if stamps is not None else tm.log_times
        topics[topic] = TopicTimes(st[ok], tm.order[ok])
        col = {r.path: j for j, r in enumerate(dec.resolved)}
        for name, s in chans.items():
            raw = values[ok, col[s.field]]
            val = s.sign * (s.scale * raw + s.offset)
            wild = np.abs(val) > IMPLAUSIBLE
            if wild.any():
                implausible[name] = int(wild.sum())
                warnings.append(f'{name} ({topic} {s.field}): {implausible[name]} value(s) beyond {IMPLAUSIBLE:g} '
                                f'treated as missing')
                val = np.where(wild, np.nan, val)
            channels[name] = (topic, val, _rule(name))
    t2 = time.perf_counter()
    warnings = list(bag.notes) + warnings
    if read.error is not None:
        warnings.append(str(read.error))
    return Channels(topics, channels, read, counts, bad, implausible, stamp_src, t1 - t0, t2 - t1, warnings)


def require_samples(ch: Channels, names: Sequence[str], what: str) -> None:
    empty = [n for n in names if n in ch.channels and not len(ch.channels[n][1])]
    if empty:
        raise BagDataError(f'no messages for {what}: {", ".join(empty)} '
                           f'(topics {", ".join(sorted({ch.channels[n][0] for n in empty}))})')
