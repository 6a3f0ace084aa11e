"""The propagation over a sample (filters/propagation.py): accuracy, the inputs of the interval,
the transition matrix, the order predict-then-correct, and the noise files that belong to it."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vehicle_estimator import config as cfg
from vehicle_estimator.errors import ConfigError
from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices, NoiseMatrixError, propagation
from vehicle_estimator.filters.compiled import linearise, tape_argument
from vehicle_estimator.filters.noise import random_walk
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet, wheel_inputs

from .test_config import base

T = 0.02
SYSTEM = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b'))
#: a state in a turn at the paper's speed, and the inputs at both ends of a sample: the steer
#: moving fast (a 5 Hz, 1.5 deg steer changes by ~0.01 rad in 20 ms)
CHI = np.array([18.0, 0.15, 0.05, 0.2, 0.01, 0.347, 1.1])
U0, U1 = np.array([0.02, 18.05]), np.array([0.035, 18.10])


def step(chi, u0, u1, method, inputs, nsub=1):
    args = (SYSTEM.eta, SYSTEM.adapted_index, SYSTEM._opt, SYSTEM._sens)
    w0, w1 = wheel_inputs(u0[1]), wheel_inputs(u1[1])
    f = linearise(chi, u0[0], w0, *args, tape_argument(SYSTEM, 'forward'))[0]
    return propagation.propagate_state(chi, f, u0[0], w0, u1[0], w1, T, nsub, propagation.METHODS[method],
                                       propagation.INPUTS[inputs], *args)


def exact(chi, u0, u1):
    """The model over one sample with the inputs linear in time, integrated to 1e-11."""
    sol = solve_ivp(lambda t, x: SYSTEM.evaluate(x, u0 + (t / T) * (u1 - u0))[0], (0.0, T), chi, method='DOP853',
                    rtol=1e-12, atol=1e-14)
    return sol.y[:, -1]


def test_rk4_with_interval_inputs_is_the_model_over_the_sample():
    # the error of one RK4 step is orders below the Euler step's, and below the held inputs' lag
    ref = exact(CHI, U0, U1)
    scale = np.abs(exact(CHI, U0, U1) - CHI)[:5]          # the change over the sample
    err = {(m, i): np.abs(step(CHI, U0, U1, m, i) - ref)[:5] / scale
           for m in ('rk4', 'euler') for i in ('interval', 'held')}
    assert err['rk4', 'interval'].max() < 1e-3
    assert err['euler', 'held'].max() > 30 * err['rk4', 'interval'].max()
    assert err['rk4', 'held'].max() > 30 * err['rk4', 'interval'].max()      # the T/2 lag of held inputs
    np.testing.assert_array_equal(step(CHI, U0, U1, 'rk4', 'interval')[5:], CHI[5:])   # f_a = 0


def test_sub_steps_converge_to_the_model():
    ref = exact(CHI, U0, U1)
    e1, e4 = (np.abs(step(CHI, U0, U1, 'rk4', 'interval', n) - ref).max() for n in (1, 4))
    assert e4 < e1 / 50                                   # fourth order: (1/4)^4 = 1/256


def test_a_near_rigid_roll_is_sub_stepped_to_the_model():
    """A roll spring of 1e7 N m/rad per axle (a model without roll, configured as rigid) rings at
    about 180 rad/s, beyond RK4's stability at 20 ms (|lambda T| 2.8) and invisible on the
    Jacobian's diagonal: the sub-steps follow its frequency, and the sample is the model's."""
    from vehicle_estimator.model import parameter_vector
    rigid = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), eta=parameter_vector({'Kf': 1e7, 'Kr': 1e7}))
    chi = np.array([18.0, 0.15, 0.05, 0.2, 0.001])
    F = linearise(chi, U0[0], wheel_inputs(U0[1]), rigid.eta, rigid.adapted_index, rigid.opt, rigid.sens,
                  tape_argument(rigid, 'forward'))[2]
    nsub = propagation.substeps(F, T, EKFOptions().max_step_rho, EKFOptions().max_substeps)
    assert T * np.max(np.abs(np.linalg.eigvals(F))) / nsub <= EKFOptions().max_step_rho
    inputs = np.vstack([U0, U1] * 25)
    sim = propagation.simulate(rigid, chi, inputs, EKFOptions(T=T))
    assert np.all(np.isfinite(sim)) and np.max(np.abs(sim[:, 2])) < 1.0, np.max(np.abs(sim[:, 2]))
    sol = solve_ivp(lambda t, x: rigid.evaluate(x, U0 + (t / T) * (U1 - U0))[0], (0.0, T), chi, method='DOP853',
                    rtol=1e-12, atol=1e-14)
    # RK4 at |lambda h| <= 0.5 resolves the ringing to |lambda h|^5 / 120 ~ 3e-4 of it per sub-step
    # (8 here): within 1e-3 m/s, rad/s of the model; 3e-4 measured
    np.testing.assert_allclose(sim[1], sol.y[:, -1], rtol=1e-4, atol=1e-3)


def test_transition_matrix_is_the_jacobian_of_the_step():
    # Phi (the Taylor series of e^(TF) at the start of the sample) against the finite-difference
    # Jacobian of the RK4 step: equal but for the change of F over the sample, far closer than
    # the Euler step's I + T F
    args = (SYSTEM.eta, SYSTEM.adapted_index, SYSTEM._opt, SYSTEM._sens)
    F = linearise(CHI, U0[0], wheel_inputs(U0[1]), *args, tape_argument(SYSTEM, 'forward'))[2]
    J = np.empty((SYSTEM.n, SYSTEM.n))
    for j in range(SYSTEM.n):
        d = np.zeros(SYSTEM.n)
        d[j] = 1e-6 * max(1.0, abs(CHI[j]))
        J[:, j] = (step(CHI + d, U0, U0, 'rk4', 'held') - step(CHI - d, U0, U0, 'rk4', 'held')) / (2 * d[j])
    Phi = propagation.transition(F, T, 1, propagation.RK4)
    off = np.abs(J - np.eye(SYSTEM.n)).max()
    assert np.abs(Phi - J).max() < 0.01 * off
    assert np.abs(Phi - J).max() < 0.1 * np.abs(np.eye(SYSTEM.n) + T * F - J).max()
    np.testing.assert_allclose(propagation.transition(F, T, 1, propagation.EULER), np.eye(SYSTEM.n) + T * F,
                               rtol=0, atol=1e-15)


def filter_with(options, S=None):
    n, m = SYSTEM.n, SYSTEM.m
    nm = NoiseMatrices(SYSTEM.state_names, FOUR_ACCELEROMETERS, np.eye(n) * 1e-2, np.eye(m),
                       np.zeros((n, m)) if S is None else S, T, propagation=propagation.name(options))
    return ExtendedKalmanFilter(SYSTEM, nm, CHI, np.eye(n) * 1e-4, options)


def test_a_sample_propagates_from_the_last_one_then_corrects():
    # the first sample is only corrected; the next is propagated from it with the inputs of both
    # (predict), then corrected: with the Euler step and held inputs (the paper's (21), S = 0)
    # the prior is chi_0(+) + T f(chi_0(+), u_0), whatever u_1 is; with interval inputs u_1 counts
    y = SYSTEM.evaluate(CHI, U0)[1] + 0.3
    prior = {}
    for rule in ('euler/held', 'rk4/interval'):
        disc, inputs = rule.split('/')
        opts = EKFOptions(T=T, discretisation=disc, inputs=inputs)
        ekf = filter_with(opts)
        first = ekf.step(y, U0)
        np.testing.assert_array_equal(first.chi, ekf.chi)                  # the state is chi_0(+)
        assert not np.allclose(first.chi, CHI)                             # corrected, not propagated
        for u1 in (U0, U1):
            ref = filter_with(EKFOptions(T=T, discretisation=disc, inputs=inputs, backend='reference'))
            ref.update(ref._in_range(y), U0)
            np.testing.assert_allclose(ref.chi, first.chi, rtol=1e-12, atol=1e-12)
            ref.predict(u1)
            prior[rule, tuple(u1)] = ref.chi.copy()
            nxt = filter_with(EKFOptions(T=T, discretisation=disc, inputs=inputs, backend='reference'))
            nxt.step(y, U0)
            np.testing.assert_allclose(nxt.step(np.full(SYSTEM.m, np.nan), u1).chi, ref.chi, rtol=1e-12, atol=1e-12)
    first_euler = filter_with(EKFOptions(T=T, discretisation='euler', inputs='held')).step(y, U0).chi
    expected = first_euler + T * SYSTEM.evaluate(first_euler, U0)[0]
    for u1 in (U0, U1):
        np.testing.assert_allclose(prior['euler/held', tuple(u1)], expected, rtol=1e-12, atol=1e-12)
    assert np.abs(prior['rk4/interval', tuple(U1)] - prior['rk4/interval', tuple(U0)])[:5].max() > 1e-4


def test_compiled_and_reference_propagate_alike_in_every_rule():
    rng = np.random.default_rng(4)
    n, m = SYSTEM.n, SYSTEM.m
    A = rng.standard_normal((n + m, 3 * (n + m)))
    M = A @ A.T / A.shape[1] * 0.05
    M[n:, n:] += np.eye(m)
    Y = SYSTEM.evaluate(CHI, U0)[1] + rng.standard_normal((40, m))
    U = U0 + np.outer(np.arange(40), U1 - U0)
    for disc in ('rk4', 'euler'):
        for inputs in ('interval', 'held'):
            out = []
            for backend in ('auto', 'reference'):
                opts = EKFOptions(T=T, discretisation=disc, inputs=inputs, backend=backend)
                nm = NoiseMatrices(SYSTEM.state_names, FOUR_ACCELEROMETERS, M[:n, :n], M[n:, n:], M[:n, n:], T)
                ekf = ExtendedKalmanFilter(SYSTEM, nm, CHI, np.eye(n) * 1e-3, opts)
                out.append(np.array([ekf.step(Y[k], U[k]).chi for k in range(len(Y))]))
            np.testing.assert_allclose(out[0], out[1], rtol=1e-9, atol=1e-9, err_msg=f'{disc}/{inputs}')


def test_a_filter_refuses_noise_matrices_of_another_propagation_or_sample_time():
    nm = NoiseMatrices(SYSTEM.state_names, FOUR_ACCELEROMETERS, np.eye(SYSTEM.n), np.eye(4), np.zeros((SYSTEM.n, 4)),
                       T, propagation='euler/held')
    with pytest.raises(NoiseMatrixError, match='identified for the euler/held propagation.*rk4/interval'):
        ExtendedKalmanFilter(SYSTEM, nm, CHI, np.eye(SYSTEM.n), EKFOptions(T=T))
    ExtendedKalmanFilter(SYSTEM, nm, CHI, np.eye(SYSTEM.n), EKFOptions(T=T, discretisation='euler', inputs='held'))
    with pytest.raises(NoiseMatrixError, match='sample time of 0.02 s, the filter samples every 0.01 s'):
        ExtendedKalmanFilter(SYSTEM, nm.without_correlation(), CHI, np.eye(SYSTEM.n),
                             EKFOptions(T=0.01, discretisation='euler', inputs='held'))


def test_noise_files_record_their_propagation(tmp_path):
    nm = NoiseMatrices(('u', 'v', 'p', 'r', 'roll'), FOUR_ACCELEROMETERS, np.eye(5), np.eye(4), np.zeros((5, 4)), T,
                       propagation='rk4/interval')
    back = NoiseMatrices.load(nm.save(tmp_path / 'n.yaml'))
    assert back.propagation == 'rk4/interval'
    assert back.select(('u', 'v'), ('ay_front',)).propagation == 'rk4/interval'


def test_configured_drift_sets_the_random_walk_of_a_parameter(tmp_path):
    raw = base()
    raw['noise'] = {'file': str(tmp_path / 'n.yaml')}
    nm = NoiseMatrices(('u', 'v', 'p', 'r', 'roll', 'h', 'b'), FOUR_ACCELEROMETERS, np.full((7, 7), 1e-3) + np.eye(7),
                       np.eye(4), np.full((7, 4), 1e-3), T, propagation='rk4/interval')
    nm.save(tmp_path / 'n.yaml')
    raw['adapt']['h']['drift'] = 0.05
    c = cfg.from_dict(raw, 'test', base_dir=tmp_path)
    Q, S = c.load_noise().Q, c.load_noise().S
    assert Q[5, 5] == pytest.approx(random_walk(0.05, 0.347, T)) == pytest.approx((0.05 * 0.347) ** 2 / (60 * T))
    assert not Q[5, [0, 1, 2, 3, 4, 6]].any() and not S[5].any()
    assert Q[6, 6] == nm.Q[6, 6] and S[6, 0] == nm.S[6, 0]                 # b keeps the file's
    for bad, message in ((-0.1, 'drift = -0.1'), ('fast', 'expected a number')):
        raw['adapt']['h']['drift'] = bad
        with pytest.raises(ConfigError, match=message):
            cfg.from_dict(raw, 'test', base_dir=tmp_path)
    del raw['adapt']['h']['drift']
    raw['adapt']['h']['process_std'] = 0.1
    with pytest.raises(ConfigError, match='unknown key.*process_std.*valid keys: initial, std, drift'):
        cfg.from_dict(raw, 'test', base_dir=tmp_path)


def test_a_drifting_parameter_needs_no_block_in_the_noise_file(tmp_path):
    raw = base()
    raw['noise'] = {'file': str(tmp_path / 'n5.yaml')}
    NoiseMatrices(('u', 'v', 'p', 'r', 'roll'), FOUR_ACCELEROMETERS, np.eye(5), np.eye(4), np.zeros((5, 4)), T,
                  propagation='rk4/interval').save(tmp_path / 'n5.yaml')
    raw['adapt']['h']['drift'] = 0.1
    with pytest.raises(ConfigError, match=r"states \['b'\]"):                 # b has neither a block nor a drift
        cfg.from_dict(raw, 'test', base_dir=tmp_path).load_noise()
    raw['adapt']['b']['drift'] = 0.05
    nm = cfg.from_dict(raw, 'test', base_dir=tmp_path).load_noise()
    assert nm.state_names == ('u', 'v', 'p', 'r', 'roll', 'h', 'b')
    assert nm.Q[6, 6] == pytest.approx(random_walk(0.05, 1.1, T)) and not nm.S[5:].any()
