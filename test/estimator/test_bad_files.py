"""Hostile and broken user files (issue 19): alias bombs, overflowing and non-finite numbers,
oversized integers and loop counts are refused at once with the file's error class and a short
one-line message; exponent literals such as ``1e9`` are numbers."""
from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import vehicle_source_sim as vss
from vehicle_estimator import config as cfg
from vehicle_estimator import persistence, yamlio
from vehicle_estimator.bags import MappingError
from vehicle_estimator.bags import mapping as bag_mapping
from vehicle_estimator.errors import ConfigError
from vehicle_estimator.filters import NoiseMatrices, NoiseMatrixError
from vehicle_estimator.monitor import settings as monitor_settings

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'estimator.yaml'
NOISE = REPO / 'config' / 'noise' / 'ekf_h_b_lambda0.2.yaml'
SAMPLE_BAG = REPO / 'bags' / 'cog_identification_seed101'

#: "billion laughs": 9^9 strings once expanded
BOMB = ('a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
        + ''.join(f'{c}: &{c} [{", ".join(["*" + p] * 9)}]\n' for p, c in zip('abcdefgh', 'bcdefghi')))
LEARNED = 'format: vehicle_estimator/learned_parameters\n'

LOADERS = {
    'configuration': (cfg.load, ConfigError),
    'mapping': (bag_mapping.load, MappingError),
    'noise matrices': (NoiseMatrices.load, NoiseMatrixError),
    'learned parameters': (persistence.load_parameters, ConfigError),
    'monitor settings': (monitor_settings.load, monitor_settings.MonitorConfigError),
    'source vehicle': (vss.load_config, vss.ConfigError),
}


def base() -> dict:
    d = yaml.safe_load(CONFIG.read_text())
    d['noise']['file'] = str(NOISE)
    return d


def write_config(tmp_path, text: str) -> Path:
    f = tmp_path / 'estimator.yaml'
    f.write_text(text)
    return f


def config_text(**replace: str) -> str:
    """config/estimator.yaml with lines replaced (``old=new`` by the text of the line)."""
    text = CONFIG.read_text().replace('file: noise/', f'file: {NOISE.parent}/')
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def assert_short(exc: BaseException, *words: str) -> str:
    msg = str(exc)
    assert '\n' not in msg and len(msg) < 400, msg
    for w in words:
        assert w in msg, msg
    return msg


# -- alias bombs ---------------------------------------------------------------------------------
@pytest.mark.parametrize('kind', list(LOADERS))
def test_alias_bomb_is_refused_at_once(tmp_path, kind):
    load, error = LOADERS[kind]
    f = tmp_path / 'bomb.yaml'
    f.write_text(BOMB)
    t0 = time.perf_counter()
    with pytest.raises(error) as exc:
        load(f)
    assert time.perf_counter() - t0 < 1.0
    assert_short(exc.value, str(f), 'anchors and aliases')


def test_a_single_alias_is_refused_too(tmp_path):
    f = write_config(tmp_path, config_text(**{'vehicle:\n': 'vehicle: &v\n'}) + 'x: *v\n')
    with pytest.raises(ConfigError, match='anchors and aliases'):
        cfg.load(f)


def test_values_built_in_memory_stay_brief_in_messages():
    """from_dict with a shared-reference structure (what a bomb expands to): no full repr."""
    lol = ['lol'] * 9
    for _ in range(8):
        lol = [lol] * 9
    t0 = time.perf_counter()
    for section, key in (('vehicle', 'm'), ('filter', 'T'), ('model', 'fz_iterations'), (None, 'sideslip_point')):
        d = base()
        (d if section is None else d[section])[key] = lol
        with pytest.raises(ConfigError) as exc:
            cfg.from_dict(d, 'e.yaml')
        assert_short(exc.value)
    d = base()
    d['adapt'] = {'h' * 10 ** 6: {}}
    with pytest.raises(ConfigError) as exc:
        cfg.from_dict(d, 'e.yaml')
    assert_short(exc.value, 'unknown parameter')
    with pytest.raises(MappingError) as exc:
        bag_mapping.from_dict({'sensors': {'ax_front': {'topic': '/a', 'field': 'x', 'scale': lol}}, 'inputs': {}})
    assert_short(exc.value, 'scale')
    with pytest.raises(NoiseMatrixError) as exc:
        NoiseMatrices.from_dict({'format': lol})
    assert_short(exc.value)
    assert time.perf_counter() - t0 < 1.0
    assert len(yamlio.brief(lol)) <= 80 and len(yamlio.brief(10 ** 5000)) <= 80


