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


@pytest.fixture(scope='module')
def race_esc(work):
    vehicle = acc.VEHICLES['race_car']
    return vehicle, acc.design_noise(vehicle, 'esc', work)


@pytest.mark.parametrize('sensors, scenario', [('imu', 'step_steer'), ('imu', 'sine_dwell'), ('esc', 'step_steer')])
def test_with_a_yaw_gyro_the_ekf_is_within_0_3_deg_and_0_7_of_the_linear_kf(request, work, sensors, scenario):
    """The IMU, and the same without its roll gyro ('esc': a stability control's ax, ay and
    yaw rate, what most cars carry)."""
    vehicle, noise = request.getfixturevalue(f'race_{sensors}')
    row = acc.evaluate(vehicle, scenario, sensors, noise, work)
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


def test_a_log_only_design_identified_on_a_log_is_consistent_on_it(race_imu, work):
    """The user with one log and no reference: identify on the step steer, replay it. The design
    from the random-steer log is not (mean NIS 3.18 on this log, band 3.73-4.28)."""
    own = acc.own_log_design(race_imu[0], 'step_steer', 'imu', work)
    assert own['inside'], own
    assert np.degrees(own['sideslip']) <= 0.3, own


def test_adapted_cornering_stiffnesses_within_5_percent(race_imu, work):
    """The issue asks for 15 %; with the 20 Hz steering report interpolated both end within 5 %.
    Held (``time.inputs: hold``), the steer is 25 ms late on average and C_alpha_f ends low."""
    vehicle, noise = race_imu
    res = acc.adapt_stiffness(vehicle, 'imu', noise['truth'], work)
    assert res['C_alpha_r']['truth'] / res['C_alpha_f']['truth'] == pytest.approx(1.7)
    for k, v in res.items():
        assert abs(v['final'] / v['truth'] - 1.0) <= 0.05, (k, v)
    held = acc.adapt_stiffness(vehicle, 'imu', noise['truth'], work, inputs='hold')['C_alpha_f']
    assert held['final'] / held['truth'] - 1.0 < -0.05, held


def test_a_late_stamped_steering_report_and_its_latency(race_imu, work):
    """The random-steer log with its steering report stamped 40 ms after it was measured (on
    receipt): read as stamped, C_alpha_f ends low; with the mapping's time.latency, as on time."""
    vehicle, noise = race_imu
    d = work / vehicle.name
    acc.write_log(acc.simulate(vehicle, 'random_steer'), vehicle, d / 'random_steer_late', seed=2, truth=False,
                  steer_latency=0.04)
    late = acc.adapt_stiffness(vehicle, 'imu', noise['truth'], work, log='random_steer_late')
    fixed = acc.adapt_stiffness(vehicle, 'imu', noise['truth'], work, log='random_steer_late',
                                latency={'/vehicle/steering_report': 0.04})
    assert late['C_alpha_f']['final'] / late['C_alpha_f']['truth'] - 1.0 < -0.1, late
    for k, v in fixed.items():
        assert abs(v['final'] / v['truth'] - 1.0) <= 0.05, (k, v)


def test_the_log_only_design_names_a_late_steering_report(race_imu, work):
    """``identify --config`` on a log without truth whose steering report is stamped 40 ms late
    (the log of the test above) says so, and by how much; on the log stamped on time it finds
    no latency; the design from a log with its reference checks it too."""
    from vehicle_estimator import bags, config as cfgmod
    from vehicle_estimator.bags.mapping import from_dict
    vehicle = race_imu[0]
    d = work / vehicle.name
    late = d / 'random_steer_late'
    if not late.exists():
        acc.write_log(acc.simulate(vehicle, 'random_steer'), vehicle, late, seed=2, truth=False, steer_latency=0.04)
    config = cfgmod.from_dict(acc.config_dict(vehicle, 'imu'), vehicle.name)
    mapping = from_dict(acc.mapping_dict(vehicle, 'imu', False))
    with_truth = d / 'random_steer_late_truth'
    if not with_truth.exists():
        acc.write_log(acc.simulate(vehicle, 'random_steer'), vehicle, with_truth, seed=2, steer_latency=0.04)
    # the design with a reference has absorbed part of the delay into its Q: it finds it less sharply
    cases = ((late, mapping, 0.04, 0.005), (d / 'random_steer', mapping, 0.0, 0.005),
             (with_truth, from_dict(acc.mapping_dict(vehicle, 'imu', True)), 0.04, 0.01))
    for log, m, expect, tol in cases:
        res = bags.identify([log], config=config, mapping=m)
        named = [w for w in res.warnings if 'steering report' in w and 'ms late' in w]
        line = next(x for x in res.report.splitlines() if 'steering latency' in x)
        best = float(line.split('report read ')[1].split(' ms')[0]) / 1e3
        assert abs(best - expect) <= tol, line
        assert bool(named) == (expect > 0), res.warnings
        assert not named or f'latency: {{/vehicle/steering_report: {best:.3f}}}' in named[0], named


