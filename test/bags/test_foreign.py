"""A vehicle log with foreign message types (embedded definitions only: vendor_msgs exists nowhere
but in the bag), a plain sensor_msgs/Imu on /imu/data at 100 Hz, 20 Hz steering in SAE degrees
of hand-wheel angle, 50 Hz wheel speeds in rad/s with a dropout bridged by the vehicle speed --
replayed through config/mapping_example.yaml with the documented timing rules."""
from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator.filters import NoiseMatrices

from .helpers import (MAPPING_EXAMPLE, assert_reader_matches_rosbags, assert_same_estimates, load_config, run_in_memory,
                      vendor_expectation, write_vendor_bag)

SENSORS = ('ax_front', 'ay_front', 'roll_rate', 'yaw_rate')


@pytest.fixture(scope='module')
def mapping():
    return bags.load_mapping(MAPPING_EXAMPLE)


@pytest.fixture(scope='module')
def vendor(tmp_path_factory, mapping):
    sim = vss.simulate('cog_identification', seed=101, duration=3.0, T=0.01)
    path = tmp_path_factory.mktemp('vendor') / 'log'
    raw = write_vendor_bag(sim, path, mapping)
    return sim, path, raw


@pytest.fixture(scope='module')
def vendor_config():
    return load_config(SENSORS)


@pytest.fixture(scope='module')
def vendor_replay(vendor, vendor_config, noise_file, tmp_path_factory):
    _, path, _ = vendor
    return bags.replay(path, vendor_config, tmp_path_factory.mktemp('vr') / 'out', mapping=MAPPING_EXAMPLE,
                       noise=noise_file, plots=False)


def test_vendor_types_are_not_installed():
    assert importlib.util.find_spec('vendor_msgs') is None
    from vehicle_estimator.bags.typestores import writer_typestore
    assert 'vendor_msgs/msg/SteeringReport' not in writer_typestore().fielddefs


def test_the_bag_embeds_their_definitions(vendor):
    bag = bags.open_bag(vendor[1])
    t = bag.topics['/vehicle/steering_report']
    assert t.type == 'vendor_msgs/msg/SteeringReport' and 'steering_wheel_angle' in t.schema
    assert 'vendor_msgs/msg/WheelSpeedReport' in bag.typestore.fielddefs


def test_replay_through_mapping_follows_the_rate_rules(vendor, mapping, vendor_config, vendor_replay, noise_file):
    sim, _, raw = vendor
    stamps, Y, steer, w, w_free, fallback = vendor_expectation(sim, mapping, raw, vendor_config)
    assert fallback.any() and not fallback.all()       # the odometry bridged the wheel-speed dropout
    assert np.isnan(w_free[fallback]).all() and np.isfinite(w_free[~fallback]).all()   # no fallback for w_free
    ests = run_in_memory(vendor_config, NoiseMatrices.load(noise_file), Y, steer, w, w_free)
    assert vendor_replay.read_error is None
    np.testing.assert_array_equal(vendor_replay.table['stamp_ns'], stamps)
    np.testing.assert_array_equal(vendor_replay.table['steer'], steer)
    np.testing.assert_array_equal(vendor_replay.table['w'], w)
    np.testing.assert_array_equal(vendor_replay.table['w_free'], w_free)
    assert_same_estimates(vendor_replay.table, ests)
    s = vendor_replay.summary
    assert s['steps']['decimated'] == sim.N - len(stamps)     # every second IMU message
    assert s['topics']['/imu/data']['time'] == 'header'
    assert s['rms_vs_truth'] == {}


