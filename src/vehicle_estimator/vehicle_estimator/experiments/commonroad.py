"""CommonRoad's multi-body vehicle model as an independent source of the accuracy suite.

``commonroad-vehicle-models`` (TUM's CommonRoad project, on PyPI; the ``[validate]`` extra) holds
``vehicle_dynamics_mb``: a sprung body with roll, pitch and heave on two unsprung axles with their
own roll, heave and lateral compliance, four wheel spins, and the PAC2002 magic formula with
combined slip and camber, with the parameter sets of real cars (``parameters_vehicle1..3``: Ford
Escort, BMW 320i, VW Vanagon, all on one tyre). Nothing of it is shared with this project's source
simulator. Here it is integrated as published -- its parameter files, its tyre, its steering and
acceleration constraints -- with fixed-step RK4 at 1 kHz through the suite's scenarios, and each
run is written by ``accuracy.write_log`` as the same foreign log as the source simulator's. The
estimator's configuration of each car is derived from the published parameter set alone
(``derive``), never from the estimator's results.

**Frames.** The multi-body model is written in SAE axes: x forward, y right, z down, yaw, roll
and pitch right-handed about them (its "left" wheels sit at y = -T/2, a positive steer angle
turns right, z is measured downwards, positive pitch lifts the nose, positive roll lowers the
right side). Its lateral and vertical velocities are those of the sprung body's centre of mass S
along the yawing, unrolled axes. The estimator and the logs use REP-103 (x forward, y left,
z up), a rotation by pi about x: u, p, roll and longitudinal quantities keep their sign; v, q, r,
pitch, steer angle, lateral and vertical quantities change it (``_to_rep``). Roll and pitch are
taken as the ZYX Euler angles of the sprung body, whose angular velocity and specific force in
body axes follow from them (``_body_truth``). The reference point O is the body point on the roll
axis below S (the estimator's ``sideslip_point: reference``); ``sideslip_cog`` is S's.

**Inputs.** The model's inputs are the road-wheel steering rate and a longitudinal acceleration
(turned into drive or brake torque by its torque splits). A steering actuator follows the
scenario's road-wheel angle (``STEER_GAIN``) within the model's own rate limit (0.4 rad/s for
these cars); the acceleration is 0 (the suite's cruise torque balances road load, which the
multi-body model does not have) but for braking in the turn (``BRAKE``) and for the
noise-identification run (the source simulator's throttle programme, as the acceleration it gives
Table 1's car).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import accuracy as acc

DT = 1e-3                    # s: the integration step (fixed-step RK4)
SETTLE = 1.0                 # s of straight running before t = 0: init_mb's state is not at rest in heave
STEER_GAIN = 40.0            # 1/s: steering actuator, road-wheel rate per angle error (then the model's limit)
BRAKE = -3.0                 # m/s^2 between BRAKE_WINDOW (s) of braking in the turn: the acceleration input
BRAKE_WINDOW = (4.0, 6.5)
G = 9.81                     # the multi-body model's own
MAX_ANGLE = 30.0 * acc.DEG   # roll or pitch beyond it: the car has tipped or spun, the run is void


def _vehiclemodels():
    try:
        import vehiclemodels
        from vehiclemodels import init_mb, vehicle_dynamics_mb, vehicle_parameters
    except ImportError:
        raise ImportError("the CommonRoad source needs commonroad-vehicle-models: "
                          "pip install 'vehicle_estimator[validate]'") from None
    return vehiclemodels, init_mb.init_mb, vehicle_dynamics_mb.vehicle_dynamics_mb, vehicle_parameters


@dataclass(frozen=True)
class Derived:
    """What the suite's configuration, mapping and log writer read of a source vehicle (the part
    of ``vehicle_source_sim.SourceParams`` they use): the observer parameters (``derive``), the
    height above ground of the body point S whose specific force the run gives (the sprung
    mass's centre), the roll axis' height below it, the rolling radii."""

    eq: dict[str, float]
    h_cg: float
    roll_axis_height: float
    R_f: float
    R_r: float

    def observer_equivalent(self) -> dict[str, float]:
        return dict(self.eq)


def derive(p: Any) -> dict[str, float]:
    """The estimator's vehicle parameters from a CommonRoad parameter set (docs/accuracy.md):

    * m the total mass; Ixx the sprung mass's roll inertia about its centre (the unsprung masses
      do not roll with the body), Izz the model's yaw inertia, Ixz its product;
    * b, c = the model's a, b (the sprung centre to the axles: the point its yaw and lateral
      equations are written about); h the published total CoG height (HCG, given "for conversion
      to other vehicle models") above the roll axis, h0 the roll axis there, hf, hr the CoG
      height less each roll-centre height (h_raf, h_rar);
    * Kf, Kr: per axle the corner springs at the track (K_s T^2/2) less the auxiliary torsion
      stiffness (K_ts, negative when it stiffens), in series with the tyres' vertical springs
      (K_zt T^2/2): the body's roll against the road. Bf, Br: the dampers at the track, K_sd T^2/2,
      seen through the tyres' springs in series: (K_t / (K_s + K_t))^2 of it, the low-frequency
      term of the series impedance (the damper moves by that share of the body's roll);
    * tyres at small slip, static load F_z (init_mb's): C_alpha = |p_ky1| F_z per tyre (the
      model's K_y = p_ky1 F_z, so proportional to the load: C_alpha_load = 1), K_x = p_kx1 F_z at the front
      (proportional to the load as well: K_x_load = 1); mu = p_dy1 (lateral peak, no
      camber); in normalised slip the model's magic formula is the estimator's with C = p_cy1,
      B = 1/C, D = 1, E = p_ey1;
    * camber: the wheels lean by gamma = phi + D z_S (z_S the spring's deflection, T/2 of the
      suspension's share of the roll), camber_gain = 1 + D T/2 K/K_suspension per axle; the
      tyre's camber is worth the slip angle (p_ky1 p_hy3 + p_vy3)/p_ky1 per radian at small
      camber (camber_thrust), less the offsets p_hy1, p_vy1, which switch with sign(gamma) and
      which no camber thrust describes. That slip has the sign of a tyre pushing away from its
      lean (a real tyre pushes toward it), which the observer has as a wheel leaning against the
      roll: camber_gain < 0;
    * brake_share_rear = (1 - T_sb) / T_sb, the rear brakes' torque over the front's.
    """
    L = p.a + p.b
    Fz_f = 0.5 * (p.m_s * G * p.b / L + p.m_uf * G)
    Fz_r = 0.5 * (p.m_s * G * p.a / L + p.m_ur * G)
    h_ra = p.h_raf + (p.h_rar - p.h_raf) * p.a / L
    eq = {'m': p.m, 'Ixx': p.I_Phi_s, 'Izz': p.I_z, 'Ixz': p.I_xz_s, 'b': p.a, 'c': p.b, 'h': p.h_cg - h_ra,
          'h0': h_ra, 'hf': p.h_cg - p.h_raf, 'hr': p.h_cg - p.h_rar, 'tf': p.T_f, 'tr': p.T_r}
    tyre = p.tire
    # the slip angle a camber of 1 rad is worth at small camber (the model's S_hy, S_vy less their
    # sign-switching offsets p_hy1, p_vy1): positive here, where a real tyre's is negative, so its
    # tyres push away from their lean, as the observer's wheels would leaning against the roll
    camber_slip = (tyre.p_ky1 * tyre.p_hy3 + tyre.p_vy3) / tyre.p_ky1
    for axle, K_s, K_sd, K_ts, track, D in (('f', p.K_sf, p.K_sdf, p.K_tsf, p.T_f, p.D_f),
                                            ('r', p.K_sr, p.K_sdr, p.K_tsr, p.T_r, p.D_r)):
        suspension = 0.5 * K_s * track ** 2 - K_ts
        tyres = 0.5 * p.K_zt * track ** 2
        eq[f'K{axle}'] = 1.0 / (1.0 / suspension + 1.0 / tyres)
        # (K_s + i w B) K_t / (K_s + K_t + i w B) = K + i w B (K_t / (K_s + K_t))^2 + O(w^2)
        eq[f'B{axle}'] = 0.5 * K_sd * track ** 2 * (tyres / (suspension + tyres)) ** 2
        # gamma = phi + D z_S: the spring's deflection z_S = T/2 of the suspension's share of the roll
        eq[f'camber_gain_{axle}'] = -np.sign(camber_slip) * (1.0 + D * track / 2.0 * eq[f'K{axle}'] / suspension)
    eq['camber_thrust'] = abs(camber_slip)
    eq['brake_share_rear'] = (1.0 - p.T_sb) / p.T_sb      # T_sb: the front axle's share of the brake torque
    eq.update(C_alpha_f=abs(tyre.p_ky1) * Fz_f, C_alpha_r=abs(tyre.p_ky1) * Fz_r, K_x=tyre.p_kx1 * Fz_f,
              mu=tyre.p_dy1, B=1.0 / tyre.p_cy1, C=tyre.p_cy1, D=1.0, E=tyre.p_ey1, C_alpha_load=1.0, K_x_load=1.0)
    eq['C_alpha'] = 0.5 * (eq['C_alpha_f'] + eq['C_alpha_r'])
    return {k: float(v) for k, v in eq.items()}


@dataclass
class CommonRoadRun:
    """A run sampled at ``T`` as ``accuracy.write_log`` reads a source-simulator run: REP-103
    truth at O and S, noise-free steer and wheel speeds (``wheel_speed_<w>`` = omega R)."""

    params: Derived
    truth: dict[str, np.ndarray]
    sensors_clean: dict[str, np.ndarray]
    sensor_positions: dict[str, tuple[float, float, float]]
    T: float

    @property
    def N(self) -> int:
        return len(self.truth['u'])


@dataclass(frozen=True)
class CommonRoadVehicle:
    """A CommonRoad parameter set driven through the suite: the log's steering ratio (it only
    scales the hand-wheel report, which the mapping inverts), the IMU's place (x ahead of S, z
    above the ground, m) and the speed of the manoeuvres."""

    name: str
    vehicle_id: int
    description: str
    steering_ratio: float = 15.0
    imu_x: float = 0.0
    imu_z: float = 0.45
    speed: float = 15.0

    @property
    def model_options(self) -> dict[str, str]:
        """The model's tyres take their slip from the sprung mass's lateral velocity (x[10] in
        vehicle_dynamics_mb), S's, not the roll axis'; its engine torque goes to the front
        (T_se 1) or the rear (T_se 0)."""
        return {'slip_point': 'cog', 'driven_axle': 'front' if self.parameters().T_se >= 0.5 else 'rear'}

    def parameters(self) -> Any:
        return _vehiclemodels()[3].setup_vehicle_parameters(vehicle_id=self.vehicle_id)

    def source(self) -> Derived:
        p = self.parameters()
        L = p.a + p.b
        return Derived(derive(p), float(p.h_s), float(p.h_raf + (p.h_rar - p.h_raf) * p.a / L), float(p.R_w),
                       float(p.R_w))

    def simulate(self, name: str, seed: int = 11) -> CommonRoadRun:
        """The car through scenario ``name`` of the suite (or the identification run)."""
        p = self.parameters()
        X, F = integrate(p, *programme(self, name, seed))
        return to_run(self, p, X, F)


def programme(vehicle: CommonRoadVehicle, name: str, seed: int):
    """(initial speed, steer(t), acceleration(t)) on the 1 kHz grid: the suite's road-wheel
    angle (REP-103, rad), or the source simulator's identification programme."""
    import vehicle_source_sim as vss
    sc = vss.get_scenario(name) if name == 'noise_identification' else acc.scenario(name, vehicle)
    t = np.arange(int(round(sc.duration / DT)) + 1) * DT
    d = vss.SourceParams()
    raw = sc.inputs(np.random.default_rng(np.random.SeedSequence([seed & 0xFFFFFFFF, sc.stream_key, 1])), t, d)
    if 'throttle' in raw:                # the identification programme: throttle about the cruise point
        thr0 = vss.scenarios.cruise_torque(d, 20.0) / d.T_max
        accel = (np.asarray(raw['throttle']) - thr0) * d.T_max / (d.m * d.R_f)
    elif name == 'brake_in_turn':
        accel = np.where((t >= BRAKE_WINDOW[0]) & (t < BRAKE_WINDOW[1]), BRAKE, 0.0)
    else:
        accel = np.zeros_like(t)
    speed = vehicle.speed if name == 'noise_identification' else sc.speed
    return speed, np.asarray(raw['steer'], dtype=float), accel


def integrate(p: Any, speed: float, steer: np.ndarray, accel: np.ndarray,
              every: int = int(round(acc.LOG_T / DT))) -> tuple[np.ndarray, np.ndarray]:
    """RK4 at ``DT`` from init_mb's straight running at ``speed`` (``SETTLE`` s first, inputs 0),
    inputs held over each step; states X and their derivatives F at every ``every``-th step."""
    import vehicle_source_sim as vss
    _, init_mb, mb, _ = _vehiclemodels()
    n_settle = int(round(SETTLE / DT))
    n = len(steer)
    x = np.asarray(init_mb([0.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0], p), dtype=float)
    X, F = [], []
    for k in range(-n_settle, n):
        # SAE: the model's steer is minus REP-103's
        u = [STEER_GAIN * (-steer[k] - x[2]), accel[k]] if k >= 0 else [-STEER_GAIN * x[2], 0.0]
        k1 = np.asarray(mb(list(x), u, p))
        if k >= 0 and k % every == 0:
            X.append(x.copy())
            F.append(k1)
        k2 = np.asarray(mb(list(x + 0.5 * DT * k1), u, p))
        k3 = np.asarray(mb(list(x + 0.5 * DT * k2), u, p))
        k4 = np.asarray(mb(list(x + DT * k3), u, p))
        x = x + DT / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(x)) or max(abs(x[6]), abs(x[8])) > MAX_ANGLE:
            raise vss.SimulationError(f'CommonRoad multi-body model left its range at t = {k * DT:.3f} s '
                                      f'(roll {x[6]:.3g} rad, pitch {x[8]:.3g} rad)')
    return np.array(X), np.array(F)


def _to_rep(vec: np.ndarray) -> np.ndarray:
    """SAE body axes to REP-103's: (x, y, z) -> (x, -y, -z)."""
    return vec * np.array([1.0, -1.0, -1.0])


def _body_rates(phi, theta, dphi, dtheta, dpsi):
    """SAE body angular velocity from ZYX Euler angles and rates."""
    return np.stack([dphi - dpsi * np.sin(theta),
                     dtheta * np.cos(phi) + dpsi * np.cos(theta) * np.sin(phi),
                     -dtheta * np.sin(phi) + dpsi * np.cos(theta) * np.cos(phi)], axis=-1)


def _to_body(phi, theta, vec):
    """A vector in the yawing, unrolled axes into the rolled and pitched body's (ZYX, SAE)."""
    x = np.cos(theta) * vec[:, 0] - np.sin(theta) * vec[:, 2]
    z1 = np.sin(theta) * vec[:, 0] + np.cos(theta) * vec[:, 2]
    return np.stack([x, np.cos(phi) * vec[:, 1] + np.sin(phi) * z1, -np.sin(phi) * vec[:, 1] + np.cos(phi) * z1],
                    axis=-1)


def _body_truth(X: np.ndarray, F: np.ndarray) -> dict[str, np.ndarray]:
    """S's velocity, specific force, angular velocity and acceleration in REP-103 body axes."""
    phi, theta = X[:, 6], X[:, 8]
    args = (phi, theta, X[:, 7], X[:, 9], X[:, 5])
    rates = (X[:, 7], X[:, 9], F[:, 7], F[:, 9], F[:, 5])
    omega = _body_rates(*args)
    h = 1e-30                     # complex step: the exact time derivative of the body rates
    omega_dot = _body_rates(*(a + 1j * h * d for a, d in zip(args, rates))).imag / h
    velocity = np.column_stack([X[:, 3], X[:, 10], X[:, 12]])
    # inertial acceleration of S less gravity, in the yawing axes: u' - r v, v' + r u, z'' - g
    force = np.column_stack([F[:, 3] - X[:, 5] * X[:, 10], F[:, 10] + X[:, 5] * X[:, 3], F[:, 12] - G])
    out = {}
    for key, value in (('vel', _to_body(phi, theta, velocity)), ('force', _to_body(phi, theta, force)),
                       ('omega', omega), ('omega_dot', omega_dot)):
        out[key] = _to_rep(value)
    return out


def to_run(vehicle: CommonRoadVehicle, p: Any, X: np.ndarray, F: np.ndarray) -> CommonRoadRun:
    """The truth (REP-103): u, v at O, the body rates, roll and pitch, sideslip at O and at S,
    S's specific force and angular acceleration; the 4acc boxes' places (``accuracy.config_dict``'s)."""
    import vehicle_source_sim as vss
    derived = vehicle.source()
    b = _body_truth(X, F)
    r_O = np.array([0.0, 0.0, derived.roll_axis_height - derived.h_cg])      # O from S
    vel_O = b['vel'] + np.cross(b['omega'], r_O)
    truth = {'u': vel_O[:, 0], 'v': vel_O[:, 1], 'u_cg': b['vel'][:, 0], 'v_cg': b['vel'][:, 1], 'roll': X[:, 6],
             'pitch': -X[:, 8]}
    for i, axis in enumerate('pqr'):
        truth[axis] = b['omega'][:, i]
        truth[f'{axis}dot'] = b['omega_dot'][:, i]
    for i, axis in enumerate('xyz'):
        truth[f'a{axis}_cg'] = b['force'][:, i]
    truth['sideslip'] = np.arctan2(truth['v'], truth['u'])
    truth['sideslip_cog'] = np.arctan2(truth['v_cg'], truth['u_cg'])
    clean = {'steer': -X[:, 2]}
    for i, wheel in enumerate(('fl', 'fr', 'rl', 'rr')):
        clean[f'wheel_speed_{wheel}'] = X[:, 23 + i] * p.R_w
    lay = vss.SensorLayout()
    front = (p.a + lay.front_dx, lay.front_y, p.h_raf + lay.front_dz - p.h_s)
    rear = (-p.b + lay.rear_dx, lay.rear_y, p.h_rar + lay.rear_dz - p.h_s)
    positions = {'ax_front': front, 'ay_front': front, 'ax_rear': rear, 'ay_rear': rear}
    return CommonRoadRun(derived, truth, clean, positions, acc.LOG_T)


VEHICLES: dict[str, CommonRoadVehicle] = {v.name: v for v in (
    CommonRoadVehicle('cr_ford_escort', 1, 'CommonRoad vehicle 1 (Ford Escort): 1226 kg, front drive',
                      steering_ratio=16.0),
    CommonRoadVehicle('cr_bmw_320i', 2, 'CommonRoad vehicle 2 (BMW 320i): 1093 kg, rear drive'),
    CommonRoadVehicle('cr_vw_vanagon', 3, 'CommonRoad vehicle 3 (VW Vanagon): 1479 kg, CoG 0.75 m high, rear drive',
                      steering_ratio=18.0, imu_z=0.6),
)}