def test_sensor_offsets_are_estimated(race_imu, work):
    """The IMU read with offsets (gyros 0.01 rad/s, accelerometers 0.2-0.3 m/s^2, the mapping's
    ``offset``): with the parameters fixed the sideslip error is several times the clean log's;
    with bias_accel_x, bias_accel_y, bias_gyro_x, bias_gyro_z adapted from 0 on the 40 s of
    random steer each ends within 5 % of its offset and the sideslip error within 10 % of the
    clean log's."""
    vehicle, noise = race_imu
    offsets = {'roll_rate': 0.01, 'yaw_rate': -0.01, 'ay_imu': 0.3, 'ax_imu': -0.2}
    clean = acc.sensor_offsets(vehicle, 'imu', noise['truth'], work, {}, False)
    fixed = acc.sensor_offsets(vehicle, 'imu', noise['truth'], work, offsets, False)
    learnt = acc.sensor_offsets(vehicle, 'imu', noise['truth'], work, offsets, True)
    assert fixed['sideslip'] > 2.0 * clean['sideslip'], (fixed, clean)
    assert learnt['sideslip'] <= 1.1 * clean['sideslip'], (learnt, clean)
    kind = {'roll_rate': 'gyro_x', 'yaw_rate': 'gyro_z', 'ay_imu': 'accel_y', 'ax_imu': 'accel_x'}
    for sensor, value in offsets.items():
        got = learnt['offsets'][f'bias_{kind[sensor]}']['final']
        assert got == pytest.approx(value, rel=0.05), (sensor, learnt['offsets'])


def test_an_optical_sensor_is_compared_at_its_point(race_imu, work):
    """An optical sensor on the front bumper, to the right (``acc.OPTICAL_POINT``): with its
    place in the mapping (``truth.sideslip.position``) the replay compares its sideslip with the
    estimate's at that point, which is as accurate as at O; read as if it were at O, the
    reference differs from the estimate by x r / u, several times the estimator's error."""
    vehicle, noise = race_imu
    res = acc.optical_reference(vehicle, 'imu', noise['truth'], work)
    at, as_o, ref = res['at_point'], res['as_if_at_o'], res['reference']
    assert at['estimate'] == 'sideslip_at_truth' and ref['estimate'] == 'sideslip_ref', res
    assert np.degrees(at['ekf']) <= 0.3 and at['ekf'] <= 1.5 * ref['ekf'], res
    assert at['linear'] <= 1.5 * ref['linear'], res
    assert as_o['ekf'] > 3.0 * at['ekf'], res


