"""From decoded channels to filter steps: the timing rules of the replay (and of identification).

Rules (also in docs/replay.md, "Replaying a real log"):

* Time: each message's time is its ``header.stamp`` (``time.source: header``, the default; types
  without a header use the log time) or its log time (``time.source: log``).
* Order, per topic, in file order: a message not later than the latest one of its topic is
  dropped and counted (``duplicate`` when equal, ``out_of_order`` when earlier); a message
  earlier by ``time_jump`` (default 1 s) or more is a *backward jump* (a looped or restarted
  recording): the topic starts a new piece. The n-th piece of every topic belongs to the n-th
  *segment*; each segment is replayed from a freshly initialised filter. Pieces beyond the step
  topic's last segment are dropped and counted.
* Steps: the filter steps at the times of the messages of the step topic (``time.step_on``,
  default the topic of the first configured sensor), at most once per filter period T: a message
  makes a step when it is at least 0.75 T after the previous step (a 100 Hz IMU drives a 50 Hz
  filter with every second message).
* Sensors and truth: at a step at t, a channel gives its newest sample with time in
  (t_prev, t], t_prev the previous step (t - T at the first); without one it is NaN for that step
  (the filter predicts without it). Superseded samples within a period are not used.
* Inputs (steer, wheel speeds, vehicle speed): on the line between the newest sample with time
  <= t and the next one (``time.inputs: interpolate``, the default; ``input_at``), else (no next
  one, more than ``input_timeout`` later or not finite; ``time.inputs: hold``) the newest is held;
  one older than the configuration's ``input_timeout`` is stale. w is the mean of the driven
  wheels given (``interface.axle_wheel_speed``), else the fallback (vehicle speed), which also
  stands in where the two wheels disagree (a locked or spinning wheel: their mean is not the
  axle's speed; ``axle_speed``). A step
  without a fresh steer or w is skipped (no estimate, counted) until the inputs return.
* A topic's ``time.latency`` is taken off its messages' times before any of this
  (``extract.ChannelPlan.times``; the node in its callback).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..interface import wheels_disagree

STEP_TOLERANCE = 0.75


@dataclass
class TopicTimes:
    """Times (ns) and file-order numbers of one topic's decoded messages."""

    stamps: np.ndarray
    order: np.ndarray


@dataclass
class OrderStats:
    duplicates: int = 0
    out_of_order: int = 0
    jumps: int = 0
    beyond_last_segment: int = 0


@dataclass
class Segment:
    index: int
    stamps: np.ndarray                    # (K,) int64 ns, the steps
    values: dict[str, np.ndarray]         # channel -> (K,) sampled per its rule
    skipped: int = 0                      # steps without fresh inputs
    decimated: int = 0                    # step-topic messages within 0.75 T of a step


@dataclass
class Timeline:
    segments: list[Segment]
    order_stats: dict[str, OrderStats]
    step_topic: str
    T: float
    warnings: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return sum(len(s.stamps) for s in self.segments)


def pieces(stamps: np.ndarray, jump_ns: int) -> tuple[np.ndarray, np.ndarray, OrderStats]:
    """(kept mask, piece number of each message, counts) under the order rule."""
    n = len(stamps)
    st = OrderStats()
    if n == 0:
        return np.zeros(0, bool), np.zeros(0, np.int64), st
    if n == 1 or bool(np.all(np.diff(stamps) > 0)):
        return np.ones(n, bool), np.zeros(n, np.int64), st
    keep, piece, _, _ = order_rule(stamps, None, 0, jump_ns, st)
    return keep, piece, st


def order_rule(stamps: np.ndarray, cur: int | None, p: int, jump_ns: int,
               st: OrderStats) -> tuple[np.ndarray, np.ndarray, int | None, int]:
    """The order rule over ``stamps`` after the newest kept stamp ``cur`` of piece ``p``: a newer
    stamp is kept, one at least ``jump_ns`` older starts the next piece (a time jump), an equal
    one is a duplicate and an older one out of order (both dropped, counted in ``st``).
    Returns (kept mask, piece of each message, the newest kept stamp, the last piece)."""
    n = len(stamps)
    keep = np.zeros(n, bool)
    piece = np.zeros(n, np.int64)
    for i, s in enumerate(stamps.tolist()):
        if cur is None or s > cur:
            keep[i] = True
            cur = s
        elif s <= cur - jump_ns:
            p += 1
            st.jumps += 1
            keep[i] = True
            cur = s
        elif s == cur:
            st.duplicates += 1
        else:
            st.out_of_order += 1
        piece[i] = p
    return keep, piece, cur, p


