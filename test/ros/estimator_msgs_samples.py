"""Shared helpers of the ROS tests: deterministic sample messages and NaN-aware comparison.

Used by the test modules and by the peer subprocess (ros_pubsub_peer.py), so both sides build the
same samples from the same seed. Nothing here imports rclpy at import time (test/test_import.py
checks that the core runs without it).
"""
import array
import dataclasses
import importlib
import math
import pathlib
import random
import struct
import sys

PACKAGE = 'estimator_msgs'
MESSAGE_NAMES = (
    'SteeringAngle',
    'WheelSpeeds',
    'VehicleState',
    'EstimatedParameter',
    'EstimatedParameters',
    'TyreLoads',
    'Innovation',
    'Innovations',
)
SERVICE_NAMES = ('SetAdaptation',)
REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
SOURCE_DIR = REPO_ROOT / 'src' / PACKAGE

# Float values that must survive every serialisation path bit for bit.
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308)


def installed_share_dir():
    """share/estimator_msgs of the venv the running interpreter belongs to."""
    return pathlib.Path(sys.prefix) / 'share' / PACKAGE


def message_class(name):
    return getattr(importlib.import_module(f'{PACKAGE}.msg'), name)


def service_class(name):
    return getattr(importlib.import_module(f'{PACKAGE}.srv'), name)


def _import_type(rclpy_type):
    # 'estimator_msgs/EstimatedParameter' -> the class
    pkg, name = rclpy_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _parse_type(rclpy_type):
    """('sequence'|'scalar', element type) for an rclpy field type string."""
    if rclpy_type.startswith('sequence<'):
        return 'sequence', rclpy_type[len('sequence<'):-1]
    return 'scalar', rclpy_type


def _scalar(elem, rng, special):
    if elem in ('double', 'float'):
        return rng.choice(SPECIAL_FLOATS) if special else rng.uniform(-1e4, 1e4)
    if elem == 'boolean':
        return rng.random() < 0.5
    if elem == 'int32':
        return rng.randint(-2**31, 2**31 - 1) if special else rng.randint(-1000, 1000)
    if elem == 'uint32':
        return rng.randint(0, 2**32 - 1) if special else rng.randint(0, 10**9 - 1)
    if elem == 'string':
        if special:
            return rng.choice(['', 'ä°/\\ "quoted" \t', 'x' * 300])
        return rng.choice(['a', 'b_front', 'accel_rear_y', 'Iz']) + str(rng.randint(0, 99))
    if '/' in elem:
        return make_sample(_import_type(elem), rng, special)
    raise NotImplementedError(f'no sample rule for field type {elem!r}')


def make_sample(cls, rng, special=False):
    """An instance of the rclpy message class cls with every field set from rng.

    special=True draws floats from SPECIAL_FLOATS (NaN, inf, -0.0, subnormal, max) and strings
    from awkward ones (empty, non-ASCII, long).
    """
    msg = cls()
    for field, rclpy_type in cls.get_fields_and_field_types().items():
        kind, elem = _parse_type(rclpy_type)
        if kind == 'sequence':
            n = rng.randint(0, 6)
            if field == 'covariance':
                k = rng.randint(0, 4)
                n = k * k
            value = [_scalar(elem, rng, special) for _ in range(n)]
        elif elem == 'builtin_interfaces/Time':
            value = _import_type(elem)(sec=rng.randint(0, 2**31 - 1), nanosec=rng.randint(0, 999_999_999))
        else:
            value = _scalar(elem, rng, special)
        setattr(msg, field, value)
    return msg


def samples(name, seed, count=4):
    """Deterministic samples of message `name`: the first is a 'special' one (NaN, inf, ...)."""
    rng = random.Random(f'{name}-{seed}')
    cls = message_class(name)
    return [make_sample(cls, rng, special=(i == 0)) for i in range(count)]


def to_plain(msg):
    """A comparable tree (dicts, lists, floats as bit patterns) of an rclpy or rosbags message."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if dataclasses.is_dataclass(msg):
        return {f.name: to_plain(getattr(msg, f.name)) for f in dataclasses.fields(msg)
                if not f.name.startswith('__')}
    if isinstance(msg, (list, tuple, array.array)) or type(msg).__name__ == 'ndarray':
        return [to_plain(x) for x in list(msg)]
    if isinstance(msg, bool) or type(msg).__name__ == 'bool_':
        return bool(msg)
    if isinstance(msg, float) or type(msg).__name__.startswith('float'):
        return ('f64', struct.pack('<d', float(msg)).hex())
    if type(msg).__name__.startswith(('int', 'uint')):
        return int(msg)
    return msg


def to_rosbags(msg, typestore):
    """Convert an rclpy message into the matching rosbags message of typestore."""
    import numpy as np

    cls = type(msg)
    pkg, kind = cls.__module__.split('.')[:2]  # 'estimator_msgs.msg._vehicle_state'
    rclpy_name = f'{pkg}/{kind}/{cls.__name__}'
    out_cls = typestore.types[rclpy_name]
    kwargs = {}
    for field, rclpy_type in cls.get_fields_and_field_types().items():
        kind, elem = _parse_type(rclpy_type)
        value = getattr(msg, field)
        if kind == 'sequence':
            if elem in ('double', 'float'):
                value = np.array(list(value), dtype=np.float64 if elem == 'double' else np.float32)
            elif elem in ('int32', 'uint32', 'boolean'):
                value = np.array(list(value), dtype={'int32': np.int32, 'uint32': np.uint32,
                                                     'boolean': np.bool_}[elem])
            elif '/' in elem:
                value = [to_rosbags(x, typestore) for x in value]
            else:
                value = list(value)
        elif '/' in elem:
            value = to_rosbags(value, typestore)
        kwargs[field] = value
    return out_cls(**kwargs)


def msg_texts(directory):
    """{ros type name: .msg text} for every message and service part of estimator_msgs in directory
    (a share/estimator_msgs or the source folder); services are split into _Request/_Response."""
    directory = pathlib.Path(directory)
    texts = {}
    for name in MESSAGE_NAMES:
        texts[f'{PACKAGE}/msg/{name}'] = (directory / 'msg' / f'{name}.msg').read_text()
    for name in SERVICE_NAMES:
        text = (directory / 'srv' / f'{name}.srv').read_text()
        lines = text.splitlines()
        sep = [i for i, line in enumerate(lines) if line.strip() == '---']
        assert len(sep) == 1, f'{name}.srv: expected one --- separator'
        texts[f'{PACKAGE}/srv/{name}_Request'] = '\n'.join(lines[:sep[0]]) + '\n'
        texts[f'{PACKAGE}/srv/{name}_Response'] = '\n'.join(lines[sep[0] + 1:]) + '\n'
    return texts


def rosbags_typestore(directory=None):
    """A ROS 2 Jazzy rosbags typestore with estimator_msgs registered from its .msg/.srv text."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for typename, text in msg_texts(directory or installed_share_dir()).items():
        parsed = get_types_from_msg(text, typename)
        # rosbags files a 'pkg/srv/Name' under 'pkg/srv/msg/Name': put it back where rosidl has it
        types.update({name.replace('/srv/msg/', '/srv/'): fields for name, fields in parsed.items()})
    store.register(types)
    return store
