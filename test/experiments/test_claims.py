"""The paper's claims (Sec. 4), measured on the source simulator. Each fails if its claim fails.

The default run holds a fast subset (one lambda, one seed); ``-m slow`` runs every lambda, the
multi-parameter case and the full reproduction command.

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
H_BIASED = pytest.mark.xfail(strict=True, reason=(
    'h converges 27-66 % low (measured 0.12-0.17 m with 4 accelerometers, 0.25-0.26 m with a roll-rate gyro, '
    'source 0.362 m): a prediction-error sweep shows the data favour a low h under the observer '
    'structure, and even on exact-model data h is only known to ~20 % from 10 s at this noise'))


@pytest.fixture(scope='module')
def noise_design():
    return identify_noise(DESIGN, [('C_alpha',), ('h', 'b')])


@pytest.fixture(scope='module')
def step_steer(noise_design):
    return ex.non_adaptive(noise_design, DESIGN.test_seed)


@pytest.fixture(scope='module')
def cog_case():
    return ex.Case.make('cog_identification', DESIGN.test_seed, DESIGN.T)


def test_identified_matrices_are_valid_and_correlated(noise_design):
    nm = noise_design.ekf
    assert nm.state_names == ('u', 'v', 'p', 'r', 'roll')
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


def test_c_alpha_adaptation_lowers_v_error_by_30_percent(noise_design, step_steer):
    ca = ex.c_alpha(noise_design, step_steer)
    assert ca.rms_v_adapted <= 0.7 * ca.rms_v_fixed, (ca.rms_v_adapted, ca.rms_v_fixed)


@H_BIASED
@pytest.mark.parametrize('sensors', [ex.FOUR_ACCELEROMETERS, ex.WITH_ROLL], ids=['4acc', '4acc+roll'])
def test_cog_identification_within_10_percent(noise_design, cog_case, sensors):
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, sensors)
    for k in ('h', 'b'):
        assert abs(r.summary[k]['rel_error']) <= 0.1, (k, r.summary[k])


@H_BIASED
@pytest.mark.parametrize('lambda_mod', DESIGN.lambda_mods)
def test_nominal_matrices_identify_cog(noise_design, cog_case, lambda_mod):
    nm = noise_design.nominal(('h', 'b'), DESIGN.lambda_default, lambda_mod)
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, ex.FOUR_ACCELEROMETERS, nm)
    for k in ('h', 'b'):
        assert abs(r.summary[k]['rel_error']) <= 0.1, (k, r.summary[k])


def test_b_is_identified_within_10_percent(noise_design, cog_case):
    # the longitudinal CoG position is identified in every variant (the part of Sec. 4.4 that holds)
    for sensors in (ex.FOUR_ACCELEROMETERS, ex.WITH_ROLL):
        r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, sensors)
        assert abs(r.summary['b']['rel_error']) <= 0.1, r.summary['b']


@pytest.mark.xfail(strict=True, reason='roll angle RMS 0.0053 rad vs the paper\'s 0.0044 (u, v, p, r are all '
                                      'below the paper\'s: 0.056, 0.026, 0.044, 0.017)')
def test_table2_identified_state_errors_no_worse_than_paper(noise_design, cog_case):
    r = ex.cog_run(noise_design, cog_case, DESIGN.lambda_default, ex.FOUR_ACCELEROMETERS)
    worse = {k: (r.rms[k], PAPER_TABLE2[k][2]) for k in ex.STATE_KEYS if r.rms[k] > PAPER_TABLE2[k][2]}
    assert not worse, worse


@pytest.mark.slow
@H_BIASED
def test_cog_every_lambda_and_larger_lambda_is_faster():
    nd = identify_noise(DESIGN, [('h', 'b')])
    case, results = ex.cog_identification(nd, DESIGN.test_seed)
    for r in results:
        for k in ('h', 'b'):
            assert abs(r.summary[k]['rel_error']) <= 0.1, (r.lam, r.sensors, k, r.summary[k])
    acc = [r for r in results if r.sensors == ex.FOUR_ACCELEROMETERS]
    ts = [max(r.summary['h']['settling_time'], r.summary['b']['settling_time']) for r in acc]
    assert ts[-1] < ts[0], ts


@pytest.fixture(scope='module')
def multi_run():
    nd = identify_noise(DESIGN, [tuple(ex.MULTI_START)])
    return ex.multi_parameter(nd, DESIGN.test_seed)[1][0].summary


def test_multi_parameter_inertias_within_20_percent(multi_run):
    # the part of Sec. 4.6 that holds: both inertias from 100 kg m^2 to within 20 %, no reset
    for k in ('Ixx', 'Izz'):
        assert abs(multi_run[k]['rel_error']) <= 0.2, (k, multi_run[k])


@pytest.mark.xfail(strict=True, reason=(
    'Ixx and Izz are within 20 % but m and b end 16 % low (measured m -16 %, b -16 %, Ixx -1 %, '
    'Izz -17 %; five seeds: m -16 +- 3 %, b -18 +- 8 %)'))
def test_multi_parameter_identification(multi_run):
    s = multi_run
    assert abs(s['m']['rel_error']) <= 0.1 and abs(s['b']['rel_error']) <= 0.1, s
    assert abs(s['Ixx']['rel_error']) <= 0.2 and abs(s['Izz']['rel_error']) <= 0.2, s


@pytest.mark.slow
def test_reproduce_command_writes_report_and_figures(tmp_path):
    from vehicle_estimator.cli import main
    assert main(['reproduce', '--out', str(tmp_path), '--no-repeats']) == 0
    text = (tmp_path / 'report.md').read_text()
    assert '## Claims' in text and 'Table 2' in text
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
    for a, b in ((shipped.Q, current.Q), (shipped.R, current.R), (shipped.S, current.S)):
        assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