def test_steering_sign_and_scale(vendor, vendor_replay, mapping):
    """SAE hand-wheel degrees -> REP-103 road-wheel radians, interpolated between the 20 Hz
    messages (time.inputs: interpolate)."""
    sim = vendor[0]
    t = vendor_replay.table
    k = np.round(t['stamp_ns'] / 1e9 / sim.T).astype(int)
    steer = np.asarray(sim.sensors['steer'])
    k0 = (k // 5) * 5
    k1 = np.where(k0 + 5 < len(steer), k0 + 5, k0)         # the next message; none after the last
    line = steer[k0] + np.where(k1 > k0, (k - k0) / 5, 0.0) * (steer[k1] - steer[k0])
    np.testing.assert_allclose(t['steer'], line, rtol=1e-6, atol=1e-9)   # float32 in the vendor message
    assert mapping.steer.sign == -1.0 and mapping.w.front_left.sign == 1.0


def test_steering_latency_moves_its_samples_back(vendor, mapping, vendor_config, vendor_replay, noise_file, tmp_path):
    """time.latency: the steering report measured 30 ms before its stamps: its samples count at
    their stamps less 30 ms (the summary says so); nothing else moves."""
    import dataclasses as dc
    sim, path, raw = vendor
    late = dc.replace(mapping, latency={'/vehicle/steering_report': 0.03})
    res = bags.replay(path, vendor_config, tmp_path / 'out', mapping=late, noise=noise_file, plots=False)
    shifted = dict(raw, steer={t - 30_000_000: v for t, v in raw['steer'].items()})
    stamps, _Y, steer, w, _, _ = vendor_expectation(sim, mapping, shifted, vendor_config)
    np.testing.assert_array_equal(res.table['stamp_ns'], stamps)
    np.testing.assert_array_equal(res.table['steer'], steer)
    np.testing.assert_array_equal(res.table['w'], vendor_replay.table['w'])
    assert not np.array_equal(res.table['steer'], vendor_replay.table['steer'])
    assert res.summary['topics']['/vehicle/steering_report']['latency_s'] == 0.03
    assert 'latency_s' not in res.summary['topics']['/imu/data']


def test_mapping_example_covers_the_default_configuration(mapping):
    from vehicle_estimator import config as C

    from .helpers import CONFIG
    cfg = C.load(CONFIG)
    m = mapping.for_sensors(cfg.sensors.names, {s.name: s.kind for s in cfg.sensors.sensors})
    assert set(m.sensors) == set(cfg.sensors.names)
    assert m.step_on == '/imu/data' and m.positions['ax_front']['axle'] == 'front'
    assert m.sensors['ay_rear'].topic == '/imu/rear/data'


def test_sensor_positions_of_the_mapping_reach_the_filter(vendor_config):
    from vehicle_estimator.bags.mapping import from_dict
    from vehicle_estimator.bags.replay import configure
    m = from_dict({'sensors': {n: {'topic': '/imu/data', 'field': 'linear_acceleration.x'} for n in SENSORS} | {
        'ay_front': {'topic': '/imu/data', 'field': 'linear_acceleration.y',
                     'position': {'axle': 'cog', 'x': 0.4, 'z': 0.1}}},
        'inputs': {'steer': {'topic': '/s', 'field': 'angle'}, 'w': {'topic': '/w', 'field': 'x'}}})
    cfg = configure(vendor_config, m.for_sensors(SENSORS, {s.name: s.kind for s in vendor_config.sensors.sensors}))
    ay = next(s for s in cfg.sensors.sensors if s.name == 'ay_front')
    assert (ay.axle, ay.x, ay.z, ay.kind) == ('cog', 0.4, 0.1, 'accel_y')
    ax = next(s for s in cfg.sensors.sensors if s.name == 'ax_front')
    assert (ax.axle, ax.z) == ('front', 0.3)


def test_nominal_matrices_for_a_log_without_ground_truth(vendor, id_bag):
    """The log decides the sensors; the reference run gives the residual scales."""
    _, path, _ = vendor
    res = bags.identify([path], sensors=SENSORS, lambda_mod=0.5, reference=[id_bag], T=0.02,
                        mapping=bags.load_mapping(MAPPING_EXAMPLE))
    assert res.noise.kind == 'nominal' and res.noise.sensor_names == SENSORS
    assert any('ground truth: no' in line for line in res.report.splitlines())


def test_identified_matrices_need_ground_truth(vendor):
    with pytest.raises(bags.IdentifyError, match='lambda-mod'):
        bags.identify([vendor[1]], sensors=SENSORS, mapping=bags.load_mapping(MAPPING_EXAMPLE))


def test_foreign_types_read_and_decode_as_rosbags_does(vendor):
    """Types known only from the bag's embedded definitions, decoded field by field as rosbags does."""
    types = assert_reader_matches_rosbags(vendor[1])
    assert {'sensor_msgs/msg/Imu', 'vendor_msgs/msg/SteeringReport'} <= types


def test_front_wheels_that_disagree_are_a_locked_or_spinning_wheel():
    from vehicle_estimator import interface as itf
    # a turn's r t_f (1.2 m/s at 20 m/s) is not; a locked wheel, and 30 % apart at speed, are
    fl = np.array([20.0, 14.0, 25.0, 30.0, np.nan, 2.0, 0.0])
    fr = np.array([21.2, 0.0, 19.0, 20.0, 0.0, 4.5, 3.5])
    assert itf.wheels_disagree(fl, fr).tolist() == [False, True, False, True, False, False, True]


def test_a_locked_front_wheel_is_counted_and_warned_about(vendor, vendor_config, vendor_replay, noise_file, mapping,
                                                          tmp_path):
    sim, _, _ = vendor
    from vehicle_estimator import interface as itf
    assert vendor_replay.summary['steps']['wheels_disagree'] == 0
    assert not any('wheels\' speeds' in w for w in vendor_replay.summary['warnings'])
    fl = np.array(sim.sensors['wheel_speed_fl'], dtype=float)
    fl[(sim.t >= 2.2) & (sim.t < 2.6)] = 0.0              # the front-left wheel locks for 0.4 s
    locked = dataclasses.replace(sim, sensors={**sim.sensors, 'wheel_speed_fl': fl})
    raw = write_vendor_bag(locked, tmp_path / 'log', mapping)
    out = bags.replay(tmp_path / 'log', vendor_config, tmp_path / 'out', mapping=MAPPING_EXAMPLE, noise=noise_file,
                      plots=False, csv=False)
    # what the timing rules give: the newest wheel report at or before each step (all within the timeout here)
    stamps = np.asarray(out.table['stamp_ns'])

    def held(series):
        times = np.array(sorted(series))
        i = np.searchsorted(times, stamps, side='right') - 1
        vals = np.array([series[t] for t in times[np.maximum(i, 0)]])
        return np.where((i >= 0) & (stamps - times[np.maximum(i, 0)] <= 500_000_000), vals, np.nan)
    expected = itf.wheels_disagree(mapping.w.front_left.scale * held(raw['fl']),
                                   mapping.w.front_right.scale * held(raw['fr']))
    assert 15 <= expected.sum() <= 25                      # 0.4 s at 50 Hz
    assert out.summary['steps']['wheels_disagree'] == int(expected.sum())
    assert any('driven wheels\' speeds disagreed' in w and f'at {int(expected.sum())} step' in w
               for w in out.summary['warnings']), out.summary['warnings']
    # there w is the mapping's fallback, the vehicle speed, not the mean that the locked wheel halves
    u = np.interp(stamps / 1e9, sim.t, sim.truth['u'])
    w = np.asarray(out.table['w'])
    assert np.abs(w[expected] - u[expected]).max() < 0.5, np.abs(w[expected] - u[expected]).max()
    assert np.all(np.abs(0.5 * held(raw['fr'])[expected] * mapping.w.front_right.scale - u[expected]) > 3.0)


def test_a_gyro_offset_shows_in_its_mean_innovation(vendor, mapping, vendor_config, vendor_replay, noise_file,
                                                    tmp_path):
    """summary.yaml consistency.innovation_means: a yaw-rate gyro reading 0.02 rad/s high moves its
    mean innovation up by a share of that (the rest goes into the states) and leaves the unbiased
    replay's near 0."""
    offset = 0.02
    biased = dataclasses.replace(mapping, sensors={
        **mapping.sensors, 'yaw_rate': dataclasses.replace(mapping.sensors['yaw_rate'], offset=offset)})
    res = bags.replay(vendor[1], vendor_config, tmp_path / 'out', mapping=biased, noise=noise_file, plots=False)
    base = vendor_replay.summary['consistency']['innovation_means']['yaw_rate']
    got = res.summary['consistency']['innovation_means']['yaw_rate']
    assert abs(base['mean']) < 0.1 * offset and got['mean'] - base['mean'] > 0.3 * offset, (base, got)
    assert got['normalised'] > base['normalised'] and got['steps'] == base['steps']


def test_the_table_carries_the_monitor_s_verdict(vendor, vendor_config, noise_file, mapping, tmp_path):
    """estimates.csv's ``verdict`` column: the monitor's verdict of each step, as summary.yaml
    counts them; a yaw-rate gyro read at three times its scale makes steps suspect."""
    import csv
    from vehicle_estimator.filters.consistency import VERDICTS
    wrong = dataclasses.replace(mapping, sensors={
        **mapping.sensors, 'yaw_rate': dataclasses.replace(mapping.sensors['yaw_rate'], scale=3.0)})
    res = bags.replay(vendor[1], vendor_config, tmp_path / 'out', mapping=wrong, noise=noise_file, plots=False)
    rows = list(csv.DictReader(open(tmp_path / 'out' / 'estimates.csv')))
    verdicts = [int(r['verdict']) for r in rows]
    counts = res.summary['consistency']['verdicts']
    assert {name: verdicts.count(code) for code, name in enumerate(VERDICTS)} == counts
    assert counts['suspect'] > 0 and counts['consistent'] > 0, counts
    np.testing.assert_array_equal(res.table['verdict'], verdicts)


def test_a_locked_free_wheel_leaves_w_free_not_given(vendor, vendor_config, noise_file, mapping, tmp_path):
    """The rear-left wheel locks for 0.4 s: where the two rears disagree the replay's w_free is
    NaN (their mean would put half the speed on both tyres), elsewhere their mean."""
    sim, _, _ = vendor
    rl = np.array(sim.sensors['wheel_speed_rl'], dtype=float)
    rl[(sim.t >= 2.2) & (sim.t < 2.6)] = 0.0
    locked = dataclasses.replace(sim, sensors={**sim.sensors, 'wheel_speed_rl': rl})
    write_vendor_bag(locked, tmp_path / 'log', mapping)
    out = bags.replay(tmp_path / 'log', vendor_config, tmp_path / 'out', mapping=MAPPING_EXAMPLE, noise=noise_file,
                      plots=False, csv=False)
    t = np.asarray(out.table['stamp_ns']) / 1e9
    w_free = np.asarray(out.table['w_free'])
    during, clear = (t >= 2.25) & (t < 2.6), (t > 0.2) & (t < 1.0)      # (no wheel speeds from 1 to 2 s)
    assert np.isnan(w_free[during]).all() and np.isfinite(w_free[clear]).all()
    u = np.interp(t[clear], sim.t, sim.truth['u'])
    assert np.abs(w_free[clear] - u).max() < 0.5
