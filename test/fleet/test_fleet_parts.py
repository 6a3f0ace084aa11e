"""The fleet's parts without a cluster: manifests, input keys, progress lines."""
from __future__ import annotations

import pytest

pytest.importorskip('pyarrow')

from vehicle_estimator.fleet import ManifestError, load_manifest  # noqa: E402
from vehicle_estimator.fleet.keys import input_key  # noqa: E402
from vehicle_estimator.fleet.progress import Progress  # noqa: E402

from .conftest import CONFIG  # noqa: E402


def test_manifest_yaml_and_globs(fleet_logs, tmp_path):
    m = tmp_path / 'm.yaml'
    m.write_text(f'logs:\n  - {{path: {fleet_logs}/car_a/run00, vehicle: a1}}\n')
    specs = load_manifest([str(fleet_logs / 'car_b' / 'run*')], str(m), config=str(CONFIG))
    assert [(s.vehicle, s.log) for s in specs][:2] == [('a1', 'run00'), ('car_b', 'run01')]
    assert all(s.config == str(CONFIG) for s in specs)


@pytest.mark.parametrize('text, words', [
    ('path,vehicle\nx,a\n', 'no config'),
    ('path,vehicle,config,colour\nx,a,c,red\n', "unknown column(s) ['colour']"),
    ('path,vehicle,config\nx,a b,c\n', "vehicle id 'a b'"),
    ('path,vehicle,config\nd1/x,a,c\nd2/x,a,c\n', 'two logs with the id x'),
])
def test_manifest_errors_say_what_is_wrong(tmp_path, text, words):
    m = tmp_path / 'm.csv'
    m.write_text(text)
    with pytest.raises(ManifestError, match=None) as exc:
        load_manifest([], str(m))
    assert words in str(exc.value)


def test_a_glob_matching_nothing_is_an_error(tmp_path):
    with pytest.raises(ManifestError, match='no log matches'):
        load_manifest([str(tmp_path / 'none*')], config=str(CONFIG))


def test_the_key_changes_with_the_bag_and_the_configuration(fleet_logs, tmp_path):
    spec = load_manifest([str(fleet_logs / 'car_a' / 'run00')], config=str(CONFIG))[0]
    key = input_key(spec)
    assert input_key(spec) == key
    own = tmp_path / 'own.yaml'
    own.write_text(CONFIG.read_text().replace('file: noise/', f'file: {CONFIG.parent}/noise/') + '\n# edited\n')
    assert input_key(load_manifest([spec.path], config=str(own))[0]) != key
    bag = tmp_path / 'run00'
    import shutil
    shutil.copytree(spec.path, bag)
    f = next(bag.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1
    f.write_bytes(bytes(data))
    assert input_key(load_manifest([str(bag)], config=str(CONFIG), vehicle='car_a')[0]) != key


def test_progress_counts_and_eta():
    now = [0.0]
    lines: list[str] = []
    p = Progress(4, lines.append, clock=lambda: now[0])
    p.update('skipped', 2)
    assert lines[-1].endswith('ETA ?')              # skipped logs say nothing of the time a replay takes
    now[0] = 10.0
    p.update('done', 2)
    assert p.eta() == pytest.approx(20.0)           # 10 s for 1 replayed log, 2 left
    now[0] = 10.5
    p.update('failed', 1)                           # within a second of the last line: not shown
    assert len(lines) == 2
    now[0] = 12.0
    p.update('done', 0)
    assert lines[-1] == 'fleet: 4/4 logs (2 done, 1 skipped, 1 failed), 0 running, 12 s, ETA 0 s'
