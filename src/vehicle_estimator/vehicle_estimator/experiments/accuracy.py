"""The accuracy suite: vehicles that are not the built-in one, through the user's workflow.

Each vehicle drives each scenario in the source simulator; the run is written as a *foreign*
log, the way a car records it: one IMU on the body at 100 Hz (``sensor_msgs/Imu``), two more
accelerometer boxes above the axles (the paper's four accelerometers), a 20 Hz steering report
in hand-wheel degrees with the SAE sign and 0.1 deg resolution, wheel speeds in rad/s at 50 Hz,
an odometry speed, and a 100 Hz reference (as an optical sensor and an INS give it) on a vendor
type. The estimator sees the log only through what a user writes for it -- a configuration
with the vehicle's parameters, a mapping file -- and the commands ``vehicle-estimator identify``
and ``replay`` (``run_workflow``), never through internal shortcuts:

* **EKF, truth matrices**: ``identify --config`` on the vehicle's noise-identification run
  with its reference (the design a user with a reference run has);
* **EKF, log-only matrices**: ``identify --config`` on the vehicle's random-steer log without
  its reference (R from the log, Q from a vehicle like the configured one), used for every
  scenario of that vehicle;
* **EKF, adaptive noise**: the log-only matrices as the start, ``noise.adaptive: true``
  (R and the vehicle states' Q estimated on-line from the innovations; no reference run);
* **linear KF**: ``replay --baseline linear`` (the EKF's noise for its states);
* **sideslip = 0**: what a vehicle reference would show without an estimator.

``benchmarks/accuracy.py`` runs the whole suite and writes ``docs/accuracy.md``;
``test/experiments/test_accuracy.py`` holds claims on a subset.
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

DEG = math.pi / 180.0
LOG_T = 0.01                 # s: the simulator's sample time, the IMU's rate
FILTER_T = 0.02
IMU_NOISE = {'accel': 0.1, 'gyro': 0.003}     # 1 sigma, m/s^2 and rad/s: an automotive MEMS IMU
ODOM_NOISE = 0.05            # m/s
STEER_RESOLUTION = 0.1       # deg of hand-wheel angle
SENSOR_SETS = {
    'imu': ('ax_imu', 'ay_imu', 'roll_rate', 'yaw_rate'),
    '4acc': ('ax_front', 'ay_front', 'ax_rear', 'ay_rear'),
    'esc': ('ax_imu', 'ay_imu', 'yaw_rate'),     # the IMU without its roll gyro: a stability control's cluster
}
#: w from the driven wheels (odometry where they disagree) and w_free from the free ones, the
#: driven wheels alone (the free axle's braking slip inferred), or the odometry alone
W_INPUTS = ('wheels', 'driven_wheels', 'odometry')
ODOMETRY = {'topic': '/vehicle/odom', 'field': 'twist.twist.linear.x'}
VENDOR_MSGS = {
    'vendor_msgs/msg/SteeringReport': 'std_msgs/Header header\nfloat32 steering_wheel_angle\nuint8 status\n',
    'vendor_msgs/msg/WheelSpeedReport': ('std_msgs/Header header\nfloat64 front_left\nfloat64 front_right\n'
                                         'float64 rear_left\nfloat64 rear_right\n'),
    'vendor_msgs/msg/ReferenceState': ('std_msgs/Header header\nfloat64 u\nfloat64 v\nfloat64 p\nfloat64 r\n'
                                       'float64 roll\nfloat64 sideslip\nfloat64 sideslip_cog\n'),
    # an optical sensor's report: its point's velocity over the ground (m/s) and its angle (deg)
    'vendor_msgs/msg/OpticalReport': ('std_msgs/Header header\nfloat64 velocity_longitudinal\n'
                                      'float64 velocity_lateral\nfloat64 angle\n'),
}
OPTICAL_TOPIC = '/optical/report'
TRUTH_FIELDS = ('u', 'v', 'p', 'r', 'roll', 'sideslip', 'sideslip_cog')


@dataclass(frozen=True)
class Vehicle:
    """A source vehicle with what its log needs: the steering ratio, the IMU's place on the body
    (x ahead of the CoG, z above the ground, m) and the speed its manoeuvres are driven at."""

    name: str
    description: str
    params: dict[str, float]
    steering_ratio: float = 15.0
    imu_x: float = 0.2
    imu_z: float = 0.45
    speed: float = 20.0

    @property
    def model_options(self) -> dict[str, str]:
        """The configuration's model section: the driven axle (the source's drive_split: 1 front,
        0 rear; the observer has no split between) and the slip point of the source's kinematics,
        whose swing-arm linkages move the contact patches with the roll centres
        (docs/source_model.md): ``roll_centres``."""
        rear = self.params.get('drive_split', 1.0) < 0.5
        return {'slip_point': 'roll_centres', **({'driven_axle': 'rear'} if rear else {})}

    def source(self):
        import vehicle_source_sim as vss
        return vss.SourceParams(**self.params)


VEHICLES: dict[str, Vehicle] = {v.name: v for v in (
    Vehicle('small_car', 'small hatchback: 1050 kg, short wheelbase, soft roll', dict(
        m=1050.0, Ixx=380.0, Izz=1500.0, Iyy=1300.0, b=0.98, c=1.47, tf=1.46, tr=1.44, h_cg=0.53, h_rc_f=0.06,
        h_rc_r=0.10, k_spring_f=20000.0, k_spring_r=17000.0, Kf=26000.0, Kr=18000.0, Bf=1600.0, Br=1400.0,
        C_alpha=42000.0, C_alpha_rear_ratio=1.1, T_max=500.0), steering_ratio=15.5, imu_z=0.42),
    Vehicle('suv', 'heavy SUV: 2300 kg, high CoG, soft tyres, mu 0.9', dict(
        m=2300.0, Ixx=1100.0, Izz=4300.0, Iyy=3800.0, b=1.38, c=1.52, tf=1.65, tr=1.66, h_cg=0.74, h_rc_f=0.12,
        h_rc_r=0.18, k_spring_f=42000.0, k_spring_r=45000.0, Kf=95000.0, Kr=70000.0, Bf=4000.0, Br=3600.0,
        C_alpha=70000.0, C_alpha_rear_ratio=1.15, mu=0.9, T_max=1500.0, Cd=0.38, A_front=2.8),
        steering_ratio=16.5, imu_z=0.62),
    Vehicle('race_car', 'race car: 760 kg, low CoG, stiff roll, rear tyres 1.7x the front, mu 1.4', dict(
        m=760.0, Ixx=220.0, Izz=950.0, Iyy=850.0, b=1.55, c=1.25, tf=1.62, tr=1.56, h_cg=0.32, h_rc_f=0.04,
        h_rc_r=0.08, k_spring_f=60000.0, k_spring_r=65000.0, Kf=110000.0, Kr=90000.0, Bf=2500.0, Br=2300.0,
        C_alpha=45000.0, C_alpha_rear_ratio=1.7, mu=1.4, T_max=900.0, Cd=0.9, A_front=1.5),
        steering_ratio=10.0, imu_x=-0.3, imu_z=0.28, speed=25.0),
    Vehicle('soft_roll', "Table 1's car with half its roll stiffness and damping", dict(
        Kf=17000.0, Kr=11500.0, k_spring_f=12000.0, k_spring_r=9500.0, Bf=900.0, Br=900.0)),
    Vehicle('stiff_roll', "Table 1's car with twice its roll stiffness, rear tyres 1.3x", dict(
        Kf=68000.0, Kr=45000.0, Bf=2500.0, Br=2500.0, C_alpha_rear_ratio=1.3)),
)}


def scenario(name: str, vehicle: Vehicle):
    """The scenarios of the suite, at the vehicle's speed (``vehicle_source_sim.Scenario``)."""
    import vehicle_source_sim as vss
    from vehicle_source_sim.scenarios import band_limited_noise, cruise_torque, fade_in

    U = vehicle.speed

    def step(rng, t, p):
        return {'steer': 4.0 * DEG * np.clip((t - 1.0) / 0.15, 0.0, 1.0), 'drive_torque': np.full_like(t, cruise_torque(p, U))}

    def sine_dwell(rng, t, p):           # NHTSA FMVSS 126: 0.7 Hz, a 0.5 s dwell at the second peak
        f, A, t0 = 0.7, 3.0 * DEG, 1.0
        s = np.where((t >= t0) & (t < t0 + 0.75 / f), A * np.sin(2 * np.pi * f * (t - t0)), 0.0)
        dwell = (t >= t0 + 0.75 / f) & (t < t0 + 0.75 / f + 0.5)
        s[dwell] = -A
        back = (t >= t0 + 0.75 / f + 0.5) & (t < t0 + 1.0 / f + 0.5)
        s[back] = A * np.sin(2 * np.pi * f * (t[back] - t0 - 0.5))
        return {'steer': s, 'drive_torque': np.full_like(t, cruise_torque(p, U))}

    def random_steer(rng, t, p, rms=1.6 * DEG, f_max=4.0):
        dt = t[1] - t[0]
        s = band_limited_noise(rng, len(t), dt, f_max, rms=rms) * fade_in(t, 0.5, 2.0)
        return {'steer': s, 'drive_torque': np.full_like(t, cruise_torque(p, U))}

    def brake_in_turn(rng, t, p):        # off the throttle and on the brake from 4 to 6.5 s, 0.15 s ramps
        s = 2.5 * DEG * fade_in(t, 0.5, 1.5)
        braking = fade_in(t, 4.0, 4.15) - fade_in(t, 6.5, 6.65)
        return {'steer': s, 'drive_torque': cruise_torque(p, U) * (1.0 - braking), 'brake_torque': 1.4 * p.m * braking}

    def low_speed(rng, t, p):
        dt = t[1] - t[0]
        return {'steer': band_limited_noise(rng, len(t), dt, 1.5, rms=6.0 * DEG) * fade_in(t, 0.5, 2.0),
                'drive_torque': np.full_like(t, cruise_torque(p, 7.0))}

    def power_in_turn(rng, t, p):        # a turn with random steer: full throttle 1.5 s, braking 1.2 s, every 8 s
        dt = t[1] - t[0]
        s = (band_limited_noise(rng, len(t), dt, 3.0, rms=1.4 * DEG) + 3.0 * DEG) * fade_in(t, 0.5, 2.0)
        phase = np.mod(t - 3.0, 8.0)
        power = (t > 3.0) & (phase < 1.5)
        brake = (t > 3.0) & (phase >= 4.0) & (phase < 5.2)
        torque = np.where(brake, 0.0, np.where(power, 0.95 * p.T_max, cruise_torque(p, U)))
        return {'steer': s, 'drive_torque': torque, 'brake_torque': np.where(brake, 1.2 * p.m, 0.0)}

    def fast_random_steer(rng, t, p):    # at FAST times the speed, the steer for about the same a_y
        return {**random_steer(rng, t, p, rms=1.6 * DEG / FAST ** 2),
                'drive_torque': np.full_like(t, cruise_torque(p, FAST * U))}

    table = {'step_steer': (8.0, U, step), 'sine_dwell': (8.0, U, sine_dwell), 'random_steer': (40.0, U, random_steer),
             'brake_in_turn': (9.0, U, brake_in_turn), 'low_speed': (30.0, 7.0, low_speed),
             'power_in_turn': (35.0, U, power_in_turn), 'fast_random_steer': (40.0, FAST * U, fast_random_steer)}
    duration, speed, fn = table[name]
    # the scenario's name keys its random inputs: equal seeds still give each scenario its own
    return vss.Scenario(f'{vehicle.name}_{name}', duration, speed, fn, name, stream=zlib.crc32(name.encode()) & 0x7FFFFFFF)


