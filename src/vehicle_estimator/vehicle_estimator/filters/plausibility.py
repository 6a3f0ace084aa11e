"""Inputs and readings that cannot be true, caught before the filter sees them (``Estimator``,
the same rule live and offline):

* a wheel speed beyond ``InputLimits.speed``, a steer angle beyond the mechanical limit (``InputLimits.steer``, road-wheel rad) and a wheel
  speed that changes faster than traction allows (``wheel_accel`` times mu g, over the time since
  the last accepted value) are rejected: the last accepted value is held in their place;
* the free axle's wheel speed (``w_free``) beyond ``speed`` is taken as not given: the model
  then infers that axle's braking slip as it does without it;
* a reading repeated exactly for ``frozen_after`` seconds (a stuck sensor or a driver repeating
  its last value) is taken as missing until it changes.

A non-finite steer or wheel speed is not a reading but a missing input: the node and the replay
hold it for ``input_timeout`` and then do not step; ``Estimator`` refuses it. Each rejection is
counted. ``None`` switches a check off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .consistency import _runs


LIMIT_KEYS = ('steer', 'wheel_accel', 'frozen_after', 'speed')     # the fields of InputLimits


@dataclass(frozen=True)
class InputLimits:
    steer: float | None = 0.7               # rad: beyond full lock of a road car's front wheels
    wheel_accel: float | None = 10.0        # times mu g: a wheel locks or spins faster than the car
                                            # decelerates, but does not jump by 2 m/s in 20 ms
    frozen_after: float | None = 1.0        # s
    speed: float | None = 100.0             # m/s: a wheel speed beyond any road vehicle's

    def __post_init__(self) -> None:
        for key in LIMIT_KEYS:
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                                  or v <= 0):
                raise ValueError(f'{key} must be a positive number or null, got {v!r}')


@dataclass
class GuardCounters:
    steer_rejected: int = 0
    w_rejected: int = 0
    w_free_rejected: int = 0
    readings_frozen: int = 0


class InputGuard:
    def __init__(self, T: float, mu_g: float, m: int, limits: InputLimits | None = None) -> None:
        self.limits = limits or InputLimits()
        self.T, self.mu_g, self.m = float(T), float(mu_g), int(m)
        self.counters = GuardCounters()
        self.reset()

    def reset(self) -> None:
        self._steer: float | None = None        # the last accepted inputs
        self._w: float | None = None
        self._w_age = 0                         # samples since it was accepted
        self._last = np.full(self.m, np.nan)     # the last reading of each sensor, and its run
        self._run = np.zeros(self.m, np.int64)

    def apply(self, Y: np.ndarray, steer: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Y`` (N, m), ``steer``, ``w`` (N,) with what cannot be true replaced (see the module)."""
        Y = np.array(Y, dtype=float, copy=True)
        steer = np.array(steer, dtype=float, copy=True)
        w = np.array(w, dtype=float, copy=True)
        lim, c = self.limits, self.counters
        max_dw = None if lim.wheel_accel is None else lim.wheel_accel * self.mu_g * self.T
        for k in range(len(w)):
            if lim.steer is not None and math.isfinite(steer[k]) and abs(steer[k]) > lim.steer:
                c.steer_rejected += 1
                steer[k] = self._steer if self._steer is not None else 0.0
            self._steer = float(steer[k]) if math.isfinite(steer[k]) else self._steer
            self._w_age += 1
            # the change allowed grows with the time since the last accepted value: after a gap or a
            # rejection the car may have slowed, and a lasting fault is passed on to the monitor
            if self._w is not None and math.isfinite(w[k]) and (
                    not self.plausible_speed(w[k]) or max_dw is not None and abs(w[k] - self._w) > max_dw * self._w_age):
                c.w_rejected += 1
                w[k] = self._w
            elif self.plausible_speed(w[k]):
                self._w, self._w_age = float(w[k]), 0
        if lim.frozen_after is not None and len(Y):
            self._frozen(Y, int(math.ceil(lim.frozen_after / self.T)))
        return Y, steer, w

    def free_wheels(self, w_free: np.ndarray) -> np.ndarray:
        """``w_free`` (N,) with NaN (not given) where it is beyond the speed limit (counted)."""
        w_free = np.array(w_free, dtype=float, copy=True)
        limit = self.limits.speed
        bad = np.zeros(w_free.shape, bool) if limit is None else np.abs(w_free) > limit     # NaN: False
        self.counters.w_free_rejected += int(bad.sum())
        w_free[bad] = np.nan
        return w_free

    def plausible_speed(self, w: float) -> bool:
        return math.isfinite(w) and (self.limits.speed is None or abs(w) <= self.limits.speed)

    def _frozen(self, Y: np.ndarray, limit: int) -> None:
        for j in range(self.m):
            col = Y[:, j]
            prev = np.concatenate(([self._last[j]], col[:-1]))
            same = np.isfinite(col) & (col == prev)
            run = _runs(same, int(self._run[j]))
            frozen = run >= limit
            self._last[j], self._run[j] = col[-1], run[-1]
            if frozen.any():
                self.counters.readings_frozen += int(frozen.sum())
                col[frozen] = np.nan
