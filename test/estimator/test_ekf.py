"""Adaptive EKF (Secs. 3.2, 3.3): consistency, parameter states, robustness."""
import numpy as np
import pytest
from scipy.stats import chi2

from vehicle_estimator.filters import (EKFOptions, ExtendedKalmanFilter, FilterDivergedError, MeasurementError,
                                       NoiseMatrices, NoiseMatrixError, run_filter)
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

from .helpers import self_generated

T = 0.02


def make(adapted=(), sensors=FOUR_ACCELEROMETERS, S_scale=0.0):
    sysm = ObserverSystem(SensorSet.from_names(sensors), adapted=adapted)
    n, m = sysm.n, sysm.m
    q = [0.5, 0.5, 0.5, 0.2, 0.01] + [0.01] * len(adapted)
    Q = np.diag(q) ** 2
    R = np.eye(m) * 0.3 ** 2
    S = np.zeros((n, m))
    if S_scale:
        S[1, [i for i, s in enumerate(sensors) if s.startswith('ay')]] = S_scale
    return sysm, NoiseMatrices(sysm.state_names, sysm.sensors.names, Q, R, S, T)


def P0_for(sysm, extra=()):
    return np.diag([0.1, 0.1, 0.1, 0.1, 0.01, *extra]) ** 2


@pytest.mark.parametrize('correlation,S_scale', [('full', 0.1), ('full', 0.0), ('rk4', 0.1)])
def test_filter_is_consistent_on_its_own_model(correlation, S_scale):
    """Mean NIS within the 95 % chi-square band: the intensity scaling Q_c = T Q and the
    decorrelation of S are right (a wrong factor of T or a missing S term fails this)."""
    sysm, nm = make(S_scale=S_scale)
    N = 1500
    X, Y, U = self_generated(sysm, nm, N, T, seed=11)
    opts = EKFOptions(T=T, discretisation='rk4' if correlation == 'rk4' else 'euler', correlation='full')
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), opts)
    h = run_filter(ekf, Y, U)
    lo, hi = chi2.ppf([0.025, 0.975], sysm.m * N) / N
    assert lo < h.nis.mean() < hi
    err = h.chi - X
    # and the reported standard deviations describe the actual errors
    ratio = np.sqrt(np.mean(err[100:] ** 2, axis=0)) / np.sqrt(np.mean(h.std[100:] ** 2, axis=0))
    assert np.all((ratio > 0.8) & (ratio < 1.25))


def test_ignoring_strong_correlation_is_inconsistent():
    # the same data with S ignored gives a NIS outside the band: the test above can fail
    sysm, nm = make(S_scale=0.1)
    N = 1500
    X, Y, U = self_generated(sysm, nm, N, T, seed=11)
    ekf = ExtendedKalmanFilter(sysm, nm.without_correlation(), X[0], P0_for(sysm), EKFOptions(T=T))
    h = run_filter(ekf, Y, U)
    lo, hi = chi2.ppf([0.025, 0.975], sysm.m * N) / N
    assert not lo < h.nis.mean() < hi


def test_parameter_state_converges_and_respects_bounds():
    sysm, nm = make(adapted=('C_alpha',), sensors=FOUR_ACCELEROMETERS + ('yaw_rate',))
    truth = sysm.eta.copy()
    truth_sys = ObserverSystem(sysm.sensors, adapted=('C_alpha',), eta=truth)
    nm_small = NoiseMatrices(nm.state_names, nm.sensor_names, nm.Q * np.diag([1, 1, 1, 1, 1, 0])[:, :] + 0,
                             nm.R, nm.S, T)
    X, Y, U = self_generated(truth_sys, nm_small, 1500, T, seed=2, steer_rms=0.03)
    chi0 = X[0].copy()
    chi0[5] = 20000.0
    Q = nm.Q.copy()
    Q[5, 5] = 2000.0 ** 2
    nm_f = NoiseMatrices(nm.state_names, nm.sensor_names, Q, nm.R, nm.S, T)
    ekf = ExtendedKalmanFilter(sysm, nm_f, chi0, np.diag([0.1, 0.1, 0.1, 0.1, 0.01, 10000.0]) ** 2, EKFOptions(T=T))
    h = run_filter(ekf, Y, U)
    assert h.state('C_alpha')[-1] == pytest.approx(35000.0, rel=0.05)
    # bounds: a parameter can never leave its physical range even when pushed hard
    sysm.upper[5] = 36000.0
    ekf2 = ExtendedKalmanFilter(sysm, nm_f, chi0, np.diag([0.1, 0.1, 0.1, 0.1, 0.01, 1e5]) ** 2, EKFOptions(T=T))
    h2 = run_filter(ekf2, Y + 3.0, U)
    assert np.all(h2.state('C_alpha') <= 36000.0) and np.all(h2.state('C_alpha') >= 1.0)