def test_standstill_is_left_out_of_the_sideslip_s_error(race_imu, work):
    """A log that starts and ends at standstill (a pit exit and entry): there atan2(v, u) of the
    reference is its noise, up to 180 deg, so the replay compares sideslips only while the car
    moves at ``MOVING_SPEED`` or more, and says how many samples it left out; its consistency
    counts the NIS of those steps only, too."""
    import vehicle_source_sim as vss
    from vehicle_source_sim.scenarios import cruise_torque
    from vehicle_estimator.bags.replay import MOVING_SPEED, replay

    def pit(rng, t, p):
        go = np.clip(t - 1.0, 0.0, 1.0) * (t < 8.0)
        return {'steer': 0.02 * np.sin(1.5 * t) * go, 'drive_torque': 5.0 * cruise_torque(p, 15.0) * go,
                'brake_torque': 1.0 * p.m * np.clip(t - 8.0, 0.0, 1.0)}

    vehicle, noise = race_imu
    sim = vss.simulate(vss.Scenario('pit', 14.0, 0.0, pit), seed=5, params=vehicle.source(), T=acc.LOG_T,
                       noise=vss.NoiseConfig.zero())
    assert sim.truth['u'].max() > 8.0 and abs(sim.truth['u'][-1]) < 0.01
    d = work / vehicle.name
    acc.write_log(sim, vehicle, d / 'pit', seed=7)
    cfg = acc.config_dict(vehicle, 'imu')
    cfg['noise'] = {'file': str(noise['truth'])}
    res = replay(d / 'pit', cfg, d / 'out_pit', mapping=d / 'mapping_imu_truth.yaml', csv=False, plots=False,
                 overwrite=True, keep_table=True)
    got = res.summary['rms_vs_truth']['sideslip']
    tab = res.table
    moving = np.abs(tab['true_u']) >= MOVING_SPEED
    assert got['left_out_below_min_speed'] == int((~moving).sum()) > 100, got
    assert got['samples'] == int(moving.sum())
    assert np.degrees(got['rms']) <= 0.3, got
    every = np.sqrt(np.mean((tab['sideslip_ref'] - tab['true_sideslip']) ** 2))
    assert every > 10.0 * got['rms'], (every, got)
    # the NIS only while it moves (the estimate's u): standing, it is a fraction of its dof
    c = res.summary['consistency']
    corrected, going = tab['dof'] > 0, np.abs(tab['u']) >= MOVING_SPEED
    assert c['steps'] == int((corrected & going).sum()) and c['steps_standing'] == int((corrected & ~going).sum()) > 100
    assert c['mean_nis'] == pytest.approx(tab['nis'][corrected & going].mean(), rel=1e-9)
    assert tab['nis'][corrected & ~going].mean() < 0.8 * c['mean_nis'], c


def test_a_rear_driven_car_takes_its_drive_from_the_rear_wheels(work):
    """The race car with its drive on the rear axle, full throttle and braking in a turn
    (``power_in_turn``): configured as rear-driven, w from its rear wheels, u is an order of
    magnitude closer than read as front-driven from its free-rolling front wheels, where the
    model has no drive force at all; the sideslip stays within 0.3 deg either way (measured in
    docs/accuracy.md, "Rear-wheel drive")."""
    base = acc.VEHICLES['race_car']
    vehicle = acc.Vehicle('race_car_rwd', 'the race car driven at the rear', {**base.params, 'drive_split': 0.0},
                          base.steering_ratio, base.imu_x, base.imu_z, base.speed)
    assert vehicle.model_options['driven_axle'] == 'rear'
    got = acc.driven_axle_comparison(vehicle, 'imu', work)
    rear, front = got['rear'], got['front']
    assert rear['u'] <= 0.2 * front['u'] and rear['u'] < 0.05, got
    assert max(np.degrees(rear['sideslip']), np.degrees(front['sideslip'])) <= 0.3, got


def test_the_free_axles_wheels_give_its_braking_slip_under_abs(work):
    """The SUV braking in a turn: its ABS releases the front wheels while the rears still brake,
    which the brakes' share (``brake_share_rear``) cannot infer from the fronts' slip. With the
    rear wheels mapped as ``w_free`` u is at most half as far off and the NIS at most 0.7 of
    what it is without (measured: u 0.27 against 0.64 m/s, NIS / dof 9.0 against 16.5)."""
    got = acc.free_wheels_comparison(acc.VEHICLES['suv'], 'imu', work)
    free, inferred = got['w_free'], got['inferred']
    assert free['u'] <= 0.5 * inferred['u'] and free['nis'] <= 0.7 * inferred['nis'], got
    assert free['sideslip'] <= inferred['sideslip'], got


