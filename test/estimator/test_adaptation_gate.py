"""Gated adaptation (issue 19, filters/adaptation.py): a parameter's random walk runs only while
the data carry information about it, and a parameter driven to a bound is set back and held."""
from __future__ import annotations

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import config as C
from vehicle_estimator.estimator import Estimator
from vehicle_source_sim.params import DEG
from vehicle_source_sim.scenarios import Scenario, band_limited_noise, fade_in

from test.bags.helpers import config_dict, sim_inputs

T = 0.02
EXCITED = 20.0                     # s of random steer, then straight running


def _excite_then_straight(rng, t, params):
    steer = np.zeros_like(t)
    sel = t >= 0.5
    steer[sel] = band_limited_noise(rng, int(sel.sum()), t[1] - t[0], 5.0, rms=1.5 * DEG)
    steer *= fade_in(t, 0.5, 1.0) * (1.0 - fade_in(t, EXCITED, EXCITED + 1.0))
    return {'steer': steer, 'drive_torque': np.full_like(t, 75.0)}


def estimator(raw, gate=True):
    if not gate:
        raw = {**raw, 'adaptation_gate': False}
    return Estimator(C.from_dict(raw, 'test'))


@pytest.fixture(scope='module')
def straight():
    """20 s of random steer, then 100 s straight with a 0.3 m/s^2 offset on the lateral
    accelerometers from 25 s (a road's camber, a sensor mounted off level): C_alpha adapted."""
    raw = config_dict()
    raw['adapt'] = {'C_alpha': {'initial': 35000.0, 'std': 7000.0, 'drift': 0.2, 'lower': 5000.0, 'upper': 150000.0}}
    cfg = C.from_dict(raw, 'test')
    sim = vss.simulate(Scenario('excite_then_straight', 120.0, 18.0, _excite_then_straight, '', 105), seed=3)
    Y, steer, w = sim_inputs(sim, cfg)
    for name in ('ay_front', 'ay_rear'):
        Y[sim.t > 25.0, cfg.sensors.names.index(name)] += 0.3
    return raw, Y, steer, w


def test_without_excitation_the_walk_is_held_and_the_parameter_does_not_wander(straight):
    raw, Y, steer, w = straight
    end = int(EXCITED / T)
    drift = {}
    for gate in (True, False):
        est = estimator(raw, gate)
        c = est.run_block(Y, steer, w).parameters['C_alpha']
        drift[gate] = abs(c[-1] - c[end]) / c[end]
        if gate:
            share = est.gate.summary()['C_alpha']['walk_held_share']
    # ungated, the offset drags the stiffness (the collapse seen on a real log); gated it stays
    assert drift[False] > 0.05, drift
    assert drift[True] < 0.01, drift
    assert share > 0.75                  # held over (most of) the 100 s straight


def test_the_gate_gives_the_same_numbers_in_blocks_and_one_sample_at_a_time(straight):
    raw, Y, steer, w = straight
    sel = slice(int(15 / T), int(30 / T))              # the gate closes in here
    a = estimator(raw)
    a.run_block(Y[:sel.start], steer[:sel.start], w[:sel.start])
    blk = a.run_block(Y[sel], steer[sel], w[sel])
    b = estimator(raw)
    b.run_block(Y[:sel.start], steer[:sel.start], w[:sel.start])
    one = [b.step(Y[k], steer[k], w[k]) for k in range(sel.start, sel.stop)]
    assert a.gate.summary() == b.gate.summary() and a.gate.summary()['events']
    np.testing.assert_allclose(blk.parameters['C_alpha'], [e.parameters['C_alpha'] for e in one], rtol=1e-9)
    np.testing.assert_allclose(blk.parameter_std['C_alpha'], [e.parameter_std['C_alpha'] for e in one], rtol=1e-9)


def test_a_parameter_driven_to_its_bound_is_set_back_and_reported():
    """ay held at +8 m/s^2 with zero steer for 30 s: the data push h to its upper bound."""
    raw = config_dict()
    cfg = C.from_dict(raw, 'test')
    sim = vss.simulate('cog_identification', seed=101, duration=60.0)
    Y, steer, w = sim_inputs(sim, cfg)
    held = slice(int(5 / T), int(35 / T))
    rng = np.random.default_rng(2)
    for name in ('ay_front', 'ay_rear'):
        Y[held, cfg.sensors.names.index(name)] = 8.0 + 1.6 * rng.standard_normal(held.stop - held.start)
    steer[held] = 0.0
    upper = next(a.upper for a in cfg.adapted if a.name == 'h')
    at_bound = {}
    for gate in (True, False):
        est = estimator(raw, gate)
        h = est.run_block(Y, steer, w).parameters['h']
        at_bound[gate] = float(np.mean(h >= upper - 1e-9))
        if gate:
            summary = est.gate.summary()
    assert summary['h']['bound_hits'] >= 1
    assert any('h reached its upper bound' in e for e in summary['events'])
    assert at_bound[True] < 0.5 * at_bound[False], at_bound