def test_nan_measurements_are_skipped_element_by_element():
    sysm, nm = make()
    X, Y, U = self_generated(sysm, nm, 300, T, seed=4)
    Y = Y.copy()
    Y[::3, 1] = np.nan
    Y[50:60, :] = np.inf
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T))
    h = run_filter(ekf, Y, U)
    assert np.all(np.isfinite(h.chi)) and np.all(np.isfinite(h.std))
    c = ekf.counters
    assert c.measurements_nonfinite == int((~np.isfinite(Y)).sum())
    assert c.measurements_used + c.measurements_nonfinite == Y.size
    assert np.sqrt(np.mean((h.chi[100:, 1] - X[100:, 1]) ** 2)) < 0.1


def test_stop_and_go_never_produces_nan():
    sysm, nm = make()
    N = 2000
    t = np.arange(N) * T
    speed = np.clip(8.0 * np.sin(2 * np.pi * t / 20.0), -2.0, None)     # includes standstill and reversing
    U = np.column_stack([0.3 * np.sin(t), speed])
    rng = np.random.default_rng(0)
    Y = rng.normal(0, 1.0, (N, 4))
    ekf = ExtendedKalmanFilter(sysm, nm, sysm.initial_state(0.0), P0_for(sysm), EKFOptions(T=T))
    h = run_filter(ekf, Y, U)
    assert np.all(np.isfinite(h.chi)) and np.all(np.isfinite(h.std)) and np.all(np.isfinite(h.nis))


def test_divergence_resets_with_a_reason_or_raises():
    sysm, nm = make()
    X, Y, U = self_generated(sysm, nm, 50, T, seed=4)
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T))
    for k in range(20):
        ekf.step(Y[k], U[k])
    ekf.P[2, 2] = -1.0                      # corrupt the covariance
    r = ekf.step(Y[20], U[20])
    assert r.event and 'positive-definite' in r.event
    assert np.all(np.isfinite(r.chi)) and np.linalg.eigvalsh(r.P).min() > 0
    assert ekf.counters.resets == 1
    strict = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T, reset_on_divergence=False))
    strict.chi[0] = np.nan
    with pytest.raises(FilterDivergedError, match='non-finite'):
        strict.step(Y[0], U[0])


def test_garbage_in_gives_an_error_not_nan():
    sysm, nm = make()
    ekf = ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), P0_for(sysm))
    with pytest.raises(MeasurementError):
        ekf.step(np.zeros(3), np.array([0.0, 18.0]))
    with pytest.raises(MeasurementError):
        ekf.step(np.zeros(4), np.array([np.nan, 18.0]))
    other, nm2 = make(adapted=('h',))
    with pytest.raises(NoiseMatrixError, match='select'):
        ExtendedKalmanFilter(other, nm, other.initial_state(18.0), np.eye(6))
    with pytest.raises(ValueError, match='correlation'):
        EKFOptions(correlation='sometimes')


def test_gate_rejects_outliers_and_counts_them():
    sysm, nm = make()
    X, Y, U = self_generated(sysm, nm, 600, T, seed=8)
    Y = Y.copy()
    Y[100::25, 1] += 50.0                    # spike train on one accelerometer
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T, gate_probability=0.9999))
    h = run_filter(ekf, Y, U)
    n_spikes = len(range(100, 600, 25))
    assert ekf.counters.measurements_rejected >= n_spikes
    assert ekf.counters.measurements_rejected < n_spikes + 5
    assert np.sqrt(np.mean((h.chi[:, 1] - X[:, 1]) ** 2)) < 0.05


def test_readings_beyond_the_physical_range_are_skipped_and_counted():
    sysm, nm = make()
    X, Y, U = self_generated(sysm, nm, 200, T, seed=5)
    Y = Y.copy()
    Y[40:60, 1] = 3000.0                     # a broken accelerometer reading 300 g
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T))
    h = run_filter(ekf, Y, U)
    assert ekf.counters.measurements_out_of_range == 20
    assert np.all(np.isnan(h.innovation[40:60, 1]))
    assert np.sqrt(np.mean((h.chi[:, 1] - X[:, 1]) ** 2)) < 0.05
