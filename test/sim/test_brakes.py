"""Brakes of the source vehicle: a friction torque that opposes each wheel's spin and never
reverses it (docs/source_model.md, "Brakes"); a drive torque still can."""
from __future__ import annotations

import numpy as np
import pytest

import vehicle_source_sim as vs
from vehicle_source_sim.diagnostics import energy_balance, energy_residual
from vehicle_source_sim.scenarios import fade_in

from .conftest import WHEELS


def _run(speed: float, duration: float, brake, drive=0.0, steer=0.0, params=None, t_on=0.5) -> vs.SimResult:
    """Straight (or constant-steer) running; the brake torque rises from ``t_on`` over 0.1 s."""
    def fn(rng, t, p):
        on = fade_in(t, t_on, t_on + 0.1)
        return {'steer': np.full_like(t, steer), 'drive_torque': np.full_like(t, drive),
                'brake_torque': (brake(p) if callable(brake) else brake) * on}
    return vs.simulate(vs.Scenario('brake', duration, speed, fn), params=params, noise=vs.NoiseConfig.zero(), T=0.01)


def _omega(res):
    return np.stack([res.truth[f'omega_{w}'] for w in WHEELS])


@pytest.fixture(scope='module')
def lock_up():
    """20 m/s, a brake torque three times what the tyres can carry: every wheel locks, the car
    slides to a standstill in about 3 s and stays there."""
    return _run(20.0, 5.0, lambda p: 3.0 * p.mu * p.m * p.g * p.R_f)


def test_heavy_braking_locks_the_wheels_and_never_reverses_them(lock_up):
    res, p = lock_up, lock_up.params
    om = _omega(res)
    assert np.all(om >= 0.0), om.min()
    after = res.t >= 0.7
    assert np.all(om[:, after] == 0.0)                     # held: exactly at rest, not creeping
    assert res.truth['u'][-1] == pytest.approx(0.0, abs=0.02)
    assert np.all(res.truth['u'] > -0.05)                  # the body rocks back on its tyres, no more
    # while it slides, the tyres' sliding friction decelerates it, and never more than their peak:
    # mu_x g, up to the higher friction of unloaded tyres (mu (F_z/F_z0)^-0.1: +7 % at half load)
    sliding = (res.t > 1.0) & (res.t < 3.0)
    assert np.mean(-res.truth['udot'][sliding]) > 0.5 * p.g
    assert np.max(-res.truth['udot']) <= 1.05 * p.mu_x_ratio * p.mu * p.g
    # a held wheel takes from its brake only the torque that holds it
    for w in WHEELS:
        share = p.brake_balance if w[0] == 'f' else 1.0 - p.brake_balance
        capacity = 0.5 * share * res.inputs['brake_torque'][after]
        assert np.all(np.abs(res.truth[f'brake_torque_{w}'][after]) <= capacity * (1 + 1e-12)), w
    assert np.max(np.abs(res.truth['brake_torque_fl'][res.t > 4.0])) < 0.1 * 0.5 * p.brake_balance * res.inputs[
        'brake_torque'][-1]


def test_moderate_braking_decelerates_by_the_brake_torque_and_closes_the_energy_balance():
    """0.3 g of brake torque, no lock: the torque reaches each wheel by brake_balance, the car
    decelerates by it (through the tyres, plus road load), and the energy the brakes take is
    what the run loses (residual < 1e-4 of the energy dissipated)."""
    p = vs.SourceParams()
    Tb = 0.3 * p.m * p.g * p.R_f
    res = _run(20.0, 3.0, Tb, t_on=0.2)
    assert np.all(_omega(res) > 0.0)
    k = -1
    for w in WHEELS:
        share = p.brake_balance if w[0] == 'f' else 1.0 - p.brake_balance
        assert res.truth[f'brake_torque_{w}'][k] == pytest.approx(-0.5 * share * Tb, rel=1e-12), w
    m_eff = p.m + 2 * p.Iw_f / p.R_f ** 2 + 2 * p.Iw_r / p.R_r ** 2
    u = res.truth['u_cg'][k]
    road_load = 0.5 * p.rho_air * p.Cd * p.A_front * u * u + p.f_rr * p.m * p.g
    # 2 %: the wheels' slip (~1 %) and the pitch settling after the ramp
    assert -res.truth['udot'][k] == pytest.approx((Tb / p.R_f + road_load) / m_eff, rel=0.02)
    residual, dissipated = energy_residual(res, t0=0.5)
    assert abs(residual) < 1e-4 * dissipated
    eb = energy_balance(res)
    assert np.all(eb['P_brake'] <= 0.0) and -np.trapezoid(eb['P_brake'], res.t) > 0.5 * dissipated


@pytest.mark.parametrize('brake, reverses', [(0.0, True), (300.0, True), (1000.0, False)])
def test_a_drive_torque_reverses_the_wheels_unless_the_brake_holds_them(brake, reverses):
    """From standstill, -400 N m of drive torque (200 per front wheel) against a front brake of
    ``brake`` N m (half per wheel): it drives the car backwards unless the brake can hold it."""
    p = vs.SourceParams(brake_balance=1.0)
    res = _run(0.0, 3.0, brake, drive=-400.0, params=p, t_on=-0.1)       # the brake on from t = 0
    om = _omega(res)
    if reverses:
        assert om[0, -1] < -1.0 and om[1, -1] < -1.0 and res.truth['u'][-1] < -0.5
    else:
        assert np.all(om[:2] == 0.0) and abs(res.truth['u'][-1]) < 1e-3
    assert np.all(om[2:] <= 1e-9)                      # rear wheels: pushed backwards or at rest


def test_a_negative_brake_torque_is_refused():
    with pytest.raises(vs.SimulationError, match='brake torque must be >= 0'):
        _run(10.0, 1.0, -100.0)
