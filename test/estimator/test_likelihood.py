"""The maximum-likelihood (prediction-error) parameter fit (identification/likelihood.py, issue 23)."""
import dataclasses

import numpy as np
import pytest

from vehicle_estimator import config as cfgmod
from vehicle_estimator.experiments.exact_model import design, noisy_run, trajectory
from vehicle_estimator.experiments.experiments import Case
from vehicle_estimator.experiments.reproduce import EXACT_SEEDS
from vehicle_estimator.filters import EKFOptions
from vehicle_estimator.identification.errors import FitError
from vehicle_estimator.identification.likelihood import Likelihood, Segment, fit
from vehicle_estimator.model import FOUR_ACCELEROMETERS

TRUTH = {'C_alpha_f': 35000.0, 'C_alpha_r': 35000.0, 'h': 0.347, 'b': 1.1}      # Table 1
OFF = {'C_alpha_f': 0.8, 'C_alpha_r': 1.2, 'h': 0.8, 'b': 1.2}                     # where the fit starts


def _data(duration, seeds):
    """Exact-model runs of the CoG scenario (the paper's accelerometer noise) and Q, R, S
    identified on exact-model data of the noise-identification run."""
    opt, sensors = EKFOptions(), FOUR_ACCELEROMETERS
    ident = Case.make('noise_identification', 1, opt.T, 15.0)
    test = Case.make('cog_identification', 101, opt.T, duration)
    (Xi, Yi), (Xt, Yt) = trajectory(ident.run, sensors, 1e-8), trajectory(test.run, sensors, 1e-8)
    nm = design(noisy_run(ident.run, Xi, Yi, sensors, 1), sensors, opt, {})
    runs = [noisy_run(test.run, Xt, Yt, sensors, s) for s in seeds]
    return nm, [Segment(r.measurements(sensors), r.inputs[:, 0], r.inputs[:, 1]) for r in runs]


def _config(names):
    return cfgmod.from_dict({'vehicle': {n: TRUTH[n] * OFF[n] for n in names},
                             'sensors': {s: {} for s in FOUR_ACCELEROMETERS}, 'filter': {'T': 0.02}})


@pytest.fixture(scope='module')
def short():
    return _data(20.0, [3])


def test_the_fit_moves_h_and_b_from_20_percent_off_to_within_its_sigma_of_the_truth(short):
    nm, segs = short
    names = ('h', 'b')
    like = Likelihood(_config(names), nm, segs, names)
    r = fit(like, slice_points=3)
    truth = np.array([TRUTH[n] for n in names])
    assert r.nll < r.nll_start
    assert np.all(np.abs(r.values - truth) < 2.5 * r.std), (r.values, r.std)
    assert np.all(np.abs(r.values - truth) < np.abs(like.start - truth)), (r.values, like.start)
    assert r.identifiability['verdict'] in ('identifiable', 'weakly identifiable')
    # the slices are minimal at the optimum (0 there, and positive around it)
    for n in names:
        grid, dj = r.slices[n]
        assert dj[1] == pytest.approx(0.0, abs=1e-6) and dj[0] > 0 and dj[2] > 0


def test_a_parameter_the_log_cannot_see_is_reported_flat(short):
    # at constant speed the longitudinal slip stiffness K_x hardly enters the sensors: flat
    nm, segs = short
    cfg = cfgmod.from_dict({'sensors': {s: {} for s in FOUR_ACCELEROMETERS}, 'filter': {'T': 0.02}})
    r = fit(Likelihood(cfg, nm, segs, ('h', 'K_x')), slice_points=3)
    ident = r.identifiability
    assert ident['verdict'] != 'identifiable'
    assert any('K_x' in f['direction'] for f in ident['flat_directions']), ident


def test_a_value_that_ends_on_its_search_bound_is_named(short):
    # b started at an eighth of its value: the box (0.25-4x the start) ends at half of it, where
    # the fit stops; that is no optimum, and the verdict says so
    nm, segs = short
    cfg = cfgmod.from_dict({'vehicle': {'b': TRUTH['b'] / 8}, 'sensors': {s: {} for s in FOUR_ACCELEROMETERS},
                            'filter': {'T': 0.02}})
    r = fit(Likelihood(cfg, nm, segs, ('b',)), slice_points=0)
    assert r.values[0] == pytest.approx(4 * TRUTH['b'] / 8, rel=1e-6)
    assert r.identifiability['verdict'] == 'at its search bound'
    assert [e['parameter'] for e in r.identifiability['at_search_bound']] == ['b']
    r = fit(Likelihood(_config(('b',)), nm, segs, ('b',)), slice_points=0)
    assert r.identifiability['at_search_bound'] == [] and r.identifiability['verdict'] != 'at its search bound'


