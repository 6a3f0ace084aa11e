"""Test scenarios (driver inputs) and band-limited random signals.

A scenario turns a random generator and a time grid into input histories: the front road-wheel
steer angle (rad, positive left), either a throttle position (0..1, drive-torque demand
``throttle * T_max``) or a prescribed total drive-torque demand at the driven wheels (N m), and
optionally a total brake torque (N m, >= 0, split between the axles by ``brake_balance``): a
negative drive torque can drive the wheels backwards, a brake only stops them.
Each scenario starts in steady straight running at its speed; its random inputs fade in over
the first ``lead_in`` seconds so that the steer is zero at t = 0.
"""
from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .params import DEG, SourceParams

InputFn = Callable[[np.random.Generator, np.ndarray, SourceParams], dict[str, np.ndarray]]


def band_limited_noise(rng: np.random.Generator, n: int, dt: float, f_max: float = 5.0,
                       rms: float = 1.0, pad: int | None = None) -> np.ndarray:
    """Gaussian noise strictly band-limited to ``f_max`` (Hz), sampled every ``dt``, RMS ``rms``.

    White Gaussian noise is generated on a padded record, every Fourier component above
    ``f_max`` is removed, and the central ``n`` samples are scaled to the requested RMS (so the
    returned record has exactly that RMS). The padding keeps the circular FFT from correlating
    the start of the record with its end.
    """
    if n <= 0:
        return np.zeros(0)
    pad = n // 2 + int(2.0 / dt) if pad is None else pad
    N = n + 2 * pad
    white = rng.standard_normal(N)
    spec = np.fft.rfft(white)
    freq = np.fft.rfftfreq(N, dt)
    spec[freq > f_max] = 0.0
    x = np.fft.irfft(spec, N)[pad:pad + n]
    s = float(np.sqrt(np.mean(x * x)))
    return x * (rms / s) if s > 0 else x