def test_a_race_cars_downforce_configured_gives_its_tyres_their_load(work):
    """The race car with wings (ClA 3 m^2, half its weight at 45 m/s) in random steer at 45 m/s,
    replayed with its downforce configured (``ClA``, ``aero_balance``) and without: the sideslip
    at most half as far off and u at most a fifth (measured: sideslip 0.009 against 0.051 deg, u
    0.002 against 0.16 m/s)."""
    got = acc.downforce_comparison(acc.AERO_RACE_CAR, 'imu', work)
    down, none = got['downforce'], got['none']
    assert down['sideslip'] <= 0.5 * none['sideslip'] and down['u'] <= 0.2 * none['u'], got
    assert np.degrees(down['sideslip']) <= 0.3, got


def test_braking_in_a_turn_brakes_and_never_reverses_a_wheel():
    """The suite's braking log on every source vehicle uses the brakes (a negative drive torque
    once ran the SUV's inner front wheel backwards at -1400 rad/s): about 0.5 g off the throttle,
    and no wheel turns backwards."""
    for name, vehicle in acc.VEHICLES.items():
        run = acc.simulate(vehicle, 'brake_in_turn')
        omega = np.stack([run.truth[f'omega_{w}'] for w in ('fl', 'fr', 'rl', 'rr')])
        assert np.all(omega >= 0.0), (name, omega.min(axis=1))
        braking = (run.t > 4.3) & (run.t < 6.5)
        assert np.all(run.inputs['brake_torque'][braking] > 0.0) and np.all(run.inputs['drive_torque'] >= 0.0)
        assert np.mean(-run.truth['udot'][braking]) > 0.4 * run.params.g, name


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
def test_suite_with_a_yaw_gyro_every_run_within_0_3_deg_and_0_7_of_the_linear_kf(suite):
    """With the IMU or without the roll gyro (esc). Until the configurations took the source's
    own slip point (roll_centres), the small car and the SUV at low speed were at 0.77x and 0.71x
    (docs/accuracy.md)."""
    bad = [(r.vehicle, r.scenario, np.degrees(r.rms['ekf_truth']['sideslip']), _ratio(r, 'ekf_truth'))
           for r in suite if r.sensors in ('imu', 'esc')
           and (np.degrees(r.rms['ekf_truth']['sideslip']) > 0.3 or _ratio(r, 'ekf_truth') > 0.7)]
    assert not bad, bad


@pytest.mark.slow
@pytest.mark.parametrize('name, sensors', [(n, s) for n in acc.VEHICLES for s in acc.SENSOR_SETS])
def test_suite_adapted_cornering_stiffnesses_within_5_percent(suite, suite_work, name, sensors):
    vehicle = acc.VEHICLES[name]
    res = acc.adapt_stiffness(vehicle, sensors, suite_work / name / f'noise_{sensors}_truth.yaml', suite_work)
    for k, v in res.items():
        assert abs(v['final'] / v['truth'] - 1.0) <= 0.05, (name, k, v)


# -- CommonRoad's multi-body model (experiments/commonroad.py): an independent source ------------
@pytest.fixture(scope='module')
def commonroad():
    pytest.importorskip('vehiclemodels', reason='the [validate] extra: commonroad-vehicle-models')
    from vehicle_estimator.experiments import commonroad
    return commonroad


@pytest.fixture(scope='module')
def bmw_turn(commonroad):
    """The BMW 320i in 3 s of a steady 2 deg left turn (REP-103: steer positive left) at 15 m/s."""
    vehicle = commonroad.VEHICLES['cr_bmw_320i']
    n = int(round(3.0 / commonroad.DT)) + 1
    steer = 2.0 * acc.DEG * np.clip(np.arange(n) * commonroad.DT / 0.5, 0.0, 1.0)
    X, F = commonroad.integrate(vehicle.parameters(), 15.0, steer, np.zeros(n))
    return vehicle, commonroad.to_run(vehicle, vehicle.parameters(), X, F)