def test_a_sensor_offset_is_fitted_from_zero(short):
    # the lateral accelerometers read 0.5 m/s^2 high (1/3 of the paper's noise): the fit starts the
    # offset at 0, in units of 1 % of its range, and finds it within 2.5 sigma
    nm, segs = short
    cols = [i for i, s in enumerate(FOUR_ACCELEROMETERS) if s.startswith('ay')]
    biased = [dataclasses.replace(g, Y=g.Y + np.isin(np.arange(g.Y.shape[1]), cols) * 0.5) for g in segs]
    cfg = cfgmod.from_dict({'sensors': {s: {} for s in FOUR_ACCELEROMETERS}, 'filter': {'T': 0.02}})
    like = Likelihood(cfg, nm, biased, ('bias_accel_y',))
    assert like.start[0] == 0.0 and like.unit[0] == pytest.approx(0.1)
    assert np.sort(like.values(np.array(like.bounds()[0]))) == pytest.approx((-5.0, 5.0))
    r = fit(like, slice_points=0)
    assert abs(r.values[0] - 0.5) < 2.5 * r.std[0] and r.std[0] < 0.1, (r.values, r.std)
    assert r.identifiability['verdict'] == 'identifiable', r.identifiability


def test_a_parameter_of_either_sign_is_searched_over_its_physical_range(short):
    # a roll steer started at -0.01 may end positive: a box of 0.25-4x the start could not cross 0
    nm, segs = short
    cfg = cfgmod.from_dict({'vehicle': {'roll_steer_r': -0.01, 'b': 1.1},
                            'sensors': {s: {} for s in FOUR_ACCELEROMETERS}, 'filter': {'T': 0.02}})
    like = Likelihood(cfg, nm, segs, ('roll_steer_r', 'b'))
    (lo, hi), (blo, bhi) = (np.sort(np.array(b) * s) for b, s in zip(like.bounds(), like.start))
    assert (lo, hi) == pytest.approx((-1.0, 1.0)) and (blo, bhi) == pytest.approx((0.275, 4.4))


def test_bad_parameter_names_are_refused(short):
    nm, segs = short
    with pytest.raises(FitError, match='valid names'):
        Likelihood(_config(('h',)), nm, segs, ('h', 'wheelbase'))
    with pytest.raises(FitError, match='twice'):
        Likelihood(_config(('h',)), nm, segs, ('h', 'h'))


#: 64 noise seeds (EXACT_SEEDS and 48 more): one fit's 1 sigma of h is 17 % of it, so the mean of
#: 16 (4.4 %) cannot resolve 5 %, the mean of 64 (2.2 %) can. Measured: over EXACT_SEEDS alone h
#: came out -7.4 %, over all 64 -3.1 % (standard error 2.4 %).
ML_SEEDS = tuple(range(EXACT_SEEDS[0], EXACT_SEEDS[0] + 64))


@pytest.fixture(scope='module')
def fits_60s():
    # the counterpart of test_exact_model's adaptive-EKF figure: 60 s of the same scenario,
    # C_alpha_f, C_alpha_r, h and b fitted together from 20 % off, over ML_SEEDS
    assert set(EXACT_SEEDS) <= set(ML_SEEDS)
    names = tuple(TRUTH)
    nm, segs = _data(60.0, ML_SEEDS)
    fits = [fit(Likelihood(_config(names), nm, [s], names), slice_points=0) for s in segs]
    values, std = np.array([f.values for f in fits]), np.array([f.std for f in fits])
    return names, values.mean(axis=0) / np.array([TRUTH[n] for n in names]) - 1.0, values, std


@pytest.mark.slow
def test_ml_fit_recovers_b_and_the_cornering_stiffnesses_within_5_percent_from_60_s(fits_60s):
    names, err, _, _ = fits_60s
    for n, e in zip(names, err):
        if n != 'h':
            assert abs(e) <= 0.05, (n, e)


@pytest.mark.slow
def test_ml_fit_recovers_h_within_5_percent_from_60_s(fits_60s):
    names, err, _, _ = fits_60s
    assert abs(err[names.index('h')]) <= 0.05, err


@pytest.mark.slow
def test_the_hessian_sigma_is_not_overconfident(fits_60s):
    # the spread of the fits over the seeds is at most 1.5 x the Hessian's mean 1 sigma
    # (measured over 64 seeds: h 1.09, b 0.89, C_alpha_f 0.87, C_alpha_r 0.96)
    names, _, values, std = fits_60s
    ratio = values.std(axis=0) / std.mean(axis=0)
    assert np.all(ratio < 1.5), dict(zip(names, ratio))
