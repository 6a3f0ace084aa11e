"""Simulator bag -> QRS identifier -> replay gives what the in-memory pipeline gives, bit for bit;
replays are deterministic; the sample bags are what `make-sample-bags` writes."""
from __future__ import annotations

import dataclasses
import filecmp
import itertools
import math
import shutil

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator import interface as itf
from vehicle_estimator.experiments.design import ALL_SENSORS
from vehicle_estimator.filters import NoiseMatrices
from vehicle_estimator.identification import ReferenceRun, Residuals, ekf_residuals, identify, nominal
from vehicle_estimator.model import ObserverSystem, SensorSet

from .helpers import SAMPLE_BAGS, assert_same_estimates, run_in_memory, sim_inputs


def in_memory_matrices(sims, parameters=()):
    system = ObserverSystem(SensorSet.from_names(ALL_SENSORS), tuple(parameters))
    return Residuals.pool([ekf_residuals(ReferenceRun.from_sim(s), system) for s in sims])


def test_sim_bag_holds_the_sim_node_topics(id_bag, id_sim):
    bag = bags.open_bag(id_bag)
    expected = set(itf.INPUT_TOPICS) | {itf.TOPIC_GROUND_TRUTH, itf.TOPIC_TRUE_PARAMETERS}
    assert set(bag.topics) == expected
    for t in expected:
        assert bag.topics[t].type == itf.MESSAGE_TYPES[t]
        assert bag.topics[t].count == id_sim.N
    desc = bags.read_description(bag.custom_data)
    assert desc['scenario'] == 'noise_identification' and desc['seed'] == 1
    assert desc['perturb'] == {'h': 0.2, 'b': 0.2}
    assert {'h', 'b'} <= set(desc['true_parameters'])


def test_sim_bag_messages_are_the_sim_node_messages(id_bag, id_sim):
    """Decoded with rosbags from the bag: the dicts of interface.sim_sample_messages."""
    from rosbags.rosbag2 import Reader

    from vehicle_estimator.bags.typestores import writer_typestore
    store = writer_typestore()
    noise_var = {k: v * v for k, v in id_sim.noise.std().items()}
    seen = 0
    with Reader(id_bag) as r:
        for conn, t, raw in r.messages():
            k = int(round(t / 1e9 / id_sim.T))
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == itf.TOPIC_TRUE_PARAMETERS:
                values = {p.name: p.value for p in msg.parameters}
                assert values['h'] == id_sim.eta_true['h'][k] and values['b'] == id_sim.eta_true['b'][k]
                continue
            exp = itf.sim_sample_messages(id_sim, k, t, noise_var)[conn.topic]
            if conn.msgtype == 'sensor_msgs/msg/Imu':
                for part in ('linear_acceleration', 'angular_velocity'):
                    got = getattr(msg, part)
                    np.testing.assert_array_equal([got.x, got.y, got.z], [exp[part][a] for a in 'xyz'])
                np.testing.assert_array_equal(msg.linear_acceleration_covariance, exp['linear_acceleration_covariance'])
            elif conn.topic == itf.TOPIC_STEER:
                assert msg.angle == exp['angle']
            else:
                for f in ('front_left', 'u', 'roll', 'fz_rear_right'):
                    if f in exp:
                        assert getattr(msg, f) == exp[f]
            assert itf.stamp_ns({'stamp': {'sec': msg.header.stamp.sec, 'nanosec': msg.header.stamp.nanosec}}) == t
            seen += 1
    assert seen == 6 * id_sim.N


def test_identify_from_bag_equals_in_memory(identified, id_sim):
    """The matrices of experiments.design.identify_noise's recipe on the SimResult, exactly."""
    res = in_memory_matrices([id_sim], ('h', 'b'))
    nm = identify(res)
    assert identified.noise.state_names == nm.state_names and identified.noise.sensor_names == nm.sensor_names
    for name in ('Q', 'R', 'S'):
        np.testing.assert_array_equal(getattr(identified.noise, name), getattr(nm, name), err_msg=name)
    assert identified.noise.meta['lambda'] == 0.2
    assert identified.noise.meta['perturbed'] == ['h', 'b']
    for word in ('model error RMS', 'sensor error RMS', 'correlation', 'condition numbers', 'Warnings'):
        assert word in identified.report


