"""fleet identify: per vehicle, Q, R, S pooled over its logs equal the single-run tool's over the
same bags; the per-log spread; a log that cannot be identified is reported, the rest pooled."""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator import config as cfgmod
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.fleet import identify_fleet, load_manifest
from vehicle_estimator.fleet.identify import NOISE_DIR, SPREAD, format_report

from .conftest import CONFIG


@pytest.fixture(scope='module')
def id_logs(tmp_path_factory):
    """2 vehicles x 2 identification runs (h and b perturbed, so the parameter blocks can be
    identified), and a log of car_y without the true parameters (the cog run): its error."""
    root = tmp_path_factory.mktemp('id_logs')
    for i, vehicle in enumerate(('car_x', 'car_x', 'car_y', 'car_y')):
        sim = vss.simulate('noise_identification', seed=40 + i, duration=2.0, perturb={'h': 0.2, 'b': 0.2})
        bags.write_sim_bag(sim, root / vehicle / f'id{i}')
    bags.write_sim_bag(vss.simulate('cog_identification', seed=9, duration=2.0), root / 'car_y' / 'cog9')
    return root


def test_pooled_matrices_are_those_of_the_single_tool_over_the_same_logs(id_logs, scheduler, tmp_path):
    specs = load_manifest([str(id_logs / '*' / '*')], config=str(CONFIG))
    res = {v.vehicle: v for v in identify_fleet(specs, tmp_path, scheduler=scheduler)}
    assert set(res) == {'car_x', 'car_y'}
    errors = {r['log']: r['error'] for v in res.values() for r in v.logs if r['error']}
    assert list(errors) == ['cog9'] and 'true parameter' in errors['cog9']
    for vehicle, v in res.items():
        logs = sorted(str(p) for p in (id_logs / vehicle).glob('id*'))
        ref = bags.identify(logs, config=cfgmod.load(CONFIG)).noise
        for m in ('Q', 'R', 'S'):
            np.testing.assert_allclose(getattr(v.noise, m), getattr(ref, m), rtol=1e-12, atol=0, err_msg=m)
        saved = NoiseMatrices.load(tmp_path / NOISE_DIR / f'{vehicle}.yaml')        # the file the EKF loads
        np.testing.assert_allclose(saved.Q, v.noise.Q, rtol=1e-12)
        spread = v.spread()
        assert {e['matrix'] for e in spread} == {'Q', 'R'}
        assert all(e['min'] <= e['median'] <= e['max'] and e['relative_spread'] >= 0 for e in spread)
        assert any(e['relative_spread'] > 0 for e in spread)             # two logs, two noise draws
    table = pq.read_table(tmp_path / SPREAD).to_pylist()
    assert {r['log'] for r in table} == {'id0', 'id1', 'id2', 'id3', 'cog9'}
    assert 'log cog9:' in format_report(list(res.values()))
