"""Estimator.run_block (one compiled loop over many samples) against Estimator.step, sample by sample."""
import numpy as np
import pytest

from vehicle_estimator import config as cfg
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.model import ObserverSystem

from .helpers import self_generated
from .test_config import REPO, base
from vehicle_estimator.filters import NoiseMatrices

N = 600


def make(gate=None, frozen=False):
    d = base()
    d['filter']['gate_probability'] = gate
    c = cfg.from_dict(d, 'estimator.yaml', base_dir=REPO / 'config')
    est = Estimator(c)
    if frozen:
        est.set_adaptation(False)
    return est


@pytest.fixture(scope='module')
def data():
    c = cfg.from_dict(base(), 'estimator.yaml')
    sysm = ObserverSystem(c.sensors, eta=c.eta)
    m = len(c.sensors.names)
    _, Y, U = self_generated(sysm, NoiseMatrices(sysm.state_names, c.sensors.names, np.eye(5) * 0.01, np.eye(m) * 0.1,
                                                 np.zeros((5, m)), 0.02), N, 0.02, seed=11)
    Y = Y.copy()
    Y[::13, 1] = np.nan                     # missing elements
    Y[100:140:3, 0] += 8.0                  # an outlier train on one sensor (gated when gating is on)
    Y[200, 2] = 1e6                         # beyond the physical range
    Y[300, :] = 4e2                         # beyond the range on every sensor
    return Y, U


def assert_same(block, steps):
    for k, e in enumerate(steps):
        b = block.estimate(k)
        assert b.event == e.event, k
        for name in e.states:
            assert b.states[name] == pytest.approx(e.states[name], rel=1e-12, abs=1e-15), (k, name)
            assert b.state_std[name] == pytest.approx(e.state_std[name], rel=1e-12, abs=1e-15), (k, name)
        for name in e.parameters:
            assert b.parameters[name] == e.parameters[name], (k, name)
        for f in ('Fz', 'Fz_std', 'alpha', 'predicted', 'innovation', 'innovation_std', 'covariance', 'measured'):
            np.testing.assert_array_equal(getattr(b, f), getattr(e, f), err_msg=f'{k} {f}')
        np.testing.assert_array_equal(b.used, e.used)
        np.testing.assert_array_equal(b.rejected, e.rejected)
        assert (b.nis, b.dof, b.adapting) == (e.nis, e.dof, e.adapting)


@pytest.mark.parametrize('gate,frozen', [(None, False), (0.999, False), (None, True)])
def test_run_block_gives_what_step_gives(data, gate, frozen):
    Y, U = data
    a, b = make(gate, frozen), make(gate, frozen)
    steps = [a.step(Y[k], U[k, 0], U[k, 1]) for k in range(N)]
    half = N // 2 + 7                         # two blocks: the state carries over
    blocks = [b.run_block(Y[:half], U[:half, 0], U[:half, 1]), b.run_block(Y[half:], U[half:, 0], U[half:, 1])]
    assert_same(blocks[0], steps[:half])
    assert_same(blocks[1], steps[half:])
    assert a.ekf.counters == b.ekf.counters
    np.testing.assert_array_equal(a.ekf.chi, b.ekf.chi)
    if gate:
        assert a.ekf.counters.measurements_rejected > 0
    assert a.ekf.counters.measurements_out_of_range == 1 + Y.shape[1]


def test_run_block_with_a_reset_inside(data):
    # a covariance that cannot stay finite: every sample of the block goes through the reset path
    Y, U = data
    a, b = make(), make()
    for est in (a, b):
        est.step(Y[0], U[0, 0], U[0, 1])
        est.ekf.P[1, 1] = np.inf
    steps = [a.step(Y[k], U[k, 0], U[k, 1]) for k in range(1, 40)]
    block = b.run_block(Y[1:40], U[1:40, 0], U[1:40, 1])
    assert steps[0].event and block.events[0] == (0, steps[0].event)
    assert_same(block, steps)
    assert a.ekf.counters == b.ekf.counters


def test_run_block_refuses_non_finite_inputs_before_running(data):
    Y, U = data
    est = make()
    steer = U[:10, 0].copy()
    steer[4] = np.nan
    with pytest.raises(Exception, match='row 4'):
        est.run_block(Y[:10], steer, U[:10, 1])
    assert est.ekf.counters.steps == 0
