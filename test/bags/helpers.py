"""Helpers of the bag tests: in-memory reference pipeline, a vendor log with foreign types, bag
surgery (duplicates, loops)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from vehicle_estimator import config as C
from vehicle_estimator import interface as itf
from vehicle_estimator.estimator import Estimator

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'estimator.yaml'
MAPPING_EXAMPLE = REPO / 'config' / 'mapping_example.yaml'
SAMPLE_BAGS = REPO / 'bags'

#: Types of the vendor log, not installed anywhere: the replay can only know them from the bag.
VENDOR_MSGS = {
    'vendor_msgs/msg/SteeringReport': (
        'std_msgs/Header header\n'
        'float32 steering_wheel_angle  # deg, positive clockwise\n'
        'float32 steering_wheel_rate   # deg/s\n'
        'uint8 status\n'
        'string driver_mode\n'),
    'vendor_msgs/msg/WheelSpeedReport': (
        'std_msgs/Header header\n'
        'float64 front_left   # rad/s\n'
        'float64 front_right\n'
        'float64 rear_left\n'
        'float64 rear_right\n'
        'uint8 valid_mask\n'),
}


def config_dict(sensors=None, **over):
    import yaml
    raw = yaml.safe_load(CONFIG.read_text())
    raw['noise'] = {'file': str((CONFIG.parent / raw['noise']['file']).resolve())}
    if sensors is not None:
        raw['sensors'] = list(sensors)
    raw.update(over)
    return raw


def load_config(sensors=None, **over):
    return C.from_dict(config_dict(sensors, **over), 'test config')


def run_in_memory(cfg, noise, Y, steer, w, w_free=None):
    """The Estimator over arrays, as a node or experiment would drive it."""
    est = Estimator(cfg, noise)
    out = []
    for k in range(len(Y)):
        out.append(est.step(np.asarray(Y[k], float), float(steer[k]), float(w[k]),
                            w_free=None if w_free is None else float(w_free[k])))
    return out


def sim_inputs(sim, cfg):
    """Measurements and inputs of a simulator run in the configured order (the in-memory pipeline)."""
    Y = np.column_stack([sim.sensors[n] for n in cfg.sensors.names])
    w = np.array([itf.axle_wheel_speed(a, b) for a, b in zip(sim.sensors['wheel_speed_fl'],
                                                              sim.sensors['wheel_speed_fr'])])
    return Y, np.asarray(sim.sensors['steer']), w


def estimates_table(ests):
    """The replay table's columns from Estimate objects."""
    cols = {k: np.array([e.states[k] for e in ests]) for k in ('u', 'v', 'p', 'r', 'roll', 'sideslip')}
    cols.update({f'{k}_std': np.array([e.state_std[k] for e in ests]) for k in ('u', 'v', 'p', 'r', 'roll')})
    for p in ests[0].parameters:
        cols[p] = np.array([e.parameters[p] for e in ests])
        cols[f'{p}_std'] = np.array([e.parameter_std[p] for e in ests])
    cols['fz_front_left'] = np.array([e.Fz[0] for e in ests])
    cols['nis'] = np.array([e.nis for e in ests])
    return cols


def assert_same_estimates(table, ests):
    exp = estimates_table(ests)
    assert len(table['u']) == len(ests)
    for k, v in exp.items():
        np.testing.assert_array_equal(table[k], v, err_msg=k)


