"""The batch CDR codec and the MCAP reader/writer against rosbags and the mcap library."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vehicle_estimator import interface as itf
from vehicle_estimator.bags import cdr, mcapio
from vehicle_estimator.bags.bagfile import OutputBag, open_bag
from vehicle_estimator.bags.typestores import estimator_msg_texts, reader_typestore, writer_typestore

from .helpers import assert_reader_matches_rosbags


@pytest.fixture(scope='module')
def store():
    return writer_typestore()


def _raw(store, typ, d, little=True):
    return bytes(store.serialize_cdr(cdr.to_rosbags(store, typ, d), typ, little_endian=little))


def test_estimator_msgs_from_the_source_tree_equal_the_installed_ones():
    from pathlib import Path
    src = Path(__file__).resolve().parents[2] / 'src' / 'estimator_msgs' / 'msg'
    assert estimator_msg_texts() == {f'estimator_msgs/msg/{p.stem}': p.read_text() for p in sorted(src.glob('*.msg'))}


def test_encoder_equals_rosbags_for_every_contract_message(store, test_sim, replayed):
    msgs = [itf.sim_sample_messages(test_sim, k, k * 20_000_000, {'ax_front': 2.56}) for k in range(40)]
    for topic in msgs[0]:
        typ = itf.MESSAGE_TYPES[topic]
        ds = [m[topic] for m in msgs]
        enc = cdr.BatchEncoder(store, typ, ds[0])
        assert enc.encode_bytes(ds) == [_raw(store, typ, d) for d in ds], topic


def test_encoder_falls_back_for_messages_unlike_the_template(store):
    typ = 'estimator_msgs/msg/EstimatedParameters'
    mk = lambda names, v: itf.true_parameters_message(7, {n: v for n in names})  # noqa: E731
    ds = [mk(['h', 'b'], 1.0), mk(['h', 'b'], 2.0), mk(['hf'], 3.0), mk(['h', 'b', 'c'], -0.0), mk(['b', 'h'], math.nan)]
    enc = cdr.BatchEncoder(store, typ, ds[0])
    rows, own = enc.encode(ds)
    assert sorted(own) == [2, 3, 4]
    assert enc.encode_bytes(ds) == [_raw(store, typ, d) for d in ds]


def test_special_floats_survive(store):
    typ = 'estimator_msgs/msg/TyreLoads'
    vals = (math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308, 1.0, 2.0)
    d = {'header': itf.header(3), **dict(zip(('front_left', 'front_right', 'rear_left', 'rear_right',
                                              'front_left_std', 'front_right_std', 'rear_left_std',
                                              'rear_right_std'), vals))}
    raw = cdr.BatchEncoder(store, typ, d).encode_bytes([d, d])
    assert raw[0] == _raw(store, typ, d)
    fields = ['front_left', 'front_right', 'rear_left', 'rear_right', 'front_left_std', 'front_right_std']
    v, st, ok = cdr.BatchDecoder(store, typ, fields, with_stamp=True).decode(raw)
    assert ok.all() and (st == 3).all()
    np.testing.assert_array_equal(v[0], np.array(vals[:6]))
    assert np.signbit(v[0, 3])


def _joint_states(store, n):
    """JointState with varying array lengths and names: several byte layouts on one topic."""
    JS = store.types['sensor_msgs/msg/JointState']
    H, Tm = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    rng = np.random.default_rng(5)
    out = []
    for i in range(n):
        k = int(rng.integers(1, 4))
        names = [f'j{int(x)}' * int(rng.integers(1, 3)) for x in rng.integers(0, 9, k)]
        out.append(JS(H(Tm(i, 7 * i), 'f' * int(rng.integers(0, 4))), names, rng.normal(size=k),
                      rng.normal(size=int(rng.integers(0, 4))), rng.normal(size=k)))
    return out


@pytest.mark.parametrize('little', [True, False])
def test_decoder_equals_rosbags_on_varying_layouts(store, little):
    msgs = _joint_states(store, 300)
    raws = [bytes(store.serialize_cdr(m, 'sensor_msgs/msg/JointState', little_endian=little)) for m in msgs]
    paths = ['position.0', 'position[2]', 'velocity.0', 'effort.1', 'header.stamp.nanosec']
    dec = cdr.BatchDecoder(store, 'sensor_msgs/msg/JointState', paths, with_stamp=True)
    v, st, ok = dec.decode(raws)
    assert ok.all()
    for i, m in enumerate(msgs):
        exp = [m.position[0], m.position[2] if len(m.position) > 2 else math.nan,
               m.velocity[0] if len(m.velocity) else math.nan, m.effort[1] if len(m.effort) > 1 else math.nan,
               m.header.stamp.nanosec]
        np.testing.assert_array_equal(v[i], exp)
        assert st[i] == m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def test_decoder_selects_sequence_elements_by_name(store):
    """parameters[h].value finds h wherever it is in the list, also when names of equal length
    swap places (the layout check compares the key strings)."""
    typ = 'estimator_msgs/msg/EstimatedParameters'
    orders = [['h', 'b'], ['b', 'h'], ['h', 'b', 'c'], ['b']]
    ds = [itf.true_parameters_message(i, {n: 10 * i + j for j, n in enumerate(orders[i % 4])}) for i in range(20)]
    raws = [_raw(store, typ, d) for d in ds]
    v, _, ok = cdr.BatchDecoder(store, typ, ['parameters[h].value', 'parameters[b].value']).decode(raws)
    for i, d in enumerate(ds):
        vals = {p['name']: p['value'] for p in d['parameters']}
        np.testing.assert_array_equal(v[i], [vals.get('h', math.nan), vals.get('b', math.nan)])


def test_undecodable_messages_are_counted(store):
    typ = 'estimator_msgs/msg/SteeringAngle'
    good = _raw(store, typ, {'header': itf.header(5), 'angle': 0.1})
    raws = [good, good[:10], b'\x00\x07\x00\x00' + good[4:], good]
    dec = cdr.BatchDecoder(store, typ, ['angle'])
    v, _, ok = dec.decode(raws)
    assert ok.tolist() == [True, False, False, True] and len(dec.failed) == 2
    with pytest.raises(Exception, match='none of its'):
        d2 = cdr.BatchDecoder(store, typ, ['angle'])
        d2.decode([good[:10]])
        cdr.raise_if_all_failed(d2, '/s', 1)


def test_list_fields(store):
    f = cdr.list_fields(store, 'estimator_msgs/msg/Innovations')
    assert 'sensors[i].innovation' in f and 'dof' in f and 'header.stamp.sec' in f


def test_reader_typestore_from_embedded_definitions_only(id_bag):
    bag = open_bag(id_bag)
    schemas = [(t.type, t.schema_encoding, t.schema) for t in bag.topics.values()]
    st, origin = reader_typestore(schemas, fallback=False)
    assert origin['estimator_msgs/msg/WheelSpeeds'] == 'bag' and 'sensor_msgs/msg/Imu' in st.fielddefs
    assert 'nav_msgs/msg/Odometry' not in st.fielddefs


def test_writer_rows_and_single_messages_read_back_everywhere(tmp_path, store):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    typ = 'estimator_msgs/msg/SteeringAngle'
    enc = cdr.BatchEncoder(store, typ, {'header': itf.header(0), 'angle': 0.0})
    stamps = np.arange(5000, dtype=np.int64) * 10_000_000
    rows, _ = enc.encode([{'header': itf.header(int(t)), 'angle': float(i)} for i, t in enumerate(stamps)])
    with OutputBag(tmp_path / 'b', {'/a': typ, '/b': typ}, store, chunk_size=4096, custom_data={'k': 'v'}) as ob:
        ob.write_rows(['/a', '/b'], stamps, [rows, rows])
        ob.write('/a', int(stamps[-1]) + 1, rows[0].tobytes())
    with Reader(tmp_path / 'b') as r:
        n = sum(1 for _ in r.messages())
        assert n == 10001 and r.message_count == 10001
    with open(tmp_path / 'b' / 'b.mcap', 'rb') as fh:
        reader = make_reader(fh, validate_crcs=True)
        assert len(reader.get_summary().chunk_indexes) > 10
        assert sum(1 for _ in reader.iter_messages()) == 10001
    bag = open_bag(tmp_path / 'b')
    assert bag.custom_data == {'k': 'v'} and bag.topics['/a'].count == 5001
    res = bag.read(['/b'])
    assert res.topics['/b'].datas == [rows[i].tobytes() for i in range(5000)]
    assert (res.topics['/b'].log_times == stamps).all()


def test_bare_mcap_file_and_rosbags_written_bag(tmp_path, store):
    """A bag written by rosbags' own Writer (1 MiB chunks, no CRC) and its .mcap on its own."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    typ = 'estimator_msgs/msg/SteeringAngle'
    w = Writer(tmp_path / 'rb', version=8, storage_plugin=StoragePlugin.MCAP)
    w.set_custom_data('vehicle_estimator', 'seed: 4\n')
    with w:
        c = w.add_connection('/vehicle/steer', typ, typestore=store)
        for i in range(100):
            w.write(c, i, _raw(store, typ, {'header': itf.header(i), 'angle': i / 10}))
    for path in (tmp_path / 'rb', tmp_path / 'rb' / 'rb.mcap'):
        bag = open_bag(path)
        assert bag.custom_data == {'vehicle_estimator': 'seed: 4\n'}
        tm = bag.read(['/vehicle/steer']).topics['/vehicle/steer']
        v, st, ok = cdr.BatchDecoder(bag.typestore, typ, ['angle'], True).decode(tm.datas)
        np.testing.assert_array_equal(v[:, 0], np.arange(100) / 10)