SCENARIOS = ('step_steer', 'sine_dwell', 'random_steer', 'brake_in_turn', 'low_speed')
#: scenarios outside the suite's table: power on and off in a turn (a rear drive's case), random
#: steer at FAST times the vehicle's speed (downforce's case)
OTHER_SCENARIOS = ('power_in_turn', 'fast_random_steer')
FAST = 1.8


def log_seed(name: str) -> int:
    """The sensor-noise seed of a scenario's log (its own per scenario)."""
    return 3 + (SCENARIOS + OTHER_SCENARIOS).index(name)


def simulate(vehicle: Vehicle, name: str, seed: int = 11):
    """The vehicle through scenario ``name`` (or the simulator's own noise_identification), noise
    free (the log writer adds the sensors' own noise); a vehicle of another source (``vehicle``)
    simulates itself."""
    if not isinstance(vehicle, Vehicle):
        return vehicle.simulate(name, seed)
    import vehicle_source_sim as vss
    sc = 'noise_identification' if name == 'noise_identification' else scenario(name, vehicle)
    return vss.simulate(sc, seed=seed, params=vehicle.source(), T=LOG_T, noise=vss.NoiseConfig.zero())


def find_vehicle(name: str):
    """A vehicle of the suite by name: the source simulator's (``VEHICLES``) or CommonRoad's
    multi-body model's (``commonroad.VEHICLES``, needs the ``[validate]`` extra)."""
    if name in VEHICLES:
        return VEHICLES[name]
    from . import commonroad
    try:
        return commonroad.VEHICLES[name]
    except KeyError:
        raise KeyError(f'unknown vehicle {name!r}; valid: {", ".join([*VEHICLES, *commonroad.VEHICLES])}') from None


