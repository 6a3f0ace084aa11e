"""Adaptive noise (``noise.adaptive``, filters/adaptive_noise.py) on data of the observer model
itself with known noise: the sensors' noise variance is k times the configured R."""
import math

import numpy as np
import pytest
from scipy.stats import chi2

from vehicle_estimator import config as cfg
from vehicle_estimator.errors import ConfigError
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.filters.adaptive_noise import OUTLIER_PROBABILITY
from vehicle_estimator.model import ObserverSystem

from .helpers import self_generated
from .test_config import base

T = 0.02
N = 4500                                  # 90 s
MEMORY = 30.0                             # s
SENSORS = ['ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate']
Q_DIAG = np.array([0.5, 0.5, 0.5, 0.2, 0.01]) ** 2
R_DIAG = np.array([0.3] * 4 + [0.01, 0.01]) ** 2


def config(adaptive):
    d = base()
    d.update(sensors=SENSORS, adapt={}, adaptation_gate=False, noise={'adaptive': adaptive})
    return cfg.from_dict(d, 'estimator.yaml')


def matrices(k: float, names) -> NoiseMatrices:
    m = len(SENSORS)
    return NoiseMatrices(names, SENSORS, np.diag(Q_DIAG), np.diag(k * R_DIAG), np.zeros((5, m)), T)


CONFIGURED = matrices(1.0, ('u', 'v', 'p', 'r', 'roll'))


def generated(k: float, n: int = N, seed: int = 5):
    c = config(False)
    sysm = ObserverSystem(c.sensors, eta=c.eta)
    return self_generated(sysm, matrices(k, sysm.state_names), n, T, seed=seed, steer_rms=0.03)


def run(Y, U, adaptive):
    est = Estimator(config(adaptive), CONFIGURED)
    return est, est.run_block(Y, U[:, 0], U[:, 1])


@pytest.fixture(scope='module', params=[3.0, 1 / 3], ids=['k=3', 'k=1/3'])
def case(request):
    k = request.param
    _, Y, U = generated(k)
    return k, run(Y, U, {'memory': MEMORY}), run(Y, U, False)


def nis_band(n: int):
    lo, hi = chi2.ppf([0.025, 0.975], len(SENSORS) * n) / n
    return lo, hi


