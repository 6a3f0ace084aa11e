"""``replay --smooth`` and ``vehicle-estimator fit`` on simulator bags (issue 23)."""
import numpy as np
import pytest
import yaml

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator import config as cfgmod
from vehicle_estimator.cli import main

from .helpers import config_dict


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp('smooth')
    sim = vss.simulate('cog_identification', seed=101, duration=12.0, perturb={'h': 0.05, 'b': 0.05})
    return bags.write_sim_bag(sim, d / 'bag')


def test_smoothed_estimates_beside_the_forward_ones_streamed(bag, noise_file, tmp_path):
    raw = config_dict()
    kw = dict(noise=str(noise_file), plots=False)
    whole = bags.replay(bag, raw, tmp_path / 'a', smooth=20.0, **kw)        # one buffer: the full smoother
    streamed = bags.replay(bag, raw, tmp_path / 'b', smooth=1.0, block_steps=64, **kw)
    tab, rms = whole.table, whole.summary['rms_vs_truth']
    header = (whole.out / 'estimates.csv').read_text().splitlines()[0].split(',')
    for k in ('v_smooth', 'sideslip_smooth', 'sideslip_smooth_std', 'h_smooth', 'b_smooth_std'):
        assert k in header and np.isfinite(tab[k]).all(), k
    # the forward columns are the replay's without --smooth
    plain = bags.replay(bag, raw, tmp_path / 'c', **kw)
    np.testing.assert_array_equal(tab['sideslip'], plain.table['sideslip'])
    assert rms['sideslip_smooth']['samples'] == rms['sideslip']['samples'] == whole.steps
    assert rms['sideslip_smooth']['rms'] < rms['sideslip']['rms'], (rms['sideslip_smooth'], rms['sideslip'])
    assert np.all(tab['v_smooth_std'][:-1] < tab['v_std'][:-1])
    # 1 s of lag in blocks of 64 steps: every row, in order, the last second as the full smoother's
    st = streamed.table
    np.testing.assert_array_equal(st['stamp_ns'], tab['stamp_ns'])
    np.testing.assert_allclose(st['v_smooth'][-50:], tab['v_smooth'][-50:], rtol=0, atol=1e-9)
    assert streamed.summary['rms_vs_truth']['sideslip_smooth']['rms'] < rms['sideslip']['rms']
    with pytest.raises(bags.BagError, match='smoother lag'):
        bags.replay(bag, raw, tmp_path / 'd', smooth=-1.0, **kw)


def test_fit_writes_a_configuration_the_replay_loads(bag, noise_file, tmp_path, capsys):
    raw = config_dict()
    raw['vehicle'] = {**raw.get('vehicle', {}), 'b': 1.3}
    raw['noise'] = {'file': str(noise_file)}
    cfg = tmp_path / 'config.yaml'
    cfg.write_text(yaml.safe_dump(raw))
    out = tmp_path / 'fit'
    rc = main(['fit', str(bag), '--config', str(cfg), '--parameters', 'b', '--out', str(out)])
    said = capsys.readouterr().out
    assert rc == 0, said
    report = yaml.safe_load((out / 'fit.yaml').read_text())
    b = report['parameters']['b']
    assert abs(b['value'] - 1.1) < abs(1.3 - 1.1) and b['std'] > 0, b      # towards Table 1's 1.1 m
    assert report['negative_log_likelihood']['optimum'] < report['negative_log_likelihood']['start']
    fitted = cfgmod.load(out / 'fitted_config.yaml')
    assert fitted.eta[cfgmod.PARAM_NAMES.index('b')] == pytest.approx(b['value'], rel=1e-12)
    assert 'b' not in fitted.adapted_names and 'h' in fitted.adapted_names
    assert (out / 'profiles.png').stat().st_size > 0
    assert bags.replay(bag, out / 'fitted_config.yaml', tmp_path / 'r', plots=False).steps > 0
    assert main(['fit', str(bag), '--config', str(cfg), '--parameters', 'wheelbase', '--out',
                 str(tmp_path / 'f2')]) == 2
    assert 'valid names' in capsys.readouterr().err
