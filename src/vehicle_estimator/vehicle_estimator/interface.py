"""The topic contract, without ROS: topic names, message types and plain-dict messages.

Nodes (rclpy), the bag tools (rosbags) and the replay all build their messages from the
dictionaries made here, so the live system and the offline tools publish the same fields.
A message dictionary mirrors the ``.msg`` definition: nested dicts for nested messages, lists
for arrays, ``header`` as ``{'stamp': {'sec': s, 'nanosec': ns}, 'frame_id': ...}``.
Axes are REP-103 body axes (x forward, y left, z up), units SI.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .estimator import Estimate

BASE_FRAME = 'base_link'

#: Inputs published by the simulator (and by a vehicle), consumed by the EKF node.
TOPIC_ACCEL_FRONT = '/vehicle/accel/front'
TOPIC_ACCEL_REAR = '/vehicle/accel/rear'
TOPIC_GYRO = '/vehicle/gyro'
TOPIC_STEER = '/vehicle/steer'
TOPIC_WHEEL_SPEEDS = '/vehicle/wheel_speeds'
TOPIC_GROUND_TRUTH = '/vehicle/ground_truth'
#: True values of the physical parameters a run varies (simulator only; needed to identify the
#: parameter blocks of the noise matrices, see ``true_parameters_message``).
TOPIC_TRUE_PARAMETERS = '/vehicle/true_parameters'
#: Outputs of the EKF node.
TOPIC_STATE = '/estimator/state'
TOPIC_PARAMETERS = '/estimator/parameters'
TOPIC_TYRE_LOADS = '/estimator/tyre_loads'
TOPIC_INNOVATIONS = '/estimator/innovations'
TOPIC_DIAGNOSTICS = '/diagnostics'
#: the body velocity and rates with covariance in a standard message, for robot_localization,
#: Autoware and Nav2 (``twist_message``)
TOPIC_TWIST = '/estimator/twist'

MESSAGE_TYPES: dict[str, str] = {
    TOPIC_ACCEL_FRONT: 'sensor_msgs/msg/Imu',
    TOPIC_ACCEL_REAR: 'sensor_msgs/msg/Imu',
    TOPIC_GYRO: 'sensor_msgs/msg/Imu',
    TOPIC_STEER: 'estimator_msgs/msg/SteeringAngle',
    TOPIC_WHEEL_SPEEDS: 'estimator_msgs/msg/WheelSpeeds',
    TOPIC_GROUND_TRUTH: 'estimator_msgs/msg/VehicleState',
    TOPIC_TRUE_PARAMETERS: 'estimator_msgs/msg/EstimatedParameters',
    TOPIC_STATE: 'estimator_msgs/msg/VehicleState',
    TOPIC_PARAMETERS: 'estimator_msgs/msg/EstimatedParameters',
    TOPIC_TYRE_LOADS: 'estimator_msgs/msg/TyreLoads',
    TOPIC_INNOVATIONS: 'estimator_msgs/msg/Innovations',
    TOPIC_DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    TOPIC_TWIST: 'geometry_msgs/msg/TwistWithCovarianceStamped',
}
#: The smoothed estimates of ``replay --smooth`` (``bags/smooth.py``), beside the forward ones in
#: its estimates bag, each with its forward topic's message type so that a viewer overlays the two
#: (``smoothed_message_columns``). No node publishes them, so they are not in ``MESSAGE_TYPES``
#: (the topics the recorder subscribes to).
SMOOTHED_SUFFIX = '/smoothed'
TOPIC_STATE_SMOOTHED = TOPIC_STATE + SMOOTHED_SUFFIX
TOPIC_PARAMETERS_SMOOTHED = TOPIC_PARAMETERS + SMOOTHED_SUFFIX
SMOOTHED_TYPES: dict[str, str] = {TOPIC_STATE_SMOOTHED: MESSAGE_TYPES[TOPIC_STATE],
                                  TOPIC_PARAMETERS_SMOOTHED: MESSAGE_TYPES[TOPIC_PARAMETERS]}
INPUT_TOPICS = (TOPIC_ACCEL_FRONT, TOPIC_ACCEL_REAR, TOPIC_GYRO, TOPIC_STEER, TOPIC_WHEEL_SPEEDS)


@dataclass(frozen=True)
class Channel:
    """Where one estimator input lives: topic and dotted field path."""

    topic: str
    field: str


#: Standard sensor names (see ``model.sensors.PAPER_SENSORS``) on the simulator's topics.
SENSOR_CHANNELS: dict[str, Channel] = {
    'ax_front': Channel(TOPIC_ACCEL_FRONT, 'linear_acceleration.x'),
    'ay_front': Channel(TOPIC_ACCEL_FRONT, 'linear_acceleration.y'),
    'ax_rear': Channel(TOPIC_ACCEL_REAR, 'linear_acceleration.x'),
    'ay_rear': Channel(TOPIC_ACCEL_REAR, 'linear_acceleration.y'),
    'roll_rate': Channel(TOPIC_GYRO, 'angular_velocity.x'),
    'yaw_rate': Channel(TOPIC_GYRO, 'angular_velocity.z'),
}
STEER_CHANNEL = Channel(TOPIC_STEER, 'angle')
WHEEL_CHANNELS = {w: Channel(TOPIC_WHEEL_SPEEDS, w) for w in ('front_left', 'front_right', 'rear_left', 'rear_right')}


def header(stamp_ns: int, frame_id: str = BASE_FRAME) -> dict[str, Any]:
    return {'stamp': {'sec': int(stamp_ns // 1_000_000_000), 'nanosec': int(stamp_ns % 1_000_000_000)},
            'frame_id': frame_id}


def stamp_ns(hdr: Mapping[str, Any]) -> int:
    return int(hdr['stamp']['sec']) * 1_000_000_000 + int(hdr['stamp']['nanosec'])


def get_field(msg: Any, path: str) -> Any:
    """``linear_acceleration.y`` of a message object or dict."""
    obj = msg
    for part in path.split('.'):
        obj = obj[part] if isinstance(obj, Mapping) else getattr(obj, part)
    return obj


def axle_wheel_speed(left: float, right: float) -> float:
    """The observer's input w: the mean of the measured wheels of the driven axle (NaN ones
    ignored)."""
    vals = [x for x in (left, right) if math.isfinite(x)]
    return sum(vals) / len(vals) if vals else math.nan


#: Wheel speeds of one axle further apart than max(speed, fraction x the faster) are not the axle
#: rolling through a turn (r t, below 1.5 m/s at 1 g for a passenger car) but a wheel that
#: locks or spins: w, their mean, is then not the axle's speed that the model's slip assumes.
WHEELS_DISAGREE_SPEED = 3.0          # m/s
WHEELS_DISAGREE_FRACTION = 0.3


def wheels_disagree(left: Any, right: Any) -> Any:
    """Element-wise: an axle's two wheel speeds (m/s) are both finite and disagree (see above)."""
    fl, fr = np.asarray(left, dtype=float), np.asarray(right, dtype=float)
    with np.errstate(invalid='ignore'):
        limit = np.maximum(WHEELS_DISAGREE_SPEED, WHEELS_DISAGREE_FRACTION * np.maximum(np.abs(fl), np.abs(fr)))
        return np.abs(fl - fr) > limit


