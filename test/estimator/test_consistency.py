"""Never silently wrong (issue 19): the consistency monitor, the recovery of a diverged filter and
the plausibility of the inputs, in the core (Estimator), where the node and the replay get them."""
from __future__ import annotations

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import config as C
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.filters.consistency import CONSISTENT, DIVERGED, SUSPECT, VERDICTS, MonitorOptions

from test.bags.helpers import config_dict, sim_inputs

T = 0.02


@pytest.fixture(scope='module')
def drive():
    """40 s of the CoG scenario, its readings and inputs in the configured order."""
    cfg = C.from_dict(config_dict(), 'test')
    sim = vss.simulate('cog_identification', seed=101, duration=40.0)
    Y, steer, w = sim_inputs(sim, cfg)
    return cfg, sim, Y, steer, w


def estimator(raw_changes=None):
    raw = config_dict()
    raw.update(raw_changes or {})
    return Estimator(C.from_dict(raw, 'test'))


def run(est, Y, steer, w, mode='block'):
    if mode == 'block':
        b = est.run_block(Y, steer, w)
        return b.states['u'], b.consistency, b.events
    es = [est.step(Y[k], steer[k], w[k]) for k in range(len(w))]
    return (np.array([e.states['u'] for e in es]), np.array([VERDICTS.index(e.consistency) for e in es]),
            [(k, e.event) for k, e in enumerate(es) if e.event])


def steer_lock(steer):
    """Steer at 10 rad for 6 s from 10 s, then +-10 rad alternating for 6 s (a broken steering report)."""
    s = steer.copy()
    a, b, c = int(10 / T), int(16 / T), int(22 / T)
    s[a:b] = 10.0
    s[b:c] = 10.0 * np.where(np.arange(c - b) % 2 == 0, 1.0, -1.0)
    return s, c


@pytest.mark.parametrize('mode', ['block', 'step'])
def test_a_diverged_filter_is_flagged_and_recovers(drive, mode):
    # the plausibility check off, so that the filter is fed the broken steer: it diverges, is
    # re-initialised from the measurements, and is within 1 m/s of the truth 2 s after the data
    # are clean again, consistent
    cfg, sim, Y, steer, w = drive
    s, clean = steer_lock(steer)
    u, verdict, events = run(estimator({'input_limits': {'steer': None}}), Y, s, w, mode)
    assert any('diverged' in e for _, e in events) and (verdict == DIVERGED).any()
    assert (verdict[int(10 / T):clean] != CONSISTENT).mean() > 0.5
    after = slice(clean + int(2 / T), None)
    assert np.abs(u[after] - sim.truth['u'][after]).max() < 1.0
    assert (verdict[clean + int(4 / T):] == CONSISTENT).all()


def test_a_restart_starts_in_the_model_s_steady_turn():
    """A recovery's v and roll: where the model's v-dot and p-dot vanish for the restarted u, p, r
    and the sample's steer, from the linear tyres' v and roll 0 (which leave the body's roll
    moment and the axles' forces unbalanced); a left turn rolls the body to positive roll."""
    est = estimator()
    chi = est.ekf.chi.copy()
    u, r, steer = 15.0, 0.3, 0.06
    chi[:5] = [u, est._steady_lateral_velocity(chi, u, r), 0.0, r, 0.0]
    inputs = np.array([steer, u])
    before = est.system.derivatives(chi, inputs)
    est._settle_turn(chi, inputs)
    after = est.system.derivatives(chi, inputs)
    assert abs(before[2]) > 1.0 and abs(after[1]) < 1e-3 and abs(after[2]) < 1e-3, (before, after)
    assert 0.0 < chi[4] < 0.2, chi


def test_an_offset_near_zero_counts_as_settled(drive):
    """A sensor's offset adapted from 0 on a log without one ends near 0: settled when its 1
    sigma is within SETTLED_RSD of its prior std, as no fraction of a value near 0 would do."""
    from vehicle_estimator.estimator import SETTLED_RSD
    cfg, sim, Y, steer, w = drive
    est = estimator({'adapt': {'bias_accel_y': {'initial': 0.0, 'std': 0.3}}})
    run(est, Y, steer, w)
    value, std = est.settled['bias_accel_y']
    assert std <= SETTLED_RSD * 0.3 and abs(value) < 3.0 * std and std > SETTLED_RSD * abs(value), (value, std)