# -- a vendor log: foreign types, 100 Hz IMU, 20 Hz steering, 50 Hz wheel speeds ----------------
def vendor_store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VENDOR_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def write_vendor_bag(sim, path, mapping, latency_ns=2_000_000, wheel_gap=(1.0, 2.0)):
    """A log as a vehicle would record it, from a simulator run sampled at 100 Hz: IMU every
    sample, wheel speeds every 2nd (with a dropout ``wheel_gap`` s), odometry every 2nd,
    steering every 5th; log time = stamp + latency. Raw values are the mapping's inverse (so the
    test can compute what the replay must read). Returns the raw values written."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    store = vendor_store()
    T = store.types
    Header, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']
    V3, Q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
    Imu, Steer = T['sensor_msgs/msg/Imu'], T['vendor_msgs/msg/SteeringReport']
    Wheels, Odom = T['vendor_msgs/msg/WheelSpeedReport'], T['nav_msgs/msg/Odometry']
    Pose, PoseC = T['geometry_msgs/msg/Pose'], T['geometry_msgs/msg/PoseWithCovariance']
    Twist, TwistC, Point = T['geometry_msgs/msg/Twist'], T['geometry_msgs/msg/TwistWithCovariance'], T['geometry_msgs/msg/Point']
    steer_s = mapping.steer
    fl_s, fr_s = mapping.w.front_left, mapping.w.front_right
    s = sim.sensors
    raw = {'steer': {}, 'fl': {}, 'fr': {}, 'rl': {}, 'rr': {}, 'odom': {}}

    def hdr(k):
        st = int(round(k * sim.T * 1e9))
        return Header(Time(st // 1_000_000_000, st % 1_000_000_000), 'base_link'), st

    cov = np.zeros(9)
    w = Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        c_imu = w.add_connection('/imu/data', 'sensor_msgs/msg/Imu', typestore=store)
        c_st = w.add_connection('/vehicle/steering_report', 'vendor_msgs/msg/SteeringReport', typestore=store)
        c_wh = w.add_connection('/vehicle/wheel_speed_report', 'vendor_msgs/msg/WheelSpeedReport', typestore=store)
        c_od = w.add_connection('/vehicle/odom', 'nav_msgs/msg/Odometry', typestore=store)
        for k in range(sim.N):
            h, st = hdr(k)
            lt = st + latency_ns
            imu = Imu(h, Q(0.0, 0.0, 0.0, 1.0), cov.copy(), V3(float(s['roll_rate'][k]), 0.0, float(s['yaw_rate'][k])),
                      cov.copy(), V3(float(s['ax_front'][k]), float(s['ay_front'][k]), 9.81), cov.copy())
            w.write(c_imu, lt, store.serialize_cdr(imu, 'sensor_msgs/msg/Imu'))
            if k % 5 == 0:
                # SAE hand-wheel angle in degrees: value = -scale * raw
                r = np.float32(-float(s['steer'][k]) / steer_s.scale)
                raw['steer'][st] = float(r)
                msg = Steer(h, r, np.float32(0.0), 1, 'manual')
                w.write(c_st, lt, store.serialize_cdr(msg, 'vendor_msgs/msg/SteeringReport'))
            if k % 2 == 0:
                t = k * sim.T
                if not (wheel_gap[0] <= t < wheel_gap[1]):
                    a = float(s['wheel_speed_fl'][k]) / fl_s.scale
                    b = float(s['wheel_speed_fr'][k]) / fr_s.scale
                    raw['fl'][st], raw['fr'][st] = a, b
                    raw['rl'][st], raw['rr'][st] = (float(s[f'wheel_speed_{x}'][k]) / 0.31 for x in ('rl', 'rr'))
                    msg = Wheels(h, a, b, raw['rl'][st], raw['rr'][st], 15)
                    w.write(c_wh, lt, store.serialize_cdr(msg, 'vendor_msgs/msg/WheelSpeedReport'))
                speed = float(sim.truth['u'][k])
                raw['odom'][st] = speed
                od = Odom(h, 'base_link', PoseC(Pose(Point(0.0, 0.0, 0.0), Q(0.0, 0.0, 0.0, 1.0)), np.zeros(36)),
                          TwistC(Twist(V3(speed, 0.0, 0.0), V3(0.0, 0.0, 0.0)), np.zeros(36)))
                w.write(c_od, lt, store.serialize_cdr(od, 'nav_msgs/msg/Odometry'))
    return raw


def vendor_expectation(sim, mapping, raw, cfg, T_filter=0.02, input_timeout=0.5):
    """What the documented timing rules give for the vendor log, computed by hand: steps at
    every second IMU message; IMU values at the step; steering and wheels interpolated between
    the newest sample at or before the step and the next one (held when there is none or it is
    more than input_timeout later; stale after input_timeout); w = mean of the front wheels,
    else odometry; w_free = mean of the rear wheels where the mapping has them (NaN in the
    wheel-speed gap)."""
    stride = int(round(T_filter / sim.T))
    ks = np.arange(0, sim.N, stride)
    stamps = np.array([int(round(k * sim.T * 1e9)) for k in ks])
    names = cfg.sensors.names
    field = {'ax_front': 'ax_front', 'ay_front': 'ay_front', 'roll_rate': 'roll_rate', 'yaw_rate': 'yaw_rate'}
    Y = np.column_stack([np.asarray(sim.sensors[field[n]])[ks] for n in names])
    tout = int(round(input_timeout * 1e9))

    def at(series, src, t):
        times = sorted(series)
        before = [x for x in times if x <= t]
        if not before:
            return math.nan
        last = before[-1]
        if t - last > tout:
            return math.nan
        v0 = src.sign * (src.scale * series[last] + src.offset)
        later = [x for x in times if x > last]
        if not later or later[0] - last > tout or t == last:
            return v0
        v1 = src.sign * (src.scale * series[later[0]] + src.offset)
        if not (math.isfinite(v0) and math.isfinite(v1)):
            return v0
        return v0 + (t - last) / (later[0] - last) * (v1 - v0)

    st_s, fl_s, fr_s, fb_s = mapping.steer, mapping.w.front_left, mapping.w.front_right, mapping.w.fallback
    steer = np.array([at(raw['steer'], st_s, t) for t in stamps])
    fl = np.array([at(raw['fl'], fl_s, t) for t in stamps])
    fr = np.array([at(raw['fr'], fr_s, t) for t in stamps])
    fb = np.array([at(raw['odom'], fb_s, t) for t in stamps])
    w = np.array([itf.axle_wheel_speed(a, b) for a, b in zip(fl, fr)])
    used_fallback = ~np.isfinite(w)
    w = np.where(np.isfinite(w), w, fb)
    w_free = np.full(len(stamps), np.nan)
    if mapping.w_free is not None:
        rl, rr = (np.array([at(raw[x], getattr(mapping.w_free, f'rear_{side}'), t) for t in stamps])
                  for x, side in (('rl', 'left'), ('rr', 'right')))
        w_free = np.array([itf.axle_wheel_speed(a, b) for a, b in zip(rl, rr)])
    return stamps, Y, steer, w, w_free, used_fallback


def _concrete_paths(fields, seq_items=3):
    """``cdr.list_fields`` paths made concrete: ``a[0..n-1]`` as n paths, ``a[i]`` as the first
    ``seq_items`` elements (NaN where a message has fewer)."""
    import re
    out = []
    for f in fields:
        m = re.search(r'\[(0\.\.(\d+)|i)\]', f)
        if not m:
            out.append(f)
            continue
        count = int(m.group(2)) + 1 if m.group(2) else seq_items
        out += _concrete_paths([f[:m.start()] + f'[{k}]' + f[m.end():] for k in range(count)], seq_items)
    return out


def _field_value(msg, path):
    """The value at ``path`` (``a.b[2].c``) of a rosbags message, NaN past a sequence's end."""
    value = msg
    for name, index in re.findall(r'([A-Za-z_]\w*)(?:\[(\d+)\])?', path):
        value = getattr(value, name)
        if index:
            if int(index) >= len(value):
                return math.nan
            value = value[int(index)]
    return float(value)


