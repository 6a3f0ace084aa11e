"""The timeline rules of :mod:`.timeline`, applied while the bag is read (the replay's streaming).

:func:`.timeline.build` needs every decoded number of the log at once; :class:`StreamTimeline`
gets the decoded messages batch by batch (file order, as :meth:`Bag.read` hands them over) and
releases the steps as soon as nothing still to come can change them, with the same numbers as
``build``. What it carries from batch to batch is small: per topic the latest kept time and the
piece number (order rule, backward jumps), the newest sample at or before the last released
step (inputs are held or interpolated from it), the samples not yet behind that step, the
decimation's last step and the not yet released steps of the step topic.

When is a step at time t of segment s final? Per topic, kept times within a piece strictly
increase, so every later message of a topic that is in piece s with latest kept time c has a
time > c (or is dropped, or starts piece s + 1). A step with t <= c of every channel topic (or
whose topics are past piece s, or have been read completely) cannot change any more. A topic
counts as read completely at the end of the file, or earlier when the bag's index (the MCAP
summary statistics) says how many messages it has and that many were read; so a topic that ends
early or is empty does not hold the rest of the log back. What stays pending is bounded by the
lag between topics (a silent input holds the steps back until it sends again or its count is
reached), not by the log's length.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from .timeline import (STEP_TOLERANCE, OrderStats, axle_speed, free_axle_speed, hold_index, input_at, order_rule, pick,
                       window_index)

INF = np.iinfo(np.int64).max
NEG = np.iinfo(np.int64).min


@dataclass
class StepBlock:
    """Released steps of one segment that have fresh inputs, with every channel sampled."""

    segment: int
    stamps: np.ndarray                     # (K,) int64 ns
    values: dict[str, np.ndarray]          # channel -> (K,), plus input.steer, input.w and input.w_free


@dataclass
class SegmentStats:
    index: int
    steps: int = 0                         # with fresh inputs (estimated)
    skipped: int = 0                       # without fresh inputs
    decimated: int = 0                     # step-topic messages within 0.75 T of a step
    first: int | None = None               # first and last step with fresh inputs (ns)
    last: int | None = None
    all_steps: int = 0                     # every step, skipped ones included
    wheels_disagree: int = 0               # steps whose driven wheels disagree (interface.wheels_disagree)
    diffs: dict[int, int] = field(default_factory=dict)    # step spacing (ns) -> how often

    def median_period_ns(self) -> float:
        """``np.median(np.diff(steps))`` from the counted spacings."""
        n = sum(self.diffs.values())
        lo, hi = (n - 1) // 2, n // 2
        a = b = None
        seen = 0
        for d in sorted(self.diffs):
            c = self.diffs[d]
            if a is None and seen + c > lo:
                a = d
            if seen + c > hi:
                b = d
                break
            seen += c
        return float(a) if a == b else (float(a) + float(b)) / 2


class _Piece:
    """Kept messages of one topic in one piece, not yet behind the last released step."""

    __slots__ = ('parts', 'stamps', 'values')

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self.stamps: np.ndarray | None = None
        self.values: dict[str, np.ndarray] = {}

    def add(self, stamps: np.ndarray, values: dict[str, np.ndarray]) -> None:
        self.parts.append((stamps, values))

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        if self.parts:
            st = [] if self.stamps is None else [self.stamps]
            st += [p[0] for p in self.parts]
            names = self.parts[0][1].keys()
            vals = {k: ([self.values[k]] if self.stamps is not None else []) + [p[1][k] for p in self.parts]
                    for k in names}
            self.stamps = np.concatenate(st) if len(st) > 1 else st[0]
            self.values = {k: (np.concatenate(v) if len(v) > 1 else v[0]) for k, v in vals.items()}
            self.parts = []
        assert self.stamps is not None
        return self.stamps, self.values

    def drop_before(self, t: int) -> None:
        """Forget the samples older than the newest one at or before ``t``."""
        st, vals = self.arrays()
        j = int(np.searchsorted(st, t, side='right')) - 1
        if j > 0:
            self.stamps = st[j:]
            self.values = {k: v[j:] for k, v in vals.items()}


class _Topic:
    def __init__(self, name: str, channels: list[str], expected: int | None) -> None:
        self.name = name
        self.channels = channels
        self.cur: int | None = None        # latest kept time
        self.piece = 0
        self.stats = OrderStats()
        self.kept: dict[int, int] = {}     # piece -> kept messages
        self.pieces: dict[int, _Piece] = {}
        self.expected = expected           # messages in the bag (its index), None when unknown
        self.read = 0
        self.done = expected == 0
        self.waived: tuple[int, int] | None = None     # (segment, time): not waited for up to then (live)

    def frontier(self, s: int) -> int:
        """Every message of piece ``s`` still to come is later than this (or is not waited for)."""
        if self.done or self.piece > s:
            return INF
        f = self.cur if self.piece == s and self.cur is not None else NEG
        if self.waived is not None and self.waived[0] == s:
            f = max(f, self.waived[1])
        return f


class StreamTimeline:
    """Incremental :func:`.timeline.build`: :meth:`feed` the decoded messages of each batch,
    :meth:`advance` to get the steps that are final, :meth:`finish` at the end of the file."""

    def __init__(self, channels: Mapping[str, tuple[str, str]], topics: Iterable[str], step_topic: str, T: float,
                 input_timeout: float, time_jump: float, expected: Mapping[str, int | None] | None = None,
                 interpolate: bool = True) -> None:
        """``channels``: name -> (topic, rule) with rule ``window`` or ``hold`` (see ``build``);
        ``topics``: every topic read (their order statistics are reported); ``expected``:
        messages per topic according to the bag's index (None: unknown); ``interpolate``: the
        inputs between their samples (``timeline.input_at``)."""
        self.T = T
        self.interpolate = interpolate
        self.T_ns = int(round(T * 1e9))
        self.jump_ns = int(round(time_jump * 1e9))
        self.timeout_ns = int(round(input_timeout * 1e9))
        self.gap = int(round(STEP_TOLERANCE * self.T_ns))
        self.step_topic = step_topic
        self.rules = {name: rule for name, (_topic, rule) in channels.items()}
        expected = expected or {}
        names = list(dict.fromkeys(list(topics) + [t for t, _ in channels.values()] + [step_topic]))
        self.topics = {t: _Topic(t, [n for n, (tt, _) in channels.items() if tt == t], expected.get(t))
                       for t in names}
        self.channel_topics = [tp for tp in self.topics.values() if tp.channels]
        # the step topic's steps per piece (decimated on arrival), not yet released
        self.steps: dict[int, list[np.ndarray]] = {}
        self.dec_piece = -1
        self.dec_last: int | None = None
        self.decimated: dict[int, int] = {}
        self.seg = 0                       # the segment being released
        self.last_step: int | None = None  # last released step of it (skipped or not)
        self.segments: list[SegmentStats] = []
        self.warnings: list[str] = []
        self.finished = False

    # -- input ----------------------------------------------------------------------------------
    def feed(self, topic: str, stamps: np.ndarray, values: Mapping[str, np.ndarray], read: int) -> None:
        """Decoded messages of one topic in file order (``read``: messages read, undecodable
        ones included, for the completeness count)."""
        tp = self.topics[topic]
        tp.read += read
        if tp.expected is not None and tp.read >= tp.expected:
            tp.done = True
        n = len(stamps)
        if n == 0:
            return
        stamps = np.asarray(stamps, dtype=np.int64)
        if (tp.cur is None or int(stamps[0]) > tp.cur) and (n == 1 or bool(np.all(np.diff(stamps) > 0))):
            runs = [(tp.piece, 0, n)]
            keep = None
            tp.cur = int(stamps[-1])
        else:
            keep, piece, tp.cur, tp.piece = order_rule(stamps, tp.cur, tp.piece, self.jump_ns, tp.stats)
            idx = np.flatnonzero(keep)
            stamps = stamps[idx]
            values = {k: np.asarray(v)[idx] for k, v in values.items()}
            piece = piece[idx]
            runs = []
            if len(idx):
                cuts = np.flatnonzero(np.diff(piece)) + 1
                bounds = [0, *cuts.tolist(), len(idx)]
                runs = [(int(piece[a]), a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        for p, a, b in runs:
            st_p = stamps[a:b]
            tp.kept[p] = tp.kept.get(p, 0) + (b - a)
            if tp.channels:
                tp.pieces.setdefault(p, _Piece()).add(st_p, {k: np.asarray(values[k])[a:b] for k in tp.channels})
            if topic == self.step_topic:
                self._decimate(p, st_p)

    def _decimate(self, p: int, st: np.ndarray) -> None:
        """``timeline.decimate`` continued across batches (each piece starts with a step)."""
        if p != self.dec_piece:
            self.dec_piece, self.dec_last = p, None
        last = self.dec_last
        if (last is None or int(st[0]) - last >= self.gap) and bool(np.all(np.diff(st) >= self.gap)):
            chosen = st
        else:
            out = []
            for s in st.tolist():
                if last is None or s - last >= self.gap:
                    out.append(s)
                    last = s
            chosen = np.asarray(out, dtype=np.int64)
        if len(chosen):
            self.dec_last = int(chosen[-1])
            self.steps.setdefault(p, []).append(chosen)
        self.decimated[p] = self.decimated.get(p, 0) + len(st) - len(chosen)

    # -- output ---------------------------------------------------------------------------------
    def advance(self) -> list[StepBlock]:
        """The steps that nothing still to come can change."""
        out: list[StepBlock] = []
        step = self.topics[self.step_topic]
        while not self.finished:
            s = self.seg
            started = step.kept.get(s, 0) > 0
            if not started:
                if step.done:
                    self.finished = True
                break
            complete = step.done or step.piece > s        # every step of segment s is known
            limit = min((tp.frontier(s) for tp in self.channel_topics), default=INF)
            parts = self.steps.get(s, [])
            if parts:
                st = np.concatenate(parts) if len(parts) > 1 else parts[0]
                k = len(st) if limit == INF else int(np.searchsorted(st, limit, side='right'))
                if k:
                    out += self._release(s, st[:k])
                self.steps[s] = [st[k:]] if k < len(st) else []
                if k < len(st):
                    break
            if not complete:
                break
            self._close(s)
        return out

    def finish(self) -> list[StepBlock]:
        """At the end of the file: everything is read, release the rest."""
        for tp in self.topics.values():
            tp.done = True
        out = self.advance()
        nseg = self.segments[-1].index + 1 if self.segments else 0
        for tp in self.topics.values():
            tp.stats.beyond_last_segment = int(sum(n for p, n in tp.kept.items() if p >= nseg))
        return out

    def _stats(self, s: int) -> SegmentStats:
        if not self.segments or self.segments[-1].index != s:
            self.segments.append(SegmentStats(s))
        return self.segments[-1]

    def _release(self, s: int, steps: np.ndarray) -> list[StepBlock]:
        seg = self._stats(s)
        prev0 = self.last_step if self.last_step is not None else int(steps[0]) - self.T_ns
        K = len(steps)
        vals: dict[str, np.ndarray] = {}
        for tp in self.channel_topics:
            piece = tp.pieces.get(s)
            if piece is None:
                for name in tp.channels:
                    vals[name] = np.full(K, np.nan)
                continue
            cs, cv = piece.arrays()
            index = {}                     # per rule, once for the topic's channels
            for name in tp.channels:
                rule = self.rules[name]
                if rule not in index:
                    index[rule] = (hold_index(cs, steps, self.timeout_ns) if rule == 'hold'
                                   else window_index(cs, steps, self.T_ns, prev0=prev0))
                vals[name] = (input_at(cs, cv[name], steps, index[rule], self.timeout_ns, self.interpolate)
                              if rule == 'hold' else pick(cv[name], index[rule]))
            piece.drop_before(int(steps[-1]))
        steer = vals.get('steer', np.full(K, np.nan))
        w, split = axle_speed(vals, K)
        good = np.isfinite(steer) & np.isfinite(w)
        seg.wheels_disagree += int(np.count_nonzero(split & good))
        vals['input.steer'] = steer
        vals['input.w'] = w
        vals['input.w_free'] = free_axle_speed(vals, K)
        d = np.diff(steps) if self.last_step is None else np.diff(steps, prepend=self.last_step)
        if len(d):
            u, c = np.unique(d, return_counts=True)
            for a, b in zip(u.tolist(), c.tolist()):
                seg.diffs[a] = seg.diffs.get(a, 0) + b
        seg.all_steps += K
        self.last_step = int(steps[-1])
        n_good = int(good.sum())
        seg.skipped += K - n_good
        if not n_good:
            return []
        if n_good < K:
            steps = steps[good]
            vals = {k: v[good] for k, v in vals.items()}
        if seg.first is None:
            seg.first = int(steps[0])
        seg.last = int(steps[-1])
        seg.steps += n_good
        return [StepBlock(s, steps, vals)]

    def _close(self, s: int) -> None:
        seg = self._stats(s)
        seg.decimated = self.decimated.pop(s, 0)
        if seg.all_steps > 2:
            period = seg.median_period_ns() / 1e9
            if abs(period - self.T) > 0.1 * self.T:
                self.warnings.append(
                    f'segment {s}: steps every {period * 1e3:.1f} ms on {self.step_topic}, but the filter '
                    f'period T is {self.T * 1e3:.1f} ms; set filter.T to the step topic\'s period or step on '
                    f'a topic at least as fast as 1/T')
        for tp in self.topics.values():
            tp.pieces.pop(s, None)
        self.steps.pop(s, None)
        self.seg += 1
        self.last_step = None

    @property
    def order_stats(self) -> dict[str, OrderStats]:
        return {t: tp.stats for t, tp in self.topics.items()}

    @property
    def pending_messages(self) -> int:
        """Samples held for steps not yet released (what the streaming keeps in memory)."""
        n = 0
        for tp in self.topics.values():
            for p in tp.pieces.values():
                n += sum(len(x[0]) for x in p.parts) + (0 if p.stamps is None else len(p.stamps))
        return n


def block_inputs(block: StepBlock, sensor_channels: list[str], a: int = 0, b: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(Y, steer, w, w_free)`` of the steps ``a:b`` of a block for ``Estimator.run_block``: the
    sensor channels (``sensor.<name>``) as columns in the configured order."""
    v, b = block.values, len(block.stamps) if b is None else b
    Y = np.column_stack([v[c][a:b] for c in sensor_channels]) if sensor_channels else np.zeros((b - a, 0))
    return Y, v['input.steer'][a:b], v['input.w'][a:b], v['input.w_free'][a:b]