def test_the_monitor_s_events_say_when(drive):
    """The monitor's events (summary.yaml monitor_events, /diagnostics) carry their time into the
    run, counted in filter steps: the divergences lie in the broken steer's 10-22 s, or within
    the monitor's NIS window after it (a window ending there still sums broken samples)."""
    cfg, sim, Y, steer, w = drive
    s, clean = steer_lock(steer)
    est = estimator({'input_limits': {'steer': None}})
    run(est, Y, s, w)
    events = est.monitor.summary()['events']
    times = [float(e.split(' s: ')[0]) for e in events if 'diverged' in e]
    late = clean * T + MonitorOptions().window
    assert times and all(10.0 <= t <= late for t in times), events


def test_recovery_reads_the_yaw_rate_at_the_cog(drive):
    """Without a yaw gyro a recovery sets r from the lateral acceleration over u. The front
    accelerometer also feels b r' (at 7 m/s as much as u r): the line through the front and the
    rear one at the CoG is the better reading, over the whole drive."""
    cfg, sim, Y, steer, w = drive
    est = estimator({'adapt': {}})
    assert 'yaw_rate' not in cfg.sensors.names
    cog = np.array([est._lateral_at_cog(y, est.ekf.chi) for y in Y]) / w
    front = Y[:, list(cfg.sensors.names).index('ay_front')] / w
    err = [np.sqrt(np.mean((a - sim.truth['r']) ** 2)) for a in (cog, front)]
    assert err[0] < 0.7 * err[1], err


