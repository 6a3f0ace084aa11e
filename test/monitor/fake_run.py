"""A synthetic live run as the topic contract's plain-dict messages (vehicle_estimator.interface):
inputs, ground truth and every output of the EKF node, for sample ``k`` at 50 Hz.

The stand-in for the simulator and EKF nodes in the monitor tests (``fake_run_publisher.py``
publishes these over ROS); deterministic in ``k``. b converges 0.2 -> 1.1 m (time constant 4 s),
h 0.7 -> 0.36 m (8 s), under a random-looking steer of ~1.5 deg RMS at 18 m/s.
"""
import math

from vehicle_estimator import interface as itf

T = 0.02
SENSORS = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')
TRUTH = {'b': 1.1, 'h': 0.362}
START_NS = 1_700_000_000 * 1_000_000_000


def _noise(k, i):
    """Deterministic pseudo-random number in [-1, 1]."""
    x = math.sin(k * 12.9898 + i * 78.233) * 43758.5453
    return 2.0 * (x - math.floor(x)) - 1.0


def messages(k, start_ns=START_NS, diagnostics_every=50, excited=True):
    t = k * T
    stamp = start_ns + k * 20_000_000
    hdr = itf.header(stamp)
    amp = math.radians(1.5) * math.sqrt(2) / 1.4 if excited else 0.0
    steer = amp * (math.sin(2 * math.pi * 0.7 * t) + 0.4 * math.sin(2 * math.pi * 1.9 * t + 1.0)) * min(t / 1.0, 1.0)
    u = 18.0
    ay = 130.0 * steer
    r = ay / u
    v = -0.4 * steer * u * 0.1
    roll = -0.008 * ay
    p = -0.008 * 130.0 * amp * 2 * math.pi * 0.7 * math.cos(2 * math.pi * 0.7 * t)
    fz = [2000.0 - 150.0 * ay, 2000.0 + 150.0 * ay, 1900.0 - 120.0 * ay, 1900.0 + 120.0 * ay]
    out = {
        itf.TOPIC_STEER: {'header': hdr, 'angle': steer},
        itf.TOPIC_ACCEL_FRONT: itf.imu(stamp, accel=(0.05 * _noise(k, 1), ay + 0.05 * _noise(k, 2), math.nan), accel_var=0.01),
        itf.TOPIC_ACCEL_REAR: itf.imu(stamp, accel=(0.05 * _noise(k, 3), ay + 0.05 * _noise(k, 4), math.nan), accel_var=0.01),
        itf.TOPIC_GYRO: itf.imu(stamp, gyro=(p, math.nan, r), gyro_var=1e-4),
        itf.TOPIC_WHEEL_SPEEDS: {'header': hdr, 'front_left': u, 'front_right': u, 'rear_left': u, 'rear_right': u},
    }
    truth = {'u': u, 'v': v, 'p': p, 'r': r, 'roll': roll, 'sideslip': math.atan2(v, u)}
    out[itf.TOPIC_GROUND_TRUTH] = {
        'header': hdr, **truth, **{f'{n}_std': 0.0 for n in truth}, 'covariance': [], 'state_names': [],
        'pitch': 0.0, 'heave': 0.0, 'fz_front_left': fz[0], 'fz_front_right': fz[1], 'fz_rear_left': fz[2],
        'fz_rear_right': fz[3]}
    std = {'u': 0.05, 'v': 0.03, 'p': 0.01, 'r': 0.005, 'roll': 0.002, 'sideslip': 0.002}
    est = {n: truth[n] + 0.5 * std[n] * _noise(k, 10 + i) for i, n in enumerate(truth)}
    out[itf.TOPIC_STATE] = {
        'header': hdr, **est, **{f'{n}_std': std[n] for n in truth}, 'covariance': [0.0] * 49,
        'state_names': ['u', 'v', 'p', 'r', 'roll', 'h', 'b'], 'pitch': math.nan, 'heave': math.nan,
        'fz_front_left': fz[0], 'fz_front_right': fz[1], 'fz_rear_left': fz[2], 'fz_rear_right': fz[3]}
    b_std = 0.08 + 0.42 * math.exp(-t / 3.0)
    h_std = 0.04 + 0.26 * math.exp(-t / 6.0)
    b = 1.1 - 0.9 * math.exp(-t / 4.0) + 0.3 * b_std * _noise(k, 20)
    h = 0.362 + 0.338 * math.exp(-t / 8.0) + 0.3 * h_std * _noise(k, 21)
    out[itf.TOPIC_PARAMETERS] = {'header': hdr, 'adapting': True, 'parameters': [
        {'name': 'h', 'value': h, 'std': h_std, 'lower': 0.0, 'upper': 1.5},
        {'name': 'b', 'value': b, 'std': b_std, 'lower': 0.05, 'upper': 2.4}]}
    names = ('front_left', 'front_right', 'rear_left', 'rear_right')
    out[itf.TOPIC_TYRE_LOADS] = {'header': hdr, **{n: fz[i] * (1 + 0.02 * _noise(k, 30 + i)) for i, n in enumerate(names)},
                                 **{f'{n}_std': 60.0 for n in names}}
    chans = []
    nis = 0.0
    for i, name in enumerate(SENSORS):
        s = 0.3
        inn = s * 1.75 * _noise(k, 40 + i)
        meas = ay if name.startswith('ay') else 0.0
        chans.append({'sensor': name, 'measured': meas, 'predicted': meas - inn, 'innovation': inn, 'std': s,
                      'accepted': True, 'nis': (inn / s) ** 2, 'gate': math.inf})
        nis += (inn / s) ** 2
    out[itf.TOPIC_INNOVATIONS] = {'header': hdr, 'sensors': chans, 'nis': nis, 'dof': len(SENSORS)}
    if diagnostics_every and k % diagnostics_every == 0:
        out[itf.TOPIC_DIAGNOSTICS] = {'header': hdr, 'status': [{
            'level': 0, 'name': 'ekf_node: filter', 'message': 'ok', 'hardware_id': 'fake_run',
            'values': [{'key': 'update_rate', 'value': '50.0'}, {'key': 'sensor_timeouts', 'value': 'none'}]}]}
    return out


class FakeClock:
    """A monitor's clock the test advances by hand."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def feed(mon, k0, k1, clock=None):
    """Samples k0..k1 of the fake run into ``mon``, ``clock`` advanced by T per sample."""
    for k in range(k0, k1):
        if clock is not None:
            clock.now += T
        for topic, msg in messages(k).items():
            mon.feed(topic, msg)