def test_chunks_without_wanted_channels_are_skipped(tmp_path, store):
    typ = 'estimator_msgs/msg/SteeringAngle'
    enc = cdr.BatchEncoder(store, typ, {'header': itf.header(0), 'angle': 0.0})
    rows, _ = enc.encode([{'header': itf.header(i), 'angle': 1.0} for i in range(2000)])
    with OutputBag(tmp_path / 's', {'/big': typ, '/small': typ}, store, chunk_size=8192) as ob:
        ob.write_rows(['/big'], np.arange(2000), [rows])
        ob.write_rows(['/small'], np.arange(2000, 2010), [rows[:10]])
    r = mcapio.McapReader(tmp_path / 's' / 's.mcap')
    assert r.has_summary and len(r.chunk_channels) > 5
    res = r.scan(wanted_topics=['/small'])
    assert [len(v) for v in res.times.values()] == [10] and res.messages < 100   # only the last chunk read


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap-file-compressed'])
def test_other_rosbag2_storages(tmp_path, store, storage):
    """sqlite3 bags (read through rosbags) and MCAP bags compressed as a whole file (.mcap.zstd)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    typ = 'estimator_msgs/msg/SteeringAngle'
    w = Writer(tmp_path / 'b', version=8,
               storage_plugin=StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP)
    if storage != 'sqlite3':
        w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    with w:
        c = w.add_connection('/vehicle/steer', typ, typestore=store)
        for i in range(50):
            w.write(c, i * 1000, _raw(store, typ, {'header': itf.header(i * 1000), 'angle': i / 4}))
    bag = open_bag(tmp_path / 'b')
    assert bag.topics['/vehicle/steer'].count == 50
    got = []
    bag.read(['/vehicle/steer'], sink=lambda b: got.extend(b['/vehicle/steer'].datas))
    v, st, ok = cdr.BatchDecoder(bag.typestore, typ, ['angle'], True).decode(got)
    np.testing.assert_array_equal(v[:, 0], np.arange(50) / 4)
    np.testing.assert_array_equal(st, np.arange(50) * 1000)


def test_estimator_typestore_defines_what_the_jazzy_store_defines():
    """The replay's small type store gives the same embedded schemas, type hashes and bytes."""
    from vehicle_estimator import interface as itf
    from vehicle_estimator.bags.typestores import estimator_typestore, msgdef_of, writer_typestore
    small, full = estimator_typestore(), writer_typestore()
    names = [n for n in small.fielddefs if n.startswith(('estimator_msgs/', 'std_msgs/', 'builtin_interfaces/'))]
    assert 'std_msgs/msg/Header' in names and len(names) > 8
    for name in names:
        assert small.fielddefs[name] == full.fielddefs[name], name
        assert msgdef_of(name, small) == msgdef_of(name, full), name
    msg = itf.true_parameters_message(1_500_000_123, {'h': 0.5, 'b': 1.25})
    from vehicle_estimator.bags.cdr import to_rosbags
    t = itf.MESSAGE_TYPES[itf.TOPIC_TRUE_PARAMETERS]
    assert bytes(small.serialize_cdr(to_rosbags(small, t, msg), t)) == bytes(full.serialize_cdr(to_rosbags(full, t, msg), t))


