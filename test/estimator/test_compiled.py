"""The compiled filter sample (filters/compiled.py) against the Python reference (ekf.py)."""
import numpy as np
import pytest

from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices, run_filter
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

from .helpers import self_generated

T = 0.02


@pytest.mark.parametrize('correlation', ['full', 'paper', 'none'])
@pytest.mark.parametrize('adapted', [(), ('h', 'b'), ('m', 'Ixx', 'Izz', 'b')])
def test_compiled_and_reference_paths_give_the_same_numbers(correlation, adapted):
    sensors = FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate')
    sysm = ObserverSystem(SensorSet.from_names(sensors), adapted=adapted)
    n, m = sysm.n, sysm.m
    rng = np.random.default_rng(len(adapted))
    A = rng.standard_normal((n + m, 3 * (n + m)))
    M = A @ A.T / A.shape[1] * 0.05
    M[n:, n:] += np.eye(m)
    nm = NoiseMatrices(sysm.state_names, sensors, M[:n, :n], M[n:, n:], M[:n, n:], T)
    X, Y, U = self_generated(ObserverSystem(sysm.sensors), NoiseMatrices(
        sysm.state_names[:5], sensors, np.eye(5) * 0.01, np.eye(m), np.zeros((5, m)), T), 300, T, seed=3)
    Y = Y.copy()
    Y[::7, 2] = np.nan                                  # some missing elements too
    chi0 = sysm.initial_state(18.0)
    P0 = np.eye(n) * 0.01
    runs = []
    for backend in ('auto', 'reference'):
        ekf = ExtendedKalmanFilter(sysm, nm, chi0, P0, EKFOptions(T=T, correlation=correlation,
                                                                  gate_probability=0.999, backend=backend))
        runs.append((run_filter(ekf, Y, U), ekf))
    (a, ea), (b, eb) = runs
    assert ea._compiled and not eb._compiled
    assert np.allclose(a.chi, b.chi, rtol=1e-9, atol=1e-9)
    assert np.allclose(a.std, b.std, rtol=1e-9, atol=1e-12)
    assert np.allclose(a.nis, b.nis, rtol=1e-9, atol=1e-9)
    assert np.array_equal(np.isnan(a.innovation), np.isnan(b.innovation))
    assert ea.counters == eb.counters


@pytest.mark.parametrize('jacobian', ['forward', 'complex_step'])
def test_compiled_tyre_load_uncertainty_equals_the_python_complex_step(jacobian):
    from vehicle_estimator.filters import compiled
    from vehicle_estimator.filters.jacobian import complex_step
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), adapted=('h', 'b'))
    chi = np.array([17.0, -0.3, 0.1, 0.25, 0.02, 0.4, 1.0])
    u = np.array([0.04, 17.3])
    P = np.diag([0.1, 0.05, 0.05, 0.02, 0.01, 0.2, 0.3]) ** 2
    tape = sysm.tape.args() if jacobian == 'forward' else compiled.NO_TAPE
    Fz, std, alpha = compiled.loads(chi, u[0], u[1], P, sysm.eta, sysm.adapted_index, sysm._opt, sysm._sens, tape)

    def fn(c):
        o = sysm.outputs(c, u.astype(c.dtype))
        return o.Fz, o.alpha
    (Fz_ref, alpha_ref), (J, _) = complex_step(fn, chi)
    assert Fz == pytest.approx(Fz_ref, rel=1e-12)
    assert alpha == pytest.approx(alpha_ref, rel=1e-12)
    assert std == pytest.approx(np.sqrt(np.einsum('ij,jk,ik->i', J, P, J)), rel=1e-9)
