"""`identify --config`: residuals with the user's vehicle and sensors, and the log-only design
for a log without ground truth (bags/log_design.py)."""
from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest
import yaml

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator import config as C
from vehicle_estimator import interface as itf
from vehicle_estimator.bags.mapping import from_dict
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.identification.noise_floor import noise_floor

from .helpers import CONFIG

identify = importlib.import_module('vehicle_estimator.bags.identify')
log_design = importlib.import_module('vehicle_estimator.bags.log_design')
SENSORS = ['ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate']
#: a vehicle unlike Table 1's: heavier, longer, stiffer in roll, rear tyres stiffer than the front
CAR = vss.SourceParams(m=1400.0, Ixx=500.0, Izz=2300.0, b=1.15, c=1.45, Kf=50000.0, Kr=35000.0, C_alpha=55000.0,
                       C_alpha_rear_ratio=1.3, h_cg=0.55, h_rc_f=0.08, h_rc_r=0.12)


def car_config(tmp_path, sensors=SENSORS, noise=None):
    raw = yaml.safe_load(CONFIG.read_text())
    eq = CAR.observer_equivalent(h0=0.3)
    raw['vehicle'] = {k: eq[k] for k in ('m', 'Ixx', 'Izz', 'Ixz', 'b', 'c', 'h', 'h0', 'hf', 'hr', 'tf', 'tr', 'Kf',
                                         'Kr', 'Bf', 'Br', 'K_x', 'mu', 'C_alpha_f', 'C_alpha_r')}
    raw['sensors'] = list(sensors)
    raw['adapt'] = {}
    raw.pop('noise')
    if noise is not None:
        raw['noise'] = {'file': str(noise)}
    path = tmp_path / 'car.yaml'
    path.write_text(yaml.safe_dump(raw))
    return C.load(path), raw


def suite_mapping(truth: bool = False, positions: dict | None = None) -> dict:
    """The suite's own topics as a mapping file (dict), with or without the ground truth, with
    sensor ``positions`` that override the configuration's."""
    sensors = {n: {'topic': c.topic, 'field': c.field} for n, c in itf.SENSOR_CHANNELS.items()}
    for n, pos in (positions or {}).items():
        sensors[n]['position'] = pos
    out = {'format': 'vehicle_estimator/bag_mapping', 'version': 1, 'sensors': sensors, 'inputs': {
        'steer': {'topic': itf.TOPIC_STEER, 'field': 'angle'},
        'w': {'front_left': {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'front_left'},
              'front_right': {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'front_right'}}}}
    if truth:
        out['truth'] = {k: {'topic': itf.TOPIC_GROUND_TRUTH, 'field': k} for k in ('u', 'v', 'p', 'r', 'roll')}
    return out


def no_truth_mapping():
    """The log as a car without a reference records it."""
    return from_dict(suite_mapping())


@pytest.fixture(scope='module')
def car_log(tmp_path_factory):
    sim = vss.simulate('cog_identification', seed=7, params=CAR, duration=40.0)
    return sim, bags.write_sim_bag(sim, tmp_path_factory.mktemp('car') / 'log')


def test_noise_floor_is_the_white_noise_under_manoeuvres(car_log):
    sim, _ = car_log
    for s in SENSORS:
        e = sim.sensors[s] - sim.sensors_clean[s]
        assert noise_floor(sim.sensors[s], sim.T) == pytest.approx(np.std(e), rel=0.1), s
        assert noise_floor(sim.sensors_clean[s], sim.T) < 0.05 * np.std(e), s         # the manoeuvre is not noise


def test_log_only_design_is_consistent_and_as_accurate_as_truth(car_log, tmp_path):
    sim, bag = car_log
    cfg, raw = car_config(tmp_path)
    res = identify.run([bag], config=cfg, mapping=no_truth_mapping())
    nm = res.noise
    assert nm.kind == 'log-only' and nm.state_names == cfg.state_names and nm.sensor_names == cfg.sensors.names
    assert nm.propagation == 'rk4/interval' and 'noise floor' in res.report
    assert np.all(np.diag(nm.R) >= 0.69 * np.square([1.6, 1.6, 1.6, 1.6, 0.1, 0.1]))     # at least the floors
    # no two states' model errors more correlated than the independent share leaves them
    sd = np.sqrt(np.diag(nm.Q))
    corr = nm.Q / np.outer(sd, sd) - np.eye(len(sd))
    assert np.max(np.abs(corr)) <= 1.0 / (1.0 + log_design.INDEPENDENT_SHARE) + 1e-12
    assert nm.meta['independent_share'] == log_design.INDEPENDENT_SHARE
    nm.save(tmp_path / 'log_only.yaml')
    raw['noise'] = {'file': str(tmp_path / 'log_only.yaml')}
    log_only = bags.replay(bag, raw, tmp_path / 'a', plots=False)
    assert log_only.summary['consistency']['inside_band'], log_only.summary['consistency']
    # the same vehicle's matrices identified with truth, on its own noise-identification run
    ref = bags.write_sim_bag(vss.simulate('noise_identification', seed=1, params=CAR), tmp_path / 'ref')
    identify.run([ref], config=cfg).noise.save(tmp_path / 'truth.yaml')
    raw['noise'] = {'file': str(tmp_path / 'truth.yaml')}
    truth = bags.replay(bag, raw, tmp_path / 'b', plots=False)
    a, b = (r.summary['rms_vs_truth']['sideslip']['rms'] for r in (log_only, truth))
    assert a <= 1.2 * b, (np.degrees(a), np.degrees(b))


