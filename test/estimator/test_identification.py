"""Noise matrices (Secs. 4.1, 4.3, 4.5): identification, nominal form, files."""
import numpy as np
import pytest

from vehicle_estimator.filters import NoiseMatrices, NoiseMatrixError
from vehicle_estimator.identification import ReferenceRun, ReferenceRunError, ekf_residuals, identify, nominal
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

from .helpers import band_limited, self_generated

T = 0.02


def known_noise(sysm):
    Q = np.diag([0.4, 0.5, 0.6, 0.2, 0.01]) ** 2
    R = np.eye(4) * 0.3 ** 2
    S = np.zeros((5, 4))
    S[1, 1] = S[1, 3] = 0.08
    return NoiseMatrices(sysm.state_names, sysm.sensors.names, Q, R, S, T)


def test_identification_recovers_the_noise_that_generated_the_data():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    nm = known_noise(sysm)
    X, Y, U = self_generated(sysm, nm, 6000, T, seed=3)
    run = ReferenceRun(T=T, states=X, inputs=U, sensors=dict(zip(FOUR_ACCELEROMETERS, Y.T)))
    est = identify(ekf_residuals(run, sysm))
    assert np.diag(est.Q) == pytest.approx(np.diag(nm.Q), rel=0.1)
    assert np.diag(est.R) == pytest.approx(np.diag(nm.R), rel=0.1)
    assert est.S[1, 1] == pytest.approx(0.08, rel=0.15) and est.S[1, 3] == pytest.approx(0.08, rel=0.15)
    assert np.abs(est.S[[0, 2, 3, 4]]).max() < 0.02


def test_parameter_block_is_the_second_moment_of_the_perturbation_rate():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), adapted=('h',))
    base = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    X, Y, U = self_generated(base, known_noise(base), 1000, T, seed=1)
    rng = np.random.default_rng(0)
    h_t = 0.347 + band_limited(rng, 1000, T, 0.2 * 0.347, fc=5.0)
    run = ReferenceRun(T=T, states=X, inputs=U, sensors=dict(zip(FOUR_ACCELEROMETERS, Y.T)), eta={'h': h_t})
    res = ekf_residuals(run, sysm)
    nm = identify(res)
    rate = np.diff(h_t) / T
    assert nm.Q[5, 5] == pytest.approx(np.mean(rate ** 2), rel=1e-9)
    nom = nominal(res, 0.05)
    assert nom.Q[5, 5] == pytest.approx(nm.Q[5, 5])            # parameter entries are not scaled
    assert nom.Q[1, 1] == pytest.approx(0.05 * nm.Q[1, 1])
    assert nom.R[0, 0] == pytest.approx(0.05 * nm.R[0, 0])
    assert not nom.S.any() and not (nom.Q - np.diag(np.diag(nom.Q))).any()


def test_missing_parameter_truth_is_a_clear_error():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), adapted=('b',))
    base = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    X, Y, U = self_generated(base, known_noise(base), 100, T)
    run = ReferenceRun(T=T, states=X, inputs=U, sensors=dict(zip(FOUR_ACCELEROMETERS, Y.T)))
    with pytest.raises(ReferenceRunError, match='perturbed'):
        ekf_residuals(run, sysm)
    with pytest.raises(ReferenceRunError, match='lacks sensor'):
        ekf_residuals(ReferenceRun(T=T, states=X, inputs=U, sensors={}), base)
    with pytest.raises(ReferenceRunError, match='too short'):
        ReferenceRun(T=T, states=X[:10], inputs=U[:10], sensors={})


def test_noise_file_round_trip_and_mismatch_errors(tmp_path):
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    nm = known_noise(sysm)
    path = nm.save(tmp_path / 'noise.yaml')
    back = NoiseMatrices.load(path)
    assert back.state_names == nm.state_names and back.sensor_names == nm.sensor_names
    assert np.array_equal(back.Q, nm.Q) and np.array_equal(back.S, nm.S) and np.array_equal(back.R, nm.R)
    sub = back.select(('u', 'v', 'p', 'r', 'roll'), ('ay_front', 'ay_rear'))
    assert sub.R.shape == (2, 2) and sub.S[1, 0] == pytest.approx(0.08)
    with pytest.raises(NoiseMatrixError, match=r"sensors \['yaw_rate'\]"):
        back.select(nm.state_names, ('ay_front', 'yaw_rate'))
    with pytest.raises(NoiseMatrixError, match='does not exist'):
        NoiseMatrices.load(tmp_path / 'nope.yaml')
    with pytest.raises(NoiseMatrixError, match='R is not positive definite'):
        NoiseMatrices(nm.state_names, nm.sensor_names, nm.Q, -nm.R, nm.S)
    with pytest.raises(NoiseMatrixError, match='semi-definite'):
        NoiseMatrices(nm.state_names, nm.sensor_names, nm.Q, nm.R, nm.S * 10)
    with pytest.raises(NoiseMatrixError, match='shape'):
        NoiseMatrices(nm.state_names, nm.sensor_names[:3], nm.Q, nm.R, nm.S)
    (tmp_path / 'bad.yaml').write_text('format: something-else\n')
    with pytest.raises(NoiseMatrixError, match='not a noise-matrix file'):
        NoiseMatrices.load(tmp_path / 'bad.yaml')