def test_adapted_R_converges_to_the_true_noise(case):
    k, (est, blk), _ = case
    ratio = est.adapter.r_scale / k
    # The estimate is a forgotten mean of nu_j^2 - (H P H^T)_jj, nu_j ~ N(0, s_j): var(nu^2) = 2 s^2,
    # and the weights b^i (b = exp(-T / memory)) give (sum w^2) / (sum w)^2 = (1 - b) / (1 + b)
    # = T / (2 memory), so its relative std is sqrt(T / memory) s_j / r_j; 4 sigma of it, plus the
    # configured R's prior weight left after 90 s (b^N prior / (b^N prior + memory / T)).
    tail = slice(N // 2, None)
    s = np.mean(np.square(blk.innovation_std[tail]), axis=0)
    r_true = k * R_DIAG
    sigma = math.sqrt(T / MEMORY) * s / r_true
    w0 = 2.0 / T * math.exp(-N * T / MEMORY)
    tol = 4 * sigma + w0 / (w0 + MEMORY / T) * abs(1 / k - 1)
    # and the claim, within 20 % in variance, where the statistics alone allow more (roll_rate at
    # k = 1/3: H P H^T is 3.7 R there, 4 sigma is 48 %)
    assert np.all(np.abs(ratio - 1) <= np.minimum(tol, 0.2)), (ratio, tol)


def test_nis_moves_into_its_band_with_adaptation_only(case):
    _, (_, blk), (_, fixed) = case
    tail = slice(N // 2, None)
    lo, hi = nis_band(N - N // 2)
    assert lo <= blk.nis[tail].mean() <= hi
    assert not lo <= fixed.nis[tail].mean() <= hi


def test_q_stays_at_the_true_intensity(case):
    # Q0 is the truth here: every state's stays within 10 % (measured: 1-3 %). The roll angle's
    # ended 2.0x at k = 3 while every sample weighed the same: taken in the first seconds, while
    # R was 3x too small, and held by its persistent prior (see the module)
    _, (est, _), _ = case
    assert np.all(np.abs(est.adapter.q_scale - 1) < 0.1), est.adapter.q_scale


def test_an_outlier_burst_and_a_step_fault_stay_bounded():
    _, Y, U = generated(1.0)
    Y = Y.copy()
    burst = slice(1000, 1050)
    Y[burst, 1] += 20.0                      # 50 readings 67 sigma off
    Y[2000:, 5] += 0.2                       # a yaw-gyro offset of 20 sigma from 40 s on
    est = Estimator(config({'memory': MEMORY}), CONFIGURED)
    est.run_block(Y[:burst.stop], U[:burst.stop, 0], U[:burst.stop, 1])
    after_burst = est.adapter.r_scale[1]
    # each reading counts at most c1 S_jj (the 99.99 % quantile): the burst raises the mean by at
    # most n c1 s / (memory / T) over its value, s the innovation variance bounded by 2 R here
    c1 = chi2.ppf(OUTLIER_PROBABILITY, 1)
    assert after_burst <= 1.3 + 50 * c1 * 2.0 / (MEMORY / T), after_burst
    blk = est.run_block(Y[burst.stop:], U[burst.stop:, 0], U[burst.stop:, 1])
    o = est.adapter.o
    scales = np.r_[est.adapter.r_scale, est.adapter.q_scale]
    assert np.all(np.isfinite(scales)) and np.all((scales >= o.floor) & (scales <= o.ceiling)), scales
    assert np.all(np.isfinite(blk.states['v']))
    # the faulty gyro is trusted less: its R grows towards offset^2 (its innovations' size)
    assert est.adapter.r_scale[5] > 10.0


def test_the_initial_covariance_does_not_drive_r_to_its_floor():
    # Started 20x less sure of the states than the defaults, the first samples' innovations are
    # far inside what H P(-) H^T expects: unweighted, their terms nu^2 - H P H^T are large and
    # negative and took R to its floor within the first interval (the accuracy suite's low-speed
    # logs diverged so); weighted by (R/S)^2 they count for little. The configured R is the
    # truth here, so every estimate must stay near 1 and the filter must not diverge.
    _, Y, U = generated(1.0, n=750)
    d = base()
    d.update(sensors=SENSORS, adapt={}, adaptation_gate=False, noise={'adaptive': {'memory': MEMORY}},
             initial_state_std={'u': 10.0, 'v': 4.0, 'p': 2.0, 'r': 1.0, 'roll': 0.4})
    est = Estimator(cfg.from_dict(d, 'estimator.yaml'), CONFIGURED)
    blk = est.run_block(Y, U[:, 0], U[:, 1])
    assert not blk.events, blk.events
    # after 15 s the estimate's own spread is sqrt(T / 15 s) S/R ~ 4-7 % (S/R up to 1.7 here)
    assert np.all(np.abs(est.adapter.r_scale - 1) < 0.3), est.adapter.r_scale


def test_a_divergence_puts_the_estimates_below_the_configured_ones_back():
    nm = CONFIGURED
    from vehicle_estimator.filters.adaptive_noise import AdaptiveOptions, NoiseAdapter
    a = NoiseAdapter(nm, AdaptiveOptions())
    a.num[:] = 0.0                              # as if every reading had said R = 0 (the floor)
    a.num[1] = 4.0 * a.r0[1] * a.den[1]         # ay_front: 4x the configured R
    a.r_scale = np.r_[1e-4, 4.0, np.full(len(a.r0) - 2, 1e-4)]      # and in use so
    after = a.recovered(10)
    est = (a.keep_num + a.num) / (a.keep_den + a.den)
    assert est[1] == pytest.approx(4.0 * a.r0[1])
    np.testing.assert_allclose(np.delete(est[:len(a.r0)], 1), np.delete(a.r0, 1), rtol=1e-12)
    np.testing.assert_allclose(np.diag(after.R), np.r_[a.r0[0], 4.0 * a.r0[1], a.r0[2:]], rtol=1e-12)


def test_run_block_gives_what_step_gives_with_adaptation():
    _, Y, U = generated(3.0, n=260, seed=2)
    a, b = (Estimator(config({'memory': MEMORY, 'interval': 0.5}), CONFIGURED) for _ in range(2))
    steps = [a.step(Y[k], U[k, 0], U[k, 1]) for k in range(len(U))]
    blk = b.run_block(Y, U[:, 0], U[:, 1])
    # the same arithmetic in the same order: equal to rounding
    np.testing.assert_allclose(blk.states['v'], [e.states['v'] for e in steps], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a.adapter.r_scale, b.adapter.r_scale, rtol=1e-12)
    np.testing.assert_allclose(a.ekf.R, b.ekf.R, rtol=1e-12)
    assert not np.allclose(a.ekf.R, CONFIGURED.R)


@pytest.mark.parametrize('adaptive,message', [
    ({'memry': 1}, 'noise.adaptive: unknown key.*memry'),
    ({'memory': -1}, 'noise.adaptive.memory: expected a positive'),
    ({'floor': 2.0}, 'floor .* must be at most 1'),
    ({'floor': 1e-9}, 'noise.adaptive.floor: .* too small'),
    ({'R': 'yes'}, 'noise.adaptive.R: expected true or false'),
    ({'R': False, 'Q': False}, 'both off'),
    ({'interval': 0.001}, 'shorter than one sample'),
])
def test_bad_adaptive_options_name_the_key(adaptive, message):
    with pytest.raises(ConfigError, match=message):
        config(adaptive)


def test_adaptive_true_takes_the_defaults():
    assert config(True).adaptive_noise.memory == 20.0
    assert config(False).adaptive_noise is None
