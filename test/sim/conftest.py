"""Shared runs of the source simulator (module-level caching keeps test/sim fast)."""
from __future__ import annotations

import numpy as np
import pytest

import vehicle_source_sim as vs
from vehicle_source_sim.scenarios import constant_scenario, cruise_torque

WHEELS = ('fl', 'fr', 'rl', 'rr')


def steady_turn(steer_deg: float, speed: float = 20.0, duration: float = 8.0, T: float = 0.01, **kw) -> vs.SimResult:
    """Constant steer (ramped in over 0.2..1.2 s) with a drive torque that about holds speed."""
    params = kw.pop('params', vs.SourceParams())
    sc = constant_scenario(f'turn_{steer_deg:+.1f}', duration, speed, steer=np.radians(steer_deg),
                           drive_torque=1.3 * cruise_torque(params, speed))
    return vs.simulate(sc, T=T, params=params, noise=vs.NoiseConfig.zero(), **kw)


@pytest.fixture(scope='session')
def turn_left():
    return steady_turn(3.0)


@pytest.fixture(scope='session')
def turn_right():
    return steady_turn(-3.0)


@pytest.fixture(scope='session')
def step_fine():
    """The paper's step steer sampled at 200 Hz, noise-free."""
    return vs.simulate('step_steer', T=0.005, noise=vs.NoiseConfig.zero())
