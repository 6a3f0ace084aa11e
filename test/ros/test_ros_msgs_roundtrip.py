"""estimator_msgs as installed into the venv by `make setup`: import, serialisation round trips
through rclpy and through rosbags (types registered from the .msg text) in both directions,
identical type hashes, and a bag written and read back with embedded definitions."""
import json
import pathlib
import sys

import pytest

import estimator_msgs_samples as samples

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]


def _all_classes():
    """(ros type name, rclpy class) of every message and service part."""
    out = [(f'estimator_msgs/msg/{name}', samples.message_class(name)) for name in samples.MESSAGE_NAMES]
    for name in samples.SERVICE_NAMES:
        srv = samples.service_class(name)
        out.append((f'estimator_msgs/srv/{name}_Request', srv.Request))
        out.append((f'estimator_msgs/srv/{name}_Response', srv.Response))
    return out


def _samples_of(cls, seed=0, count=4):
    import random

    rng = random.Random(f'{cls.__name__}-{seed}')
    return [samples.make_sample(cls, rng, special=(i == 0)) for i in range(count)]


@pytest.fixture(scope='module')
def typestore():
    return samples.rosbags_typestore()


def test_installed_into_the_venv():
    import estimator_msgs
    import estimator_msgs.msg
    import estimator_msgs.srv

    location = pathlib.Path(estimator_msgs.__file__).resolve()
    assert location.is_relative_to(pathlib.Path(sys.prefix).resolve()), location
    for name in samples.MESSAGE_NAMES:
        assert hasattr(estimator_msgs.msg, name), name
    assert hasattr(estimator_msgs.srv, 'SetAdaptation')


def test_installed_definitions_match_the_source():
    """A stale install (make setup not re-run after a .msg edit) fails here."""
    installed = samples.msg_texts(samples.installed_share_dir())
    source = samples.msg_texts(samples.SOURCE_DIR)
    assert installed == source
    extra = {p.name for p in (samples.SOURCE_DIR / 'msg').glob('*.msg')} - {
        f'{n}.msg' for n in samples.MESSAGE_NAMES}
    assert not extra, f'messages not covered by the tests: {extra}'


def test_documented_fields():
    """The field lists the nodes and the README rely on."""
    f = lambda name: list(samples.message_class(name).get_fields_and_field_types())  # noqa: E731
    assert f('SteeringAngle') == ['header', 'angle']
    assert f('WheelSpeeds') == ['header', 'front_left', 'front_right', 'rear_left', 'rear_right']
    state = ['u', 'v', 'p', 'r', 'roll', 'sideslip']
    assert f('VehicleState') == (['header'] + state + [s + '_std' for s in state]
                                 + ['covariance', 'state_names', 'pitch', 'heave', 'fz_front_left',
                                    'fz_front_right', 'fz_rear_left', 'fz_rear_right'])
    assert f('EstimatedParameter') == ['name', 'value', 'std', 'lower', 'upper']
    assert f('EstimatedParameters') == ['header', 'parameters', 'adapting']
    wheels = ['front_left', 'front_right', 'rear_left', 'rear_right']
    assert f('TyreLoads') == ['header'] + wheels + [w + '_std' for w in wheels]
    assert f('Innovation') == ['sensor', 'measured', 'predicted', 'innovation', 'std', 'accepted',
                               'nis', 'gate']
    assert f('Innovations') == ['header', 'sensors', 'nis', 'dof']
    srv = samples.service_class('SetAdaptation')
    assert list(srv.Request.get_fields_and_field_types()) == ['enable']
    assert list(srv.Response.get_fields_and_field_types()) == ['success', 'message']


@pytest.mark.parametrize('typename,cls', _all_classes(), ids=lambda x: x if isinstance(x, str) else '')
def test_rclpy_roundtrip(typename, cls):
    from rclpy.serialization import deserialize_message, serialize_message

    for msg in _samples_of(cls):
        back = deserialize_message(serialize_message(msg), cls)
        assert samples.to_plain(back) == samples.to_plain(msg)


@pytest.mark.parametrize('typename,cls', _all_classes(), ids=lambda x: x if isinstance(x, str) else '')
def test_rclpy_and_rosbags_cdr_agree(typename, cls, typestore):
    """rclpy bytes decode with rosbags, and rosbags bytes decode with rclpy, to equal messages
    (the bytes themselves may differ in padding after strings)."""
    from rclpy.serialization import deserialize_message, serialize_message

    for msg in _samples_of(cls, seed=1):
        expected = samples.to_plain(msg)
        # rclpy -> rosbags
        decoded = typestore.deserialize_cdr(serialize_message(msg), typename)
        assert samples.to_plain(decoded) == expected
        # rosbags -> rclpy
        data = typestore.serialize_cdr(samples.to_rosbags(msg, typestore), typename)
        assert samples.to_plain(deserialize_message(bytes(data), cls)) == expected


def test_type_hashes_agree(typestore):
    """rosbags computes the same RIHS01 type hashes as rosidl did at build time, so bags written
    with rosbags carry the hashes live nodes use."""
    share = samples.installed_share_dir()
    checked = 0
    for folder in ('msg', 'srv'):
        for path in sorted((share / folder).glob('*.json')):
            hashes = {h['type_name']: h['hash_string'] for h in json.loads(path.read_text())['type_hashes']}
            names = [f'estimator_msgs/{folder}/{path.stem}']
            if folder == 'srv':
                names = [f'{names[0]}_Request', f'{names[0]}_Response']
            for name in names:
                assert typestore.hash_rihs01(name) == hashes[name], name
                checked += 1
    assert checked == len(samples.MESSAGE_NAMES) + 2 * len(samples.SERVICE_NAMES)


def test_mcap_bag_with_embedded_definitions(tmp_path, typestore):
    """Every message type written to a rosbag2 MCAP bag (Jazzy, version 8) reads back through
    rosbags with a typestore that never registered estimator_msgs (definitions from the file)."""
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / 'bag'
    written = {}
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        for name in samples.MESSAGE_NAMES:
            typename = f'estimator_msgs/msg/{name}'
            conn = writer.add_connection(f'/test/{name}', typename, typestore=typestore)
            written[f'/test/{name}'] = msgs = samples.samples(name, seed=2)
            for i, msg in enumerate(msgs):
                writer.write(conn, 1_000_000_000 + i, serialize_message(msg))
    assert 'version: 8' in (bag / 'metadata.yaml').read_text()

    read = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            read.setdefault(conn.topic, []).append(samples.to_plain(reader.deserialize(raw, conn.msgtype)))
    assert read == {topic: [samples.to_plain(m) for m in msgs] for topic, msgs in written.items()}
