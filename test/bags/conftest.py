"""Shared short simulator runs and bags of the bag tests (a few seconds each, session-scoped)."""
from __future__ import annotations

import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags

from .helpers import load_config


@pytest.fixture(scope='session')
def id_sim():
    """A short noise-identification run with h and b perturbed (lambda 0.2)."""
    return vss.simulate('noise_identification', seed=1, duration=5.0, perturb={'h': 0.2, 'b': 0.2})


@pytest.fixture(scope='session')
def id_bag(id_sim, tmp_path_factory):
    return bags.write_sim_bag(id_sim, tmp_path_factory.mktemp('bags') / 'id')


@pytest.fixture(scope='session')
def identified(id_bag):
    return bags.identify([id_bag], parameters=('h', 'b'))


@pytest.fixture(scope='session')
def noise_file(identified, tmp_path_factory):
    return identified.noise.save(tmp_path_factory.mktemp('noise') / 'ekf_h_b.yaml')


@pytest.fixture(scope='session')
def test_sim():
    """A short CoG-identification test run (seed of Design.test_seed)."""
    return vss.simulate('cog_identification', seed=101, duration=3.0)


@pytest.fixture(scope='session')
def test_bag(test_sim, tmp_path_factory):
    return bags.write_sim_bag(test_sim, tmp_path_factory.mktemp('bags') / 'test')


@pytest.fixture(scope='session')
def config():
    return load_config()


@pytest.fixture(scope='session')
def replayed(test_bag, config, noise_file, tmp_path_factory):
    return bags.replay(test_bag, config, tmp_path_factory.mktemp('replay') / 'out', noise=noise_file, plots=False)