def decimate(stamps: np.ndarray, T_ns: int) -> np.ndarray:
    """Indices of the step-topic messages that make steps (>= 0.75 T after the previous step)."""
    if len(stamps) == 0:
        return np.zeros(0, np.int64)
    gap = int(round(STEP_TOLERANCE * T_ns))
    d = np.diff(stamps)
    if bool(np.all(d >= gap)):
        return np.arange(len(stamps))
    out = [0]
    last = int(stamps[0])
    for i, s in enumerate(stamps.tolist()[1:], start=1):
        if s - last >= gap:
            out.append(i)
            last = s
    return np.asarray(out, dtype=np.int64)


def window_index(stamps: np.ndarray, steps: np.ndarray, T_ns: int, prev0: int | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(index, found) of the newest sample in (previous step, step] of each step. The step before
    the first is ``prev0`` (a step released earlier), else one period T before it."""
    if len(stamps) == 0 or len(steps) == 0:
        return np.zeros(len(steps), np.int64), np.zeros(len(steps), bool)
    j = np.searchsorted(stamps, steps, side='right') - 1
    prev = np.empty_like(steps)
    prev[0] = steps[0] - T_ns if prev0 is None else prev0
    prev[1:] = steps[:-1]
    ok = j >= 0
    jj = np.where(ok, j, 0)
    ok &= stamps[jj] > prev
    return jj, ok


def hold_index(stamps: np.ndarray, steps: np.ndarray, timeout_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(index, found) of the newest sample at or before each step, not older than ``timeout_ns``."""
    if len(stamps) == 0 or len(steps) == 0:
        return np.zeros(len(steps), np.int64), np.zeros(len(steps), bool)
    j = np.searchsorted(stamps, steps, side='right') - 1
    ok = j >= 0
    jj = np.where(ok, j, 0)
    ok &= (steps - stamps[jj]) <= timeout_ns
    return jj, ok


def pick(values: np.ndarray, index: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """``values`` at the found indices, NaN where none was found."""
    jj, ok = index
    out = np.full(len(jj), np.nan)
    out[ok] = values[jj[ok]]
    return out


def sample_window(stamps: np.ndarray, values: np.ndarray, steps: np.ndarray, T_ns: int,
                  prev0: int | None = None) -> np.ndarray:
    """Newest sample in (previous step, step]; NaN where there is none (``window_index``)."""
    return pick(values, window_index(stamps, steps, T_ns, prev0))


def input_at(stamps: np.ndarray, values: np.ndarray, steps: np.ndarray, index: tuple[np.ndarray, np.ndarray],
             timeout_ns: int, interpolate: bool) -> np.ndarray:
    """An input at the steps: the held sample (``index`` from ``hold_index``), or with
    ``interpolate`` the line between it and the next sample where that one is there, finite and
    at most ``timeout_ns`` after it. A slow input held is on average half its period late (a
    20 Hz steering report 25 ms), which a filter reads as a slower vehicle (lower C_alpha_f)."""
    out = pick(values, index)
    jj, ok = index
    if not interpolate or len(stamps) < 2:
        return out
    nx = np.minimum(jj + 1, len(stamps) - 1)
    t0, t1 = stamps[jj], stamps[nx]
    v0, v1 = values[jj], values[nx]
    lin = ok & (nx > jj) & (steps > t0) & (t1 - t0 <= timeout_ns) & np.isfinite(v0) & np.isfinite(v1)
    if lin.any():
        f = (steps[lin] - t0[lin]).astype(float) / (t1[lin] - t0[lin]).astype(float)
        out[lin] = v0[lin] + f * (v1[lin] - v0[lin])
    return out


def axle_speed(vals: dict[str, np.ndarray], K: int) -> tuple[np.ndarray, np.ndarray]:
    """The input w at K steps from the sampled ``w.*`` channels: ``w.direct``, else the mean of
    the driven axle's wheels (``axle_wheels``; ``w.rear_*`` where mapped, else ``w.front_*``);
    the fallback (a vehicle speed) where that is missing or where the two wheels disagree
    (``interface.wheels_disagree``: a wheel that locks or spins, whose mean with the other
    halves or doubles the speed, which a recovery would then restart at). Returns (w, the steps
    whose wheels disagree)."""
    split = np.zeros(K, bool)
    if 'w.direct' in vals:
        w = vals['w.direct']
    else:
        left, right = _wheel_pair(vals, 'w', K) or (np.full(K, np.nan),) * 2
        w, split = axle_wheels(left, right), wheels_disagree(left, right)
    if 'w.fallback' in vals:
        fb = vals['w.fallback']
        w = np.where(np.isfinite(w) & ~(split & np.isfinite(fb)), w, fb)
    return w, split


def free_axle_speed(vals: dict[str, np.ndarray], K: int) -> np.ndarray:
    """The input w_free at K steps: the mean of the ``w_free.*`` wheels given, NaN (the model
    then infers that axle's braking slip) where none is or where the two disagree
    (``interface.wheels_disagree``): a wheel locked beside one rolling is not one slip of the
    axle, and their mean's would take both tyres' grip."""
    pair = _wheel_pair(vals, 'w_free', K)
    if pair is None:
        return np.full(K, np.nan)
    return np.where(wheels_disagree(*pair), np.nan, axle_wheels(*pair))


def _wheel_pair(vals: dict[str, np.ndarray], prefix: str, K: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(left, right) of the axle whose ``<prefix>.*`` wheels are sampled (the rear where one of
    them is, else the front; NaN for a wheel not mapped), None where neither axle's is."""
    for axle in ('rear', 'front'):
        names = [f'{prefix}.{axle}_{side}' for side in ('left', 'right')]
        if any(n in vals for n in names):
            return vals.get(names[0], np.full(K, np.nan)), vals.get(names[1], np.full(K, np.nan))
    return None


def axle_wheels(fl: np.ndarray, fr: np.ndarray) -> np.ndarray:
    """``interface.axle_wheel_speed`` element-wise (the mean of the finite ones)."""
    a, b = np.isfinite(fl), np.isfinite(fr)
    out = np.full(len(fl), np.nan)
    both = a & b
    out[both] = (fl[both] + fr[both]) / 2
    out[a & ~b] = fl[a & ~b]
    out[b & ~a] = fr[b & ~a]
    return out


def build(topics: Mapping[str, TopicTimes], channels: Mapping[str, tuple[str, np.ndarray, str]],
          step_topic: str, T: float, input_timeout: float, time_jump: float, interpolate: bool = True) -> Timeline:
    """Segments of steps with every channel sampled.

    ``channels``: name -> (topic, values aligned with that topic's messages, rule) with rule
    ``window`` (sensors, truth) or ``hold`` (inputs). Channels ``steer`` and ``w.direct`` /
    ``w.front_left`` / ``w.front_right`` (or ``w.rear_*``) / ``w.fallback`` make the inputs
    ``steer`` and ``w``; ``w_free.*`` the input ``w_free``."""
    T_ns = int(round(T * 1e9))
    jump_ns = int(round(time_jump * 1e9))
    timeout_ns = int(round(input_timeout * 1e9))
    order_stats: dict[str, OrderStats] = {}
    split: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}     # topic -> per piece (index array)
    for topic, tt in topics.items():
        keep, piece, st = pieces(tt.stamps, jump_ns)
        order_stats[topic] = st
        idx = np.flatnonzero(keep)
        split[topic] = [idx[piece[idx] == p] for p in range(int(piece[idx].max()) + 1 if idx.size else 0)]
    nseg = len(split.get(step_topic, []))
    for topic, parts in split.items():
        extra = parts[nseg:]
        order_stats[topic].beyond_last_segment = int(sum(len(p) for p in extra))
    segments = []
    warnings: list[str] = []
    for s in range(nseg):
        idx = split[step_topic][s]
        st = topics[step_topic].stamps[idx]
        chosen = decimate(st, T_ns)
        steps = st[chosen]
        vals: dict[str, np.ndarray] = {}
        for name, (topic, values, rule) in channels.items():
            parts = split.get(topic, [])
            if s >= len(parts):
                vals[name] = np.full(len(steps), np.nan)
                continue
            ii = parts[s]
            cs, cv = topics[topic].stamps[ii], np.asarray(values)[ii]
            vals[name] = (input_at(cs, cv, steps, hold_index(cs, steps, timeout_ns), timeout_ns, interpolate)
                          if rule == 'hold' else sample_window(cs, cv, steps, T_ns))
        steer = vals.get('steer', np.full(len(steps), np.nan))
        w, _ = axle_speed(vals, len(steps))
        good = np.isfinite(steer) & np.isfinite(w)
        vals['input.steer'] = steer
        vals['input.w'] = w
        vals['input.w_free'] = free_axle_speed(vals, len(steps))
        seg = Segment(s, steps[good], {k: v[good] for k, v in vals.items()}, int((~good).sum()),
                      int(len(st) - len(chosen)))
        segments.append(seg)
        if len(steps) > 2:
            period = float(np.median(np.diff(steps))) / 1e9
            if abs(period - T) > 0.1 * T:
                warnings.append(f'segment {s}: steps every {period * 1e3:.1f} ms on {step_topic}, but the filter '
                                f'period T is {T * 1e3:.1f} ms; set filter.T to the step topic\'s period or step on '
                                f'a topic at least as fast as 1/T')
    return Timeline(segments, order_stats, step_topic, T, warnings)