@dataclass
class LiveCounters:
    messages: int = 0
    late: int = 0                  # arrived for a step already released (not waited for)
    waits: int = 0                 # times the steps stopped waiting for a silent topic
    steps_waited_out: int = 0      # steps released without every topic's message at or after them
    overflow: int = 0              # samples forgotten to bound what a stalled step topic keeps
    waited_for: dict[str, int] = field(default_factory=dict)    # topic -> steps released without it


class LiveTimeline(StreamTimeline):
    """The replay's rules on messages as they arrive (``ekf_node``): :meth:`add` each message
    at its receive time, :meth:`poll` now and then, :meth:`finish` at the end.

    A step is released once every channel topic has a message at or after it: then nothing still
    to come can change it, and its numbers are the replay's. A step that has waited ``wait``
    seconds (receive time) for a silent topic goes without it: that topic's window channels are
    NaN there and its held inputs what they were; a message that then comes for a released step
    is counted ``late``. Everything else (per-topic order, backward jumps as segments, the
    decimation to at most one step per T, windows, holds, the input timeout) is :mod:`.timeline`.
    Memory is bounded: a topic keeps at most ``max_samples`` samples while no step uses them."""

    def __init__(self, channels: Mapping[str, tuple[str, str]], topics: Iterable[str], step_topic: str, T: float,
                 input_timeout: float, time_jump: float, wait: float, max_samples: int = 5000,
                 interpolate: bool = True) -> None:
        super().__init__(channels, topics, step_topic, T, input_timeout, time_jump, interpolate=interpolate)
        self._args = (channels, tuple(topics), step_topic, T, input_timeout, time_jump, None, interpolate)
        self.wait = float(wait)
        self.max_samples = int(max_samples)
        self.live = LiveCounters(waited_for={t: 0 for t in self.topics})
        self.released_steps = 0                # every step released, skipped ones included
        self.closed = SegmentStats(-1)         # totals of the closed segments
        self.recent: deque[int] = deque(maxlen=250)           # the last steps released (ns)
        self._arrivals: deque[tuple[int, int, float]] = deque()   # step-topic messages: (piece, time, received)

    def restart(self) -> None:
        """Forget every sample and step (``~/reset``: what comes next starts afresh, a replay from
        the start included); the counts are kept."""
        live, totals, released = self.live, self.stats(), self.released_steps
        old = self.topics
        StreamTimeline.__init__(self, *self._args)
        self.live, self.closed, self.released_steps = live, totals, released
        for name, tp in self.topics.items():
            tp.stats, tp.read = old[name].stats, old[name].read
        self.recent.clear()
        self._arrivals.clear()

    def add(self, topic: str, stamp: int, values: Mapping[str, float], now: float) -> list[StepBlock]:
        """One message of ``topic`` (its channels' values) received at ``now`` (s, monotonic)."""
        tp = self.topics[topic]
        self.live.messages += 1
        last = self.last_step
        if (last is not None and tp.piece == self.seg and (tp.cur is None or stamp > tp.cur)
                and last - self.jump_ns < stamp <= last):
            self.live.late += 1
        self.feed(topic, np.array([stamp], np.int64), {k: np.array([values[k]], float) for k in tp.channels}, 1)
        if topic == self.step_topic and tp.cur == stamp:
            self._arrivals.append((tp.piece, stamp, now))
        if tp.read % 256 == 0:
            self._bound(tp)
        return self.poll(now)

    def poll(self, now: float) -> list[StepBlock]:
        """The steps that are final, or have waited long enough for a silent topic."""
        out = self.advance()
        arr = self._arrivals
        while arr and (arr[0][0] < self.seg or arr[0][0] == self.seg and self.last_step is not None
                       and arr[0][1] <= self.last_step):
            arr.popleft()
        due = None
        for piece, stamp, received in arr:
            if piece != self.seg or now - received < self.wait:
                break
            due = stamp
        if due is not None:
            silent = [tp for tp in self.channel_topics if tp.frontier(self.seg) < due]
            for tp in silent:
                tp.waived = (self.seg, due)
            n0 = self.released_steps
            out += self.advance()
            n = self.released_steps - n0
            if n and silent:
                self.live.waits += 1
                self.live.steps_waited_out += n
                for tp in silent:
                    self.live.waited_for[tp.name] += n
        return out

    def _release(self, s: int, steps: np.ndarray) -> list[StepBlock]:
        self.released_steps += len(steps)
        self.recent.extend(steps.tolist())
        out = super()._release(s, steps)
        diffs = self.segments[-1].diffs
        if len(diffs) > 2000:                  # jittered stamps: keep the common spacings only
            keep = sorted(diffs, key=diffs.get, reverse=True)[:1000]
            self.segments[-1].diffs = {d: diffs[d] for d in keep}
        return out

    def _close(self, s: int) -> None:
        super()._close(s)
        seg = self.segments[-1]
        c = self.closed
        c.steps, c.skipped, c.decimated = c.steps + seg.steps, c.skipped + seg.skipped, c.decimated + seg.decimated
        c.wheels_disagree += seg.wheels_disagree
        del self.segments[:-1]
        del self.warnings[:-10]
        for tp in self.topics.values():
            for p in [p for p in tp.kept if p < s]:
                del tp.kept[p]

    def _bound(self, tp: _Topic) -> None:
        for piece in tp.pieces.values():
            st, vals = piece.arrays()
            if len(st) > self.max_samples:
                cut = len(st) - self.max_samples // 2
                piece.stamps, piece.values = st[cut:], {k: v[cut:] for k, v in vals.items()}
                self.live.overflow += cut

    def stats(self) -> SegmentStats:
        """Steps, skipped steps and decimated messages of every segment so far."""
        c, cur = self.closed, (self.segments[-1] if self.segments and self.segments[-1].index == self.seg else None)
        if cur is None:
            return SegmentStats(-1, c.steps, c.skipped, c.decimated + self.decimated.get(self.seg, 0),
                                wheels_disagree=c.wheels_disagree)
        return SegmentStats(-1, c.steps + cur.steps, c.skipped + cur.skipped,
                            c.decimated + self.decimated.get(self.seg, 0),
                            wheels_disagree=c.wheels_disagree + cur.wheels_disagree)

    def step_period(self) -> float:
        """Median spacing (s) of the last steps released, NaN before two."""
        if len(self.recent) < 2:
            return float('nan')
        return float(np.median(np.diff(np.asarray(self.recent)))) / 1e9
