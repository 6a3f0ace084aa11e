"""``replay --smooth`` and ``vehicle-estimator fit`` on simulator bags (issue 23)."""
import numpy as np
import pytest
import yaml

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator import config as cfgmod
from vehicle_estimator import interface as itf
from vehicle_estimator.bags import cdr
from vehicle_estimator.bags.fit import run as run_fit
from vehicle_estimator.cli import main

from .helpers import assert_reader_matches_rosbags, config_dict


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp('smooth')
    sim = vss.simulate('cog_identification', seed=101, duration=12.0, perturb={'h': 0.05, 'b': 0.05})
    return bags.write_sim_bag(sim, d / 'bag')


@pytest.fixture(scope='module')
def replays(bag, noise_file, tmp_path_factory):
    """The replay without --smooth, and with 1 s of lag in blocks of 64 steps (streamed)."""
    d = tmp_path_factory.mktemp('smooth_replays')
    kw = dict(noise=str(noise_file), plots=False)
    return {'plain': bags.replay(bag, config_dict(), d / 'plain', **kw),
            'streamed': bags.replay(bag, config_dict(), d / 'streamed', smooth=1.0, block_steps=64, **kw)}


def test_smoothed_estimates_beside_the_forward_ones_streamed(bag, noise_file, replays, tmp_path):
    raw = config_dict()
    kw = dict(noise=str(noise_file), plots=False)
    whole = bags.replay(bag, raw, tmp_path / 'a', smooth=20.0, **kw)        # one buffer: the full smoother
    streamed, plain = replays['streamed'], replays['plain']
    tab, rms = whole.table, whole.summary['rms_vs_truth']
    header = (whole.out / 'estimates.csv').read_text().splitlines()[0].split(',')
    for k in ('v_smooth', 'sideslip_smooth', 'sideslip_smooth_std', 'h_smooth', 'b_smooth_std'):
        assert k in header and np.isfinite(tab[k]).all(), k
    # the forward columns are the replay's without --smooth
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


