"""The accuracy suite's claims (docs/accuracy.md): vehicles that are not the built-in one, written
as foreign logs and run through the user's workflow (experiments/accuracy.py).

The default run holds one vehicle (the race car: rear tyres 1.7x the front, stiff roll) with the
IMU in its two strongest manoeuvres; ``-m slow`` runs every vehicle, scenario and sensor set.
"""
import numpy as np
import pytest

from vehicle_estimator.experiments import accuracy as acc


@pytest.fixture(scope='module')
def work(tmp_path_factory):
    return tmp_path_factory.mktemp('accuracy')


@pytest.fixture(scope='module')
def race_imu(work):
    vehicle = acc.VEHICLES['race_car']
    noise = acc.design_noise(vehicle, 'imu', work)
    return vehicle, noise


@pytest.mark.parametrize('scenario', ['step_steer', 'sine_dwell'])
def test_with_a_yaw_gyro_the_ekf_is_within_0_3_deg_and_0_7_of_the_linear_kf(race_imu, work, scenario):
    vehicle, noise = race_imu
    row = acc.evaluate(vehicle, scenario, 'imu', noise, work)
    ekf, lin, zero = (row.rms[k]['sideslip'] for k in ('ekf_truth', 'linear', 'zero'))
    assert np.degrees(ekf) <= 0.3, np.degrees([ekf, lin, zero])
    assert ekf <= 0.7 * lin, np.degrees([ekf, lin, zero])
    assert np.degrees(row.rms['ekf_log']['sideslip']) <= 0.3, row.rms['ekf_log']


def test_log_only_design_is_consistent_on_its_log(race_imu, work):
    from vehicle_estimator.filters import NoiseMatrices
    vehicle, noise = race_imu
    nm = NoiseMatrices.load(noise['log'])
    assert nm.kind == 'log-only' and nm.meta['source'] == 'log-only'
    row = acc.evaluate(vehicle, 'random_steer', 'imu', noise, work)
    assert abs(row.nis['ekf_log'] - 1.0) < 0.03, row.nis                # its trial replay's target


def test_adapted_cornering_stiffnesses_within_15_percent(race_imu, work):
    vehicle, noise = race_imu
    res = acc.adapt_stiffness(vehicle, 'imu', noise['truth'], work)
    assert res['C_alpha_r']['truth'] / res['C_alpha_f']['truth'] == pytest.approx(1.7)
    for k, v in res.items():
        assert abs(v['final'] / v['truth'] - 1.0) <= 0.15, (k, v)


@pytest.fixture(scope='module')
def suite_work(tmp_path_factory):
    return tmp_path_factory.mktemp('all')


@pytest.fixture(scope='module')
def suite(suite_work):
    return acc.suite(list(acc.VEHICLES), list(acc.SCENARIOS), list(acc.SENSOR_SETS), suite_work)


def _ratio(row, a, b='linear'):
    return row.rms[a]['sideslip'] / row.rms[b]['sideslip']


@pytest.mark.slow
def test_suite_the_ekf_is_never_worse_than_the_linear_kf(suite):
    for row in suite:
        assert _ratio(row, 'ekf_truth') <= 1.0, (row.vehicle, row.scenario, row.sensors, row.rms)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    'with the IMU: sideslip above 0.3 deg on soft_roll step_steer (0.56), soft_roll brake_in_turn (0.42), suv '
    'brake_in_turn (0.30); above 0.7x the linear KF at low speed on every vehicle (0.70-0.90) and braking in the '
    'turn on small_car (0.88) and stiff_roll (0.75); see docs/accuracy.md'))
def test_suite_with_a_yaw_gyro_every_run_within_0_3_deg_and_0_7_of_the_linear_kf(suite):
    bad = [(r.vehicle, r.scenario, np.degrees(r.rms['ekf_truth']['sideslip']), _ratio(r, 'ekf_truth'))
           for r in suite if r.sensors == 'imu'
           and (np.degrees(r.rms['ekf_truth']['sideslip']) > 0.3 or _ratio(r, 'ekf_truth') > 0.7)]
    assert not bad, bad


@pytest.mark.slow
def test_suite_adapted_cornering_stiffnesses_with_the_imu(suite, suite_work):
    for name, vehicle in acc.VEHICLES.items():
        res = acc.adapt_stiffness(vehicle, 'imu', suite_work / name / 'noise_imu_truth.yaml', suite_work)
        for k, v in res.items():
            assert abs(v['final'] / v['truth'] - 1.0) <= 0.15, (name, k, v)