def fade_in(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before t0, raised-cosine rise to 1 at t1."""
    s = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * s)


def cruise_torque(params: SourceParams, speed: float) -> float:
    """Total drive torque at the driven wheels that balances road load at ``speed`` (straight)."""
    drag = 0.5 * params.rho_air * params.Cd * params.A_front * speed * abs(speed)
    rr = params.f_rr * params.m * params.g if speed > 0 else 0.0
    return (drag + rr) * params.R_f


@dataclass(frozen=True)
class Scenario:
    """A named input programme. ``inputs(rng, t, params)`` returns ``steer`` and ``throttle``
    or ``drive_torque`` arrays on the grid ``t``, optionally ``brake_torque``; ``speed`` is the
    initial forward speed."""

    name: str
    duration: float
    speed: float
    inputs: InputFn
    description: str = ''
    stream: int | None = None

    @property
    def stream_key(self) -> int:
        """Per-scenario key mixed into the seed: equal seeds still give independent inputs."""
        return int(self.stream) if self.stream is not None else zlib.crc32(self.name.encode()) & 0x7FFFFFFF


# ------------------------------------------------------------------------------------------------
def _noise_identification(rng, t, params):
    """Random steer and throttle sections, 5 Hz band-limited white noise, high amplitude."""
    dt = t[1] - t[0]
    n = len(t)
    r_steer, r_thr, r_sec = rng.spawn(3)
    base_s = band_limited_noise(r_steer, n, dt, 5.0)
    base_t = band_limited_noise(r_thr, n, dt, 5.0)
    # sections of random length, each with its own steer and throttle amplitude (one may be off)
    env_s = np.zeros(n)
    env_t = np.zeros(n)
    t_start = 0.5
    edges = [t_start]
    while edges[-1] < t[-1]:
        edges.append(edges[-1] + r_sec.uniform(1.2, 2.8))
    for a, b_ in zip(edges[:-1], edges[1:]):
        sel = (t >= a) & (t < b_)
        kind = r_sec.integers(0, 3)          # 0: steer only, 1: throttle only, 2: both
        s_amp = r_sec.uniform(2.0, 3.5) * DEG if kind != 1 else r_sec.uniform(0.0, 0.4) * DEG
        t_amp = r_sec.uniform(0.15, 0.35) if kind != 0 else r_sec.uniform(0.0, 0.05)
        env_s[sel] = s_amp
        env_t[sel] = t_amp
    # smooth the section changes (0.2 s moving average) and fade in from t = 0
    k = max(1, int(round(0.2 / dt)))
    ker = np.ones(k) / k
    env_s = np.convolve(env_s, ker, mode='same') * fade_in(t, 0.0, t_start)
    env_t = np.convolve(env_t, ker, mode='same') * fade_in(t, 0.0, t_start)
    thr0 = cruise_torque(params, 20.0) / params.T_max
    steer = env_s * base_s
    throttle = np.clip(thr0 + env_t * base_t, 0.0, 1.0)
    return {'steer': steer, 'throttle': throttle}


def _step_steer(rng, t, params, angle=4.0 * DEG, t_step=0.5, t_rise=0.1):
    """4 deg road-wheel step (linear ramp over 0.1 s from t = 0.5 s), zero throttle."""
    steer = angle * np.clip((t - t_step) / t_rise, 0.0, 1.0)
    return {'steer': steer, 'throttle': np.zeros_like(t)}


def _cog_identification(rng, t, params):
    """5 Hz band-limited Gaussian steer, RMS 1.5 deg (after a 0.5 s fade-in), 75 N m drive torque."""
    dt = t[1] - t[0]
    sel = t >= 0.5
    steer = np.zeros_like(t)
    steer[sel] = band_limited_noise(rng, int(sel.sum()), dt, 5.0, rms=1.5 * DEG)
    steer *= fade_in(t, 0.5, 1.0)
    return {'steer': steer, 'drive_torque': np.full_like(t, 75.0)}


def _multi_parameter(rng, t, params):
    """Combined excitation: 5 Hz steer, RMS 2.5 deg, and 2 Hz throttle around cruise, RMS 0.25."""
    dt = t[1] - t[0]
    r1, r2 = rng.spawn(2)
    sel = t >= 0.5
    n = int(sel.sum())
    steer = np.zeros_like(t)
    thr = np.zeros_like(t)
    steer[sel] = band_limited_noise(r1, n, dt, 5.0, rms=2.5 * DEG)
    thr[sel] = band_limited_noise(r2, n, dt, 2.0, rms=0.25)
    env = fade_in(t, 0.5, 1.0)
    thr0 = cruise_torque(params, 18.0) / params.T_max
    return {'steer': steer * env, 'throttle': np.clip(thr0 + thr * env, 0.0, 1.0)}


SCENARIOS: dict[str, Scenario] = {
    'noise_identification': Scenario(
        'noise_identification', 15.0, 20.0, _noise_identification,
        'paper 4.1 / Fig. 2: random steer and throttle sections, 5 Hz band-limited, high amplitude', 101),
    'step_steer': Scenario(
        'step_steer', 5.0, 18.0, _step_steer,
        'paper 4.2: 4 deg road-wheel step steer at 18 m/s, zero throttle', 102),
    'cog_identification': Scenario(
        'cog_identification', 10.0, 18.0, _cog_identification,
        'paper 4.4: 5 Hz band-limited Gaussian steer RMS 1.5 deg, constant 75 N m drive torque', 103),
    'multi_parameter': Scenario(
        'multi_parameter', 10.0, 18.0, _multi_parameter,
        'paper 4.6: combined steer (RMS 2.5 deg) and throttle (RMS 0.25) excitation', 104),
}


def list_scenarios() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str | Scenario) -> Scenario:
    if isinstance(name, Scenario):
        return name
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(f'unknown scenario {name!r}; valid scenarios: {", ".join(SCENARIOS)}') from None


def constant_scenario(name: str, duration: float, speed: float, steer: float = 0.0,
                      throttle: float | None = None, drive_torque: float | None = None) -> Scenario:
    """Constant inputs (steer in rad, ramped in between 0.2 s and 1.2 s from straight running);
    the drive torque defaults to the straight-line cruise value at ``speed``."""
    def fn(rng, t, params):
        out = {'steer': steer * fade_in(t, 0.2, 1.2)}
        if throttle is not None:
            out['throttle'] = np.full_like(t, throttle)
        else:
            tq = cruise_torque(params, speed) if drive_torque is None else drive_torque
            out['drive_torque'] = np.full_like(t, tq)
        return out
    return Scenario(name, duration, speed, fn, 'constant inputs')


__all__ = ['Scenario', 'SCENARIOS', 'band_limited_noise', 'constant_scenario', 'cruise_torque',
           'fade_in', 'get_scenario', 'list_scenarios']