# -- inputs -----------------------------------------------------------------------------------
_UNUSED = [-1.0] + [0.0] * 8        # sensor_msgs/Imu: covariance[0] = -1 marks a field as absent
_ZERO9 = [0.0] * 9


def imu(stamp: int, accel: Sequence[float] | None = None, gyro: Sequence[float] | None = None,
        accel_var: float = 0.0, gyro_var: float = 0.0, frame_id: str = BASE_FRAME) -> dict[str, Any]:
    """An Imu dict with the unused parts flagged per the message's convention. NaN components
    of ``accel``/``gyro`` are axes this sensor does not measure."""
    def vec(v):
        return {'x': float(v[0]), 'y': float(v[1]), 'z': float(v[2])}
    nan3 = (math.nan, math.nan, math.nan)
    return {
        'header': header(stamp, frame_id),
        'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0},
        'orientation_covariance': list(_UNUSED),
        'angular_velocity': vec(gyro if gyro is not None else nan3),
        'angular_velocity_covariance': (np.diag([gyro_var] * 3).ravel().tolist() if gyro is not None else list(_UNUSED)),
        'linear_acceleration': vec(accel if accel is not None else nan3),
        'linear_acceleration_covariance': (np.diag([accel_var] * 3).ravel().tolist() if accel is not None else list(_UNUSED)),
    }


