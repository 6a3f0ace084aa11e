"""When an adapted parameter may adapt (``Estimator``, the same rule live and offline).

A parameter's random walk (its process noise, the drift it is allowed) is what lets the filter
follow it; without data that carry information about the parameter, the walk only widens its
variance until unmodelled effects are read as a change of the parameter (a cornering stiffness
that collapses on a long straight). So, over consecutive windows of ``window`` seconds:

* the information the window's data gave about parameter i is measured from its posterior
  variance at the window's start and end, ``I = 1/var_end - 1/(var_start + a)`` with ``a`` the
  variance its walk added (``T^2 Q_ii`` a sample; 0 while the walk is held). Its
  walk runs in the next window only if ``I >= min_information / std0^2``: the window's data alone
  would determine the parameter at least as well as its configured initial ``std0``. Otherwise
  the walk is held (the gain is not: data that do inform it still correct it);
* a parameter that reached one of its bounds at a window's end is not left pinned there: it is
  set back to its last settled value (``Estimator.settled``; else its initial value) and held
  (no gain, no walk) for ``bound_hold`` seconds, and this is reported.

The decisions fall at fixed sample counts from the filter's start, so that a block of samples
and the same samples one at a time give the same numbers.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

MAX_EVENTS = 20


@dataclass(frozen=True)
class GateOptions:
    window: float = 2.0              # s
    min_information: float = 1.0     # times 1/std0^2
    bound_hold: float = 10.0         # s


@dataclass
class Decision:
    """What changes from the next sample on."""

    walking: np.ndarray              # (p,) the walk runs
    held: np.ndarray                 # (p,) held at a value (no gain, no walk)
    reverts: list[int] = field(default_factory=list)     # parameters just set back from a bound


class AdaptationGate:
    def __init__(self, names: tuple[str, ...], T: float, walk_var: np.ndarray, std0: np.ndarray,
                 lower: np.ndarray, upper: np.ndarray, options: GateOptions | None = None) -> None:
        self.o = options or GateOptions()
        self.names = tuple(names)
        self.W = max(1, int(round(self.o.window / T)))
        self.hold_windows = max(1, int(math.ceil(self.o.bound_hold / self.o.window)))
        # the variance the walk adds between a window's first and last sample
        self.a = (self.W - 1) * np.asarray(walk_var, dtype=float)
        self.need = self.o.min_information / np.square(np.asarray(std0, dtype=float))
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        p = len(self.names)
        self.walk_held_windows = np.zeros(p, np.int64)
        self.windows = 0
        self.bound_hits = np.zeros(p, np.int64)
        self.events: deque[str] = deque(maxlen=MAX_EVENTS)
        self.reset()

    def reset(self) -> None:
        """A new filter (start or recovery): every walk runs, the window starts again."""
        p = len(self.names)
        self.walking = np.ones(p, dtype=bool)
        self._hold_left = np.zeros(p, np.int64)     # windows a parameter stays held after a bound
        self._n = 0                                 # samples of the current window
        self._var0: np.ndarray | None = None         # the variances at its start

    @property
    def held(self) -> np.ndarray:
        return self._hold_left > 0

    def span(self) -> int:
        """Samples to the end of the current window."""
        return self.W - self._n

    def observe(self, value: np.ndarray, std: np.ndarray) -> Decision | None:
        """The parameters' posterior values and std (k, p) of the next k <= ``span()`` samples
        (the first sample of a filter starts the window); a decision at the window's end."""
        if not len(std):
            return None
        var = np.square(np.asarray(std, dtype=float))
        if self._var0 is None:
            self._var0 = var[0]
        self._n += len(var)
        if self._n < self.W:
            return None
        return self._decide(np.asarray(value, dtype=float)[-1], var[-1])

    def _decide(self, value: np.ndarray, var: np.ndarray) -> Decision:
        added = np.where(self.walking, self.a, 0.0)
        information = 1.0 / var - 1.0 / (self._var0 + added)
        was_held = self.held
        self._hold_left = np.maximum(self._hold_left - 1, 0)
        free = ~self.held
        walking = free & (information >= self.need)
        for i in np.flatnonzero((walking != self.walking) & free):
            self.events.append(f'{self.names[i]}: walk {"resumed" if walking[i] else "held"} '
                               f'(information {information[i] / self.need[i]:.2g} of the needed)')
        reverts = []
        span = self.upper - self.lower
        for i in np.flatnonzero(free & ~was_held):
            tol = 1e-6 * (span[i] if math.isfinite(span[i]) else max(abs(value[i]), 1.0))
            side = 'lower' if value[i] <= self.lower[i] + tol else 'upper' if value[i] >= self.upper[i] - tol else None
            if side is not None:
                self.bound_hits[i] += 1
                self._hold_left[i] = self.hold_windows
                walking[i] = False
                reverts.append(int(i))
                self.events.append(f'{self.names[i]} reached its {side} bound '
                                   f'{self.lower[i] if side == "lower" else self.upper[i]:g}: set back to its last '
                                   f'settled value and held for {self.o.bound_hold:g} s')
        self.walking = walking
        self.windows += 1
        self.walk_held_windows += ~walking
        self._n, self._var0 = 0, None
        return Decision(walking.copy(), self.held.copy(), reverts)

    def summary(self) -> dict:
        share = self.walk_held_windows / max(self.windows, 1)
        return {n: {'walk_held_share': round(float(share[i]), 4), 'bound_hits': int(self.bound_hits[i])}
                for i, n in enumerate(self.names)} | {'events': list(self.events)}
