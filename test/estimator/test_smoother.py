"""The extended RTS smoother over the forward pass (filters/smoother.py, issue 23)."""
import numpy as np
import pytest

from vehicle_estimator.experiments.exact_model import design, noisy_run, trajectory
from vehicle_estimator.experiments.experiments import COG_START, Case, start_at
from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter
from vehicle_estimator.filters.smoother import StreamSmoother, rts
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

from .helpers import self_generated
from .test_ekf import P0_for, make

T = 0.02


def _rms(a, b):
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def test_smoother_on_its_own_model_with_strong_correlation_is_better_and_consistent():
    # data of the filter's own model with a strong S: the smoother, using the decorrelated
    # transition Phi_d the forward pass used, has smaller errors than the filter, and its sigma
    # describes them
    sysm, nm = make(S_scale=0.1)
    X, Y, U = self_generated(sysm, nm, 1500, T, seed=11)
    ekf = ExtendedKalmanFilter(sysm, nm, X[0], P0_for(sysm), EKFOptions(T=T))
    r = ekf.run(Y, U, keep_prior=True)
    chi_s, P_s = rts(r.chi, r.P, r.prior)
    fwd, smo = _rms(r.chi[100:], X[100:]), _rms(chi_s[100:], X[100:])
    assert np.all(smo < fwd), (smo, fwd)
    std = np.sqrt(np.mean(np.diagonal(P_s, axis1=1, axis2=2)[100:], axis=0))
    assert np.all((smo / std > 0.8) & (smo / std < 1.25)), smo / std
    assert np.all(std < np.sqrt(np.mean(r.std[100:] ** 2, axis=0)))


@pytest.fixture(scope='module')
def exact():
    """20 s of the CoG scenario on exact-model data (the paper's accelerometer noise), h and b
    adapted from far off, and the filter's forward pass with its priors."""
    opt, sensors = EKFOptions(), FOUR_ACCELEROMETERS
    ident = Case.make('noise_identification', 1, opt.T, 15.0)
    test = Case.make('cog_identification', 101, opt.T, 20.0)
    (Xi, Yi), (Xt, Yt) = trajectory(ident.run, sensors, 1e-8), trajectory(test.run, sensors, 1e-8)
    start = start_at(COG_START)
    nm = design(noisy_run(ident.run, Xi, Yi, sensors, 1), sensors, opt, {k: 0.05 for k in start})
    run = noisy_run(test.run, Xt, Yt, sensors, 3)
    system = ObserverSystem(SensorSet.from_names(sensors), tuple(start))
    chi0 = system.initial_state(float(run.inputs[0, 1]), [v[0] for v in start.values()])
    P0 = np.diag(np.square([0.5, 0.2, 0.1, 0.05, 0.02] + [v[1] for v in start.values()]))
    ekf = ExtendedKalmanFilter(system, nm.select(system.state_names, sensors), chi0, P0, opt)
    return run, ekf, ekf.run(run.measurements(sensors), run.inputs, keep_prior=True)


def test_smoother_state_rms_is_below_the_forward_filter_s_on_exact_model_data(exact):
    run, _, r = exact
    chi_s, _ = rts(r.chi, r.P, r.prior)
    fwd, smo = _rms(r.chi[:, :5], run.states), _rms(chi_s[:, :5], run.states)
    assert np.all(smo < fwd), (smo, fwd)
    assert smo[1] < 0.7 * fwd[1], (smo[1], fwd[1])          # v, hence the sideslip
    # the parameters: the smoothed h, b over the run are nearer their (constant) truth
    truth = np.array([0.347, 1.1])
    assert np.all(_rms(chi_s[:, 5:], truth) < _rms(r.chi[:, 5:], truth))


def test_streamed_smoother_is_the_rts_given_the_samples_of_its_buffer(exact):
    _, _, r = exact
    chi_s, _ = rts(r.chi, r.P, r.prior)
    lag, window = 250, 300
    ss = StreamSmoother(lag, window)
    parts = [ss.push(r.chi[a:a + 128], r.P[a:a + 128], r.prior[a:a + 128]) for a in range(0, len(r.chi), 128)]
    parts.append(ss.finish())
    assert [len(p[0]) for p in parts[:5]] == [0, 0, 0, 0, 640 - lag]      # released once window + lag are in
    got = np.concatenate([p[0] for p in parts])
    assert got.shape == chi_s.shape
    # the last buffer is the full smoother's to rounding; before it, each step has seen 5 s to
    # 11 s of samples after it: the vehicle states are close to the full smoother's (they follow
    # the adapted h, b, which gain from every later sample) and far better than the filter's
    tail = len(got) - (lag + window)
    np.testing.assert_allclose(got[tail:], chi_s[tail:], rtol=0, atol=1e-9)
    run = exact[0]
    streamed, full, fwd = (_rms(x[:, :5], run.states) for x in (got, chi_s, r.chi))
    assert np.all(streamed < 1.15 * full) and np.all(streamed < fwd), (streamed, full, fwd)
    # one buffer holding the whole run is the full smoother
    ss = StreamSmoother(len(r.chi), 1)
    assert len(ss.push(r.chi, r.P, r.prior)[0]) == 0
    np.testing.assert_allclose(ss.finish()[0], chi_s, rtol=0, atol=1e-12)


def test_the_chain_breaks_where_a_sample_was_not_propagated_to(exact):
    _, _, r = exact
    prior = r.prior[:]
    assert np.isnan(prior.Phi[0]).all() and np.isfinite(prior.Phi[1:]).all()
    prior.Phi = prior.Phi.copy()
    prior.Phi[400] = np.nan
    chi_s, P_s = rts(r.chi, r.P, prior)
    np.testing.assert_array_equal(chi_s[399], r.chi[399])
    np.testing.assert_array_equal(P_s[399], r.P[399])
    whole, _ = rts(r.chi[400:], r.P[400:], r.prior[400:])
    np.testing.assert_allclose(chi_s[400:], whole, rtol=0, atol=1e-12)


def test_the_compiled_pass_keeps_the_priors_of_the_reference_pass(exact):
    run, ekf, _ = exact
    sensors = FOUR_ACCELEROMETERS
    Y, U = run.measurements(sensors)[:200], run.inputs[:200]
    ref = ExtendedKalmanFilter(ekf.system, ekf.noise, ekf.chi0, ekf.P0, EKFOptions(backend='reference'))
    a, b = ref.run(Y, U, keep_prior=True), ExtendedKalmanFilter(ekf.system, ekf.noise, ekf.chi0, ekf.P0).run(
        Y, U, keep_prior=True)
    for f in ('chi', 'P', 'Phi'):
        x, y = getattr(a.prior, f)[1:], getattr(b.prior, f)[1:]
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * np.abs(x).max())
    np.testing.assert_allclose(a.logdet, b.logdet, rtol=0, atol=1e-9)