def sim_sample_messages(sim: Any, k: int, stamp: int, noise_var: Mapping[str, float] | None = None) -> dict[str, dict]:
    """Input and ground-truth messages of sample ``k`` of a ``vehicle_source_sim.SimResult``."""
    s = sim.sensors
    var = noise_var or {}
    out = {
        TOPIC_ACCEL_FRONT: imu(stamp, accel=(s['ax_front'][k], s['ay_front'][k], math.nan), accel_var=var.get('ax_front', 0.0)),
        TOPIC_ACCEL_REAR: imu(stamp, accel=(s['ax_rear'][k], s['ay_rear'][k], math.nan), accel_var=var.get('ax_rear', 0.0)),
        TOPIC_GYRO: imu(stamp, gyro=(s['roll_rate'][k], math.nan, s['yaw_rate'][k]), gyro_var=var.get('roll_rate', 0.0)),
        TOPIC_STEER: {'header': header(stamp), 'angle': float(s['steer'][k])},
        TOPIC_WHEEL_SPEEDS: {'header': header(stamp), **{
            w: float(s[f'wheel_speed_{a}'][k]) for w, a in (('front_left', 'fl'), ('front_right', 'fr'),
                                                          ('rear_left', 'rl'), ('rear_right', 'rr'))}},
    }
    tr = sim.truth
    truth = {'header': header(stamp), **{k2: float(tr[k2][k]) for k2 in ('u', 'v', 'p', 'r', 'roll', 'sideslip')},
             **{f'{k2}_std': 0.0 for k2 in ('u', 'v', 'p', 'r', 'roll', 'sideslip')},
             'covariance': [], 'state_names': [], 'pitch': float(tr['pitch'][k]), 'heave': float(tr['heave'][k]),
             'fz_front_left': float(tr['Fz_fl'][k]), 'fz_front_right': float(tr['Fz_fr'][k]),
             'fz_rear_left': float(tr['Fz_rl'][k]), 'fz_rear_right': float(tr['Fz_rr'][k])}
    out[TOPIC_GROUND_TRUTH] = truth
    return out


def sim_true_parameter_names(sim: Any) -> list[str]:
    """Parameters of a simulator run worth publishing on TOPIC_TRUE_PARAMETERS: the perturbed
    ones and every parameter whose true value varies (e.g. c and h0 follow a perturbed b, h),
    in the simulator's order; empty for a run without perturbation."""
    perturbed = {k for k, lam in (getattr(sim, 'perturb', None) or {}).items() if lam}
    if not perturbed:
        return []
    eta = sim.eta_true
    return [k for k in eta if k in perturbed or float(np.max(eta[k])) != float(np.min(eta[k]))]


def true_parameters_message(stamp: int, values: Mapping[str, float]) -> dict[str, Any]:
    """The true parameter values at one sample as an EstimatedParameters dict (std 0 as in
    ground-truth messages, unbounded, adapting false)."""
    return {'header': header(stamp), 'adapting': False, 'parameters': [
        {'name': n, 'value': float(v), 'std': 0.0, 'lower': -math.inf, 'upper': math.inf} for n, v in values.items()]}


