"""The compiled filter sample (filters/compiled.py) against the Python reference (ekf.py)."""
import copy

import numpy as np
import pytest

from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices, run_filter
from vehicle_estimator.filters._arguments import CONSTANTS, TAPE, pack_constants, unpack_constants
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet, wheel_inputs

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
    Fz, std, alpha = compiled.loads(chi, u[0], wheel_inputs(u[1]), P, sysm.eta, sysm.adapted_index, sysm._opt,
                                    sysm._sens, tape)

    def fn(c):
        o = sysm.outputs(c, u.astype(c.dtype))
        return o.Fz, o.alpha
    (Fz_ref, alpha_ref), (J, _) = complex_step(fn, chi)
    assert Fz == pytest.approx(Fz_ref, rel=1e-12)
    assert alpha == pytest.approx(alpha_ref, rel=1e-12)
    assert std == pytest.approx(np.sqrt(np.einsum('ij,jk,ik->i', J, P, J)), rel=1e-9)


def _filter_and_samples(N=20):
    sensors = FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate')
    sysm = ObserverSystem(SensorSet.from_names(sensors), adapted=('h', 'b'))
    m = sysm.m
    _, Y, U = self_generated(ObserverSystem(sysm.sensors), NoiseMatrices(
        sysm.state_names[:5], sensors, np.eye(5) * 0.01, np.eye(m), np.zeros((5, m)), T), N, T, seed=5)
    nm = NoiseMatrices(sysm.state_names, sensors, np.eye(sysm.n) * 1e-3, np.eye(m), np.zeros((sysm.n, m)), T)
    ekf = ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), np.eye(sysm.n) * 0.01, EKFOptions(T=T))
    assert ekf._compiled
    return ekf, Y, U


def test_step_hands_out_arrays_that_later_steps_leave_alone():
    # the compiled step writes into buffers it keeps between samples: what it hands out (the
    # result, the filter's chi and P) must be the caller's own
    ekf, Y, U = _filter_and_samples()
    fields = ('chi', 'P', 'y_pred', 'innovation', 'innovation_cov', 'used', 'rejected')
    first = ekf.step(Y[0], U[0])
    kept = {f: getattr(first, f).copy() for f in fields}
    kept_loads = [a.copy() for a in first.loads]
    chi, P = ekf.chi, ekf.P
    chi_kept, P_kept = chi.copy(), P.copy()
    later = [ekf.step(Y[k], U[k]) for k in range(1, 5)]
    assert not np.array_equal(later[-1].chi, kept['chi'])           # the buffers did change
    for f in fields:
        np.testing.assert_array_equal(getattr(first, f), kept[f], err_msg=f)
    for a, b in zip(first.loads, kept_loads):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(chi, chi_kept)
    np.testing.assert_array_equal(P, P_kept)


def test_step_leaves_alone_a_view_of_what_it_handed_out():
    # every sample writes new arrays: a view of a result's array (or of the filter's chi) keeps
    # what it showed, though the result itself is gone
    ekf, Y, U = _filter_and_samples()
    res = ekf.step(Y[0], U[0])
    P_part, used_part, chi_part = res.P[1:3, :2], res.used[::2], ekf.chi[:3]
    kept = [a.copy() for a in (P_part, used_part, chi_part)]
    del res
    for k in range(1, 6):
        ekf.step(Y[k], U[k])
    for a, b in zip((P_part, used_part, chi_part), kept):
        np.testing.assert_array_equal(a, b)


def test_a_deep_copy_of_the_filter_runs_on_as_the_original():
    # the copy must not hand out arrays that were views of the buffers and are not any more
    ekf, Y, U = _filter_and_samples()
    for k in range(5):
        ekf.step(Y[k], U[k])
    twin = copy.deepcopy(ekf)
    for k in range(5, 15):
        a, b = ekf.step(Y[k], U[k]), twin.step(Y[k], U[k])
        for f in ('chi', 'P', 'y_pred', 'innovation', 'innovation_cov', 'used', 'rejected'):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
        np.testing.assert_array_equal(a.loads, b.loads)
    np.testing.assert_array_equal(ekf.chi, twin.chi)


def test_packed_constants_unpack_to_what_was_packed():
    # the layout of pack_constants (Python) and unpack_constants (compiled) must agree
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), adapted=('m', 'b'))
    nm = NoiseMatrices(sysm.state_names, FOUR_ACCELEROMETERS, np.diag(np.arange(1.0, 8.0)), np.eye(4) * 2.0,
                       np.full((7, 4), 0.1), T)
    ekf = ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), np.eye(sysm.n) * 0.01,
                               EKFOptions(T=T, gate_probability=0.99))
    ekf.freeze(np.r_[np.zeros(5, bool), True, False])
    by_name = ekf._constant_arguments()
    C, I = pack_constants(by_name)
    unpacked = unpack_constants(C, I)
    unpacked = unpacked[:-1] + tuple(unpacked[-1])          # the tape's items, spread out as packed
    constants = [by_name[n] for n, _ in CONSTANTS] + list(by_name['tape'])
    assert len(unpacked) == len(constants) == len(CONSTANTS) + len(TAPE)
    for i, (a, b) in enumerate(zip(constants, unpacked)):
        np.testing.assert_array_equal(np.asarray(b), a, err_msg=f'constant {i}')
        assert np.shape(b) == np.shape(a), f'constant {i}'


def test_the_constants_layout_is_the_compiled_signature():
    # one layout (_arguments.CONSTANTS) for the packer, the unpacker and ekf_step's parameters
    import inspect

    from vehicle_estimator.filters import compiled
    params = list(inspect.signature(getattr(compiled.ekf_step, 'py_func', compiled.ekf_step)).parameters)
    first = params.index('eta_base')
    assert params[first:] == [n for n, _ in CONSTANTS] + ['tape', 'check_prior']
    ekf, _, _ = _filter_and_samples()
    wrong = dict(ekf._constant_arguments())
    wrong['corr_mode'] = 1.5                                  # a float where the layout says integer
    with pytest.raises(ValueError, match='corr_mode'):
        pack_constants(wrong)
    with pytest.raises(ValueError, match='CONSTANTS'):
        pack_constants({k: v for k, v in ekf._constant_arguments().items() if k != 'gate'})


def test_step_takes_measurements_from_a_strided_view():
    # a row of a column-major block is not contiguous: the same numbers as from a contiguous copy
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    m = sysm.m
    _, Y, U = self_generated(sysm, NoiseMatrices(sysm.state_names, FOUR_ACCELEROMETERS, np.eye(5) * 0.01, np.eye(m),
                                                 np.zeros((5, m)), T), 10, T, seed=6)
    nm = NoiseMatrices(sysm.state_names, FOUR_ACCELEROMETERS, np.eye(5) * 1e-3, np.eye(m), np.zeros((5, m)), T)
    a, b = (ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), np.eye(5) * 0.01, EKFOptions(T=T))
            for _ in range(2))
    Yf = np.asfortranarray(Y)
    assert not Yf[0].flags.c_contiguous
    for k in range(len(Y)):
        ra, rb = a.step(np.ascontiguousarray(Y[k]), U[k]), b.step(Yf[k], U[k])
        np.testing.assert_array_equal(ra.chi, rb.chi)
        np.testing.assert_array_equal(ra.P, rb.P)
