"""Assembling the estimator's samples from messages on several topics (ROS-free).

The EKF node (and anything else that feeds the estimator from separate topics) puts every
arriving message into a :class:`StampSynchronizer`; it groups messages by header stamp and
releases samples strictly in stamp order. The oldest pending sample goes when

1. all *awaited* topics of its stamp have arrived ('complete'), or
2. it has waited ``timeout`` seconds (receive time) for the rest ('timeout', NaN for what is
   missing), or
3. more than ``max_pending`` samples are pending ('overflow', with what it has).

A complete sample behind an older incomplete one waits for it (at most ``timeout``): that is the
reorder window. With ``period_ns`` (the sample time) set, a complete sample more than 1.5 periods
after the last released one also waits (at most ``timeout``, then it goes as 'complete') for the
samples in between, whose messages may still be on their way.

A topic is awaited while it is alive: it is part of the last released sample, or it delivered a
message within the last ``topic_timeout`` seconds (receive time; a topic never heard of counts
from the first message of any topic). So a sensor that dies delays the samples of the next
``topic_timeout`` seconds by at most ``timeout`` each, and then no longer, while after a pause of
the whole stream the first sample still waits for every topic of the sample before the pause.
Stamps within ``tolerance`` of a pending sample's stamp join that sample; the sample keeps its
first stamp. Nothing grows without bound: at most ``max_pending`` samples are held.

Time rules (each counted in :class:`SyncCounters`):

- **Out of order** within the window: a message older than a pending sample but newer than the
  last released one joins (or opens) its own sample, samples still go in stamp order, and it is
  counted in ``out_of_order``.
- **Duplicate**: a second message of one topic for one stamp (pending, or already released and
  still remembered, the last ``max_pending`` released samples) is dropped (the first is kept) and
  counted in ``duplicates``.
- **Late**: any other message whose stamp is at or before the last released sample (its sample
  is gone) is dropped and counted in ``late``.
- **Backwards time jump**: a stamp more than ``jump_threshold`` seconds before the last released
  sample (a looped bag, a restarted simulator) is not late but a new timeline: the pending samples
  of the old one are dropped (``dropped_on_jump``), the synchroniser resets, ``time_jumps`` is
  counted, the message opens the first sample of the new timeline, and the first sample released
  after it carries ``time_jump = (old stamp, new stamp)`` so that the consumer resets its filter
  (the EKF node keeps the learned parameters) before stepping it.

:func:`sample_inputs` turns one sample's messages into the estimator's arguments, and
:class:`InputHold` holds steer and wheel speed over short gaps (``input_timeout`` of the
estimator configuration, in measurement time).
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..interface import Channel, front_wheel_speed, get_field


@dataclass
class Sample:
    """The messages of one stamp (``topic -> message``), as released by the synchroniser."""

    stamp: int                                  # ns, the measurement time
    messages: dict[str, Any]
    missing: tuple[str, ...] = ()               # synchronised topics without a message
    reason: str = 'complete'                    # complete (all awaited topics), timeout, overflow, flush
    time_jump: tuple[int, int] | None = None    # first sample after a backwards jump: (last stamp before, first after)

    @property
    def complete(self) -> bool:
        return not self.missing


@dataclass
class SyncCounters:
    messages: int = 0
    late: int = 0                 # dropped: stamp at or before the last released sample
    duplicates: int = 0           # dropped: a second message of one topic for one stamp (the first is kept)
    time_jumps: int = 0           # backwards jumps beyond jump_threshold (synchroniser reset)
    dropped_on_jump: int = 0      # pending samples of the old timeline dropped at a jump
    out_of_order: int = 0         # messages older than a pending sample (reordered)
    gap_waits: int = 0            # complete samples held for a missing predecessor (period_ns)
    released: int = 0
    incomplete: int = 0           # released with some topic missing
    timeouts: int = 0
    overflows: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)


@dataclass
class _Pending:
    stamp: int
    first: float                  # receive time of its first message
    messages: dict[str, Any]
    gap_wait: bool = False        # held for a missing predecessor (counted once)


class StampSynchronizer:
    def __init__(self, topics: Iterable[str], tolerance_ns: int = 0, timeout: float = 0.1,
                 max_pending: int = 50, topic_timeout: float = 0.5, jump_threshold: float = 1.0,
                 period_ns: int = 0) -> None:
        self.topics = tuple(dict.fromkeys(topics))
        if not self.topics:
            raise ValueError('StampSynchronizer needs at least one topic')
        if tolerance_ns < 0 or not timeout > 0 or max_pending < 1 or not topic_timeout > timeout \
                or not jump_threshold > 0:
            raise ValueError(f'StampSynchronizer needs tolerance_ns >= 0, timeout > 0, max_pending >= 1, '
                             f'topic_timeout > timeout and jump_threshold > 0; got {tolerance_ns}, {timeout}, '
                             f'{max_pending}, {topic_timeout}, {jump_threshold}')
        self.jump_threshold_ns = int(round(jump_threshold * 1e9))
        self.period_ns = max(int(period_ns), 0)
        self.tolerance_ns = int(tolerance_ns)
        self.timeout = float(timeout)
        self.max_pending = int(max_pending)
        self.topic_timeout = float(topic_timeout)
        self.reset()

    def reset(self) -> None:
        """Forget pending samples and the last released stamp (counters are kept)."""
        self._pending: dict[int, _Pending] = {}
        self._last_released: int | None = None
        self._first_seen: float | None = None
        self._last_seen: dict[str, float] = {}
        self._last_topics: frozenset[str] = frozenset()
        self._recent: deque[tuple[int, frozenset[str]]] = deque(maxlen=self.max_pending)   # released
        self._jump: tuple[int, int] | None = None
        if not hasattr(self, 'counters'):
            self.counters = SyncCounters(per_topic={t: 0 for t in self.topics})

    # -- state ------------------------------------------------------------------------------
    @property
    def pending(self) -> int:
        return len(self._pending)

    @property
    def last_released(self) -> int | None:
        return self._last_released

    def last_seen(self, topic: str) -> float | None:
        return self._last_seen.get(topic)

    def awaited(self, now: float) -> tuple[str, ...]:
        """The topics a sample waits for at receive time ``now`` (see the module docstring)."""
        if self._first_seen is None:
            return self.topics
        return tuple(t for t in self.topics if t in self._last_topics
                     or now - self._last_seen.get(t, self._first_seen) < self.topic_timeout)

    # -- feeding ----------------------------------------------------------------------------
    def add(self, topic: str, stamp: int, msg: Any, now: float) -> list[Sample]:
        """File one message (receive time ``now``, s); returns the samples it releases, oldest first."""
        if topic not in self.counters.per_topic:
            raise KeyError(f'topic {topic!r} is not synchronised; topics: {", ".join(self.topics)}')
        c = self.counters
        c.messages += 1
        c.per_topic[topic] += 1
        if self._first_seen is None:
            self._first_seen = now
        self._last_seen[topic] = now
        stamp = int(stamp)
        last = self._last_released
        if last is not None and stamp < last - self.jump_threshold_ns:
            c.time_jumps += 1
            c.dropped_on_jump += len(self._pending)
            self.reset()
            self._jump = (last, stamp)
            self._first_seen = now
            self._last_seen[topic] = now
        elif last is not None and stamp <= last + self.tolerance_ns:
            if any(abs(k - stamp) <= self.tolerance_ns and topic in topics for k, topics in self._recent):
                c.duplicates += 1
            else:
                c.late += 1
            return self.poll(now)
        key = self._match(stamp)
        if key is None:
            key = stamp
            if self._pending and key < max(self._pending):
                c.out_of_order += 1
            self._pending[key] = _Pending(stamp, now, {})
        entry = self._pending[key]
        if topic in entry.messages:
            c.duplicates += 1
        else:
            entry.messages[topic] = msg
        return self.poll(now)

    def poll(self, now: float) -> list[Sample]:
        """Samples released by completion, a timeout or the pending bound, oldest first (call it now and then)."""
        out: list[Sample] = []
        awaited = None
        while self._pending:
            key = min(self._pending)
            entry = self._pending[key]
            if awaited is None:
                awaited = self.awaited(now)
            if all(t in entry.messages for t in awaited):
                reason = 'complete'
                if self.period_ns and self._last_released is not None \
                        and key - self._last_released > 1.5 * self.period_ns and now - entry.first < self.timeout:
                    if not entry.gap_wait:
                        entry.gap_wait = True
                        self.counters.gap_waits += 1
                    break
            elif len(self._pending) > self.max_pending:
                reason = 'overflow'
                self.counters.overflows += 1
            elif now - entry.first >= self.timeout:
                reason = 'timeout'
                self.counters.timeouts += 1
            else:
                break
            out.append(self._release(key, reason))
        return out

    def flush(self) -> list[Sample]:
        """Release everything pending (at shutdown or before a reset)."""
        out = []
        while self._pending:
            out.append(self._release(min(self._pending), 'flush'))
        return out

    # -- internals --------------------------------------------------------------------------
    def _match(self, stamp: int) -> int | None:
        if stamp in self._pending:
            return stamp
        if self.tolerance_ns:
            near = [k for k in self._pending if abs(k - stamp) <= self.tolerance_ns]
            if near:
                return min(near, key=lambda k: abs(k - stamp))
        return None

    def _release(self, key: int, reason: str) -> Sample:
        entry = self._pending.pop(key)
        missing = tuple(t for t in self.topics if t not in entry.messages)
        c = self.counters
        c.released += 1
        if missing:
            c.incomplete += 1
        if self._last_released is None or key > self._last_released:
            self._last_released = key
            self._last_topics = frozenset(entry.messages)
        self._recent.append((key, frozenset(entry.messages)))
        jump, self._jump = self._jump, None
        return Sample(entry.stamp, entry.messages, missing, reason, jump)


def sample_inputs(messages: Mapping[str, Any], sensors: Sequence[Channel], steer: Channel,
                  wheel_front_left: Channel, wheel_front_right: Channel) -> tuple[np.ndarray, float, float]:
    """``(measurements, steer, w)`` of one sample for ``Estimator.step``: NaN where a message or
    value is missing; ``w`` is the mean of the finite front wheel speeds (``interface.front_wheel_speed``)."""
    def value(ch: Channel) -> float:
        msg = messages.get(ch.topic)
        if msg is None:
            return math.nan
        try:
            return float(get_field(msg, ch.field))
        except (AttributeError, KeyError, TypeError, ValueError):
            return math.nan
    y = np.array([value(ch) for ch in sensors], dtype=float)
    return y, value(steer), front_wheel_speed(value(wheel_front_left), value(wheel_front_right))


class InputHold:
    """Holds the last finite steer and wheel speed for at most ``timeout_ns`` of measurement time."""

    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = int(timeout_ns)
        self.held = 0             # samples that used a held value
        self.missing = 0          # samples without a usable value
        self.reset()

    def reset(self) -> None:
        """Forget the held values (counters are kept)."""
        self._last: dict[str, tuple[int, float]] = {}

    def __call__(self, name: str, stamp: int, value: float) -> float:
        if math.isfinite(value):
            self._last[name] = (stamp, value)
            return value
        last = self._last.get(name)
        if last is not None and 0 <= stamp - last[0] <= self.timeout_ns:
            self.held += 1
            return last[1]
        self.missing += 1
        return math.nan
