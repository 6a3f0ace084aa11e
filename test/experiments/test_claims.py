"""The paper's claims (Sec. 4), measured on the source simulator. Each fails if its claim fails.

The adaptive experiments run for the paper's 10 s and for 60 s (``Design.long_run``). The default
run holds a fast subset (one lambda, one seed); ``-m slow`` runs every lambda and the full
reproduction command.

Claims that do not hold in this setup are marked ``xfail(strict=True)`` with the measured
figures: the test still runs and asserts the claim, and turns red (XPASS) the day it holds, so
the mark and the report get updated. See docs/reproduction.md for why they fail.
"""
import numpy as np
import pytest

from vehicle_estimator.experiments import experiments as ex
from vehicle_estimator.experiments.design import Design, identify_noise
from vehicle_estimator.experiments.reproduce import PAPER_TABLE2

DESIGN = Design()
TEN_S_TOO_SHORT = (
    'in 10 s h is still on its way from 0.7 m: 0.438 m at 10 s with 4 accelerometers (+26 %), 0.382 m with the '
    'roll-rate gyro (+10.1 %), truth 0.347 m; it is within 6 % and 3 % at 60 s. The parameter random walk '
    '(0.2 per minute) lets h settle instead of wandering over its range, so its convergence is set by the '
    'information in the data, not by the walk')


@pytest.fixture(scope='module')
def noise_design():
    return identify_noise(DESIGN, [('C_alpha',), ('h', 'b')])


@pytest.fixture(scope='module')
def step_steer(noise_design):
    return ex.non_adaptive(noise_design, DESIGN.test_seed)


@pytest.fixture(scope='module', params=[None, DESIGN.long_run], ids=['10s', '60s'])
def cog_case(request):
    return ex.Case.make('cog_identification', DESIGN.test_seed, DESIGN.T, request.param)


def short(case):
    return case.duration < DESIGN.long_run


def xfail_if(request, condition, reason):
    if condition:
        request.applymarker(pytest.mark.xfail(strict=True, reason=reason))


def test_identified_matrices_are_valid_and_correlated(noise_design):
    nm = noise_design.ekf
    assert nm.state_names == ('u', 'v', 'p', 'r', 'roll')
    assert nm.propagation == 'rk4/interval'
    # the accelerometers share model error with the states they sense (the reason for S, Sec. 3.1):
    # the longitudinal model error (no road load in the observer) shows in both ax sensors
    corr = nm.S / np.sqrt(np.outer(np.diag(nm.Q), np.diag(nm.R)))
    assert corr[0, nm.sensor_names.index('ax_front')] > 0.1
    assert corr[0, nm.sensor_names.index('ax_rear')] > 0.1


def test_ekf_beats_linear_kf_on_step_steer(step_steer):
    e, lin = step_steer.rms['ekf'], step_steer.rms['linear']
    for k in ('v', 'r', 's2'):
        assert e[k] < lin[k], (k, e[k], lin[k])


def test_ekf_estimates_tyre_loads(step_steer):
    # Fz is an intermediate variable of the EKF (Sec. 4.2): it must track the source's loads
    # far better than assuming static loads.
    c = step_steer.case
    fz_true = np.column_stack([c.truth(f'Fz_{w}') for w in ('fl', 'fr', 'rl', 'rr')])
    static = np.broadcast_to(fz_true[0], fz_true.shape)
    assert step_steer.rms['ekf']['Fz'] < 0.5 * ex.rms(static, fz_true)


@pytest.fixture(scope='module')
def c_alpha(noise_design, step_steer):
    return ex.c_alpha(noise_design, step_steer)


def test_c_alpha_adaptation_lowers_v_error(c_alpha):
    assert c_alpha.rms_v_adapted < 0.9 * c_alpha.rms_v_fixed, (c_alpha.rms_v_adapted, c_alpha.rms_v_fixed)


@pytest.mark.xfail(strict=True, reason=(
    'RMS v 0.0364 -> 0.0263 m/s (-28 %): with the propagation over the sample the fixed filter\'s v error is half '
    'what it was with the Euler step (0.0714 m/s), so adapting C_alpha has less to correct; the adapted error is '
    '41 % below the Euler filter\'s adapted 0.0448 m/s'))
def test_c_alpha_adaptation_lowers_v_error_by_30_percent(c_alpha):
    assert c_alpha.rms_v_adapted <= 0.7 * c_alpha.rms_v_fixed, (c_alpha.rms_v_adapted, c_alpha.rms_v_fixed)