def test_replay_equals_in_memory_estimator(replayed, test_sim, config, noise_file):
    """Sim bag -> identified matrices (from a bag) -> replay == Estimator over the SimResult."""
    Y, steer, w = sim_inputs(test_sim, config)
    ests = run_in_memory(config, NoiseMatrices.load(noise_file), Y, steer, w)
    assert replayed.read_error is None
    assert replayed.steps == test_sim.N
    assert_same_estimates(replayed.table, ests)
    np.testing.assert_array_equal(replayed.table['stamp_ns'], np.round(test_sim.t * 1e9))
    assert set(replayed.summary['rms_vs_truth']) >= {'u', 'v', 'p', 'r', 'roll', 'sideslip', 'fz_front_left'}
    rms_v = np.sqrt(np.mean((replayed.table['v'] - test_sim.truth['v']) ** 2))
    assert replayed.summary['rms_vs_truth']['v']['rms'] == pytest.approx(rms_v, rel=1e-12)


def test_replay_output_bag_holds_the_estimator_topics(replayed, test_sim):
    from rosbags.rosbag2 import Reader

    from vehicle_estimator.bags.typestores import writer_typestore
    store = writer_typestore()
    with Reader(replayed.paths['bag']) as r:
        assert {c.topic: c.msgtype for c in r.connections} == {
            t: itf.MESSAGE_TYPES[t] for t in (itf.TOPIC_STATE, itf.TOPIC_PARAMETERS, itf.TOPIC_TYRE_LOADS,
                                              itf.TOPIC_INNOVATIONS)}
        assert r.message_count == 4 * test_sim.N
        u, h, nis = [], [], []
        for conn, t, raw in r.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == itf.TOPIC_STATE:
                u.append(msg.u)
                assert msg.state_names == ['u', 'v', 'p', 'r', 'roll', 'h', 'b'] and len(msg.covariance) == 49
            elif conn.topic == itf.TOPIC_PARAMETERS:
                h.append({p.name: p.value for p in msg.parameters}['h'])
            elif conn.topic == itf.TOPIC_INNOVATIONS:
                nis.append(msg.nis)
    np.testing.assert_array_equal(u, replayed.table['u'])
    np.testing.assert_array_equal(h, replayed.table['h'])
    np.testing.assert_array_equal(nis, replayed.table['nis'])


def test_output_bag_reads_with_the_mcap_library(replayed):
    from mcap.reader import make_reader
    f = replayed.paths['bag'] / 'estimates.mcap'
    with open(f, 'rb') as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 4 * replayed.steps
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        n = sum(1 for _ in reader.iter_messages(log_time_order=True))
    assert n == 4 * replayed.steps


def test_replay_is_bit_identical(test_bag, config, noise_file, replayed, tmp_path):
    again = bags.replay(test_bag, config, tmp_path / 'again', noise=noise_file, plots=False)
    for rel in ('estimates/estimates.mcap', 'estimates/metadata.yaml', 'estimates.csv'):
        assert filecmp.cmp(replayed.out / rel, again.out / rel, shallow=False), rel


def test_pooled_bags_equal_pooled_residuals(id_bag, id_sim, tmp_path):
    other = vss.simulate('noise_identification', seed=2, duration=3.0, perturb={'h': 0.2, 'b': 0.2})
    bag2 = bags.write_sim_bag(other, tmp_path / 'id2')
    got = bags.identify([id_bag, bag2], parameters=('h', 'b'))
    exp = identify(in_memory_matrices([id_sim, other], ('h', 'b')))
    for name in ('Q', 'R', 'S'):
        np.testing.assert_array_equal(getattr(got.noise, name), getattr(exp, name), err_msg=name)
    assert got.noise.meta['seed'] == [1, 2]


def test_identify_five_state_matrices_from_unperturbed_bag(tmp_path):
    sim = vss.simulate('noise_identification', seed=1, duration=3.0)
    bag = bags.write_sim_bag(sim, tmp_path / 'plain')
    assert itf.TOPIC_TRUE_PARAMETERS not in bags.open_bag(bag).topics
    got = bags.identify([bag])
    exp = identify(in_memory_matrices([sim]))
    assert got.noise.state_names == ('u', 'v', 'p', 'r', 'roll')
    np.testing.assert_array_equal(got.noise.Q, exp.Q)
    np.testing.assert_array_equal(got.noise.S, exp.S)