def test_block_and_step_judge_alike(drive):
    cfg, sim, Y, steer, w = drive
    s, _ = steer_lock(steer)
    a, b = (run(estimator({'input_limits': {'steer': None}}), Y, s, w, m) for m in ('block', 'step'))
    np.testing.assert_allclose(a[0], b[0], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(a[1], b[1])
    assert [k for k, _ in a[2]] == [k for k, _ in b[2]]


def test_a_steer_beyond_full_lock_is_rejected(drive):
    cfg, sim, Y, steer, w = drive
    s, clean = steer_lock(steer)
    est = estimator()
    u, verdict, events = run(est, Y, s, w)
    assert est.guard.counters.steer_rejected == clean - int(10 / T)
    after = slice(clean + int(2 / T), None)
    assert np.abs(u[after] - sim.truth['u'][after]).max() < 1.0


def test_garbage_accelerations_after_a_dropout_are_caught(drive):
    # 22 s without accelerometers, then 10 s of +-100 m/s^2: the speed left the wheel speed for
    # good before (u 1-10 m/s against w 15); now the state is impossible, the filter is recovered
    cfg, sim, Y, steer, w = drive
    Y = Y.copy()
    Y[int(2 / T):int(24 / T)] = np.nan
    bad = slice(int(24 / T), int(34 / T))
    Y[bad] = 100.0 * np.sign(np.random.default_rng(1).standard_normal(Y[bad].shape))
    u, verdict, events = run(estimator(), Y, steer, w)
    assert (verdict[bad] != CONSISTENT).any()
    after = slice(int(36 / T), None)
    assert np.abs(u[after] - sim.truth['u'][after]).max() < 1.0


def test_a_lateral_acceleration_without_a_turn_is_suspect(drive):
    # ay held near +8 m/s^2 (with the sensor's noise) while the steer is zero: the innovations are far
    # beyond what the filter expects, and it says so within 2 s
    cfg, sim, Y, steer, w = drive
    Y, steer = Y.copy(), steer.copy()
    held = slice(int(5 / T), int(35 / T))
    rng = np.random.default_rng(2)
    for j in (cfg.sensors.names.index('ay_front'), cfg.sensors.names.index('ay_rear')):
        Y[held, j] = 8.0 + 1.6 * rng.standard_normal(len(Y[held]))
    steer[held] = 0.0
    u, verdict, events = run(estimator(), Y, steer, w)
    assert (verdict[int(7 / T):int(35 / T)] != CONSISTENT).mean() > 0.9


def test_a_frozen_reading_is_taken_as_missing(drive):
    cfg, sim, Y, steer, w = drive
    Y = Y.copy()
    j = cfg.sensors.names.index('ay_front')
    Y[int(5 / T):int(15 / T), j] = 8.0                       # a stuck sensor, repeated exactly
    est = estimator()
    b = est.run_block(Y, steer, w)
    assert est.guard.counters.readings_frozen == int(10 / T) - int(1.0 / T)
    assert not b.used[int(7 / T):int(15 / T), j].any() and b.used[int(16 / T):, j].all()


def test_an_impossible_wheel_speed_jump_is_held(drive):
    cfg, sim, Y, steer, w = drive
    w = w.copy()
    w[int(10 / T)] = -2.8                                    # 17 m/s to -2.8 m/s in 20 ms
    est = estimator()
    u, verdict, events = run(est, Y, steer, w)
    assert est.guard.counters.w_rejected == 1
    assert np.abs(u - sim.truth['u']).max() < 1.0


def test_the_reasons_kept_are_bounded(drive):
    from vehicle_estimator.filters.consistency import MAX_EVENTS
    from vehicle_estimator.filters.ekf import MAX_REASONS
    cfg, sim, Y, steer, w = drive
    est = estimator({'input_limits': {'steer': None}})
    for _ in range(4):
        s, _ = steer_lock(steer)
        est.run_block(Y, s, w)
    assert len(est.monitor.events) <= MAX_EVENTS and len(est.ekf.counters.reset_reasons) <= MAX_REASONS
    assert est.monitor.recoveries >= 4


def test_recovery_starts_in_the_steady_turn():
    """A recovery sets v from the steady turn at the yaw rate it reads: at 6 m/s, 0.5 rad/s the
    rear tyres of a restart at v = 0 would slip c r / u (7 deg, saturated), where the first
    corrections sent v the wrong way (the accuracy suite's soft-roll car at low speed: sideslip
    RMS 18 deg after two false alarms). Against the model's own steady turn: within 3 % (its
    tyres are nearly linear at this slip)."""
    est = estimator({'adapt': {}})
    sysm = est.system
    chi = sysm.initial_state(6.0)
    inputs = np.array([0.2, 6.0])
    for _ in range(int(8.0 / 0.002)):
        f = sysm.derivatives(chi, inputs)
        f[0] = 0.0                      # hold the speed
        chi = chi + 0.002 * f
    u, v, r = chi[0], chi[1], chi[3]
    assert r > 0.4 and v > 0.5, (r, v)
    assert est._steady_lateral_velocity(chi, u, r) == pytest.approx(v, rel=0.03)


def test_the_clipped_nis_of_a_consistent_filter_is_its_expectation():
    """consistency.clipped_nis: for chi-square NIS of mixed dof (steps missing a sensor) the clipped
    sum over its expectation is 1 (200 000 steps: its standard error is about 0.002); a tenth of
    the steps at 100x their dof move the mean NIS 10x, the clipped ratio to about 1.2 (those
    steps count at the 99 % quantile, about 3x their dof)."""
    from vehicle_estimator.filters.consistency import clipped_nis
    rng = np.random.default_rng(3)
    dof = rng.choice([3, 4], size=200_000, p=[0.2, 0.8])
    nis = rng.chisquare(dof)
    got, expect = clipped_nis(nis, dof)
    assert got / expect == pytest.approx(1.0, abs=0.01)
    bad = nis.copy()
    bad[::10] = 100.0 * dof[::10]
    got_bad, _ = clipped_nis(bad, dof)
    assert bad.sum() / dof.sum() > 10.0
    assert 1.0 < got_bad / expect < 1.3
    assert clipped_nis(nis, np.zeros_like(dof)) == (0.0, 0.0)