# -- outputs ----------------------------------------------------------------------------------
def estimate_messages(est: Estimate, stamp: int, bounds: Mapping[str, tuple[float, float]] | None = None,
                      gate: float = math.inf) -> dict[str, dict]:
    """The EKF node's output messages for one estimate (stamped with the measurement time)."""
    hdr = header(stamp)
    s, sd = est.states, est.state_std
    state = {'header': hdr, **{k: s[k] for k in ('u', 'v', 'p', 'r', 'roll', 'sideslip')},
             **{f'{k}_std': sd[k] for k in ('u', 'v', 'p', 'r', 'roll', 'sideslip')},
             'covariance': np.asarray(est.covariance, dtype=float).ravel().tolist(),
             'state_names': list(est.state_names), 'pitch': math.nan, 'heave': math.nan,
             'fz_front_left': float(est.Fz[0]), 'fz_front_right': float(est.Fz[1]),
             'fz_rear_left': float(est.Fz[2]), 'fz_rear_right': float(est.Fz[3])}
    bounds = bounds or {}
    params = {'header': hdr, 'adapting': bool(est.adapting), 'parameters': [
        {'name': n, 'value': est.parameters[n], 'std': est.parameter_std[n],
         'lower': float(bounds.get(n, (-math.inf, math.inf))[0]), 'upper': float(bounds.get(n, (-math.inf, math.inf))[1])}
        for n in est.parameters]}
    names = ('front_left', 'front_right', 'rear_left', 'rear_right')
    loads = {'header': hdr, **{n: float(est.Fz[i]) for i, n in enumerate(names)},
             **{f'{n}_std': float(est.Fz_std[i]) for i, n in enumerate(names)}}
    chans = []
    for i, name in enumerate(est.sensor_names):
        std = float(est.innovation_std[i])
        inn = float(est.measured[i] - est.predicted[i])
        z = inn / std if std > 0 and math.isfinite(inn) else math.nan
        chans.append({'sensor': name, 'measured': float(est.measured[i]), 'predicted': float(est.predicted[i]),
                      'innovation': inn, 'std': std, 'accepted': bool(est.used[i]),
                      'nis': z * z, 'gate': float(gate)})    # z * z: inf, not OverflowError, when absurd
    innov = {'header': hdr, 'sensors': chans, 'nis': float(est.nis), 'dof': int(est.dof)}
    return {TOPIC_STATE: state, TOPIC_PARAMETERS: params, TOPIC_TYRE_LOADS: loads, TOPIC_INNOVATIONS: innov}


#: the state behind each row of a ROS twist covariance (linear x y z, angular x y z); None: not
#: estimated (heave velocity, pitch rate), given UNESTIMATED_VARIANCE so that a fusing filter
#: ignores it
TWIST_STATES = ('u', 'v', None, 'p', None, 'r')
UNESTIMATED_VARIANCE = 1e6


def twist_message(est: Estimate, stamp: int) -> dict:
    """geometry_msgs/TwistWithCovarianceStamped of an estimate: the velocity (u, v) and rates
    (p, r) of the reference point on the roll axis below the CoG, in the body frame, with their
    covariance taken from the state covariance (``VehicleState.covariance``)."""
    idx = {n: i for i, n in enumerate(est.state_names)}
    P = np.asarray(est.covariance, dtype=float)
    cov = np.zeros((6, 6))
    for i, a in enumerate(TWIST_STATES):
        for j, b in enumerate(TWIST_STATES):
            if a is not None and b is not None:
                cov[i, j] = P[idx[a], idx[b]]
        if a is None:
            cov[i, i] = UNESTIMATED_VARIANCE
    s = est.states
    twist = {'linear': {'x': s['u'], 'y': s['v'], 'z': 0.0}, 'angular': {'x': s['p'], 'y': 0.0, 'z': s['r']}}
    return {'header': header(stamp), 'twist': {'twist': twist, 'covariance': cov.ravel().tolist()}}


