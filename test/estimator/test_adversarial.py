"""Adversarial input sequences through the core (issue 19): whatever comes in, no NaN or inf
comes out, the kept histories stay bounded, and the consistency monitor is never silent while
the NIS stays beyond its 99.9 % bound for more than 2 s.

The default run draws ``FAST`` sequences; ``-m slow`` draws ``SLOW`` (10 000)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

import vehicle_source_sim as vss
from vehicle_estimator import config as C
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.filters import MeasurementError
from vehicle_estimator.filters.adaptation import MAX_EVENTS as GATE_EVENTS
from vehicle_estimator.filters.consistency import CONSISTENT, MAX_EVENTS, MonitorOptions
from vehicle_estimator.filters.ekf import MAX_REASONS

from test.bags.helpers import config_dict, sim_inputs

T = 0.02
N = 300                            # samples a sequence (6 s)
FAST, SLOW = 60, 10_000
VALUES = (np.nan, np.inf, -np.inf, 0.0, 1e6, -1e6, 1e300, 100.0, -100.0, 8.0)


@pytest.fixture(scope='module')
def core():
    cfg = C.from_dict(config_dict(), 'test')
    sim = vss.simulate('cog_identification', seed=7, duration=40.0)
    Y, steer, w = sim_inputs(sim, cfg)
    return Estimator(cfg), Y, steer, w


faults = st.lists(st.tuples(
    st.sampled_from(['sensor', 'all_sensors', 'steer', 'w', 'stuck', 'flip', 'sensor', 'steer', 'w']),
    st.integers(0, N - 1), st.integers(1, N),                 # where and how long
    st.integers(0, 5), st.sampled_from(VALUES)), max_size=6)


def _apply(Y, steer, w, fs):
    Y, steer, w = Y.copy(), steer.copy(), w.copy()
    for kind, a, n, j, value in fs:
        s = slice(a, min(a + n, len(w)))
        if kind == 'sensor':
            Y[s, j % Y.shape[1]] = value
        elif kind == 'all_sensors':
            Y[s] = value
        elif kind == 'steer':
            steer[s] = value
        elif kind == 'w':
            w[s] = value
        elif kind == 'stuck':
            Y[s, j % Y.shape[1]] = Y[a, j % Y.shape[1]]
        else:
            Y[s] *= -1.0
    return Y, steer, w


def _never_silent(blk, events):
    """Between recoveries (the monitor's window starts again at each), wherever the NIS summed
    over 2 s has been beyond its 99.9 % bound for more than 2 s, the verdict is not consistent."""
    o = MonitorOptions()
    W = int(round(o.window / T))
    cuts = [0] + [k + 1 for k, e in events if 'diverged' in e] + [len(blk.nis)]
    for a, b in zip(cuts[:-1], cuts[1:]):
        nis, dof = np.cumsum(np.r_[0.0, blk.nis[a:b]]), np.cumsum(np.r_[0.0, blk.dof[a:b]])
        end = np.arange(1, b - a + 1)
        start = np.maximum(end - W, 0)
        s_nis, s_dof = nis[end] - nis[start], dof[end] - dof[start]
        beyond = (end - start >= W) & (s_dof > 0) & (s_nis > chi2.ppf(o.probability, np.maximum(s_dof, 1)))
        run = 0
        for k, bad in enumerate(beyond):
            run = run + 1 if bad else 0
            if run > W:
                assert blk.consistency[a + k] != CONSISTENT, (a + k, s_nis[k], s_dof[k])


def _check(core, fs, start):
    est, Y0, S0, W0 = core
    est.reset()
    sel = slice(start, start + N)
    Y, steer, w = _apply(Y0[sel], S0[sel], W0[sel], fs)
    if not (np.isfinite(steer).all() and np.isfinite(w).all()) or not abs(w[0]) <= 100.0:
        # a missing input (the node and the replay do not step without one), or no plausible
        # speed to start at: refused before any sample is run
        with pytest.raises(MeasurementError, match='inputs must be finite'):
            est.run_block(Y, steer, w)
        assert est.ekf.counters.steps == 0
        return
    blk = est.run_block(Y, steer, w)
    for d in (blk.states, blk.state_std, blk.parameters, blk.parameter_std):
        for k, v in d.items():
            assert np.isfinite(v).all(), (k, fs)
    assert np.isfinite(blk.Fz).all() and np.isfinite(blk.nis).all()
    assert len(est.monitor.events) <= MAX_EVENTS and len(est.ekf.counters.reset_reasons) <= MAX_REASONS
    assert len(est.gate.events) <= GATE_EVENTS
    _never_silent(blk, blk.events)


@settings(max_examples=FAST, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                    HealthCheck.function_scoped_fixture])
@given(fs=faults, start=st.integers(0, 1700))
def test_adversarial_sequences(core, fs, start):
    _check(core, fs, start)


@pytest.mark.slow
@settings(max_examples=SLOW, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                    HealthCheck.function_scoped_fixture])
@given(fs=faults, start=st.integers(0, 1700))
def test_adversarial_sequences_10000(core, fs, start):
    _check(core, fs, start)