def test_compiled_csv_formatting_is_pythons():
    """The compiled '%.10g' / '%d' rows are Python's bytes: random magnitudes, round-half-even
    ties at the tenth digit and their neighbours, edge values; out-of-range values decline."""
    from vehicle_estimator.bags._csv import format_rows, format_values
    from vehicle_estimator.bags.replay import _csv_lines
    rng = np.random.default_rng(5)
    edge = [0.0, -0.0, np.nan, np.inf, -np.inf, 0.5, 123456789.5, 1234567890.5, 1234567891.5, 9999999999.5,
            9999999999.4, 1e-4, 1e-5, 9.9999999995e-5, 1e-13, 9.999999999e9, 999999999.95, 0.1, 2.5, -7.25e-7]
    ties = []
    for _ in range(5000):
        v = (int(rng.integers(10 ** 9, 10 ** 10)) + 0.5) * 10.0 ** int(rng.integers(-13, 10) - 9)
        ties += [v, np.nextafter(v, 0), np.nextafter(v, np.inf)]
    x = np.concatenate([edge, ties, rng.standard_normal(30000) * 10.0 ** rng.integers(-15, 12, 30000),
                        np.frombuffer(rng.bytes(8 * 5000), np.float64)])
    got = format_values(x)
    assert sum(g is None for g in got) < len(x) / 4
    for v, g in zip(x.tolist(), got):
        assert g is None or g == '%.10g' % v, v
        assert g is not None or not (1e-13 <= abs(v) < 1e10)
    A = rng.standard_normal((500, 12)) * 10.0 ** rng.integers(-6, 6, (500, 12))
    is_int = np.zeros(12, bool)
    is_int[[1, 2, 9]] = True
    A[:, is_int] = np.round(A[:, is_int] * 100)
    stamps = 1_700_000_000_123_456_789 + np.arange(500, dtype=np.int64) * 20_000_001
    fmt = ','.join('%d' if i else '%.10g' for i in is_int) + '\n'
    rows = A.tolist()
    for r, s in zip(rows, stamps.tolist()):
        r[1] = s
    ref = ''.join(fmt % tuple(r) for r in rows).encode()
    assert format_rows(A, is_int, 1, stamps) == ref
    A[7, 4] = 3e15                                    # beyond the compiled range: Python formats the block
    rows[7][4] = 3e15
    ref = ''.join(fmt % tuple(r) for r in rows).encode()
    assert format_rows(A, is_int, 1, stamps) is None and _csv_lines(A, is_int, fmt, stamps) == ref


SAMPLE_BAGS = sorted(p for p in (Path(__file__).resolve().parents[2] / 'bags').iterdir() if p.is_dir())


@pytest.mark.parametrize('path', SAMPLE_BAGS, ids=lambda p: p.name)
def test_sample_bags_read_and_decode_as_rosbags_does(path):
    types = assert_reader_matches_rosbags(path)
    assert 'estimator_msgs/msg/WheelSpeeds' in types


def test_test_and_output_bags_read_and_decode_as_rosbags_does(test_bag, replayed):
    types = assert_reader_matches_rosbags(test_bag) | assert_reader_matches_rosbags(replayed.out / 'estimates')
    assert {'estimator_msgs/msg/VehicleState', 'estimator_msgs/msg/Innovations', 'estimator_msgs/msg/TyreLoads',
            'estimator_msgs/msg/EstimatedParameters', 'sensor_msgs/msg/Imu'} <= types