def header_columns(stamps: np.ndarray, frame_id: str = BASE_FRAME) -> dict[str, Any]:
    """``header`` of many messages column-wise (see ``estimate_message_columns``)."""
    st = np.asarray(stamps, dtype=np.int64)
    return {'stamp': {'sec': st // 1_000_000_000, 'nanosec': st % 1_000_000_000}, 'frame_id': frame_id}


def estimate_message_columns(block: Any, stamps: np.ndarray, bounds: Mapping[str, tuple[float, float]] | None = None,
                             gate: float = math.inf) -> dict[str, dict]:
    """``estimate_messages`` for N estimates at once, column-wise: the same message dicts, with an
    (N,) array at every numeric field and an (N, k) array at every numeric array (strings and
    constants as in one message). ``block`` holds the N estimates as arrays
    (``Estimator.run_block``'s EstimateBlock: ``states``/``state_std``/``parameters``/
    ``parameter_std`` name -> (N,), ``Fz``/``Fz_std`` (N, 4), ``measured``/``predicted``/
    ``innovation_std``/``used`` (N, m), ``nis``, ``dof``, ``adapting`` (N,), ``covariance`` (N, n, n),
    ``state_names``, ``sensor_names``). Row k equals ``estimate_messages`` of estimate k."""
    st = np.asarray(stamps, dtype=np.int64)
    hdr = header_columns(st)
    Fz, Fz_std = np.asarray(block.Fz, dtype=float), np.asarray(block.Fz_std, dtype=float)
    state = _state_columns(hdr, block.states, block.state_std, block.covariance, block.state_names, Fz)
    params = _parameter_columns(hdr, block.parameters, block.parameter_std, block.adapting, bounds)
    names = ('front_left', 'front_right', 'rear_left', 'rear_right')
    loads = {'header': hdr, **{n: Fz[:, i] for i, n in enumerate(names)},
             **{f'{n}_std': Fz_std[:, i] for i, n in enumerate(names)}}
    measured, predicted = np.asarray(block.measured, dtype=float), np.asarray(block.predicted, dtype=float)
    std = np.asarray(block.innovation_std, dtype=float)
    inn = measured - predicted
    with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
        z = np.where((std > 0) & np.isfinite(inn), inn / std, math.nan)
        nis = z * z
    used = np.asarray(block.used, dtype=bool)
    chans = [{'sensor': name, 'measured': measured[:, i], 'predicted': predicted[:, i], 'innovation': inn[:, i],
              'std': std[:, i], 'accepted': used[:, i], 'nis': nis[:, i], 'gate': float(gate)}
             for i, name in enumerate(block.sensor_names)]
    innov = {'header': hdr, 'sensors': chans, 'nis': np.asarray(block.nis, dtype=float),
             'dof': np.asarray(block.dof)}
    return {TOPIC_STATE: state, TOPIC_PARAMETERS: params, TOPIC_TYRE_LOADS: loads, TOPIC_INNOVATIONS: innov}


def smoothed_message_columns(block: Any, smoothed: Any, stamps: np.ndarray,
                             bounds: Mapping[str, tuple[float, float]] | None = None) -> dict[str, dict]:
    """The smoother's state and parameters at N steps as ``estimate_message_columns`` gives the
    filter's, on ``TOPIC_STATE_SMOOTHED`` and ``TOPIC_PARAMETERS_SMOOTHED``: values, σ and
    covariance from ``smoothed`` (``states``/``state_std``/``parameters``/``parameter_std`` name ->
    (N,), ``covariance`` (N, n, n)), state names and ``adapting`` from the forward ``block``. The
    smoother gives no tyre loads: VehicleState's ``fz_*`` are NaN, as its ``pitch`` and ``heave``."""
    hdr = header_columns(np.asarray(stamps, dtype=np.int64))
    nan = np.full((len(block.nis), 4), math.nan)
    return {TOPIC_STATE_SMOOTHED: _state_columns(hdr, smoothed.states, smoothed.state_std, smoothed.covariance,
                                                 block.state_names, nan),
            TOPIC_PARAMETERS_SMOOTHED: _parameter_columns(hdr, smoothed.parameters, smoothed.parameter_std,
                                                          block.adapting, bounds)}


_STATE_KEYS = ('u', 'v', 'p', 'r', 'roll', 'sideslip')


def _state_columns(hdr: dict[str, Any], s: Mapping[str, np.ndarray], sd: Mapping[str, np.ndarray],
                   covariance: np.ndarray, state_names: Sequence[str], Fz: np.ndarray) -> dict[str, Any]:
    """VehicleState column-wise (``estimate_message_columns``); ``Fz`` (N, 4)."""
    cov = np.asarray(covariance, dtype=float)
    return {'header': hdr, **{k: s[k] for k in _STATE_KEYS}, **{f'{k}_std': sd[k] for k in _STATE_KEYS},
            'covariance': cov.reshape(len(cov), -1), 'state_names': list(state_names), 'pitch': math.nan,
            'heave': math.nan, 'fz_front_left': Fz[:, 0], 'fz_front_right': Fz[:, 1], 'fz_rear_left': Fz[:, 2],
            'fz_rear_right': Fz[:, 3]}


def _parameter_columns(hdr: dict[str, Any], values: Mapping[str, np.ndarray], std: Mapping[str, np.ndarray],
                       adapting: np.ndarray, bounds: Mapping[str, tuple[float, float]] | None) -> dict[str, Any]:
    """EstimatedParameters column-wise (``estimate_message_columns``)."""
    bounds = bounds or {}
    unbounded = (-math.inf, math.inf)
    return {'header': hdr, 'adapting': np.asarray(adapting, dtype=bool), 'parameters': [
        {'name': n, 'value': values[n], 'std': std[n], 'lower': float(bounds.get(n, unbounded)[0]),
         'upper': float(bounds.get(n, unbounded)[1])} for n in values]}