@pytest.mark.parametrize('sensors', [ex.FOUR_ACCELEROMETERS, ex.WITH_ROLL], ids=['4acc', '4acc+roll'])
def test_cog_identification_within_10_percent(request, noise_design, cog_case, sensors):
    xfail_if(request, short(cog_case), TEN_S_TOO_SHORT)
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, sensors)
    for k in ('h', 'b'):
        assert abs(r.summary[k]['rel_error']) <= 0.1, (k, r.summary[k])


@pytest.mark.parametrize('lambda_mod', DESIGN.lambda_mods)
def test_nominal_matrices_identify_cog(request, noise_design, cog_case, lambda_mod):
    xfail_if(request, short(cog_case), 'in 10 s h is still converging: nominal 0.5 h +30.1 %, nominal 0.05 h -28.6 %')
    xfail_if(request, lambda_mod == 0.05, 'nominal 0.05, 60 s: h +20.6 % (b +2.9 %); nominal 0.5: h +9.4 %, b -0.4 %')
    nm = noise_design.nominal(('h', 'b'), DESIGN.lambda_default, lambda_mod)
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, ex.FOUR_ACCELEROMETERS, nm)
    for k in ('h', 'b'):
        assert abs(r.summary[k]['rel_error']) <= 0.1, (k, r.summary[k])


def test_b_is_identified_within_10_percent(noise_design, cog_case):
    # the longitudinal CoG position is identified in every variant, in 10 s as well
    for sensors in (ex.FOUR_ACCELEROMETERS, ex.WITH_ROLL):
        r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, sensors)
        assert abs(r.summary['b']['rel_error']) <= 0.1, r.summary['b']


def test_table2_identified_state_errors_no_worse_than_paper(request, noise_design, cog_case):
    xfail_if(request, short(cog_case), (
        'roll angle RMS 0.0060 rad in the first 10 s vs the paper\'s 0.0044 (u, v, p, r are all below the paper\'s: '
        '0.054, 0.025, 0.035, 0.008): h is still converging from 0.7 m and the filter is overconfident while it '
        'does (h 0.685 +- 0.061 m at 2 s, truth 0.347; roll errors of 7 sigma); started at the truth with the '
        'same prior roll is 0.0042, with the parameters fixed 0.0010; an iterated update (3 passes) gives 0.0058, '
        'so the overconfidence is in the propagation, not the correction; over 60 s roll is 0.0010 rad. Seed 101 is '
        'the hardest of the five seeds (the others 0.0024-0.0035, median 0.0032: the test below); sigma-point '
        '(cubature) moments instead of the linearisation gave 0.0039 here but 0.0049 on seed 103 (mean of six seeds '
        '0.0034 -> 0.0032), not kept'))
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, ex.FOUR_ACCELEROMETERS)
    worse = {k: (r.rms[k], PAPER_TABLE2[k][2]) for k in ex.STATE_KEYS if r.rms[k] > PAPER_TABLE2[k][2]}
    assert not worse, worse


@pytest.mark.parametrize('duration', [None, DESIGN.long_run], ids=['10s', '60s'])
def test_table2_state_errors_over_seeds_no_worse_than_paper(noise_design, duration):
    """The paper's Table 2 is one noise realisation, as seed 101 is: over the design's five
    seeds the median of each state's RMS is held to the paper's figure (seed 101 is the worst
    of them for roll in 10 s, above)."""
    rms = []
    for seed in DESIGN.repeat_seeds:
        case = ex.Case.make('cog_identification', seed, DESIGN.T, duration)
        rms.append(ex.cog_run(noise_design, case, DESIGN.lambda_default, ex.FOUR_ACCELEROMETERS).rms)
    median = {k: float(np.median([r[k] for r in rms])) for k in ex.STATE_KEYS}
    worse = {k: (median[k], PAPER_TABLE2[k][2]) for k in ex.STATE_KEYS if median[k] > PAPER_TABLE2[k][2]}
    assert not worse, (worse, [round(r['roll'], 4) for r in rms])