def assert_reader_matches_rosbags(path):
    """Every topic of the bag at ``path`` read by our MCAP reader (``Bag.read``) and by rosbags'
    Reader: the same message bytes and log times; and every numeric field of every message decoded
    by our batch CDR decoder and by rosbags' ``deserialize_cdr``, compared field by field. Both
    decode the same bytes into IEEE doubles, so equality is exact on any machine. Returns the
    message types seen."""
    from rosbags.rosbag2 import Reader

    from vehicle_estimator.bags import cdr
    from vehicle_estimator.bags.bagfile import open_bag

    bag = open_bag(path)
    ours = bag.read().topics
    store = bag.typestore
    theirs: dict[str, list] = {}
    with Reader(path) as reader:
        for conn, t, raw in reader.messages():
            theirs.setdefault(conn.topic, []).append((t, bytes(raw)))
    assert sorted(ours) == sorted(theirs)
    for topic, msgs in ours.items():
        assert [bytes(d) for d in msgs.datas] == [raw for _, raw in theirs[topic]], topic
        np.testing.assert_array_equal(msgs.log_times, [t for t, _ in theirs[topic]])
        paths = _concrete_paths(cdr.list_fields(store, msgs.type))
        values, _, ok = cdr.BatchDecoder(store, msgs.type, paths).decode(msgs.datas)
        assert ok.all(), topic
        decoded = [store.deserialize_cdr(raw, msgs.type) for _, raw in theirs[topic]]
        expected = [[_field_value(m, p) for p in paths] for m in decoded]
        np.testing.assert_array_equal(values, np.array(expected).reshape(values.shape), err_msg=topic)
    return {m.type for m in ours.values()}