def test_deep_nesting_and_huge_files_are_refused(tmp_path):
    f = write_config(tmp_path, 'vehicle: ' + '[' * 5000 + ']' * 5000 + '\n')
    with pytest.raises(ConfigError) as exc:
        cfg.load(f)
    assert_short(exc.value, 'nested deeper')
    f.write_text('# padding\n' * 200_000)
    with pytest.raises(ConfigError) as exc:
        cfg.load(f)
    assert_short(exc.value, 'larger than')


# -- number literals ---------------------------------------------------------------------------
@pytest.mark.parametrize('text,value', [('1e9', 1e9), ('-2E-3', -2e-3), ('1.5e3', 1500.0), ('.5e-3', 5e-4),
                                        ('1.0e+9', 1e9), ('3', 3), ('0x1F', 31), ('.inf', np.inf), ('2.5', 2.5)])
def test_exponent_literals_are_numbers(text, value):
    assert yamlio.parse_yaml(f'a: {text}', 'f', ValueError) == {'a': value}
    assert yamlio.parse_yaml('a: e9\nb: "1e9"', 'f', ValueError) == {'a': 'e9', 'b': '1e9'}


def test_exponent_literals_in_a_configuration(tmp_path):
    f = write_config(tmp_path, config_text(**{'T: 0.02 ': 'T: 2e-2 ', 'u_min: 0.5 ': 'u_min: 5E-1 ',
                                              'std: 0.3,': 'std: 3e-1,'}))
    c = cfg.load(f)
    assert c.filter.T == 0.02 and c.model.u_min == 0.5 and c.adapted[0].std == 0.3
    f = write_config(tmp_path, config_text(**{'T: 0.02 ': 'T: 1e9 '}))
    with pytest.raises(ConfigError) as exc:                  # a number now, and refused as too long
        cfg.load(f)
    assert_short(exc.value, 'filter.T', 'at most')


@pytest.mark.parametrize('literal,words', [
    ('9' * 5000, ['integer', 'out of range']),
    ('1' + '0' * 400, ['integer', 'out of range']),
    ('9223372036854775808', ['out of range']),
    ('1e400', ['overflows to infinity']),
    ('-1.0e+999', ['overflows to infinity']),
])
def test_numbers_beyond_range_are_refused_in_every_file(tmp_path, literal, words):
    files = {
        'configuration': config_text(**{'m: 830.0 ': f'm: {literal} '}),
        'mapping': f'sensors: {{ax_front: {{topic: /a, field: x, scale: {literal}}}}}\n',
        'noise matrices': NOISE.read_text().replace('T: 0.02', f'T: {literal}'),
        'learned parameters': LEARNED + f'parameters: {{h: {{value: {literal}}}}}\n',
        'monitor settings': f'history_points: {literal}\n',
        'source vehicle': f'vehicle: {{m: {literal}}}\n',
    }
    for kind, text in files.items():
        load, error = LOADERS[kind]
        f = tmp_path / 'f.yaml'
        f.write_text(text)
        with pytest.raises(error) as exc:
            load(f)
        assert_short(exc.value, str(f), *words)