def test_commonroad_truth_is_in_rep103_axes(bmw_turn):
    """A left turn is positive yaw rate, lateral acceleration and roll (right side down) in
    REP-103, whatever the multi-body model's own SAE axes say; at rest the accelerometer reads +g."""
    _, run = bmw_turn
    tr = run.truth
    end = slice(-50, None)                                        # the last 0.5 s: steady
    assert np.all(tr['r'][end] > 0.1) and np.all(tr['ay_cg'][end] > 2.0) and np.all(tr['roll'][end] > 0.0)
    assert np.all(run.sensors_clean['steer'][end] > 0.0)
    # up, not down; within 2 %: 1 s after init_mb's state its heave still settles (by 0.9 %)
    np.testing.assert_allclose(tr['az_cg'][:20], 9.81, rtol=0.02)
    # the specific force is the centripetal one: u r, and the rolled body sees g sin(roll) of gravity
    np.testing.assert_allclose(tr['ay_cg'][end], tr['u'][end] * tr['r'][end] + 9.81 * np.sin(tr['roll'][end]),
                               rtol=0.02)


def test_commonroad_configuration_roll_gradient(bmw_turn):
    """The configuration derived from the published parameters (``derive``) predicts the
    multi-body model's quasi-static roll, m h a_y / (Kf + Kr), within 15 %: what it leaves out
    are the lateral compliances of the joints and tyres and the unsprung masses' roll."""
    vehicle, run = bmw_turn
    eq = vehicle.source().eq
    end = slice(-50, None)
    predicted = eq['m'] * eq['h'] * np.mean(run.truth['ay_cg'][end]) / (eq['Kf'] + eq['Kr'])
    assert predicted == pytest.approx(np.mean(run.truth['roll'][end]), rel=0.15)


def test_commonroad_configuration_roll_response(commonroad):
    """From 0.5 to 3 Hz the derived roll inertia, stiffness and damping give the multi-body
    model's roll response to the roll axis' lateral specific force a_O,
    (Ixx + m h^2) s^2 + B s + K = m h a_O / phi, in gain within 10 % and phase within 6 deg (at
    most 7.4 % and 5.0 deg measured). The dampers act through the tyres' vertical springs; taken as
    they stand (B = K_sd T^2/2) the gain at 1.5 Hz was 0.75 of the model's, the phase 11 deg off at 1 Hz."""
    vehicle = commonroad.VEHICLES['cr_bmw_320i']
    freqs = np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    t = np.arange(int(round(8.0 / commonroad.DT))) * commonroad.DT
    # 0.2 deg road-wheel per tone: inside the model's 0.4 rad/s steering-rate limit
    phases = np.random.default_rng(3).uniform(0.0, 2.0 * np.pi, len(freqs))
    steer = 0.2 * acc.DEG * np.sin(2.0 * np.pi * freqs[:, None] * t + phases[:, None]).sum(axis=0)
    X, F = commonroad.integrate(vehicle.parameters(), 15.0, steer, np.zeros_like(t))
    run = commonroad.to_run(vehicle, vehicle.parameters(), X, F)
    keep = slice(int(round(2.0 / run.T)), None)           # 6 s: whole periods of every tone
    ts = np.arange(run.N)[keep] * run.T
    d = vehicle.source()
    eq = d.eq
    a_O = run.truth['ay_cg'] + run.truth['pdot'] * (d.h_cg - d.roll_axis_height)     # S's, moved to O

    def tone(x, f):                  # lock-in: the complex amplitude of x at f
        return np.mean(x[keep] * np.exp(-2j * np.pi * f * ts))

    for f in freqs:
        measured = tone(run.truth['roll'], f) / tone(a_O, f)
        s = 2j * np.pi * f
        derived = eq['m'] * eq['h'] / ((eq['Ixx'] + eq['m'] * eq['h'] ** 2) * s * s
                                       + (eq['Bf'] + eq['Br']) * s + eq['Kf'] + eq['Kr'])
        assert abs(derived) == pytest.approx(abs(measured), rel=0.10), (f, abs(derived), abs(measured))
        assert abs(np.degrees(np.angle(derived / measured))) < 6.0, (f, np.angle(derived), np.angle(measured))


