"""The contract the rest of the project codes against: names, shapes, seeds, noise, perturbations,
configuration, files and the command line."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import vehicle_source_sim as vs
from vehicle_source_sim import model as M
from vehicle_source_sim.cli import main as cli_main
from vehicle_source_sim.params import PARAM_META, PARAM_NAMES

from .conftest import WHEELS

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'source_vehicle.yaml'

SENSOR_KEYS = ['ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate', 'steer',
               'wheel_speed_fl', 'wheel_speed_fr', 'wheel_speed_rl', 'wheel_speed_rr']
ETA_KEYS = ['Ixx', 'Izz', 'Ixz', 'm', 'b', 'c', 'h', 'h0', 'hf', 'hr', 'tf', 'tr', 'Kf', 'Kr', 'Bf', 'Br',
            'B', 'C', 'D', 'E', 'C_alpha', 'K_x', 'mu', 'C_alpha_f', 'C_alpha_r', 'roll_steer_f', 'roll_steer_r',
            'camber_f', 'camber_r', 'camber_gain_f', 'camber_gain_r', 'camber_thrust', 'C_alpha_load',
            'C_alpha_load_shape', 'mu_load', 'K_x_load', 'CdA', 'rho_air', 'ClA', 'aero_balance', 'f_rr',
            'brake_share_rear']
TRUTH_KEYS = ['u', 'v', 'p', 'r', 'roll', 'u_cg', 'v_cg', 'w', 'q', 'pitch', 'yaw', 'heave', 'udot', 'vdot',
              'pdot', 'rdot', 'sideslip', 'sideslip_cog'] + [f'{k}_{w}' for w in WHEELS for k in (
                  'omega', 'wheel_speed', 'Fz', 'Fx', 'Fy', 'alpha', 'kappa', 'camber')]


@pytest.fixture(scope='module')
def cog():
    return vs.simulate('cog_identification', seed=3)


def test_scenarios_and_lengths():
    assert vs.list_scenarios() == ['noise_identification', 'step_steer', 'cog_identification', 'multi_parameter']
    durations = {'noise_identification': 15.0, 'step_steer': 5.0, 'cog_identification': 10.0,
                 'multi_parameter': 10.0}
    for name, d in durations.items():
        assert vs.get_scenario(name).duration == d
    res = vs.simulate('step_steer', duration=1.0, T=0.02)
    assert res.N == 51 and np.allclose(res.t, np.arange(51) * 0.02)
    with pytest.raises(ValueError, match='valid scenarios'):
        vs.simulate('no_such_scenario')
    with pytest.raises(ValueError, match='multiple'):
        vs.simulate('step_steer', T=0.0215)


def test_result_contract(cog):
    N = cog.N
    assert cog.scenario == 'cog_identification' and cog.seed == 3 and cog.T == 0.02
    for k in TRUTH_KEYS:
        assert cog.truth[k].shape == (N,), k
    assert list(cog.sensors) == SENSOR_KEYS and list(cog.sensors_clean) == SENSOR_KEYS
    assert sorted(cog.eta_true) == sorted(ETA_KEYS)
    for group in (cog.sensors, cog.sensors_clean, cog.eta_true, cog.inputs):
        for k, v in group.items():
            assert v.shape == (N,) and np.all(np.isfinite(v)), k
    assert set(cog.inputs) >= {'steer', 'throttle', 'drive_torque'}
    assert isinstance(cog.params, vs.SourceParams)
    assert set(cog.sensor_positions) == {'ax_front', 'ay_front', 'ax_rear', 'ay_rear'}


def test_scenario_inputs_as_specified(cog):
    # cog_identification: 75 N m constant drive torque, steer RMS 1.5 deg after the fade-in
    np.testing.assert_allclose(cog.inputs['drive_torque'], 75.0, rtol=1e-9)
    sel = cog.t > 1.0
    rms = math.degrees(np.sqrt(np.mean(cog.inputs['steer'][sel] ** 2)))
    assert rms == pytest.approx(1.5, rel=0.1)
    assert cog.inputs['steer'][0] == 0.0 and cog.truth['u'][0] == pytest.approx(18.0, abs=0.02)
    # band-limited to 5 Hz: hardly any power above 6 Hz
    f = np.fft.rfftfreq(len(cog.t), cog.T)
    P = np.abs(np.fft.rfft(cog.inputs['steer'])) ** 2
    assert P[f > 6.0].sum() < 1e-3 * P.sum()
    step = vs.simulate('step_steer')
    assert step.inputs['steer'][-1] == pytest.approx(math.radians(4.0))
    assert np.all(step.inputs['throttle'] == 0.0) and np.all(step.inputs['steer'][step.t < 0.5] == 0.0)
    assert step.truth['u'][0] == pytest.approx(18.0, abs=0.02)
    noise = vs.simulate('noise_identification')
    assert noise.t[-1] == pytest.approx(15.0)
    assert np.ptp(noise.inputs['throttle']) > 0.3 and math.degrees(np.ptp(noise.inputs['steer'])) > 6.0


def test_seeds_reproducible_and_streams_independent():
    a = vs.simulate('multi_parameter', seed=11, duration=3.0)
    b = vs.simulate('multi_parameter', seed=11, duration=3.0)
    c = vs.simulate('multi_parameter', seed=12, duration=3.0)
    for k in SENSOR_KEYS:
        np.testing.assert_array_equal(a.sensors[k], b.sensors[k])
    assert not np.allclose(a.inputs['steer'], c.inputs['steer'])
    # noise comes from its own stream: a different noise level leaves inputs and truth unchanged
    d = vs.simulate('multi_parameter', seed=11, duration=3.0, noise=vs.NoiseConfig.zero())
    np.testing.assert_array_equal(a.inputs['steer'], d.inputs['steer'])
    np.testing.assert_array_equal(a.truth['v'], d.truth['v'])
    np.testing.assert_array_equal(d.sensors['ay_front'], d.sensors_clean['ay_front'])
    # the same seed in another scenario gives independent inputs (test runs are not the
    # identification run): correlation of the two 5 Hz steer signals is small
    e = vs.simulate('cog_identification', seed=11, duration=3.0)
    s1, s2 = a.inputs['steer'][a.t > 1], e.inputs['steer'][e.t > 1]
    assert abs(np.corrcoef(s1, s2)[0, 1]) < 0.3


def test_sensor_noise_levels():
    res = vs.simulate('noise_identification', seed=5)
    std = {k: np.std(res.sensors[k] - res.sensors_clean[k]) for k in SENSOR_KEYS}
    for k in ('ax_front', 'ay_front', 'ax_rear', 'ay_rear'):
        assert std[k] == pytest.approx(8 * 0.2, rel=0.08)             # eq. (11), N = 751
    for k in ('roll_rate', 'yaw_rate'):
        assert std[k] == pytest.approx(0.1, rel=0.08)
    for k in ('steer', 'wheel_speed_fl', 'wheel_speed_fr', 'wheel_speed_rl', 'wheel_speed_rr'):
        assert std[k] == 0.0
    e = res.sensors['ay_front'] - res.sensors_clean['ay_front']
    assert abs(np.corrcoef(e[:-1], e[1:])[0, 1]) < 0.15                 # white
    custom = vs.simulate('step_steer', noise=vs.NoiseConfig.from_rho(0.1, gyro=0.0, wheel_speed=0.05))
    assert np.std(custom.sensors['ax_rear'] - custom.sensors_clean['ax_rear']) == pytest.approx(0.8, rel=0.15)
    assert np.all(custom.sensors['yaw_rate'] == custom.sensors_clean['yaw_rate'])
    assert np.std(custom.sensors['wheel_speed_fl'] - custom.sensors_clean['wheel_speed_fl']) > 0.03


def test_accelerometer_sign_convention():
    """f = a - g: at rest on a level road (0, 0, +g); rolled right side down, +g sin(roll) on y."""
    rest = vs.simulate(vs.constant_scenario('rest', 1.0, 0.0, drive_torque=0.0), noise=vs.NoiseConfig.zero())
    tr = rest.truth
    th = tr['pitch'][-1]          # static camber thrust jacks the body to a tiny pitch (< 0.1 deg)
    assert abs(th) < 2e-3 and tr['roll'][-1] == 0.0
    # the reading is minus gravity in body axes: (-g sin(pitch), g cos(pitch) sin(roll), ...)
    assert tr['az_cg'][-1] == pytest.approx(9.81 * math.cos(th), rel=1e-9)
    assert rest.sensors_clean['ax_front'][-1] == pytest.approx(-9.81 * math.sin(th), abs=1e-9)
    assert rest.sensors_clean['ay_rear'][-1] == pytest.approx(0.0, abs=1e-12)
    # a body held rolled by +0.05 rad at rest: the ground forces are vertical in the world, so
    # in body axes the specific force tilts toward +y (camber thrust off: the leaning tyres
    # would otherwise push sideways at zero slip)
    p = vs.SourceParams(camber_thrust=0.0)
    x = vs.trim_straight(p, 0.0, 0.0)
    x[6] = 0.05
    xd, aux = M.rhs_once(x, M.param_vector(p), 0.0, 0.0)
    f = aux[M.A_FNG:M.A_FNG + 3] / p.m
    total_Fz = sum(aux[M.A_WHEEL + M.W_N * i + M.W_FZ] for i in range(4))
    assert f[1] > 0.0
    assert f[1] == pytest.approx(total_Fz / p.m * math.sin(0.05), rel=1e-6)


def test_sensor_positions_follow_layout():
    p = vs.SourceParams()
    pos = vs.SensorLayout().positions(p)
    assert pos['ax_front'] == pytest.approx((p.b, 0.0, p.h_rc_f + 0.3 - p.h_cg))
    assert pos['ay_rear'] == pytest.approx((-p.c, 0.0, p.h_rc_r + 0.5 - p.h_cg))
    # in a yawing vehicle a sensor further forward reads more lateral specific force (b rdot)
    base = vs.simulate('step_steer', noise=vs.NoiseConfig.zero(), duration=1.0)
    moved = vs.simulate('step_steer', noise=vs.NoiseConfig.zero(), duration=1.0,
                        sensors=vs.SensorLayout(front_dx=0.5))
    k = np.argmax(base.truth['rdot'])
    diff = moved.sensors_clean['ay_front'][k] - base.sensors_clean['ay_front'][k]
    assert diff == pytest.approx(0.5 * base.truth['rdot'][k], rel=0.05)
    assert moved.sensor_positions['ax_front'][0] == pytest.approx(p.b + 0.5)


def test_eta_true_and_perturbations():
    eta0 = vs.SourceParams().observer_equivalent()
    # Table 1 values the source reproduces, and the geometry identities
    for k, v in {'m': 830.0, 'b': 1.1, 'c': 1.4, 'Ixx': 600.0, 'Izz': 1300.0, 'Ixz': 80.0, 'tf': 1.5, 'tr': 1.5,
                 'Kf': 34000.0, 'Kr': 22500.0, 'Bf': 1700.0, 'Br': 1700.0, 'C_alpha': 35000.0, 'K_x': 35000.0,
                 'mu': 1.0, 'B': 0.714, 'C': 1.4, 'D': 1.0, 'E': -0.2, 'hf': 0.45, 'hr': 0.25}.items():
        assert eta0[k] == pytest.approx(v), k
    assert eta0['h'] + eta0['h0'] == pytest.approx(0.647)
    res = vs.simulate('noise_identification', seed=2, perturb={'h': 0.2, 'b': 0.2, 'C_alpha': 0.2})
    eta = res.eta_true
    for k in ETA_KEYS:
        varies = np.ptp(eta[k]) > 0
        # b moves the CoG with the wheelbase fixed, so c, the roll-axis height below the CoG (h0)
        # and h follow; h moves hf and hr with it
        assert varies == (k in {'h', 'b', 'c', 'h0', 'hf', 'hr', 'C_alpha', 'C_alpha_f', 'C_alpha_r'}), k
    np.testing.assert_allclose(eta['b'] + eta['c'], 2.5, rtol=1e-12)
    np.testing.assert_allclose(eta['h'] + eta['h0'] - eta['hf'], 0.197, rtol=1e-9)   # front RC fixed
    # a random walk from the nominal value that drifts by lambda eta per minute (1 sigma): its
    # increments over T have the variance (lambda eta)^2 T / 60 s (751 of them: ~5 % sampling error)
    for k in ('b', 'C_alpha'):
        assert eta[k][0] == pytest.approx(eta0[k], rel=1e-12), k
        step = np.diff(eta[k])
        assert np.sqrt(np.mean(step ** 2)) == pytest.approx(0.2 * eta0[k] * np.sqrt(res.T / 60.0), rel=0.15), k
        assert abs(np.corrcoef(step[1:], step[:-1])[0, 1]) < 0.15, k            # independent increments
    # the perturbation really acts on the vehicle; reproducible from the seed
    plain = vs.simulate('noise_identification', seed=2)
    assert np.max(np.abs(plain.truth['v'] - res.truth['v'])) > 0.01
    again = vs.simulate('noise_identification', seed=2, perturb={'C_alpha': 0.2, 'b': 0.2, 'h': 0.2})
    np.testing.assert_array_equal(again.eta_true['h'], eta['h'])
    with pytest.raises(vs.ConfigError, match='valid keys'):
        vs.simulate('step_steer', perturb={'wheelbase': 0.1})


@pytest.mark.parametrize('name', ['m', 'Ixx', 'Izz', 'Ixz', 'K_x', 'mu', 'Kf', 'Kr', 'Bf', 'Br'])
def test_each_supported_perturbation_varies_its_parameter(name):
    res = vs.simulate('cog_identification', duration=2.0, perturb={name: 0.2})
    varying = {k for k, v in res.eta_true.items() if np.ptp(v) > 0}
    assert varying == {name}


# --- configuration ----------------------------------------------------------------------------------
def test_config_file_matches_defaults_with_units_and_descriptions():
    import yaml

    params, layout, noise = vs.load_config(CONFIG)
    assert params == vs.SourceParams() and layout == vs.SensorLayout() and noise == vs.NoiseConfig()
    data = yaml.safe_load(CONFIG.read_text())
    assert list(data['vehicle']) == list(PARAM_NAMES)            # every parameter, in order
    for k, entry in data['vehicle'].items():
        assert entry['unit'] == PARAM_META[k]['unit'] and len(entry['description']) >= 10, k


def test_derived_suspension_quantities():
    p = vs.SourceParams()
    for axle, t in (('f', p.tf), ('r', p.tr)):
        k = p.k_spring_f if axle == 'f' else p.k_spring_r
        assert p.arb_stiffness(axle) > 0
        assert k * t * t / 2 + p.arb_stiffness(axle) == pytest.approx(p.Kf if axle == 'f' else p.Kr)
        assert p.damper_rate(axle) * t * t / 2 == pytest.approx(p.Bf if axle == 'f' else p.Br)
        assert 1.0 < p.ride_frequency(axle) < 2.0
    assert p.roll_axis_height == pytest.approx(0.197 + 0.2 * 1.1 / 2.5)


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('vehicle:\n  mass: 830\n')
    with pytest.raises(vs.ConfigError, match="'mass'.*valid keys: m, Ixx"):
        vs.load_config(bad)
    bad.write_text('vehicle:\n  m: {value: 830, unit: lb}\n')
    with pytest.raises(vs.ConfigError, match='vehicle.m: unit'):
        vs.load_config(bad)
    bad.write_text('vehicle:\n  Kf: 5000\n')
    with pytest.raises(vs.ConfigError, match="'Kf'.*springs alone"):
        vs.load_config(bad)
    bad.write_text('sensors:\n  front_height: 0.3\n')
    with pytest.raises(vs.ConfigError, match="'front_height'.*valid keys: front_dx"):
        vs.load_config(bad)
    bad.write_text('noise:\n  rho: 0.1\n  gyro: 0.2\n')
    with pytest.raises(vs.ConfigError, match="'gyro'.*valid keys"):
        vs.load_config(bad)
    bad.write_text('noise:\n  rho: 0.1\n')
    assert vs.load_config(bad)[2].ay_rear == pytest.approx(0.8)
    with pytest.raises(vs.ConfigError, match='m'):
        vs.SourceParams(m=-1.0)


# --- files and command line -----------------------------------------------------------------------
def test_npz_and_csv_roundtrip(tmp_path, cog):
    path = cog.save_npz(tmp_path / 'run.npz')
    back = vs.load_npz(path)
    assert back.scenario == cog.scenario and back.seed == cog.seed and back.params == cog.params
    for group in ('truth', 'sensors', 'sensors_clean', 'eta_true', 'inputs'):
        for k, v in getattr(cog, group).items():
            np.testing.assert_array_equal(getattr(back, group)[k], v)
    assert back.sensor_positions == cog.sensor_positions
    csv = cog.to_csv(tmp_path / 'run.csv')
    header = csv.read_text().splitlines()[0].split(',')
    assert 'truth.v' in header and 'sensors.ay_front' in header and 'eta_true.h' in header
    data = np.loadtxt(csv, delimiter=',', skiprows=1)
    np.testing.assert_allclose(data[:, header.index('truth.r')], cog.truth['r'], rtol=1e-8, atol=1e-12)


def test_cli_run_writes_histories_and_plots(tmp_path, capsys):
    rc = cli_main(['run', 'step_steer', '--seed', '4', '--out', str(tmp_path), '--plot', '--duration', '2'])
    assert rc == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {'step_steer_seed4.npz', 'step_steer_seed4.csv', 'step_steer_seed4_states.png',
            'step_steer_seed4_sensors.png', 'step_steer_seed4_tyres.png', 'step_steer_seed4_inputs.png'} <= names
    res = vs.load_npz(tmp_path / 'step_steer_seed4.npz')
    assert res.seed == 4 and res.t[-1] == pytest.approx(2.0)
    assert cli_main(['list']) == 0
    assert 'cog_identification' in capsys.readouterr().out
    assert cli_main(['run', 'step_steer', '--out', str(tmp_path), '--perturb', 'nonsense=0.1']) == 2