# -- the configuration ---------------------------------------------------------------------------
@pytest.mark.parametrize('mutate,words', [
    (lambda d: d['adapt']['h'].update(std=1e200), ['adapt.h.std', 'variance']),
    (lambda d: d['adapt']['h'].update(std=2e6), ['adapt.h.std', 'variance']),
    (lambda d: d['initial_state_std'].update(v=1e300), ['initial_state_std.v', 'variance']),
    (lambda d: d['model'].update(fz_iterations=100000000), ['model.fz_iterations', 'from 0 to 100']),
    (lambda d: d['model'].update(fz_iterations=2.5), ['model.fz_iterations', 'integer']),
    (lambda d: d['filter'].update(max_substeps=10 ** 9), ['filter.max_substeps', 'from 1 to 1024']),
    (lambda d: d['vehicle'].update(m=10 ** 400), ['vehicle.m', 'finite number', 'about 401 digits']),
    (lambda d: d['vehicle'].update(m=float('nan')), ['vehicle.m', 'finite']),
    (lambda d: d['vehicle'].update(Kf=float('inf')), ['vehicle.Kf', 'finite']),
    (lambda d: d['adapt']['b'].update(upper=float('inf')), ['adapt.b.upper', 'finite']),
    (lambda d: d['adapt']['h'].update(drift=1e300), ['adapt.h.drift', 'at most 100']),
    (lambda d: d['filter'].update(gate_probability=float('nan')), ['filter.gate_probability', 'finite']),
    (lambda d: d['model'].update(u_min=float('inf')), ['model.u_min', 'finite']),
    (lambda d: d['input_limits'].update(steer=10 ** 400), ['input_limits.steer', 'finite']),
    (lambda d: d['sensors']['ax_front'].update(z=float('nan')), ['sensors.ax_front.z', 'finite']),
    (lambda d: d['sensors']['ax_front'].update(x=[0.0]), ['sensors.ax_front.x', 'list']),
    (lambda d: d.update(input_timeout=float('inf')), ['input_timeout', 'finite']),
    (lambda d: d['noise'].update(file=['a']), ['noise.file', 'path']),
])
def test_bad_numbers_in_the_configuration_are_refused(mutate, words):
    d = base()
    mutate(d)
    with pytest.raises(ConfigError) as exc:
        cfg.from_dict(d, 'e.yaml')
    assert_short(exc.value, 'e.yaml', *words)


def test_bounds_leave_the_shipped_configuration_valid():
    d = base()
    d['model']['fz_iterations'] = 100
    d['filter']['max_substeps'] = 1024
    d['adapt']['h']['std'] = 1e5
    c = cfg.from_dict(d, 'e.yaml')
    assert c.model.fz_iterations == 100 and c.filter.max_substeps == 1024


# -- noise matrices ------------------------------------------------------------------------------
def noise_dict() -> dict:
    return yaml.safe_load(NOISE.read_text())


@pytest.mark.parametrize('edit,words', [
    (lambda d: d['S'][0].__setitem__(0, 1e200), ['S', 'magnitude']),
    (lambda d: d['Q'][1].__setitem__(1, float('nan')), ['Q', 'non-finite']),
    (lambda d: d['R'][0].__setitem__(0, float('inf')), ['R', 'non-finite']),
    (lambda d: d['Q'][0].__setitem__(0, 10 ** 400), ['beyond the float range']),
    (lambda d: d.update(T=float('nan')), ['sample time T']),
    (lambda d: d.update(T=float('inf')), ['sample time T']),
    (lambda d: d.update(states='uvprl'), ['states']),
    (lambda d: d.update(sensors=[['ax_front']] * 4), ['sensors']),
])
def test_bad_noise_matrices_are_refused(edit, words):
    d = noise_dict()
    edit(d)
    with pytest.raises(NoiseMatrixError) as exc:
        NoiseMatrices.from_dict(d, 'n.yaml')
    assert_short(exc.value, 'n.yaml', *words)


def test_an_overflowing_decorrelation_is_not_positive_semi_definite():
    """S R^-1 S^T beyond the float range: NaN eigenvalues used to pass the PSD check."""
    Q, R, S = np.eye(2), np.eye(1) * 1e-200, np.array([[1e140], [0.0]])
    with pytest.raises(NoiseMatrixError, match='overflows'):
        NoiseMatrices(('u', 'v'), ('ay_front',), Q, R, S)