def test_the_estimates_bag_holds_the_smoothed_topics(replays):
    """--smooth: the smoothed state and parameters in the estimates bag, one message per step at
    the forward stamps, with the forward topics' types; values and σ those of the CSV's
    ``*_smooth`` columns (printed with %.10g: rtol 1e-9); written as the smoother releases them
    (among the forward messages of later steps); read alike by rosbags. Without --smooth: none."""
    res = replays['streamed']
    out = bags.open_bag(res.paths['bag'])
    for t, fwd in ((itf.TOPIC_STATE_SMOOTHED, itf.TOPIC_STATE), (itf.TOPIC_PARAMETERS_SMOOTHED, itf.TOPIC_PARAMETERS)):
        assert out.topics[t].type == itf.MESSAGE_TYPES[fwd] == itf.SMOOTHED_TYPES[t]
        assert out.topics[t].count == out.topics[fwd].count == res.steps
    csv = np.genfromtxt(res.paths['csv'], delimiter=',', names=True)
    msgs = out.read().topics
    plain = bags.open_bag(replays['plain'].paths['bag']).read().topics      # the forward topics alone
    assert set(plain) == set(msgs) - set(itf.SMOOTHED_TYPES)
    assert all(plain[t].datas == msgs[t].datas for t in plain)
    store = out.typestore
    for t in itf.SMOOTHED_TYPES:          # same-run integers: the forward stamps
        np.testing.assert_array_equal(msgs[t].log_times, msgs[itf.TOPIC_STATE].log_times)
    state = itf.TOPIC_STATE_SMOOTHED
    n = len(store.deserialize_cdr(msgs[state].datas[0], msgs[state].type).state_names)
    keys = ['u', 'v', 'p', 'r', 'roll', 'sideslip']
    diagonal = [f'covariance[{(n + 1) * i}]' for i in range(5)]
    paths = keys + [f'{k}_std' for k in keys] + diagonal
    paths += [f'fz_{w}' for w in ('front_left', 'front_right', 'rear_left', 'rear_right')]
    vals = dict(zip(paths, cdr.BatchDecoder(store, msgs[state].type, paths).decode(msgs[state].datas)[0].T))
    for k in keys:
        np.testing.assert_allclose(vals[k], csv[f'{k}_smooth'], rtol=1e-9, atol=0, err_msg=k)
        np.testing.assert_allclose(vals[f'{k}_std'], csv[f'{k}_smooth_std'], rtol=1e-9, atol=0, err_msg=k)
    for d, k in zip(diagonal, keys):      # σ from the smoothed covariance, which the message carries
        np.testing.assert_allclose(np.sqrt(vals[d]), vals[f'{k}_std'], rtol=1e-12, atol=0, err_msg=k)
    assert np.isnan([vals[p] for p in paths if p.startswith('fz_')]).all()      # no smoothed tyre loads
    assert np.all(vals['v_std'][:-1] < csv['v_std'][:-1])          # not the forward σ
    par = msgs[itf.TOPIC_PARAMETERS_SMOOTHED]
    first = store.deserialize_cdr(par.datas[0], par.type)
    names = [q.name for q in first.parameters]
    assert names == ['h', 'b']
    ppaths = [f'parameters[{i}].{f}' for i in range(len(names)) for f in ('value', 'std')]
    pvals = cdr.BatchDecoder(store, par.type, ppaths).decode(par.datas)[0]
    for i, name in enumerate(names):
        np.testing.assert_allclose(pvals[:, 2 * i], csv[f'{name}_smooth'], rtol=1e-9, atol=0, err_msg=name)
        np.testing.assert_allclose(pvals[:, 2 * i + 1], csv[f'{name}_smooth_std'], rtol=1e-9, atol=0, err_msg=name)
    # streamed: the first smoothed message is in the file before the last forward one; the
    # readers that merge the chunks in time (rosbags, the mcap library) give each topic in order
    assert msgs[state].order.min() < msgs[itf.TOPIC_STATE].order.max()
    assert assert_reader_matches_rosbags(res.paths['bag']) >= set(itf.SMOOTHED_TYPES.values())
    from mcap.reader import make_reader
    with open(res.paths['bag'] / 'estimates.mcap', 'rb') as fh:
        seen = [(c.topic, m.log_time) for _, c, m in make_reader(fh, validate_crcs=True).iter_messages(
            topics=list(itf.SMOOTHED_TYPES), log_time_order=True)]
    for t in itf.SMOOTHED_TYPES:
        np.testing.assert_array_equal([lt for topic, lt in seen if topic == t], msgs[t].log_times)


def _fit_config(tmp_path, noise_file):
    """The test configuration started at b = 1.3 m (Table 1: 1.1 m)."""
    raw = config_dict()
    raw['vehicle'] = {**raw.get('vehicle', {}), 'b': 1.3}
    raw['noise'] = {'file': str(noise_file)}
    cfg = tmp_path / 'config.yaml'
    cfg.write_text(yaml.safe_dump(raw))
    return cfg


def test_fit_writes_a_configuration_the_replay_loads(bag, noise_file, tmp_path, capsys):
    cfg = _fit_config(tmp_path, noise_file)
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


def test_a_fit_over_several_logs_adds_their_likelihoods(bag, noise_file, tmp_path, capsys):
    # the same log twice: the same optimum, the likelihood and the Hessian doubled, so the 1 sigma
    # shrinks by sqrt(2) (to the optimizer's tolerance: it stops within a fraction of a sigma)
    cfg = _fit_config(tmp_path, noise_file)
    one, _ = run_fit(bag, cfg, ['b'], tmp_path / 'one', slice_points=0)
    two, _ = run_fit([bag, bag], cfg, ['b'], tmp_path / 'two', slice_points=0)
    assert two.steps == 2 * one.steps
    assert two.nll == pytest.approx(2 * one.nll, rel=1e-6, abs=1e-3)
    assert abs(two.values[0] - one.values[0]) < 0.05 * one.std[0], (one.values, two.values, one.std)
    assert two.std[0] / one.std[0] == pytest.approx(1 / np.sqrt(2), rel=0.02)
    assert yaml.safe_load((tmp_path / 'two' / 'fit.yaml').read_text())['logs'] == [str(bag), str(bag)]
    assert main(['fit', str(bag), str(bag), '--config', str(cfg), '--parameters', 'b', '--out',
                 str(tmp_path / 'cli')]) == 0
    assert 'over {} steps'.format(two.steps) in capsys.readouterr().out
