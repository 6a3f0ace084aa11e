"""Synthetic recorded parameter histories (50 Hz, measurement time) for the verdict tests.

Shaped after this repository's EKF on the CoG-identification scenario: a random-walk parameter
state jitters by ~0.6 of its 1-sigma with a correlation time of ~0.3 s (see monitor.rules).
"""
import numpy as np

T = 0.02


def _ar1(rng, n, sigma, tau):
    """Stationary AR(1) noise of standard deviation ``sigma`` and correlation time ``tau``."""
    a = np.exp(-T / tau)
    e = rng.standard_normal(n) * sigma * np.sqrt(1 - a * a)
    x = np.empty(n)
    x[0] = rng.standard_normal() * sigma
    for k in range(1, n):
        x[k] = a * x[k - 1] + e[k]
    return x


def excited_inputs(t, rng, steer_rms=np.radians(1.5), ay_per_rad=130.0, speed=18.0):
    """Band-limited random steer (RMS 1.5 deg) and the lateral acceleration it causes at 18 m/s."""
    steer = _ar1(rng, t.size, steer_rms, 0.05)
    ay = ay_per_rad * steer + rng.standard_normal(t.size) * 0.05
    return {'lateral': (t, ay), 'steer': (t, steer), 'speed': (t, np.full(t.size, speed))}


def straight_inputs(t, rng, speed=18.0):
    """Straight driving: steer and lateral acceleration are sensor noise only."""
    return {'lateral': (t, rng.standard_normal(t.size) * 0.05), 'steer': (t, rng.standard_normal(t.size) * 2e-4),
            'speed': (t, np.full(t.size, speed))}


def converging(duration=60.0, seed=1):
    """b from 0.2 towards 1.1 (time constant 4 s); sigma shrinks from 0.5 to 0.08."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / T)) + 1) * T
    std = 0.08 + 0.42 * np.exp(-t / 3.0)
    value = 1.1 - 0.9 * np.exp(-t / 4.0) + 0.6 * std * _ar1(rng, t.size, 1.0, 0.3)
    return t, value, std, excited_inputs(t, rng)


def drifting(duration=60.0, seed=2):
    """Looks converged (sigma 2 % of the value) but keeps moving: +0.6 % of the value per second."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / T)) + 1) * T
    std = np.full(t.size, 0.02)
    value = 1.0 + 0.006 * t + 0.6 * std * _ar1(rng, t.size, 1.0, 0.3)
    return t, value, std, excited_inputs(t, rng)


def noisy_settled(duration=60.0, seed=3):
    """Settled at 1.1 but noisy: sigma 9 % of the value, jitter 0.6 sigma (~5 % of the value)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / T)) + 1) * T
    std = np.full(t.size, 0.10)
    value = 1.1 + 0.6 * std * _ar1(rng, t.size, 1.0, 0.3)
    return t, value, std, excited_inputs(t, rng)


def unexcited(duration=60.0, seed=4):
    """Driving straight: the estimate stays flat and its sigma small, because nothing tests it."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / T)) + 1) * T
    std = np.full(t.size, 0.03)
    value = 0.7 + 0.2 * std * _ar1(rng, t.size, 1.0, 0.3)
    return t, value, std, straight_inputs(t, rng)