def test_shipped_configuration_settles_h_and_b_in_a_minute():
    """config/estimator.yaml (its noise file, lambda 0.2) on 60 s of cog_identification, through
    the Estimator as the node and the replay drive it: 1 sigma at most 15 % of the value, and the
    2 sigma band holds the truth."""
    from vehicle_estimator import config
    from vehicle_estimator.estimator import Estimator
    from test.bags.helpers import CONFIG
    cfg = config.load(CONFIG)
    case = ex.Case.make('cog_identification', DESIGN.test_seed, cfg.filter.T, 60.0)
    blk = Estimator(cfg).run_block(case.run.measurements(cfg.sensors.names), *case.run.inputs.T[:2])
    for k in ('h', 'b'):
        value, std = blk.parameters[k][-1], blk.parameter_std[k][-1]
        assert std <= 0.15 * value, (k, value, std)
        assert abs(value - case.eta(k)) <= 2 * std, (k, value, std, case.eta(k))


@pytest.fixture(scope='module', params=[None, DESIGN.long_run], ids=['10s', '60s'])
def multi_run(request):
    nd = identify_noise(DESIGN, [tuple(ex.MULTI_START)])
    return ex.multi_parameter(nd, DESIGN.test_seed, request.param)


def test_multi_parameter_identification(request, multi_run):
    case, results = multi_run
    xfail_if(request, short(case), 'in 10 s the parameters are still converging: m -24 %, b -26 %, Ixx -16 %, '
                                   'Izz -25 %; at 60 s m -5 %, b +7 %, Ixx -5 %, Izz +6 %')
    s = results[0].summary
    assert abs(s['m']['rel_error']) <= 0.1 and abs(s['b']['rel_error']) <= 0.1, s
    assert abs(s['Ixx']['rel_error']) <= 0.2 and abs(s['Izz']['rel_error']) <= 0.2, s


@pytest.mark.slow
def test_cog_every_lambda_and_larger_lambda_is_faster_and_noisier():
    nd = identify_noise(DESIGN, [('h', 'b')])
    _, results = ex.cog_identification(nd, DESIGN.test_seed, DESIGN.long_run)
    for r in results:
        if r.lam == 0.5 and r.sensors == ex.FOUR_ACCELEROMETERS:
            continue            # its own 1 sigma is 18 % of h (below)
        for k in ('h', 'b'):
            assert abs(r.summary[k]['rel_error']) <= 0.1, (r.lam, r.sensors, k, r.summary[k])
    _, ten = ex.cog_identification(nd, DESIGN.test_seed)
    acc = [r for r in ten if r.sensors == ex.FOUR_ACCELEROMETERS]
    err = [max(abs(r.summary[k]['rel_error']) for k in ('h', 'b')) for r in acc]
    std = [r.summary['h']['final_std'] for r in acc]
    assert np.all(np.diff(err) < 0) and np.all(np.diff(std) > 0), (err, std)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    'lambda 0.5, 4 accelerometers, 60 s: h +14.1 % with its own 1 sigma 0.061 m (18 % of h): a parameter told it '
    'may drift by half its value per minute is not known to 10 %; b +0.8 %'))
def test_cog_within_10_percent_at_the_largest_lambda():
    nd = identify_noise(DESIGN, [('h', 'b')])
    case = ex.Case.make('cog_identification', DESIGN.test_seed, DESIGN.T, DESIGN.long_run)
    r = ex.cog_run(nd, case, 0.5, ex.FOUR_ACCELEROMETERS)
    for k in ('h', 'b'):
        assert abs(r.summary[k]['rel_error']) <= 0.1, (k, r.summary[k])


@pytest.mark.slow
def test_reproduce_command_writes_report_and_figures(tmp_path):
    from vehicle_estimator.cli import main
    assert main(['reproduce', '--out', str(tmp_path), '--no-repeats']) == 0
    text = (tmp_path / 'report.md').read_text()
    assert '## Claims' in text and 'Table 2' in text and 'as printed' in text and 'Exact-model data' in text
    for i in (2, 3, 4, 5, 6, 7):
        assert list(tmp_path.glob(f'fig{i}_*.png'))
    assert (tmp_path / 'noise' / 'ekf.yaml').is_file()


def test_shipped_noise_matrices_are_those_the_design_identifies(noise_design):
    # config/noise/ is regenerated by `vehicle-estimator design-noise`; a stale file fails here
    from pathlib import Path

    from vehicle_estimator.filters import NoiseMatrices
    shipped = NoiseMatrices.load(Path(__file__).resolve().parents[2] / 'config' / 'noise' / 'ekf_h_b_lambda0.2.yaml')
    current = noise_design.for_parameters(('h', 'b'), DESIGN.lambda_default)
    assert shipped.state_names == current.state_names and shipped.sensor_names == current.sensor_names
    assert shipped.propagation == current.propagation
    for a, b in ((shipped.Q, current.Q), (shipped.R, current.R), (shipped.S, current.S)):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