def test_nominal_matrices_from_reference(identified, id_bag, id_sim):
    got = bags.identify([], parameters=('h', 'b'), lambda_mod=0.5, reference=[id_bag])
    exp = nominal(in_memory_matrices([id_sim], ('h', 'b')), 0.5)
    np.testing.assert_array_equal(got.noise.Q, exp.Q)
    np.testing.assert_array_equal(got.noise.R, exp.R)
    assert not got.noise.S.any() and got.noise.kind == 'nominal'


def test_identify_cli_writes_the_file_the_ekf_loads(id_bag, tmp_path, capsys):
    from vehicle_estimator.cli import main
    out = tmp_path / 'noise'
    out.mkdir()
    assert main(['identify', str(id_bag), '--parameters', 'h,b', '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'condition numbers' in text
    f = out / 'ekf_h_b_lambda0.2.yaml'
    nm = NoiseMatrices.load(f)
    assert nm.state_names == ('u', 'v', 'p', 'r', 'roll', 'h', 'b')


def _assert_messages_close(a, b, where, rtol=1e-9, atol=1e-9):
    """Two decoded messages equal field by field: integers, strings and stamps exactly, floats
    to ``rtol``/``atol`` (NaN, the contract's "not measured", equals NaN)."""
    if dataclasses.is_dataclass(a):
        assert type(a).__name__ == type(b).__name__, where
        for f in dataclasses.fields(a):
            _assert_messages_close(getattr(a, f.name), getattr(b, f.name), f'{where}.{f.name}', rtol, atol)
    elif isinstance(a, np.ndarray) and a.dtype.kind == 'f':
        np.testing.assert_allclose(a, b, rtol=rtol, atol=atol, err_msg=where)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_messages_close(x, y, f'{where}[{i}]', rtol, atol)
    elif isinstance(a, float):
        assert math.isclose(a, b, rel_tol=rtol, abs_tol=atol) or (math.isnan(a) and math.isnan(b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


def test_sample_bags_are_regenerable(tmp_path):
    """bags/ holds what `vehicle-estimator make-sample-bags` writes (if this fails after a change
    of the simulator or the bag writer, run that command with --force and commit bags/).

    What is deterministic is compared exactly: the metadata, the topics, types and order of the
    messages, their log times and header stamps (integers: k T of the sample). The values are
    the simulator's compiled floating point, which differs in the last bits between CPUs (fused
    multiply-adds, vector width) and stays within ~1e-12 relative over a run of this stable
    model, so they are compared to 1e-9: far tighter than any change of the model or the inputs."""
    import yaml
    from rosbags.rosbag2 import Reader

    from vehicle_estimator.bags.cli import SAMPLE_BAGS as NAMES
    from vehicle_estimator.bags.cli import make_sample_bags
    from vehicle_estimator.bags.typestores import writer_typestore
    make_sample_bags(tmp_path)
    store = writer_typestore()
    for name, *_ in NAMES:
        committed, fresh = SAMPLE_BAGS / name, tmp_path / name
        assert (yaml.safe_load((committed / 'metadata.yaml').read_text())
                == yaml.safe_load((fresh / 'metadata.yaml').read_text())), name
        with Reader(committed) as ra, Reader(fresh) as rb:
            n = 0
            for (ca, ta, da), (cb, tb, db) in itertools.zip_longest(ra.messages(), rb.messages(), fillvalue=(None,) * 3):
                assert ca is not None and cb is not None, f'{name}: message counts differ'
                assert (ca.topic, ca.msgtype, ta) == (cb.topic, cb.msgtype, tb), (name, n)
                _assert_messages_close(store.deserialize_cdr(da, ca.msgtype), store.deserialize_cdr(db, cb.msgtype),
                                       f'{name}: message {n} on {ca.topic}')
                n += 1
        assert (committed / f'{name}.mcap').stat().st_size < 500_000


def test_sample_identification_bag_gives_the_design_matrices():
    """The committed h,b bag identifies to the matrices experiments.design builds in memory (to
    1e-9: the bag's values were written on whatever CPU made it, see the test above)."""
    got = bags.identify([SAMPLE_BAGS / 'noise_identification_seed1_h_b_lambda0.2'], parameters=('h', 'b'))
    sim = vss.simulate('noise_identification', seed=1, perturb={'h': 0.2, 'b': 0.2})
    exp = identify(in_memory_matrices([sim], ('h', 'b')))
    for a, b in ((got.noise.Q, exp.Q), (got.noise.S, exp.S)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max())


def test_cli_sim_to_bag_then_replay_writes_every_output(tmp_path, noise_file, capsys):
    from vehicle_estimator.cli import main
    bag = tmp_path / 'run'
    assert main(['sim-to-bag', 'step_steer', '--out', str(bag), '--duration', '1.5', '--seed', '3',
                 '--perturb', 'h=0.1', '--start-time', '1765600000']) == 0      # an epoch stamp, as a car logs
    b = bags.open_bag(bag)
    assert itf.TOPIC_TRUE_PARAMETERS in b.topics and bags.read_description(b.custom_data)['perturb'] == {'h': 0.1}
    assert main(['sim-to-bag', 'step_steer', '--out', str(bag)]) == 2          # exists: not overwritten
    assert 'exists already' in capsys.readouterr().err
    out = tmp_path / 'out'
    assert main(['replay', str(bag), '--config', 'config/estimator.yaml', '--noise', str(noise_file),
                 '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'RMS error' in text and 'real-time factor' in text
    for f in ('estimates/metadata.yaml', 'estimates/estimates.mcap', 'estimates.csv', 'summary.yaml',
              'states.png', 'parameters.png', 'tyre_loads.png', 'innovations.png'):
        assert (out / f).is_file(), f
    header = (out / 'estimates.csv').read_text().splitlines()[0].split(',')
    for c in ('t', 'stamp_ns', 'u', 'sideslip_std', 'h', 'b_std', 'fz_rear_right_std', 'innov_ay_rear',
              'true_u', 'true_h', 'true_fz_front_left'):
        assert c in header, c
    rows = np.loadtxt(out / 'estimates.csv', delimiter=',', skiprows=1, usecols=(0, 1), dtype=np.float64)
    # t counts from the first step, so that '%.10g' keeps sub-millisecond steps of epoch stamps
    assert rows[0, 0] == 0.0 and np.allclose(np.diff(rows[:, 0]), 0.02, rtol=0, atol=1e-9)
    import yaml
    s = yaml.safe_load((out / 'summary.yaml').read_text())
    assert s['steps']['first_stamp_ns'] == 1_765_600_000_000_000_000 and 'h' in s['rms_vs_truth']
    assert main(['bag-info', str(bag), '--fields']) == 0
    assert 'parameters[i].value' in capsys.readouterr().out


@pytest.mark.parametrize('max_points', [50, 7])
def test_long_logs_keep_only_the_plotted_rows(test_bag, config, noise_file, replayed, tmp_path, monkeypatch,
                                              max_points):
    """keep_table=False (the CLI): the CSV has every step, memory only the rows plotted (every
    k-th step, at most MAX_POINTS rows, however many steps come)."""
    from vehicle_estimator.bags import plots
    monkeypatch.setattr(plots, 'MAX_POINTS', max_points)
    res = bags.replay(test_bag, config, tmp_path / 'o', noise=noise_file, plots=False, keep_table=False)
    n = replayed.steps
    kept = len(res.table['u'])
    assert max_points // 2 <= kept <= max_points
    stride = int(np.diff(res.table['stamp_ns'][:2])[0] // 20_000_000)
    np.testing.assert_array_equal(res.table['u'], replayed.table['u'][::stride])
    assert (res.out / 'estimates.csv').read_text().count('\n') == n + 1
    for k, v in replayed.summary['rms_vs_truth'].items():
        assert res.summary['rms_vs_truth'][k]['rms'] == pytest.approx(v['rms'], rel=1e-12)
        assert res.summary['rms_vs_truth'][k]['samples'] == v['samples']


def test_identify_through_a_mapping_with_truth(id_bag, identified):
    """A mapping that names every channel (truth included) gives what the default topics give."""
    from vehicle_estimator.bags.mapping import from_dict
    sensors = {n: {'topic': c.topic, 'field': c.field} for n, c in itf.SENSOR_CHANNELS.items()}
    truth = {k: {'topic': itf.TOPIC_GROUND_TRUTH, 'field': k} for k in ('u', 'v', 'p', 'r', 'roll')}
    m = from_dict({'sensors': sensors, 'truth': truth, 'true_parameters': itf.TOPIC_TRUE_PARAMETERS,
                   'inputs': {'steer': {'topic': itf.TOPIC_STEER, 'field': 'angle'},
                              'w': {'front_left': {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'front_left'},
                                    'front_right': {'topic': itf.TOPIC_WHEEL_SPEEDS, 'field': 'front_right'}}}})
    got = bags.identify([id_bag], parameters=('h', 'b'), mapping=m)
    for name in ('Q', 'R', 'S'):
        np.testing.assert_array_equal(getattr(got.noise, name), getattr(identified.noise, name))


def test_gated_replay_reports_the_gate(test_bag, noise_file, tmp_path):
    from rosbags.rosbag2 import Reader
    from scipy.stats import chi2

    from vehicle_estimator.bags.typestores import writer_typestore

    from .helpers import config_dict
    raw = config_dict()
    raw['filter'] = dict(raw['filter'], gate_probability=0.9999)
    res = bags.replay(test_bag, raw, tmp_path / 'o', noise=noise_file, plots=False)
    store = writer_typestore()
    with Reader(res.paths['bag']) as r:
        conn = [c for c in r.connections if c.topic == itf.TOPIC_INNOVATIONS]
        gates = {s.gate for _, _, d in r.messages(connections=conn) for s in store.deserialize_cdr(d, conn[0].msgtype).sensors}
    assert gates == {float(chi2.ppf(0.9999, 1))}


def test_cli_compile_runs_every_compiled_path_and_cleans_up(capsys, tmp_path, monkeypatch):
    import tempfile

    from vehicle_estimator.cli import main
    from vehicle_estimator.model import native
    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))
    assert main(['compile']) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith('compiled paths ready in '), out
    expected = 'native code' if shutil.which(native.compiler()[0]) else 'tape interpreter'
    assert out[0].endswith(f'Jacobians by forward mode, {expected}'), out
    assert list(tmp_path.iterdir()) == []                # its bag and replay outputs are gone
    assert main(['compile', '--config', str(tmp_path / 'missing.yaml')]) == 2


def test_identify_forms_the_model_errors_of_the_filter_s_propagation(id_bag, identified):
    """The default is the configuration's rk4/interval; the paper's Euler step gives other
    (larger) model errors, and a file records which it is."""
    assert identified.noise.propagation == 'rk4/interval'
    euler = bags.identify([id_bag], parameters=('h', 'b'), propagation='euler/held')
    assert euler.noise.propagation == 'euler/held'
    assert np.all(np.diag(euler.noise.Q)[1:4] > 2 * np.diag(identified.noise.Q)[1:4])     # v, p, r
    np.testing.assert_array_equal(euler.noise.R, identified.noise.R)                      # the same v_k
    with pytest.raises(bags.IdentifyError, match="propagation 'rk5/held'.*discretisation must be one of"):
        bags.identify([id_bag], propagation='rk5/held')


def test_linear_baseline_on_the_same_timeline(tmp_path):
    """replay(baseline='linear'): the speed-scheduled linear KF beside the EKF on the same steps,
    with its RMS errors; on the CoG scenario (random steer, 15 s) the EKF's sideslip is better."""
    from .helpers import config_dict
    sim = vss.simulate('cog_identification', seed=101, duration=15.0)
    bag = bags.write_sim_bag(sim, tmp_path / 'bag')
    ref = bags.write_sim_bag(vss.simulate('noise_identification', seed=1), tmp_path / 'ref')
    raw = config_dict()
    raw['adapt'] = {}
    raw.pop('noise')
    bags.identify([ref], sensors=('ax_front', 'ay_front', 'ax_rear', 'ay_rear')).noise.save(tmp_path / 'n.yaml')
    res = bags.replay(bag, raw, tmp_path / 'out', noise=str(tmp_path / 'n.yaml'), plots=False, baseline='linear')
    tab, rms = res.table, res.summary['rms_vs_truth']
    for k in ('linear_v', 'linear_r', 'linear_sideslip', 'linear_sideslip_cog'):
        assert k in tab and np.isfinite(tab[k]).all(), k
    header = (res.out / 'estimates.csv').read_text().splitlines()[0].split(',')
    assert 'linear_sideslip' in header and 'sideslip_ref' in header and 'sideslip_cog' in header
    assert rms['sideslip']['samples'] == rms['linear_sideslip']['samples'] == res.steps
    assert rms['sideslip']['rms'] < rms['linear_sideslip']['rms'], (rms['sideslip'], rms['linear_sideslip'])
    with pytest.raises(bags.BagError, match="baseline 'kalman'"):
        bags.replay(bag, raw, tmp_path / 'o2', noise=str(tmp_path / 'n.yaml'), plots=False, baseline='kalman')
