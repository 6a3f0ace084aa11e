"""Configuration validation: errors name the key and the valid choices."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from vehicle_estimator import config as cfg
from vehicle_estimator.errors import ConfigError
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.model import PARAM_NAMES, BodyPoint

REPO = Path(__file__).resolve().parents[2]


def base():
    return yaml.safe_load((REPO / 'config' / 'estimator.yaml').read_text())


def test_example_configuration_is_valid():
    c = cfg.from_dict(base(), 'estimator.yaml')
    assert c.state_names == ('u', 'v', 'p', 'r', 'roll', 'h', 'b')
    assert c.sensors.names == ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')
    assert c.adapted[0].initial == 0.7


@pytest.mark.parametrize('mutate,message', [
    (lambda d: d.update(vehicl={}), 'unknown key.*vehicl.*valid keys: vehicle'),
    (lambda d: d['vehicle'].update(mass=3), 'unknown key.*mass.*valid keys: Ixx'),
    (lambda d: d['vehicle'].update(m='heavy'), "parameter 'm' must be a number"),
    (lambda d: d['adapt'].update(cog_height={}), 'adapt.cog_height: unknown parameter; the 46 valid names are '
                                                  'listed in config/estimator.yaml'),
    (lambda d: d['adapt'].update(C_alpha_front={}), 'unknown parameter; did you mean C_alpha_.*listed in'),
    (lambda d: d['adapt']['h'].update(initial=5.0), r'adapt.h.initial = 5.0 is outside \[0.0, 1.5\]'),
    (lambda d: d['adapt']['h'].update(speed=1), 'unknown key.*speed.*valid keys: initial'),
    (lambda d: d['sensors'].update(gps={'kind': 'gnss'}), 'valid kinds: accel_x'),
    (lambda d: d['sensors']['ay_front'].update(axle='middle'), 'valid choices: front, rear, cog'),
    (lambda d: d.update(accelerometer_model='ideal'), "'specific_force' or 'paper'"),
    (lambda d: d['filter'].update(discretisation='rk45'), 'discretisation must be one of euler, rk4'),
    (lambda d: d['filter'].update(T=-1), 'T must be positive'),
    (lambda d: d['model'].update(roll_inertia='cg'), "roll_inertia must be 'cog' or 'roll_axis'"),
    (lambda d: d.update(initial_state_std={'u': 0}), 'initial_state_std.u: expected a positive'),
])
def test_bad_configuration_names_the_problem(mutate, message):
    d = base()
    mutate(d)
    with pytest.raises(ConfigError, match=message):
        cfg.from_dict(d, 'estimator.yaml')


def test_the_template_lists_every_parameter_name():
    """An unknown parameter's error points to the template's list (there are too many names
    for one line)."""
    from vehicle_estimator.model.parameters import NAMES_LISTED_IN
    words = set((Path(__file__).resolve().parents[2] / NAMES_LISTED_IN).read_text().replace('(', ' ').split())
    assert not [n for n in cfg.PARAM_NAMES if n not in words]


def test_a_parameter_at_zero_drifts_relative_to_its_prior_std():
    """A sensor's offset is configured at 0: without a drift it is a constant (no block needed in
    the noise file); with one its random walk is that share of its prior std per minute."""
    from vehicle_estimator.filters.noise import random_walk
    d = base()
    d['adapt'] = {'bias_accel_y': {'std': 0.5}, 'bias_accel_x': {'std': 0.4, 'drift': 0.2}}
    c = cfg.from_dict(d, 'estimator.yaml')
    nm = c.select_noise(NoiseMatrices.load(Path(__file__).resolve().parents[2] / 'config' / 'noise' / 'ekf.yaml'))
    q = dict(zip(nm.state_names, np.diag(nm.Q)))
    assert q['bias_accel_y'] == 0.0
    assert q['bias_accel_x'] == pytest.approx(random_walk(0.2, 0.4, nm.T), rel=1e-12) and q['bias_accel_x'] > 0


def test_noise_file_must_match_configured_states_and_sensors(tmp_path):
    d = base()
    states = ('u', 'v', 'p', 'r', 'roll', 'h')          # lacks b
    sensors = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')
    NoiseMatrices(states, sensors, np.eye(6), np.eye(4), np.zeros((6, 4))).save(tmp_path / 'n.yaml')
    d['noise']['file'] = str(tmp_path / 'n.yaml')
    c = cfg.from_dict(d, 'estimator.yaml')
    with pytest.raises(ConfigError, match=r"states \['b'\]"):
        c.load_noise()
    d['noise']['file'] = str(tmp_path / 'missing.yaml')
    with pytest.raises(ConfigError, match='does not exist'):
        cfg.from_dict(d, 'estimator.yaml').load_noise()


def test_estimator_facade_names_its_outputs_and_can_stop_adapting(tmp_path):
    c = cfg.from_dict(base(), 'estimator.yaml')
    n = len(c.state_names)
    nm = NoiseMatrices(c.state_names, c.sensors.names, np.diag([0.3] * 5 + [1e-3, 1e-3]) ** 2,
                       np.eye(4) * 1.6 ** 2, np.zeros((n, 4)))
    est = Estimator(c, nm)
    e = est.step(np.array([0.1, 2.0, 0.1, 2.0]), 0.02, 18.0)
    assert set(e.states) == {'u', 'v', 'p', 'r', 'roll', 'sideslip', 'sideslip_ref', 'sideslip_cog'}
    assert set(e.parameters) == {'h', 'b'} and e.parameters['h'] != 0.7   # adapted by the sample
    assert e.Fz.sum() == pytest.approx(830 * 9.81, rel=1e-6) and np.all(e.Fz_std > 0)
    est.set_adaptation(False)
    before = dict(est.step(np.array([0.1, 2.0, 0.1, 2.0]), 0.02, 18.0).parameters)
    after = est.step(np.array([3.0, -5.0, 3.0, -5.0]), 0.02, 18.0).parameters
    assert after == before


@pytest.mark.parametrize('point', ['reference', 'cog'])
def test_sideslip_is_at_the_configured_point_and_both_are_given(point):
    # reference: atan2(v, u) of the point O the states refer to; cog: the CoG h above it, whose
    # lateral velocity has the roll term v - h p
    raw = base()
    raw['sideslip_point'] = point
    c = cfg.from_dict(raw, 'estimator.yaml')
    n = len(c.state_names)
    nm = NoiseMatrices(c.state_names, c.sensors.names, np.diag([0.3] * 5 + [1e-3, 1e-3]) ** 2,
                       np.eye(4) * 1.6 ** 2, np.zeros((n, 4)))
    est = Estimator(c, nm)
    for k in range(20):                       # a turn with roll rate
        e = est.step(np.array([0.1, 4.0 + 0.3 * k, 0.1, 4.0 + 0.3 * k]), 0.05, 18.0)
    s, h = e.states, e.parameters['h']
    ureg = np.hypot(s['u'], c.model.u_min)
    assert s['sideslip_ref'] == pytest.approx(np.arctan2(s['v'], ureg), rel=1e-12)
    assert s['sideslip_cog'] == pytest.approx(np.arctan2(s['v'] - h * s['p'], ureg), rel=1e-12)
    assert abs(s['p']) > 1e-3 and s['sideslip_ref'] != s['sideslip_cog']
    assert s['sideslip'] == s[f'sideslip_{"ref" if point == "reference" else "cog"}']
    assert e.state_std['sideslip'] == e.state_std[f'sideslip_{"ref" if point == "reference" else "cog"}']


def test_sideslip_at_a_body_point_moves_with_the_body():
    """An optical sensor's point (``sideslip_point: {axle, x, y, z}``, placed as a sensor is):
    its velocity is O's plus the body's rotation, (u - y r, v + x r - z p); the std is the
    first-order one of the covariance, checked against a numerical gradient."""
    raw = base()
    raw['sideslip_point'] = {'axle': 'front', 'x': 0.6, 'y': -0.4, 'z': 0.2}
    c = cfg.from_dict(raw, 'estimator.yaml')
    n = len(c.state_names)
    nm = NoiseMatrices(c.state_names, c.sensors.names, np.diag([0.3] * 5 + [1e-3, 1e-3]) ** 2,
                       np.eye(4) * 1.6 ** 2, np.zeros((n, 4)))
    est = Estimator(c, nm, sideslip_points={'at_o': BodyPoint()})
    for k in range(20):                       # a turn with roll rate
        e = est.step(np.array([0.1, 4.0 + 0.3 * k, 0.1, 4.0 + 0.3 * k]), 0.05, 18.0)
    s, eta = e.states, dict(zip(PARAM_NAMES, c.eta))
    x, y, z = 0.6 + e.parameters['b'], -0.4, 0.2 + e.parameters['h'] - eta['hf']

    def beta(chi):
        u, v, p, r = chi[:4]
        return np.arctan2(v + x * r - z * p, np.hypot(u - y * r, c.model.u_min))

    chi = np.array([s[k] for k in ('u', 'v', 'p', 'r')])
    assert abs(s['r']) > 0.05 and abs(s['p']) > 1e-3
    assert s['sideslip'] == pytest.approx(beta(chi), rel=1e-12)
    assert abs(s['sideslip'] - s['sideslip_ref']) > 0.5 * abs(x * s['r'] / s['u'])
    g = np.array([(beta(chi + d) - beta(chi - d)) / 2e-6 for d in np.eye(4) * 1e-6])
    P = e.covariance[:4, :4]
    assert e.state_std['sideslip'] == pytest.approx(np.sqrt(g @ P @ g), rel=1e-6)
    assert s['at_o'] == pytest.approx(s['sideslip_ref'], rel=1e-15)
    assert e.state_std['at_o'] == pytest.approx(e.state_std['sideslip_ref'], rel=1e-12)


@pytest.mark.parametrize('point, message', [
    ({'axle': 'middle'}, "sideslip_point: unknown axle 'middle'; valid choices: front, rear, cog"),
    ({'x': 1.0, 'height': 0.3}, 'sideslip_point: unknown key.s. height; valid: axle, x, y, z'),
    ({'x': '1 m'}, 'sideslip_point: position x must be a finite number'),
    ({}, 'sideslip_point: empty: give the point as axle, x, y, z'),
])
def test_sideslip_point_as_a_body_point_is_validated(point, message):
    raw = base()
    raw['sideslip_point'] = point
    with pytest.raises(ConfigError, match=message):
        cfg.from_dict(raw, 'estimator.yaml')


def test_sideslip_point_is_validated():
    raw = base()
    raw['sideslip_point'] = 'cg'
    with pytest.raises(ConfigError, match="sideslip_point: 'cg'; valid choices: reference, cog"):
        cfg.from_dict(raw, 'estimator.yaml')


def test_native_code_is_a_configuration_option():
    d = base()
    assert cfg.from_dict(d, 'estimator.yaml').filter.native == 'auto'
    d['filter']['native'] = 'off'
    assert cfg.from_dict(d, 'estimator.yaml').filter.native == 'off'
    d['filter']['native'] = 'on'
    with pytest.raises(ConfigError, match='native'):
        cfg.from_dict(d, 'estimator.yaml')
