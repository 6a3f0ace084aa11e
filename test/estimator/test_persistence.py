"""Learned parameters: atomic save, load, clear errors, and a start from a saved file."""
import os

import numpy as np
import pytest
import yaml

from vehicle_estimator import config as cfg
from vehicle_estimator.errors import ConfigError
from vehicle_estimator.estimator import Estimator
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.persistence import load_parameters, save_parameters

from .test_config import base


def test_round_trip_and_start_from_saved_file(tmp_path):
    path = save_parameters(tmp_path / 'learned.yaml', {'h': 0.41, 'b': 1.07}, {'h': 0.05, 'b': 0.02})
    assert load_parameters(path) == {'h': 0.41, 'b': 1.07}
    c = cfg.from_dict(base(), 'estimator.yaml')
    n = len(c.state_names)
    nm = NoiseMatrices(c.state_names, c.sensors.names, np.eye(n) * 1e-4, np.eye(4), np.zeros((n, 4)))
    est = Estimator(c, nm)
    est.reset(u0=18.0, parameters=load_parameters(path))
    assert est.ekf.chi[5:] == pytest.approx([0.41, 1.07])
    # a deferred restart (speed from the first sample) keeps the parameters too
    est.reset(parameters=load_parameters(path))
    est.step(np.full(4, np.nan), 0.0, 17.0)                 # no measurement: the prior is kept
    assert est.ekf.chi[0] == pytest.approx(17.0, abs=0.1)
    assert est.ekf.chi[5:] == pytest.approx([0.41, 1.07], abs=1e-6)


def test_a_failed_write_leaves_the_previous_file_intact(tmp_path, monkeypatch):
    path = save_parameters(tmp_path / 'learned.yaml', {'h': 0.4})
    before = path.read_text()

    def crash(*a, **k):
        raise OSError('disk full')
    monkeypatch.setattr(os, 'replace', crash)
    with pytest.raises(OSError):
        save_parameters(path, {'h': 0.9})
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ['learned.yaml']     # no temporary left behind


@pytest.mark.parametrize('content,message', [
    (None, 'does not exist'),
    ('format: other\n', 'not a learned-parameter file'),
    (yaml.safe_dump({'format': 'vehicle_estimator/learned_parameters', 'parameters': {'mass': {'value': 1}}}),
     'unknown parameter'),
    (yaml.safe_dump({'format': 'vehicle_estimator/learned_parameters', 'parameters': {'m': {'value': 'x'}}}),
     'finite number'),
])
def test_bad_files_are_clear_errors(tmp_path, content, message):
    path = tmp_path / 'p.yaml'
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        load_parameters(path)