def test_commonroad_tyre_offsets_switch_with_the_camber_sign(commonroad):
    """CommonRoad's PAC2002 lateral force multiplies its offsets p_hy1, p_vy1 by sign(gamma)
    (``utils/tire_model.formula_lateral``), so that a tyre at zero slip pushes 2.1 % of its load
    one way or the other with the sign of its camber, which in a turn follows the roll: a force
    toward the turn, jumping as the roll crosses zero, that no camber thrust describes and the
    derived configuration leaves out (docs/accuracy.md: the largest share of the sideslip error of
    its mild runs with the IMU)."""
    from vehiclemodels.utils import tire_model
    tyre = commonroad.VEHICLES['cr_bmw_320i'].parameters().tire
    Fz = 3000.0
    lean = [tire_model.formula_lateral(0.0, g, Fz, tyre)[0] for g in (1e-9, -1e-9)]
    jump = (lean[0] - lean[1]) / (2.0 * Fz)
    assert jump == pytest.approx(tyre.p_vy1 + tyre.p_ky1 * tyre.p_hy1, rel=0.01)     # to first order in p_hy1
    assert abs(jump) > 0.02


@pytest.fixture(scope='module')
def bmw_step(commonroad, work):
    """The BMW 320i's step steer through the user's workflow, matrices from its reference run and
    from its random-steer log without the truth (the log-only design)."""
    vehicle = commonroad.VEHICLES['cr_bmw_320i']
    noise = acc.design_noise(vehicle, 'imu', work)
    return acc.evaluate(vehicle, 'step_steer', 'imu', noise, work)


def test_commonroad_linear_kf_with_the_derived_configuration(bmw_step):
    """At small slip the derived configuration is right: the linear KF's sideslip within 0.3 deg."""
    assert np.degrees(bmw_step.rms['linear']['sideslip']) <= 0.3, bmw_step.rms


def test_commonroad_with_a_yaw_gyro_within_0_3_deg_and_0_7_of_the_linear_kf(bmw_step):
    """The BMW's step steer at 0.6 g with the configuration derived from its parameter set: the
    camber its suspension and tyre give (commonroad.derive) and the tyres' slip from the sprung
    mass's velocity, as the model computes it (model.slip_point: cog). Without the two the EKF
    was at 0.36 deg against the linear KF's 0.21 deg (docs/accuracy.md)."""
    ekf, lin = (np.degrees(bmw_step.rms[k]['sideslip']) for k in ('ekf_truth', 'linear'))
    assert ekf <= 0.3 and ekf <= 0.7 * lin, (ekf, lin, np.degrees(bmw_step.rms['zero']['sideslip']))


def test_commonroad_log_only_design_within_0_5_of_the_linear_kf(bmw_step):
    """Without a reference run, the design from the BMW's random-steer log (its Q from the
    source simulator's vehicle like the configured one, made less correlated by
    log_design.INDEPENDENT_SHARE) on its step steer. With the stand-in's correlations as they are
    the EKF was at 0.092 deg, 0.75x the linear KF's and 3.0x the design with truth's."""
    log, truth, lin = (np.degrees(bmw_step.rms[k]['sideslip']) for k in ('ekf_log', 'ekf_truth', 'linear'))
    assert log <= 0.5 * lin and log <= 2.0 * truth, (log, truth, lin)


def test_a_mapping_without_wheel_speeds_reads_w_as_a_vehicle_speed():
    """``benchmarks/accuracy.py --w odometry``: the mapping a log without wheel speeds gets, which
    the log-only design reads as a vehicle speed (bags/log_design.w_source)."""
    from vehicle_estimator.bags import log_design
    from vehicle_estimator.bags.mapping import from_dict
    vehicle = acc.VEHICLES['small_car']
    mappings = {w: from_dict(acc.mapping_dict(vehicle, 'esc', False, w)) for w in acc.W_INPUTS}
    kinds = {w: log_design.w_source(m) for w, m in mappings.items()}
    assert kinds == {'wheels': 'driven_wheels', 'driven_wheels': 'driven_wheels', 'odometry': 'vehicle_speed'}
    assert {w: m.w_free is not None for w, m in mappings.items()} == {'wheels': True, 'driven_wheels': False,
                                                                      'odometry': False}
