"""The monitor's command line: where the true parameter values come from."""
import argparse
from pathlib import Path

import pytest

from vehicle_estimator import config as C
from vehicle_estimator.monitor import cli
from vehicle_estimator.monitor.settings import MonitorConfigError

REPO = Path(__file__).resolve().parents[2]


def truth(*argv):
    p = argparse.ArgumentParser()
    cli._common(p)
    return cli._settings_and_truth(p.parse_args(list(argv)))[1]


def test_true_h_is_taken_above_the_estimators_roll_axis(tmp_path):
    from vehicle_source_sim import load_config
    source = load_config(REPO / 'config' / 'source_vehicle.yaml')[0]
    h0 = float(C.load(REPO / 'config' / 'estimator.yaml').eta[C.PARAM_NAMES.index('h0')])
    t = truth('--source-config', str(REPO / 'config' / 'source_vehicle.yaml'))
    assert t['h'] == pytest.approx(source.h_cg - h0, rel=1e-12)
    assert t['h'] != pytest.approx(source.observer_equivalent()['h'], rel=1e-3)   # not the source's own h0
    assert truth('--source-config', str(REPO / 'config' / 'source_vehicle.yaml'), '--truth', 'h=0.3')['h'] == 0.3


def test_a_bad_estimator_configuration_is_a_clear_error(tmp_path):
    (tmp_path / 'bad.yaml').write_text('vehicle: {no_such_parameter: 1}\n')
    with pytest.raises(MonitorConfigError, match='--estimator-config'):
        truth('--source-config', str(REPO / 'config' / 'source_vehicle.yaml'),
              '--estimator-config', str(tmp_path / 'bad.yaml'))