def test_noise_file_with_nan_in_yaml(tmp_path):
    f = tmp_path / 'n.yaml'
    f.write_text(NOISE.read_text().replace('T: 0.02', 'T: .nan'))
    with pytest.raises(NoiseMatrixError) as exc:
        NoiseMatrices.load(f)
    assert_short(exc.value, str(f), 'sample time T')


# -- learned parameters, mapping, monitor ----------------------------------------------------------
@pytest.mark.parametrize('value', ['.nan', '.inf', '-.inf', '[1.0]', '"0.4"'])
def test_learned_parameters_must_be_finite_numbers(tmp_path, value):
    f = tmp_path / 'p.yaml'
    f.write_text(LEARNED + f'parameters: {{h: {{value: {value}}}}}\n')
    with pytest.raises(ConfigError) as exc:
        persistence.load_parameters(f)
    assert_short(exc.value, 'parameters.h.value', 'finite number')
    f.write_text(LEARNED + 'parameters: {h: {value: 4e-1}}\n')
    assert persistence.load_parameters(f) == {'h': 0.4}


@pytest.mark.parametrize('entry,words', [
    ({'scale': float('nan')}, ['scale', 'finite']),
    ({'offset': float('inf')}, ['offset', 'finite']),
    ({'scale': 10 ** 400}, ['scale', 'about 401 digits']),
    ({'topic': '/' + 'x' * 100_000}, ['topic', 'longer than']),
])
def test_bad_mapping_values_are_refused(entry, words):
    d = {'sensors': {'ax_front': {'topic': '/a', 'field': 'x', **entry}},
         'inputs': {'steer': {'topic': '/s', 'field': 'a'}, 'w': {'topic': '/w', 'field': 'b'}}}
    with pytest.raises(MappingError) as exc:
        bag_mapping.from_dict(d, 'm.yaml')
    assert_short(exc.value, 'm.yaml', *words)


@pytest.mark.parametrize('text,words', [
    ('nis_window: .nan\n', ['nis_window']),
    ('history_points: 100000000000\n', ['history_points', '<=']),
    ('dashboard: {columns: 1e9}\n', ['dashboard.columns']),
    ('rule: {window: .inf}\n', ['rule.window']),
    ('truth: [1, 2]\n', ['truth']),
])
def test_bad_monitor_settings_are_refused(tmp_path, text, words):
    f = tmp_path / 'monitor.yaml'
    f.write_text(text)
    with pytest.raises(monitor_settings.MonitorConfigError) as exc:
        monitor_settings.load(f)
    assert_short(exc.value, *words)


# -- the command line ------------------------------------------------------------------------------
def _replay(tmp_path, capsys, *args):
    from vehicle_estimator.cli import main
    rc = main(['replay', str(SAMPLE_BAG), '--out', str(tmp_path / 'o'), '--no-plots', '--quiet', *args])
    return rc, capsys.readouterr().err


def test_cli_refuses_a_bad_configuration_with_status_2(tmp_path, capsys):
    f = write_config(tmp_path, config_text(**{'std: 0.3,': 'std: 1e200,'}))
    rc, err = _replay(tmp_path, capsys, '--config', str(f))
    assert rc == 2 and err.count('\n') == 1 and 'adapt.h.std' in err and 'variance' in err, err
    f = write_config(tmp_path, BOMB)
    rc, err = _replay(tmp_path, capsys, '--config', str(f))
    assert rc == 2 and err.count('\n') == 1 and 'anchors and aliases' in err, err
    assert not (tmp_path / 'o').exists()


def test_cli_refuses_a_bad_noise_file_with_status_2(tmp_path, capsys):
    d = noise_dict()
    d['S'][0][0] = 1e200
    f = tmp_path / 'n.yaml'
    f.write_text(yaml.safe_dump(d))
    rc, err = _replay(tmp_path, capsys, '--config', str(CONFIG), '--noise', str(f))
    assert rc == 2 and err.count('\n') == 1 and 'S has an entry' in err, err


def test_plain_structures_round_trip_through_the_loader():
    d = copy.deepcopy(noise_dict())
    assert yamlio.parse_yaml(yaml.safe_dump(d), 'f', ValueError) == d
