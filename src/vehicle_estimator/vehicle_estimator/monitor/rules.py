"""The settled / settling / not-excited verdict of one adapted parameter (ROS-free, numpy only).

The rule looks at the trailing window of ``window`` seconds of *measurement time* (header stamps,
never wall time) and decides, in this order:

1. **settling** while the window holds fewer than ``min_samples`` estimates or covers less than
   half of ``window`` (the run has just started);
2. **not-excited** when the inputs did not excite the vehicle in the window: the excitation index
   ``E = max(RMS(a_y) / min_lateral_accel, RMS(steer) / min_steer)`` is below 1, or the mean
   speed is below ``min_speed`` (then ``E = 0``). RMS is about zero, so a steady turn counts.
   Parameters configured with ``excitation: longitudinal`` use ``std(a_x) / min_longitudinal_accel``
   instead (the variation of the drive/brake force), ``any`` the larger of the two, ``none`` skips
   the check. A flat trace without excitation says nothing about convergence, so this verdict
   wins over the two below;
3. **settled** when both
   - the *relative standard deviation* ``rsd = sigma / |mean|`` (sigma: the filter's current
     1-sigma of the parameter, mean: the window mean of the estimate) is at most ``rsd_max``, and
   - the *drift* ``|slope| * window`` (slope: least-squares line through the window's estimates,
     i.e. how far the trend moved the estimate over the window) is at most
     ``max(drift_max * sigma_mean, drift_floor * |mean|)``: the trend stays within the estimate's
     own uncertainty (a random-walk parameter state jitters; jitter is not drift), or it is
     negligible in relative terms (an over-confident filter with a collapsed sigma);
4. **settling** otherwise (the reason names the failed test).

Hysteresis: a parameter that was *settled* at the previous evaluation stays settled until a
threshold is exceeded by the factor ``hysteresis`` (so a verdict does not flicker on jitter).
``|mean|`` is floored at the parameter's ``scale`` when one is configured (parameters that can be
near zero). All thresholds are set in ``config/monitor.yaml`` (globally and per parameter).

Default thresholds come from this repository's EKF on the CoG-identification scenario: with the
lambda = 0.05 noise design the estimate of b has 1-sigma of ~11 % of its value, jitters by ~0.6
sigma (correlation time 0.2-0.4 s), and its 10-s trend stays below 1 sigma in 90 % of the windows,
while the biased h estimate moves by 1.4-2.3 sigma per window.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

SETTLED = 'settled'
SETTLING = 'settling'
NOT_EXCITED = 'not-excited'
VERDICTS = (SETTLED, SETTLING, NOT_EXCITED)
EXCITATION_KINDS = ('lateral', 'longitudinal', 'any', 'none')


@dataclass(frozen=True)
class RuleSettings:
    """Thresholds of the verdict (see the module docstring)."""

    window: float = 10.0                  # s of measurement time
    min_samples: int = 10
    rsd_max: float = 0.15                 # sigma / |mean|
    drift_max: float = 1.0                # trend over the window, in units of the mean sigma
    drift_floor: float = 0.01             # ... or at most this fraction of |mean|
    hysteresis: float = 1.25              # settled -> settling only beyond threshold * hysteresis
    min_lateral_accel: float = 0.5        # m/s^2, RMS over the window
    min_steer: float = 0.0044             # rad (0.25 deg), RMS over the window
    min_longitudinal_accel: float = 0.3   # m/s^2, std over the window
    min_speed: float = 3.0                # m/s, mean over the window (when the speed is known)
    excitation: str = 'lateral'           # lateral | longitudinal | any | none
    scale: float = 0.0                    # floor of |mean| for the relative tests (0: none)

    def __post_init__(self) -> None:
        for name in ('window', 'rsd_max', 'drift_max', 'hysteresis', 'min_lateral_accel', 'min_steer',
                     'min_longitudinal_accel'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a positive number, got {v!r}')
        for name in ('drift_floor', 'min_speed', 'scale'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be a number >= 0, got {v!r}')
        if self.hysteresis < 1:
            raise ValueError(f'hysteresis must be >= 1, got {self.hysteresis!r}')
        if not (isinstance(self.min_samples, int) and self.min_samples >= 3):
            raise ValueError(f'min_samples must be an integer >= 3, got {self.min_samples!r}')
        if self.excitation not in EXCITATION_KINDS:
            raise ValueError(f'excitation must be one of {", ".join(EXCITATION_KINDS)}, got {self.excitation!r}')


@dataclass(frozen=True)
class Excitation:
    """What the inputs did over one window (NaN where that input was not seen)."""

    lateral_rms: float = math.nan        # m/s^2
    steer_rms: float = math.nan          # rad
    longitudinal_std: float = math.nan   # m/s^2
    speed_mean: float = math.nan         # m/s

    @property
    def known(self) -> bool:
        return any(math.isfinite(x) for x in (self.lateral_rms, self.steer_rms, self.longitudinal_std))

    def index(self, s: RuleSettings) -> float:
        """Excitation index for ``s.excitation``: >= 1 means excited; NaN when not measured."""
        if s.excitation == 'none':
            return math.inf
        if math.isfinite(self.speed_mean) and self.speed_mean < s.min_speed:
            return 0.0
        lat = [x for x in (self.lateral_rms / s.min_lateral_accel, self.steer_rms / s.min_steer) if math.isfinite(x)]
        lon = [self.longitudinal_std / s.min_longitudinal_accel] if math.isfinite(self.longitudinal_std) else []
        vals = {'lateral': lat, 'longitudinal': lon, 'any': lat + lon}[s.excitation]
        return max(vals) if vals else math.nan

    def describe(self) -> str:
        parts = []
        if math.isfinite(self.lateral_rms):
            parts.append(f'RMS a_y {self.lateral_rms:.2f} m/s^2')
        if math.isfinite(self.steer_rms):
            parts.append(f'RMS steer {math.degrees(self.steer_rms):.2f} deg')
        if math.isfinite(self.longitudinal_std):
            parts.append(f'std a_x {self.longitudinal_std:.2f} m/s^2')
        if math.isfinite(self.speed_mean):
            parts.append(f'speed {self.speed_mean:.1f} m/s')
        return ', '.join(parts) or 'no inputs seen'


@dataclass(frozen=True)
class Verdict:
    status: str                    # settled | settling | not-excited
    reason: str
    value: float = math.nan        # latest estimate
    std: float = math.nan          # latest 1-sigma
    mean: float = math.nan         # window mean
    change: float = math.nan       # latest minus the first estimate of the window
    rsd: float = math.nan
    drift: float = math.nan        # |trend over the window| (parameter unit)
    drift_limit: float = math.nan  # what the drift was compared with (parameter unit)
    excitation: float = math.nan   # excitation index
    span: float = 0.0              # s of measurement time in the window
    samples: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _std(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.std(x)) if x.size >= 2 else math.nan


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else math.nan


def _in_window(t: Any, x: Any, t0: float, t1: float) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size == 0:
        return x[:0]
    return x[(t >= t0) & (t <= t1)]


def excitation(t_end: float, window: float, *, lateral: tuple[Any, Any] | None = None,
               steer: tuple[Any, Any] | None = None, longitudinal: tuple[Any, Any] | None = None,
               speed: tuple[Any, Any] | None = None) -> Excitation:
    """Excitation over ``[t_end - window, t_end]`` from ``(t, values)`` pairs of the inputs
    (lateral and longitudinal acceleration in m/s^2, road-wheel steer in rad, speed in m/s)."""
    t0 = t_end - window

    def sel(pair):
        return _in_window(pair[0], pair[1], t0, t_end) if pair is not None else np.empty(0)
    return Excitation(lateral_rms=_rms(sel(lateral)), steer_rms=_rms(sel(steer)),
                      longitudinal_std=_std(sel(longitudinal)), speed_mean=_mean(sel(speed)))


def judge(t: Any, value: Any, std: Any, exc: Excitation | None, settings: RuleSettings | None = None,
          previous: str | None = None) -> Verdict:
    """The verdict at the last sample of ``t`` (s, increasing), from the estimates ``value`` and
    their 1-sigma ``std``; ``exc`` is the excitation over the same window (None: unknown, the
    excitation test is skipped); ``previous`` the verdict of the previous evaluation (hysteresis)."""
    s = settings or RuleSettings()
    t = np.asarray(t, dtype=float)
    value = np.asarray(value, dtype=float)
    std = np.asarray(std, dtype=float)
    if t.size == 0:
        return Verdict(SETTLING, 'no estimates yet')
    t_end = float(t[-1])
    keep = (t >= t_end - s.window) & np.isfinite(value) & np.isfinite(t)
    tw, xw, sw = t[keep], value[keep], std[keep]
    latest_value, latest_std = float(value[-1]), float(std[-1])
    n = int(tw.size)
    span = float(tw[-1] - tw[0]) if n else 0.0
    base = dict(value=latest_value, std=latest_std, span=span, samples=n)
    if n < s.min_samples or span < 0.5 * s.window:
        return Verdict(SETTLING, f'collecting ({span:.1f} of {s.window:g} s)', **base)

    mean = float(np.mean(xw))
    base.update(mean=mean, change=float(xw[-1] - xw[0]))
    exc_index = exc.index(s) if exc is not None else math.nan
    base['excitation'] = exc_index
    if math.isfinite(exc_index) and exc_index < 1.0:
        return Verdict(NOT_EXCITED, f'not excited over {s.window:g} s: {exc.describe()}', **base)

    factor = s.hysteresis if previous == SETTLED else 1.0
    scale = max(abs(mean), s.scale)
    sigma = latest_std if math.isfinite(latest_std) else math.nan
    sigma_mean = float(np.mean(sw[np.isfinite(sw)])) if np.any(np.isfinite(sw)) else math.nan
    rsd = sigma / scale if scale > 0 else math.inf
    tc = tw - tw.mean()
    slope = float(np.dot(tc, xw - mean) / np.dot(tc, tc)) if np.dot(tc, tc) > 0 else 0.0
    drift = abs(slope) * s.window
    limit = max(s.drift_max * sigma_mean if math.isfinite(sigma_mean) else 0.0, s.drift_floor * scale)
    base.update(rsd=rsd, drift=drift, drift_limit=limit)

    failed = []
    if not (rsd <= s.rsd_max * factor):
        failed.append(f'rsd {100 * rsd:.1f} % > {100 * s.rsd_max * factor:.1f} %')
    if not (drift <= limit * factor):
        failed.append(f'drift {drift:.3g} > {limit * factor:.3g} per {s.window:g} s')
    if failed:
        return Verdict(SETTLING, '; '.join(failed), **base)
    why = f'rsd {100 * rsd:.1f} %, drift {drift:.3g} <= {limit * factor:.3g} per {s.window:g} s'
    if exc is None or not math.isfinite(exc_index):
        why += ' (excitation unknown)'
    return Verdict(SETTLED, why, **base)


def settings_for(name: str, base: RuleSettings, overrides: Mapping[str, Mapping[str, Any]] | None) -> RuleSettings:
    """``base`` with the per-parameter overrides of ``name`` (``{name: {field: value}}``)."""
    if overrides and name in overrides:
        return replace(base, **dict(overrides[name]))
    return base


def verdict_history(t: Any, value: Any, std: Any, *, inputs: Mapping[str, tuple[Any, Any]] | None = None,
                    settings: RuleSettings | None = None, every: float = 0.5) -> list[tuple[float, Verdict]]:
    """Evaluate the rule along a recorded history every ``every`` seconds of measurement time,
    as the live monitor does (with hysteresis). ``inputs`` maps ``lateral``, ``steer``,
    ``longitudinal``, ``speed`` to ``(t, values)``; omitted or None: excitation unknown."""
    s = settings or RuleSettings()
    t = np.asarray(t, dtype=float)
    value = np.asarray(value, dtype=float)
    std = np.asarray(std, dtype=float)
    out: list[tuple[float, Verdict]] = []
    if t.size == 0:
        return out
    previous = None
    next_eval = t[0]
    for k in range(t.size):
        if t[k] + 1e-12 < next_eval and k != t.size - 1:
            continue
        lo = np.searchsorted(t, t[k] - s.window, side='left')
        exc = excitation(float(t[k]), s.window, **inputs) if inputs else None
        v = judge(t[lo:k + 1], value[lo:k + 1], std[lo:k + 1], exc, s, previous)
        out.append((float(t[k]), v))
        previous = v.status
        next_eval = t[k] + every
    return out