def test_identification_uses_the_configured_vehicle_and_sensor_positions(tmp_path):
    sim = vss.simulate('noise_identification', seed=1, params=CAR, duration=6.0)
    bag = bags.write_sim_bag(sim, tmp_path / 'ref')
    cfg, _ = car_config(tmp_path)
    own = identify.run([bag], config=cfg).noise
    builtin = identify.run([bag]).noise                          # Table 1's vehicle: a larger model error
    assert np.trace(own.Q) < 0.8 * np.trace(builtin.Q)
    high = from_dict(suite_mapping(truth=True, positions={'ay_front': {'axle': 'front', 'z': 1.5}}))
    j = cfg.sensors.names.index('ay_front')
    elevated = identify.run([bag], config=cfg, mapping=high).noise
    assert elevated.R[j, j] > 1.05 * own.R[j, j]                 # the wrong height shows as sensor error
    with pytest.raises(bags.IdentifyError, match='--propagation euler/held contradicts'):
        identify.run([bag], config=cfg, propagation='euler/held')


def test_identify_cli_with_a_configuration(car_log, tmp_path, capsys):
    from vehicle_estimator.cli import main
    _, bag = car_log
    cfg, raw = car_config(tmp_path)
    mapping = tmp_path / 'mapping.yaml'
    mapping.write_text(yaml.safe_dump(suite_mapping()))
    out = tmp_path / 'noise.yaml'
    assert main(['identify', str(bag), '--config', str(tmp_path / 'car.yaml'), '--mapping', str(mapping),
                 '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'log-only' in text and 'trial replay: mean NIS' in text and out.is_file()
    assert main(['identify', str(bag), '--config', str(tmp_path / 'car.yaml'), '--sensors', 'ax_front']) == 2
    assert '--sensors and --config' in capsys.readouterr().err


def test_the_stand_in_reads_w_as_the_mapping_does(car_log, tmp_path):
    """A log whose w is a vehicle speed (here the free-rolling rear wheel's) shows nothing of the
    driven front wheels' slip, which the model takes the drive force from: the simulated stand-in
    is then driven with its own speed as w, so that this missing information is model error."""
    _, bag = car_log
    cfg, _ = car_config(tmp_path)
    speed = suite_mapping()
    speed['inputs']['w'] = {'from': 'vehicle_speed', 'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'rear_left'}
    assert log_design.w_source(from_dict(speed)) == 'vehicle_speed'
    assert log_design.w_source(no_truth_mapping()) == 'driven_wheels' == log_design.w_source(None)
    rear = suite_mapping()
    rear['inputs']['w'] = {f'rear_{s}': {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': f'rear_{s}'} for s in ('left', 'right')}
    rear['inputs']['w']['fallback'] = {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'front_left'}
    assert log_design.w_source(from_dict(rear)) == 'driven_wheels'          # a rear drive's wheels
    wheels = log_design.initial_noise(cfg, dict.fromkeys(cfg.sensors.names, 0.1), 0.02)
    vehicle = log_design.initial_noise(cfg, dict.fromkeys(cfg.sensors.names, 0.1), 0.02, 'vehicle_speed')
    assert (wheels.meta['w'], vehicle.meta['w']) == ('driven_wheels', 'vehicle_speed')
    assert vehicle.Q[0, 0] > 2.0 * wheels.Q[0, 0]                   # 2.8x: u's model error
    res = identify.run([bag], config=cfg, mapping=from_dict(speed))
    assert res.noise.meta['w'] == 'vehicle_speed' and 'input w: its speed u' in res.report
    # the model options the design was formed with go with it; a filter with others is told
    assert res.noise.meta['model']['driven_axle'] == 'front' and not cfg.noise_caveats(res.noise)
    other = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, pitch_load_transfer=True))
    caveat, = other.noise_caveats(res.noise)
    assert 'pitch_load_transfer: False' in caveat and 'pitch_load_transfer: True' in caveat
    assert not other.noise_caveats(NoiseMatrices.from_dict(res.noise.to_dict() | {'meta': {}}))   # older files


def _design_noise(n=2):
    from vehicle_estimator.filters import NoiseMatrices
    names = ('u', 'v', 'p', 'r', 'roll')
    floors = np.eye(n) * 0.01
    return NoiseMatrices(names, tuple(f's{i}' for i in range(n)), np.eye(5) * 1e-2, floors * 2.0, np.zeros((5, n)),
                         0.02, 'log-only', {'noise_floor_variance': floors.tolist()})


def _mean_and_clipped(bulk, outliers, share):
    """A stand-in for the trial replays: the NIS over its dof of most steps is bulk(c) (the
    design's model part times c), a share of them at outliers(c) that no model error covers;
    clipping counts those at most 3x."""
    def nis_of(nm):
        c = nm.meta.get('model_scale', 1.0)
        mean = (1 - share) * bulk(c) + share * outliers(c)
        clipped = (1 - share) * min(bulk(c), 3.0) + share * min(outliers(c), 3.0)
        return 2.0 * mean, 2.0, abs(mean - 1.0) < 0.05, clipped, 1000
    return nis_of


def test_the_scale_follows_the_mean_nis_where_it_speaks_for_every_step():
    out = log_design.calibrate(_design_noise(), _mean_and_clipped(lambda c: 4.0 / c, lambda c: 4.0 / c, 0.0))
    assert out.scale == pytest.approx(4.0, rel=0.01) and not out.warnings


def test_a_trial_replay_that_diverged_is_warned_about():
    """The monitor restarted the filter in the trial replay: its NIS is that of a filter that
    lost the car, which the report says rather than calling the design consistent."""
    def nis_of(nm):
        return 2.0, 2.0, True, 1.0, 1000, 3
    out = log_design.calibrate(_design_noise(), nis_of)
    assert out.scale == 1.0 and len(out.warnings) == 1, out.warnings
    assert 'diverged and was restarted 3 time(s)' in out.warnings[0]
    assert not log_design.calibrate(_design_noise(), lambda nm: nis_of(nm)[:5]).warnings


def test_a_few_steps_the_model_does_not_describe_do_not_set_the_scale():
    """Wheelspin (the race car leaving the pits, docs/accuracy.md): a tenth of the steps at a NIS
    that no model error covers, so that no scale brings the mean NIS to its dof. The scale is not
    the range's bound (100x, which left the rest of that log with 100x the model error it shows)
    but the one at which the clipped NIS fits: the bulk's own."""
    out = log_design.calibrate(_design_noise(), _mean_and_clipped(lambda c: 2.0 / c, lambda c: 300.0 / c ** 0.5, 0.1))
    assert out.scale == pytest.approx(2.0 * 0.9 / (1.0 - 0.3), rel=0.02), out.trials
    assert len(out.warnings) == 1 and 'clipped at its 99% quantile' in out.warnings[0], out.warnings


@pytest.mark.parametrize('outliers, scale, warning', [(lambda c: 30.0 / c, 4.8, None),
                                                      (lambda c: 60.0 / c, 7.8, 'had to be scaled by 7.8')])
def test_a_hard_stretch_that_a_scale_covers_keeps_the_mean_s_scale(outliers, scale, warning):
    """Braking in a turn with wheels locking (the source vehicles): its seconds show far more model
    error than the rest, and the scale that matches the mean NIS covers them; the sideslip error
    is lower with it than with the clipped NIS's (docs/accuracy.md), so the mean sets it."""
    out = log_design.calibrate(_design_noise(), _mean_and_clipped(lambda c: 2.0 / c, outliers, 0.1))
    assert out.scale == pytest.approx(scale, rel=0.01)
    assert (out.warnings == []) if warning is None else (warning in out.warnings[0]), out.warnings


def test_at_the_bound_inside_its_band_the_bound_stays():
    """No scale in the range brings the mean NIS to its dof, but the bound leaves it inside its
    95 % band (the SUV braking in a turn without the roll gyro): that is consistent, and stays."""
    out = log_design.calibrate(_design_noise(), _mean_and_clipped(lambda c: 2.0 / c, lambda c: 10.2, 0.1))
    assert out.scale == pytest.approx(100.0) and 'cannot be brought' in out.warnings[0], out.warnings
    assert 'clipped' not in out.warnings[0]