# -- the foreign log -------------------------------------------------------------------------------
def _store():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in VENDOR_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def imu_point(vehicle: Vehicle, params) -> tuple[float, float, float]:
    """The IMU relative to the CoG (REP-103 body axes)."""
    return vehicle.imu_x, 0.0, vehicle.imu_z - params.h_cg


def write_log(sim, vehicle: Vehicle, path: str | Path, seed: int = 0, truth: bool = True,
              steer_latency: float = 0.0, optical: tuple[float, float, float] | None = None) -> Path:
    """``sim`` (sampled at ``LOG_T``) as a rosbag2/MCAP log of a car (see the module docstring);
    ``steer_latency`` (s): the steering report stamped that long after it was measured (a CAN
    message stamped on receipt); ``optical``: with the reference, an optical sensor at the body
    point (x, y, z) from the reference point O (``OPTICAL_TOPIC``, noise-free)."""
    import vehicle_source_sim as vss
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    T = store.types
    Header, Time, V3, Q = (T[n] for n in ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time',
                                          'geometry_msgs/msg/Vector3', 'geometry_msgs/msg/Quaternion'))
    Imu, Steer, Wheels, Ref = (T[n] for n in ('sensor_msgs/msg/Imu', 'vendor_msgs/msg/SteeringReport',
                                              'vendor_msgs/msg/WheelSpeedReport', 'vendor_msgs/msg/ReferenceState'))
    Odom, PoseC, Pose, Point = (T[n] for n in ('nav_msgs/msg/Odometry', 'geometry_msgs/msg/PoseWithCovariance',
                                               'geometry_msgs/msg/Pose', 'geometry_msgs/msg/Point'))
    TwistC, Twist = T['geometry_msgs/msg/TwistWithCovariance'], T['geometry_msgs/msg/Twist']
    p = sim.params
    rng = np.random.default_rng(seed)
    tr = sim.truth
    n = sim.N
    acc = {'imu': vss.specific_force_at(sim, imu_point(vehicle, p))}
    for box, s in (('front', 'ax_front'), ('rear', 'ax_rear')):
        acc[box] = vss.specific_force_at(sim, sim.sensor_positions[s])
    acc = {k: a + rng.standard_normal(a.shape) * IMU_NOISE['accel'] for k, a in acc.items()}
    gyro = np.column_stack([tr['p'], tr['q'], tr['r']]) + rng.standard_normal((n, 3)) * IMU_NOISE['gyro']
    hand = np.round(-np.degrees(sim.sensors_clean['steer']) * vehicle.steering_ratio / STEER_RESOLUTION) * STEER_RESOLUTION
    odom = tr['u'] + rng.standard_normal(n) * ODOM_NOISE
    steer_late = int(round(steer_latency * 1e9))
    cov = np.zeros(9)
    path = Path(path)
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {t: w.add_connection(t, ty, typestore=store) for t, ty in (
            ('/imu/data', 'sensor_msgs/msg/Imu'), ('/imu/front', 'sensor_msgs/msg/Imu'), ('/imu/rear', 'sensor_msgs/msg/Imu'),
            ('/vehicle/steering_report', 'vendor_msgs/msg/SteeringReport'),
            ('/vehicle/wheel_speed_report', 'vendor_msgs/msg/WheelSpeedReport'), ('/vehicle/odom', 'nav_msgs/msg/Odometry'))}
        if truth:
            conns['/reference/state'] = w.add_connection('/reference/state', 'vendor_msgs/msg/ReferenceState', typestore=store)
        if truth and optical is not None:
            conns[OPTICAL_TOPIC] = w.add_connection(OPTICAL_TOPIC, 'vendor_msgs/msg/OpticalReport', typestore=store)
            seen = _optical(tr, *optical)
        for k in range(n):
            st = int(round(k * sim.T * 1e9))
            h = Header(Time(st // 1_000_000_000, st % 1_000_000_000), 'base_link')
            lt = st + 3_000_000                              # the recorder 3 ms behind the stamps

            def put(topic, msg, typ):
                w.write(conns[topic], lt, store.serialize_cdr(msg, typ))

            for topic, box in (('/imu/data', 'imu'), ('/imu/front', 'front'), ('/imu/rear', 'rear')):
                a = acc[box][k]
                om = V3(*map(float, gyro[k])) if box == 'imu' else V3(math.nan, math.nan, math.nan)
                put(topic, Imu(h, Q(0.0, 0.0, 0.0, 1.0), cov.copy(), om, cov.copy(), V3(*map(float, a)), cov.copy()),
                    'sensor_msgs/msg/Imu')
            if k % 5 == 0:                                   # stamped steer_latency after it was measured
                sl = st + steer_late
                hs = Header(Time(sl // 1_000_000_000, sl % 1_000_000_000), 'base_link') if steer_late else h
                w.write(conns['/vehicle/steering_report'], sl + 3_000_000,
                        store.serialize_cdr(Steer(hs, np.float32(hand[k]), 1), 'vendor_msgs/msg/SteeringReport'))
            if k % 2 == 0:
                rad = [float(sim.sensors_clean[f'wheel_speed_{wh}'][k]) / (p.R_f if wh[0] == 'f' else p.R_r)
                       for wh in ('fl', 'fr', 'rl', 'rr')]
                put('/vehicle/wheel_speed_report', Wheels(h, *rad), 'vendor_msgs/msg/WheelSpeedReport')
                put('/vehicle/odom', Odom(h, 'base_link', PoseC(Pose(Point(0.0, 0.0, 0.0), Q(0.0, 0.0, 0.0, 1.0)),
                                                                  np.zeros(36)),
                                          TwistC(Twist(V3(float(odom[k]), 0.0, 0.0), V3(0.0, 0.0, 0.0)), np.zeros(36))),
                    'nav_msgs/msg/Odometry')
            if truth:
                put('/reference/state', Ref(h, *(float(tr[f][k]) for f in TRUTH_FIELDS)), 'vendor_msgs/msg/ReferenceState')
            if OPTICAL_TOPIC in conns:
                put(OPTICAL_TOPIC, T['vendor_msgs/msg/OpticalReport'](h, *(float(c[k]) for c in seen)),
                    'vendor_msgs/msg/OpticalReport')
    return path


def _optical(tr: dict[str, np.ndarray], x: float, y: float, z: float) -> tuple[np.ndarray, ...]:
    """What an optical sensor at (x, y, z) from O on the body reads: its point's velocity over the
    ground in body axes, O's plus omega x (x, y, z) (with the pitch rate), and its angle in degrees."""
    u = tr['u'] + tr['q'] * z - tr['r'] * y
    v = tr['v'] + tr['r'] * x - tr['p'] * z
    return u, v, np.degrees(np.arctan2(v, u))


# -- what the user writes --------------------------------------------------------------------------
#: the suite's race car with wings and a floor (ClA 3 m^2 on its 1.5 m^2, 42 % of it on the front
#: axle: at 45 m/s 0.5 of its weight), outside the table: ``downforce_comparison``
AERO_RACE_CAR = dataclasses.replace(VEHICLES['race_car'], name='race_car_aero', description=(
    'race car with downforce: ClA 3.0 m^2, 42 % front'), params={**VEHICLES['race_car'].params, 'Cl': 2.0,
                                                                'aero_balance': 0.42})


def config_dict(vehicle: Vehicle, sensors: str, adapt: dict | None = None) -> dict[str, Any]:
    """The estimator configuration a user writes for the vehicle: its parameters (the source's
    observer equivalent, with the source's own roll-axis height), the sensor set at its places."""
    from ..model import PARAM_NAMES
    p = vehicle.source()
    eq = p.observer_equivalent()
    vehicle_sec = {k: float(eq[k]) for k in PARAM_NAMES if k in eq and k != 'C_alpha'}
    if sensors != '4acc':
        x, _, z = imu_point(vehicle, p)
        z_axis = vehicle.imu_z - p.roll_axis_height
        imu = {'ax_imu': {'kind': 'accel_x', 'axle': 'cog', 'x': x, 'z': z_axis},
               'ay_imu': {'kind': 'accel_y', 'axle': 'cog', 'x': x, 'z': z_axis},
               'roll_rate': {}, 'yaw_rate': {}}
        sec = {s: imu[s] for s in SENSOR_SETS[sensors]}
    else:
        import vehicle_source_sim as vss
        lay = vss.SensorLayout()                 # the boxes above the axles (write_log's)
        sec = {'ax_front': {'kind': 'accel_x', 'axle': 'front', 'z': lay.front_dz},
               'ay_front': {'kind': 'accel_y', 'axle': 'front', 'z': lay.front_dz},
               'ax_rear': {'kind': 'accel_x', 'axle': 'rear', 'z': lay.rear_dz},
               'ay_rear': {'kind': 'accel_y', 'axle': 'rear', 'z': lay.rear_dz}}
    cfg = {'vehicle': vehicle_sec, 'sensors': sec, 'adapt': dict(adapt or {}),
           'filter': {'T': FILTER_T}, 'input_timeout': 0.5, 'sideslip_point': 'reference'}
    # every car's loads move with its longitudinal acceleration (not in the paper's (9)); their
    # open differentials and brakes give an axle's two wheels the same torque
    cfg['model'] = {'pitch_load_transfer': True, 'differential': 'open', **vehicle.model_options}
    return cfg


def mapping_dict(vehicle: Vehicle, sensors: str, truth: bool, w: str = 'wheels', axle: str | None = None
                 ) -> dict[str, Any]:
    """The mapping file a user writes for the log, w from the wheels of ``axle`` (default: the
    driven ones) and w_free from the other axle's (``w='wheels'``; ``'driven_wheels'``: not
    mapped); with ``w='odometry'`` as for a log without wheel speeds, w from the odometry speed
    alone."""
    p = vehicle.source()
    imu = {'ax_imu': ('/imu/data', 'linear_acceleration.x'), 'ay_imu': ('/imu/data', 'linear_acceleration.y'),
           'roll_rate': ('/imu/data', 'angular_velocity.x'), 'yaw_rate': ('/imu/data', 'angular_velocity.z'),
           'ax_front': ('/imu/front', 'linear_acceleration.x'), 'ay_front': ('/imu/front', 'linear_acceleration.y'),
           'ax_rear': ('/imu/rear', 'linear_acceleration.x'), 'ay_rear': ('/imu/rear', 'linear_acceleration.y')}
    odometry = {'from': 'vehicle_speed', **ODOMETRY}
    axle = axle or vehicle.model_options.get('driven_axle', 'front')          # w: the driven wheels' speed
    radius = {'front': p.R_f, 'rear': p.R_r}

    def axle_wheels(a: str) -> dict[str, Any]:
        return {f'{a}_{side}': {'topic': '/vehicle/wheel_speed_report', 'field': f'{a}_{side}', 'scale': radius[a]}
                for side in ('left', 'right')}
    wheels = {**axle_wheels(axle), 'fallback': odometry}
    out: dict[str, Any] = {
        'format': 'vehicle_estimator/bag_mapping', 'version': 1, 'description': f'accuracy suite: {vehicle.name}',
        'time': {'source': 'header', 'step_on': '/imu/front' if sensors == '4acc' else '/imu/data'},
        'sensors': {s: {'topic': imu[s][0], 'field': imu[s][1]} for s in SENSOR_SETS[sensors]},
        'inputs': {
            'steer': {'topic': '/vehicle/steering_report', 'field': 'steering_wheel_angle',
                      'scale': DEG / vehicle.steering_ratio, 'convention': 'SAE'},
            'w': odometry if w == 'odometry' else wheels},
    }
    if w == 'wheels':
        out['inputs']['w_free'] = axle_wheels('rear' if axle == 'front' else 'front')
    if truth:
        out['truth'] = {k: {'topic': '/reference/state', 'field': k} for k in TRUTH_FIELDS}
    return out


# -- the workflow ----------------------------------------------------------------------------------
@dataclass
class Row:
    vehicle: str
    scenario: str
    sensors: str
    rms: dict[str, dict[str, float]] = field(default_factory=dict)    # variant -> quantity -> RMS
    nis: dict[str, float] = field(default_factory=dict)               # variant -> mean NIS / dof


def _cli(argv: Sequence[str]) -> None:
    import contextlib
    import io
    from ..cli import main
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        rc = main(list(argv))
    if rc:
        raise RuntimeError(f'vehicle-estimator {" ".join(argv)} failed ({rc}):\n{out.getvalue()[-2000:]}')


def _write(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def design_noise(vehicle: Vehicle, sensors: str, work: Path, log_only: bool = True, w: str = 'wheels'
                 ) -> dict[str, Path]:
    """The two noise designs of a vehicle and sensor set (without ``log_only`` only the one from
    the reference run), through ``identify --config``, and the mappings (w: ``W_INPUTS``) that the
    replays of ``evaluate`` and ``own_log_design`` read."""
    d = work / vehicle.name
    cfg = _write(d / f'config_{sensors}.yaml', config_dict(vehicle, sensors))
    with_truth = _write(d / f'mapping_{sensors}_truth.yaml', mapping_dict(vehicle, sensors, True, w))
    without = _write(d / f'mapping_{sensors}.yaml', mapping_dict(vehicle, sensors, False, w))
    ref = d / 'noise_identification'
    if not ref.exists():
        write_log(simulate(vehicle, 'noise_identification', seed=1), vehicle, ref, seed=1)
    out = {'truth': d / f'noise_{sensors}_truth.yaml'}
    _cli(['identify', str(ref), '--config', str(cfg), '--mapping', str(with_truth), '--out', str(out['truth'])])
    if log_only:
        log = d / 'random_steer'
        if not log.exists():
            write_log(simulate(vehicle, 'random_steer'), vehicle, log, seed=2)
        out['log'] = d / f'noise_{sensors}_log.yaml'
        _cli(['identify', str(log), '--config', str(cfg), '--mapping', str(without), '--out', str(out['log'])])
    return out


def scenario_log(vehicle: Vehicle, name: str, work: Path) -> Path:
    """The vehicle's log of scenario ``name`` under ``work``, written on first use (its own seed)."""
    log = work / vehicle.name / name
    if not log.exists():
        write_log(simulate(vehicle, name), vehicle, log, seed=log_seed(name))
    return log


def evaluate(vehicle: Vehicle, name: str, sensors: str, noise: dict[str, Path], work: Path,
             adaptive: bool = False) -> Row:
    """One scenario of the vehicle replayed with each design, and the linear baseline; with
    ``adaptive`` also with the log-only design and ``noise.adaptive`` on."""
    from ..bags.replay import replay
    d = work / vehicle.name
    log = scenario_log(vehicle, name, work)
    mapping = d / f'mapping_{sensors}_truth.yaml'
    row = Row(vehicle.name, name, sensors)
    variants = [*noise.items()] + ([('adaptive', noise['log'])] if adaptive and 'log' in noise else [])
    for variant, nf in variants:
        cfg = config_dict(vehicle, sensors)
        cfg['noise'] = {'file': str(nf), 'adaptive': variant == 'adaptive'}
        res = replay(log, cfg, d / f'out_{name}_{sensors}_{variant}', mapping=mapping, csv=False, plots=False,
                     overwrite=True, baseline='linear' if variant == 'truth' else None)
        rms = {k: v['rms'] for k, v in res.summary['rms_vs_truth'].items()}
        row.rms[f'ekf_{variant}'] = {k: rms[k] for k in ('sideslip', 'v', 'r', 'roll')}
        if variant == 'truth':
            row.rms['linear'] = {k: rms[f'linear_{k}'] for k in ('sideslip', 'v', 'r', 'roll')}
        c = res.summary['consistency']
        row.nis[f'ekf_{variant}'] = c['mean_nis'] / c['mean_dof']
    truth = _reference(log)
    row.rms['zero'] = {'sideslip': float(np.sqrt(np.mean(truth ** 2)))}
    return row


def own_log_design(vehicle: Vehicle, name: str, sensors: str, work: Path) -> dict[str, Any]:
    """What a user with this one log and no reference does: ``identify --config`` on the log
    without its truth, then ``replay`` of the same log with those matrices. Returns the replay's
    consistency (mean NIS, its 95 % band, inside) and sideslip RMS against the reference."""
    from ..bags.replay import replay
    d = work / vehicle.name
    scenario_log(vehicle, name, work)
    cfg = d / f'config_{sensors}.yaml'
    noise = d / f'noise_{sensors}_{name}_own.yaml'
    _cli(['identify', str(d / name), '--config', str(cfg), '--mapping', str(d / f'mapping_{sensors}.yaml'),
          '--out', str(noise)])
    config = config_dict(vehicle, sensors)
    config['noise'] = {'file': str(noise)}
    res = replay(d / name, config, d / f'out_{name}_{sensors}_own', mapping=d / f'mapping_{sensors}_truth.yaml',
                 csv=False, plots=False, overwrite=True)
    c = res.summary['consistency']
    return {'mean_nis': c['mean_nis'], 'dof': c['mean_dof'], 'band_95': tuple(c['band_95']),
            'inside': bool(c['inside_band']), 'sideslip': res.summary['rms_vs_truth']['sideslip']['rms']}


def driven_axle_comparison(vehicle: Vehicle, sensors: str, work: Path, name: str = 'power_in_turn'
                           ) -> dict[str, dict[str, float]]:
    """A rear-driven vehicle's log of ``name`` replayed as configured (``model.driven_axle: rear``,
    w from the rear wheels) and read as front-driven with w from its free-rolling front wheels
    (what the observer assumed before it had the option), the other axle's wheels not mapped
    (``wheel_comparison``)."""
    return wheel_comparison(vehicle, sensors, work, name, {'rear': ('rear', 'driven_wheels'),
                                                             'front': ('front', 'driven_wheels')})


def free_wheels_comparison(vehicle: Vehicle, sensors: str, work: Path, name: str = 'brake_in_turn'
                           ) -> dict[str, dict[str, float]]:
    """The log of ``name`` replayed with the free axle's wheels mapped (``inputs.w_free``) and
    without (its braking slip inferred from ``brake_share_rear``): ``wheel_comparison``."""
    axle = vehicle.model_options.get('driven_axle', 'front')
    return wheel_comparison(vehicle, sensors, work, name, {'w_free': (axle, 'wheels'),
                                                             'inferred': (axle, 'driven_wheels')})


def wheel_comparison(vehicle: Vehicle, sensors: str, work: Path, name: str,
                     variants: dict[str, tuple[str, str]]) -> dict[str, dict[str, float]]:
    """The log of ``name`` replayed per variant label -> (the configured driven axle, the
    mapping's wheels: ``W_INPUTS``): ``comparison``."""
    setups = {}
    for label, (axle, w) in variants.items():
        cfg = config_dict(vehicle, sensors)
        cfg['model']['driven_axle'] = axle
        setups[label] = (cfg, mapping_dict(vehicle, sensors, True, w, axle=axle))
    return comparison(vehicle, sensors, work, name, setups)


def downforce_comparison(vehicle: Vehicle, sensors: str, work: Path, name: str = 'fast_random_steer'
                         ) -> dict[str, dict[str, float]]:
    """A car with downforce (``AERO_RACE_CAR``) replayed with its downforce configured (``ClA``,
    ``aero_balance``) and without it (``ClA`` 0): ``comparison``."""
    setups = {}
    for label in ('downforce', 'none'):
        cfg = config_dict(vehicle, sensors)
        if label == 'none':
            cfg['vehicle']['ClA'] = 0.0
        setups[label] = (cfg, mapping_dict(vehicle, sensors, True))
    return comparison(vehicle, sensors, work, name, setups)


def comparison(vehicle: Vehicle, sensors: str, work: Path, name: str,
               setups: dict[str, tuple[dict, dict]]) -> dict[str, dict[str, float]]:
    """The log of ``name`` replayed per variant label -> (configuration, mapping), each with the
    matrices identified on its reference run with that configuration and mapping: RMS errors of
    sideslip, u, v, r and mean NIS / dof."""
    from ..bags.replay import replay
    d = work / vehicle.name
    log = scenario_log(vehicle, name, work)
    ref = d / 'noise_identification'
    if not ref.exists():
        write_log(simulate(vehicle, 'noise_identification', seed=1), vehicle, ref, seed=1)
    out = {}
    for label, (cfg, mapping) in setups.items():
        paths = {k: d / f'{k}_{sensors}_{label}.yaml' for k in ('config', 'mapping', 'noise')}
        _write(paths['config'], cfg)
        _write(paths['mapping'], mapping)
        _cli(['identify', str(ref), '--config', str(paths['config']), '--mapping', str(paths['mapping']),
              '--out', str(paths['noise'])])
        cfg = {**cfg, 'noise': {'file': str(paths['noise'])}}
        res = replay(log, cfg, d / f'out_{name}_{sensors}_{label}', mapping=paths['mapping'], csv=False,
                     plots=False, overwrite=True)
        rms = res.summary['rms_vs_truth']
        c = res.summary['consistency']
        out[label] = {**{k: rms[k]['rms'] for k in ('sideslip', 'u', 'v', 'r')}, 'nis': c['mean_nis'] / c['mean_dof']}
    return out


#: an optical sensor on the front bumper, to the right (``optical_reference``): a mapping's
#: ``truth.sideslip.position``
OPTICAL_POINT = {'axle': 'front', 'x': 1.0, 'y': -0.5, 'z': 0.1}


def optical_reference(vehicle: Vehicle, sensors: str, noise: Path, work: Path, name: str = 'step_steer'
                      ) -> dict[str, dict[str, float]]:
    """The scenario's log with an optical sensor at ``OPTICAL_POINT`` beside the reference,
    replayed three times: its sideslip compared at its point (``position`` in the mapping), the
    same read as if it were at O (no position), and the reference's own at O. Per replay the
    EKF's and the linear KF's sideslip RMS and the estimate column compared."""
    from ..bags.replay import replay
    from ..model import BodyPoint
    d = work / vehicle.name
    eq = config_dict(vehicle, sensors)['vehicle']
    log = d / f'{name}_optical'
    if not log.exists():
        at = BodyPoint(**OPTICAL_POINT).from_O(*(np.array([eq[k]]) for k in ('b', 'c', 'h', 'hf', 'hr')))
        write_log(simulate(vehicle, name), vehicle, log, seed=log_seed(name),
                  optical=tuple(float(a[0]) for a in at))
    optical = {'topic': OPTICAL_TOPIC, 'field': 'angle', 'scale': DEG}
    truth = {'at_point': {**optical, 'position': OPTICAL_POINT}, 'as_if_at_o': optical, 'reference': None}
    cfg = config_dict(vehicle, sensors)
    cfg['noise'] = {'file': str(noise)}
    out = {}
    for tag, entry in truth.items():
        mapping = mapping_dict(vehicle, sensors, True)
        if entry is not None:
            mapping['truth']['sideslip'] = entry
        res = replay(log, cfg, d / f'out_{name}_{sensors}_optical_{tag}', csv=False, plots=False, overwrite=True,
                     mapping=_write(d / f'mapping_{sensors}_optical_{tag}.yaml', mapping), baseline='linear')
        rms = res.summary['rms_vs_truth']
        out[tag] = {'ekf': rms['sideslip']['rms'], 'linear': rms['linear_sideslip']['rms'],
                    'estimate': rms['sideslip']['estimate']}
    return out


def _reference(log: Path) -> np.ndarray:
    """The reference sideslip of a log, at the filter's steps (every second IMU sample)."""
    from rosbags.highlevel import AnyReader
    out = []
    with AnyReader([Path(log)]) as r:
        conns = [c for c in r.connections if c.topic == '/reference/state']
        for conn, _, raw in r.messages(connections=conns):
            out.append(r.deserialize(raw, conn.msgtype).sideslip)
    return np.asarray(out[::int(round(FILTER_T / LOG_T))])


def suite(vehicles: Sequence[str], scenarios: Sequence[str], sensor_sets: Sequence[str], work: str | Path,
          adaptive: bool = False, w: str = 'wheels') -> list[Row]:
    work = Path(work)
    rows = []
    for vn in vehicles:
        car = find_vehicle(vn)
        for sensors in sensor_sets:
            noise = design_noise(car, sensors, work, w=w)
            rows += [evaluate(car, sc, sensors, noise, work, adaptive) for sc in scenarios]
    return rows


#: the adapted pair of ``adapt_stiffness``: started 20 % low with a 30 % prior, drifting 5 % a minute
STIFFNESS_START = 0.8
STIFFNESS_PRIOR = 0.3
STIFFNESS_DRIFT = 0.05


def adapt_stiffness(vehicle: Vehicle, sensors: str, noise: Path, work: Path, inputs: str = 'interpolate',
                    log: str = 'random_steer', latency: dict[str, float] | None = None, w: str = 'wheels'
                    ) -> dict[str, dict[str, float]]:
    """C_alpha_f and C_alpha_r adapted on the vehicle's random-steer log (``log``) from 20 % below
    their value (the configured vehicle keeps the true values elsewhere): final value, 1 sigma and
    the small-slip truth (the source tyres' cornering stiffness at their static load). ``inputs``,
    ``latency``: the mapping's ``time.inputs`` and ``time.latency``; ``w`` as ``mapping_dict``'s."""
    from ..bags.replay import replay
    d = work / vehicle.name
    eq = vehicle.source().observer_equivalent()
    adapt = {k: {'initial': STIFFNESS_START * eq[k], 'std': STIFFNESS_PRIOR * eq[k], 'drift': STIFFNESS_DRIFT,
                 'lower': 0.2 * eq[k], 'upper': 5.0 * eq[k]} for k in ('C_alpha_f', 'C_alpha_r')}
    cfg = config_dict(vehicle, sensors, adapt)
    cfg['vehicle'].update({k: STIFFNESS_START * eq[k] for k in adapt})       # what the user believes
    cfg['noise'] = {'file': str(noise)}
    mapping = mapping_dict(vehicle, sensors, False, w)
    mapping['time'].update({'inputs': inputs, 'latency': latency or {}})
    tag = f'{log}_{sensors}_{inputs}' + ('_latency' if latency else '')
    res = replay(d / log, cfg, d / f'out_stiffness_{tag}', mapping=_write(d / f'mapping_{tag}.yaml', mapping),
                 csv=False, plots=False, overwrite=True)
    tab = res.table
    return {k: {'final': float(tab[k][-1]), 'std': float(tab[f'{k}_std'][-1]), 'truth': float(eq[k])} for k in adapt}


#: the prior (1 sigma) of an estimated sensor offset by kind, m/s^2 and rad/s
OFFSET_PRIOR = {'accel_x': 0.5, 'accel_y': 0.5, 'gyro_x': 0.05, 'gyro_z': 0.05}


def sensor_offsets(vehicle: Vehicle, sensors: str, noise: Path, work: Path, offsets: dict[str, float],
                   estimate: bool, log: str = 'random_steer') -> dict[str, Any]:
    """The vehicle's log read with ``offsets`` added to the named sensors' readings (the
    mapping's ``offset``: what a biased sensor reads), replayed with the offset of every
    offset sensor's kind adapted from 0 (``bias_<kind>``, a constant) or not: the sideslip RMS
    and each adapted offset's final value and 1 sigma."""
    from .. import config as cfgmod
    from ..bags.replay import replay
    d = work / vehicle.name
    cfg = config_dict(vehicle, sensors)
    kind = {s.name: s.kind for s in cfgmod.from_dict(cfg, vehicle.name).sensors.sensors}
    priors = {f'bias_{kind[s]}': OFFSET_PRIOR[kind[s]] for s in offsets} if estimate else {}
    cfg['adapt'] = {n: {'initial': 0.0, 'std': std} for n, std in sorted(priors.items())}
    cfg['noise'] = {'file': str(noise)}
    mapping = mapping_dict(vehicle, sensors, True)
    for s, value in offsets.items():
        mapping['sensors'][s]['offset'] = value
    tag = f'{log}_{sensors}_offsets' + ('_estimated' if estimate else '')
    res = replay(d / log, cfg, d / f'out_{tag}', mapping=_write(d / f'mapping_{tag}.yaml', mapping),
                 csv=False, plots=False, overwrite=True)
    return {'sideslip': res.summary['rms_vs_truth']['sideslip']['rms'], 'offsets': res.summary['parameters']}


def smoother_and_fit(vehicle: Vehicle, sensors: str, noise: Path, work: Path) -> dict[str, Any]:
    """On the vehicle's random-steer log (issue 23): the sideslip RMS of the forward EKF and of
    the RTS smoother (``replay --smooth``, one buffer over the log), and C_alpha_f, C_alpha_r
    fitted by maximum likelihood (``vehicle-estimator fit``) from 20 % below their value, with
    their small-slip truth; the adapted EKF's figures are ``adapt_stiffness``'s."""
    from ..bags.fit import run as fit
    from ..bags.replay import replay
    d = work / vehicle.name
    cfg = config_dict(vehicle, sensors)
    cfg['noise'] = {'file': str(noise)}
    res = replay(d / 'random_steer', cfg, d / f'out_smooth_{sensors}', mapping=d / f'mapping_{sensors}_truth.yaml',
                 csv=False, plots=False, overwrite=True, smooth=60.0)
    rms = res.summary['rms_vs_truth']
    eq = vehicle.source().observer_equivalent()
    names = ('C_alpha_f', 'C_alpha_r')
    cfg['vehicle'].update({k: STIFFNESS_START * eq[k] for k in names})
    path = _write(d / f'config_fit_{sensors}.yaml', cfg)
    result, _ = fit(d / 'random_steer', path, names, d / f'fit_{sensors}', mapping=d / f'mapping_{sensors}.yaml',
                    overwrite=True, slice_points=5)
    return {'sideslip': rms['sideslip']['rms'], 'sideslip_smooth': rms['sideslip_smooth']['rms'],
            'fit': {k: {'value': float(v), 'std': float(s), 'truth': float(eq[k])}
                    for k, v, s in zip(names, result.values, result.std)},
            'verdict': result.identifiability['verdict']}
