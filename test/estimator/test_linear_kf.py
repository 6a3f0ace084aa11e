"""Linear KF baseline (Sec. 3.1): model, Riccati gain (14) cross-checked with scipy."""
import numpy as np
import pytest
import scipy.linalg

from vehicle_estimator.filters import LinearKalmanFilter, LinearModel, NoiseMatrices, riccati_gain
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet, param_index


def linear_model(u0=18.0):
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    return sysm, LinearModel.from_system(sysm, u0)


def test_dc_yaw_gain_matches_bicycle_model():
    sysm, lm = linear_model(18.0)
    z_ss = -np.linalg.solve(lm.Ac, lm.Bc)          # steady state per unit steer
    eta = sysm.eta
    m, b, c = (eta[param_index(k)] for k in ('m', 'b', 'c'))
    Cax = 2 * eta[param_index('C_alpha')] * np.prod(eta[[param_index(k) for k in 'BCD']])
    L = b + c
    K_us = m / L * (c / Cax - b / Cax)
    assert z_ss[0] == pytest.approx(18.0 / (L + K_us * 18.0 ** 2), rel=1e-3)
    # discrete model has the same steady state
    zd = np.linalg.solve(np.eye(4) - lm.A, lm.B)
    assert zd == pytest.approx(z_ss, rel=1e-9)


def random_noise(rng, n, m):
    X = rng.standard_normal((n + m, 3 * (n + m)))
    M = X @ X.T / X.shape[1]
    return M[:n, :n], M[n:, n:], M[:n, n:]


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_riccati_gain_matches_scipy_with_cross_term(seed):
    _, lm = linear_model()
    rng = np.random.default_rng(seed)
    Q, R, S = random_noise(rng, 4, 4)
    Q = Q * 1e-3
    S = S * np.sqrt(1e-3)
    P, K = riccati_gain(lm.A, lm.C, Q, R, S)
    # scipy solves A'XA - X - (A'XB + S)(B'XB + R)^-1 (B'XA + S') + Q = 0; the filter is its dual.
    Ps = scipy.linalg.solve_discrete_are(lm.A.T, lm.C.T, Q, R, s=S)
    Ks = (lm.A @ Ps @ lm.C.T + S) @ np.linalg.inv(lm.C @ Ps @ lm.C.T + R)
    assert P == pytest.approx(Ps, rel=1e-7, abs=1e-12)
    assert K == pytest.approx(Ks, rel=1e-6, abs=1e-10)
    # the closed loop of the predictor (13) is stable
    assert np.abs(np.linalg.eigvals(lm.A - K @ lm.C)).max() < 1.0


def test_linear_filter_tracks_its_own_model():
    _, lm = linear_model()
    rng = np.random.default_rng(5)
    N = 3000
    Q = np.diag([0.01, 0.02, 0.02, 0.002]) ** 2
    R = np.eye(4) * 0.2 ** 2
    nm = NoiseMatrices(('r', 'v', 'p', 'roll'), FOUR_ACCELEROMETERS, Q, R, np.zeros((4, 4)))
    kf = LinearKalmanFilter(lm, nm)
    delta = 0.02 * np.sin(np.arange(N) * 0.05)
    z = np.zeros(4)
    Z, Y = np.empty((N, 4)), np.empty((N, 4))
    for k in range(N):
        Z[k] = z
        Y[k] = lm.y0 + lm.C @ z + lm.D * delta[k] + rng.multivariate_normal(np.zeros(4), R)
        z = lm.A @ z + lm.B * delta[k] + rng.multivariate_normal(np.zeros(4), Q)
    est = kf.run(Y, delta)
    err = est[100:] - Z[100:]
    # empirical error covariance agrees with the Riccati solution (a consistent filter)
    assert np.sqrt(np.diag(np.cov(err.T))) == pytest.approx(np.sqrt(np.diag(kf.P)), rel=0.15)
