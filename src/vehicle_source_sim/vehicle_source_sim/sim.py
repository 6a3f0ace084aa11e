"""``simulate()``: scenario -> trimmed initial state -> RK4 -> truth, sensors, true parameters."""
from __future__ import annotations

import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import model as M
from .params import (OBSERVER_PARAMETER_NAMES, PERTURBATION_MAP, SENSOR_NAMES, ConfigError, NoiseConfig,
                     SensorLayout, SourceParams, observer_equivalent_arrays)
from .scenarios import Scenario, get_scenario

#: Grid of the input tables (steer, drive-torque demand, brake torque, parameter perturbations),
#: s. Inputs are linear between its points; it does not depend on the integration step, so
#: halving the step integrates exactly the same input functions.
INPUT_DT = 0.005
DEFAULT_DT = 0.001
#: The time over which a parameter perturbation ``perturb={name: lambda}`` drifts by lambda |eta|
#: (one standard deviation of a random walk): lambda is a relative drift per minute, the reading
#: the estimator's ``adapt.<name>.drift`` shares (``vehicle_estimator.filters.noise.random_walk``).
DRIFT_HORIZON = 60.0
#: |roll| or |pitch| beyond which a run is reported as a roll-over instead of returned.
ROLLOVER_ANGLE = math.radians(30.0)


class SimulationError(RuntimeError):
    """The integration produced non-finite values or the inputs are unusable."""


@dataclass
class SimResult:
    """One run, sampled at t_k = k T (k = 0..N-1). REP-103 body axes, SI units throughout."""

    t: np.ndarray
    T: float
    scenario: str
    seed: int
    truth: dict[str, np.ndarray]
    inputs: dict[str, np.ndarray]
    sensors: dict[str, np.ndarray]
    sensors_clean: dict[str, np.ndarray]
    eta_true: dict[str, np.ndarray]
    params: SourceParams
    sensor_positions: dict[str, tuple[float, float, float]]
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    layout: SensorLayout = field(default_factory=SensorLayout)
    perturb: dict[str, float] = field(default_factory=dict)
    dt: float = DEFAULT_DT

    @property
    def N(self) -> int:
        return len(self.t)

    # --- flat views and files --------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """All time histories in one flat dict: ``t``, ``truth.u``, ``sensors.ay_front``, ..."""
        out: dict[str, np.ndarray] = {'t': self.t}
        for group in ('truth', 'inputs', 'sensors', 'sensors_clean', 'eta_true'):
            for k, v in getattr(self, group).items():
                out[f'{group}.{k}'] = np.asarray(v)
        return out

    def meta(self) -> dict:
        return {'T': self.T, 'scenario': self.scenario, 'seed': self.seed, 'dt': self.dt,
                'params': self.params.as_dict(), 'noise': self.noise.std(), 'layout': asdict(self.layout),
                'perturb': dict(self.perturb),
                'sensor_positions': {k: list(v) for k, v in self.sensor_positions.items()}}

    def save_npz(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, __meta__=np.array(json.dumps(self.meta())), **self.to_arrays())
        return path

    @classmethod
    def load_npz(cls, path: str | Path) -> SimResult:
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z['__meta__']))
            groups: dict[str, dict[str, np.ndarray]] = {g: {} for g in
                                                       ('truth', 'inputs', 'sensors', 'sensors_clean', 'eta_true')}
            for key in z.files:
                if '.' in key:
                    g, name = key.split('.', 1)
                    groups[g][name] = z[key]
            t = z['t']
        return cls(t=t, T=float(meta['T']), scenario=meta['scenario'], seed=int(meta['seed']),
                   params=SourceParams(**meta['params']), noise=NoiseConfig(**meta['noise']),
                   layout=SensorLayout(**meta['layout']), perturb=meta['perturb'], dt=float(meta['dt']),
                   sensor_positions={k: tuple(v) for k, v in meta['sensor_positions'].items()}, **groups)

    def to_csv(self, path: str | Path) -> Path:
        """Every time history as one column (header row with the flat names)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrs = self.to_arrays()
        names = [n for n in arrs if np.ndim(arrs[n]) == 1]
        data = np.column_stack([arrs[n] for n in names])
        np.savetxt(path, data, delimiter=',', header=','.join(names), comments='', fmt='%.9g')
        return path


def specific_force_at(res: SimResult, point: tuple[float, float, float]) -> np.ndarray:
    """The noise-free specific force (N, 3) of an accelerometer fixed to the body at ``point``
    (x, y, z from the CoG, REP-103 body axes, m), from the run's truth: a virtual sensor anywhere
    on the body, computed as the run's own accelerometers are."""
    tr = res.truth
    fng = np.column_stack([tr['ax_cg'], tr['ay_cg'], tr['az_cg']])
    omega = np.column_stack([tr['p'], tr['q'], tr['r']])
    omdot = np.column_stack([tr['pdot'], tr['qdot'], tr['rdot']])
    r = np.broadcast_to(np.asarray(point, dtype=float), fng.shape)
    return fng + np.cross(omdot, r) + np.cross(omega, np.cross(omega, r))


def load_npz(path: str | Path) -> SimResult:
    return SimResult.load_npz(path)


# ------------------------------------------------------------------------------------------------
def trim_straight(params: SourceParams, speed: float, Tdem: float, pv: np.ndarray | None = None,
                  steer: float = 0.0, Tbr: float = 0.0) -> np.ndarray:
    """Steady straight running at ``speed``: pitch, heave, w and wheel speeds in equilibrium.

    Solved by Newton's method for: no vertical velocity or acceleration of the CoG, no pitch
    acceleration, and wheel speeds that keep their slip constant while the vehicle accelerates
    (or decelerates) at whatever rate the drive torque, the brake torque ``Tbr`` and road load give.
    """
    pv = M.param_vector(params) if pv is None else pv
    x = np.zeros(M.NX)
    x[0] = speed
    x[16] = Tdem
    moving = abs(speed) > 0.1
    R = np.array([params.R_f, params.R_f, params.R_r, params.R_r])
    if moving:
        x[12:16] = speed / R
    unknown = [7, 9, 2] + ([12, 13, 14, 15] if moving else [])

    def residual(z):
        xx = x.copy()
        xx[unknown] = z
        xd, _ = M.rhs_once(xx, pv, steer, Tdem, Tbr)
        th = xx[7]
        res = [xd[9], -math.sin(th) * xd[0] + math.cos(th) * xd[2], xd[4]]
        if moving:
            res += list((xd[12:16] - xx[12:16] * xd[0] / xx[0]) * R)
        return np.array(res)

    z = x[unknown].copy()
    scale = np.array([1e-6, 1e-6, 1e-6] + [1e-6 * max(abs(speed), 1.0)] * (len(unknown) - 3))
    for _ in range(40):
        f = residual(z)
        if np.max(np.abs(f)) < 1e-11:
            break
        J = np.empty((len(z), len(z)))
        for j in range(len(z)):
            dz = np.zeros_like(z)
            dz[j] = scale[j]
            J[:, j] = (residual(z + dz) - residual(z - dz)) / (2 * scale[j])
        z = z - np.linalg.solve(J, f)
    else:  # pragma: no cover - would mean an unusable parameter set
        raise SimulationError(f'trim did not converge at {speed} m/s (residual {np.max(np.abs(f)):.3g})')
    x[unknown] = z
    return x


def _seed_sequence(seed: int, scenario: Scenario, *extra: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFF, scenario.stream_key, *extra])


def _perturbations(perturb: Mapping[str, float], params: SourceParams, seed: int, scenario: Scenario,
                   n: int) -> dict[str, np.ndarray]:
    """eps(t): a random walk (Wiener process) from 0 whose change over ``DRIFT_HORIZON`` has the
    standard deviation lambda |eta|, on the input grid; mapped onto source parameters."""
    eta0 = params.observer_equivalent()
    deltas: dict[str, np.ndarray] = {}
    for name in sorted(perturb):
        lam = perturb[name]
        if name not in PERTURBATION_MAP:
            raise ConfigError(f'perturb: unknown parameter {name!r}; valid keys: {", ".join(PERTURBATION_MAP)}')
        if isinstance(lam, bool) or not isinstance(lam, (int, float)) or not math.isfinite(lam) or lam < 0:
            raise ConfigError(f'perturb: {name!r} needs a relative drift per minute lambda >= 0, got {lam!r}')
        if lam == 0:
            continue
        rng = np.random.default_rng(_seed_sequence(seed, scenario, 7, zlib.crc32(name.encode())))
        scale = abs(eta0[name])
        steps = rng.standard_normal(n) * (lam * scale * math.sqrt(INPUT_DT / DRIFT_HORIZON))
        steps[0] = 0.0
        eps = np.clip(np.cumsum(steps), -0.9 * scale, 0.9 * scale)     # keep every parameter physical
        for src, factor in PERTURBATION_MAP[name]:
            deltas[src] = deltas.get(src, 0.0) + factor * eps
    return deltas


def simulate(scenario: str | Scenario, *, seed: int = 0, duration: float | None = None,
             params: SourceParams | None = None, perturb: dict[str, float] | None = None,
             T: float = 0.02, noise: NoiseConfig | None = None, sensors: SensorLayout | None = None,
             dt: float = DEFAULT_DT) -> SimResult:
    """Run ``scenario`` and return truth, inputs, sensors and true parameters sampled every ``T``.

    ``dt`` is the internal RK4 step (``T`` must be a whole multiple of it). ``perturb`` maps
    observer-parameter names to lambda: that parameter follows eta + eps(t), a random walk that
    drifts by lambda |eta| (1 sigma) per minute (see docs).
    """
    sc = get_scenario(scenario)
    params = SourceParams() if params is None else params
    noise = NoiseConfig() if noise is None else noise
    layout = SensorLayout() if sensors is None else sensors
    duration = sc.duration if duration is None else float(duration)
    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f'duration must be a positive number of seconds, got {duration!r}')
    if not (T > 0 and dt > 0):
        raise ValueError(f'T and dt must be positive, got T={T!r}, dt={dt!r}')
    sub = int(round(T / dt))
    if sub < 1 or abs(sub * dt - T) > 1e-9 * T:
        raise ValueError(f'T = {T} s must be a whole multiple of the integration step dt = {dt} s')
    n_samples = int(math.floor(duration / T + 1e-9)) + 1

    # inputs on the input grid
    n_in = int(math.ceil(duration / INPUT_DT)) + 3
    t_in = np.arange(n_in) * INPUT_DT
    rng_in = np.random.default_rng(_seed_sequence(seed, sc, 1))
    raw = sc.inputs(rng_in, t_in, params)
    steer = np.asarray(raw['steer'], dtype=float)
    if 'drive_torque' in raw:
        Tdem = np.asarray(raw['drive_torque'], dtype=float)
        throttle = Tdem / params.T_max if params.T_max > 0 else np.zeros_like(Tdem)
    else:
        throttle = np.asarray(raw['throttle'], dtype=float)
        Tdem = throttle * params.T_max
    Tbr = np.asarray(raw.get('brake_torque', np.zeros_like(t_in)), dtype=float)
    for name, arr in (('steer', steer), ('drive torque', Tdem), ('brake torque', Tbr)):
        if arr.shape != t_in.shape or not np.all(np.isfinite(arr)):
            raise SimulationError(f'scenario {sc.name!r}: {name} input must be finite with shape {t_in.shape}')
    if np.any(Tbr < 0.0):
        raise SimulationError(f'scenario {sc.name!r}: brake torque must be >= 0 (a brake only opposes the '
                              f'wheels\' spin), got {Tbr.min():g} N m')

    deltas = _perturbations(perturb or {}, params, seed, sc, n_in)
    pv_base = M.param_vector(params)
    pidx = np.array([M.PV_INDEX[k] for k in deltas], dtype=np.int64)
    U = np.column_stack([steer, Tdem, Tbr] + [deltas[k] for k in deltas])      # columns M.U_*

    pv0 = pv_base.copy()
    for j, k in enumerate(deltas):
        pv0[pidx[j]] += U[0, M.U_PARAMS + j]
    x0 = trim_straight(params, sc.speed, float(Tdem[0]), pv0, Tbr=float(Tbr[0]))

    X, n_ok = M.integrate(x0, pv_base, pidx, U, INPUT_DT, float(dt), n_samples, sub, ROLLOVER_ANGLE)
    t = np.arange(n_samples) * T
    if n_ok < n_samples:
        k = n_ok - 1
        if np.all(np.isfinite(X[k])):
            raise SimulationError(
                f'scenario {sc.name!r}: the vehicle rolled/pitched over ({math.degrees(ROLLOVER_ANGLE):.0f} deg '
                f'exceeded at t = {t[k]:.2f} s); the model has no body-to-ground contact, so it is not valid '
                f'beyond two-wheel lift')
        raise SimulationError(f'scenario {sc.name!r}: non-finite state at t = {t[k]:.3f} s')
    XD, AUX, INP, PV = M.evaluate(X, t, pv_base, pidx, U, INPUT_DT)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(AUX))):
        bad = int(np.argmax(~np.all(np.isfinite(X), axis=1) | ~np.all(np.isfinite(AUX), axis=1)))
        raise SimulationError(f'scenario {sc.name!r}: non-finite state at t = {t[bad]:.3f} s')

    thr = np.interp(t, t_in, throttle)
    return _build_result(sc, seed, t, T, dt, X, XD, AUX, INP, PV, thr, params, noise, layout, dict(perturb or {}))


def _build_result(sc, seed, t, T, dt, X, XD, AUX, INP, PV, throttle, params, noise, layout, perturb) -> SimResult:
    """The run's outputs (docs/source_model.md, "Outputs"): truth, inputs, clean and noisy
    sensors, the observer-equivalent parameters."""
    col = {n: PV[:, i] for i, n in enumerate(M.PV_NAMES)}
    truth = _body_truth(col, X, XD)
    fng = AUX[:, M.A_FNG:M.A_FNG + 3] / col['m'][:, None]
    truth['ax_cg'], truth['ay_cg'], truth['az_cg'] = fng[:, 0], fng[:, 1], fng[:, 2]
    truth['drag_x'], truth['drag_y'], truth['drag_z'] = (AUX[:, M.A_AERO + i] for i in range(3))
    _wheel_truth(truth, col, X, XD, AUX)
    inputs = {'steer': INP[:, 0], 'throttle': throttle, 'drive_torque': X[:, 16],
              'drive_torque_demand': INP[:, 1], 'brake_torque': INP[:, 2]}
    clean = _clean_sensors(col, X, XD, INP, fng, truth, params, layout)
    noisy = _noisy_sensors(clean, noise, seed, sc, len(t))
    eta = observer_equivalent_arrays({k: col[k] for k in col})
    eta = {k: (np.full(len(t), float(v)) if np.ndim(v) == 0 else np.asarray(v, dtype=float)) for k, v in eta.items()}
    return SimResult(t=t, T=float(T), scenario=sc.name, seed=int(seed), truth=truth, inputs=inputs,
                     sensors=noisy, sensors_clean=clean, eta_true=eta, params=params,
                     sensor_positions=layout.positions(params), noise=noise, layout=layout,
                     perturb=perturb, dt=float(dt))


def _body_truth(col: dict[str, np.ndarray], X: np.ndarray, XD: np.ndarray) -> dict[str, np.ndarray]:
    """The body's motion: at the reference point O (on the roll axis, the line through both
    roll centres, below the CoG; what the observer estimates) and at the CoG."""
    truth: dict[str, np.ndarray] = {}
    u, v, w = X[:, 0], X[:, 1], X[:, 2]
    p, q, r = X[:, 3], X[:, 4], X[:, 5]
    ud, vd, wd, pd, qd, rd = (XD[:, i] for i in range(6))
    L = col['b'] + col['c']
    h_O = col['h_rc_f'] + (col['h_rc_r'] - col['h_rc_f']) * col['b'] / L
    zO = h_O - col['h_cg']
    truth['u'] = u + q * zO
    truth['v'] = v - p * zO
    truth['p'] = p
    truth['r'] = r
    truth['roll'] = X[:, 6]
    truth['udot'] = ud + qd * zO
    truth['vdot'] = vd - pd * zO
    truth['pdot'] = pd
    truth['rdot'] = rd
    truth['u_cg'] = u
    truth['v_cg'] = v
    truth['w'] = w
    truth['q'] = q
    truth['pitch'] = X[:, 7]
    truth['yaw'] = X[:, 8]
    truth['heave'] = X[:, 9]
    truth['X'] = X[:, 10]
    truth['Y'] = X[:, 11]
    truth['sideslip'] = np.arctan2(truth['v'], truth['u'])      # at O (ISO 8855's vehicle sideslip)
    truth['sideslip_cog'] = np.arctan2(v, u)
    truth['qdot'] = qd
    truth['wdot'] = wd
    return truth


_WHEEL_OUTPUTS = (('Fz', M.W_FZ), ('Fx', M.W_FX), ('Fy', M.W_FY), ('alpha', M.W_ALPHA), ('kappa', M.W_KAPPA),
                  ('camber', M.W_CAMBER), ('steer', M.W_DELTA), ('susp_compression', M.W_DEFL),
                  ('jacking', M.W_JACK), ('susp_force', M.W_SUSP), ('susp_rate', M.W_DDOT),
                  ('slip_vx', M.W_VX), ('slip_vy', M.W_VY), ('rolling_resistance', M.W_MRR),
                  ('cp_x', M.W_CPX), ('cp_y', M.W_CPY), ('cp_z', M.W_CPZ), ('brake_torque', M.W_BRAKE))


def _wheel_truth(truth: dict[str, np.ndarray], col: dict[str, np.ndarray], X: np.ndarray, XD: np.ndarray,
                 AUX: np.ndarray) -> None:
    """Per wheel: spin speed, wheel speed, the auxiliary outputs (``_WHEEL_OUTPUTS``), then the
    spin accelerations, into ``truth``."""
    radius = {'fl': col['R_f'], 'fr': col['R_f'], 'rl': col['R_r'], 'rr': col['R_r']}
    for i, wname in enumerate(M.WHEELS):
        om = X[:, 12 + i]
        truth[f'omega_{wname}'] = om
        truth[f'wheel_speed_{wname}'] = om * radius[wname]
        base = M.A_WHEEL + M.W_N * i
        for nm, j in _WHEEL_OUTPUTS:
            truth[f'{nm}_{wname}'] = AUX[:, base + j]
    for i, wname in enumerate(M.WHEELS):
        truth[f'omegadot_{wname}'] = XD[:, 12 + i]


def _clean_sensors(col: dict[str, np.ndarray], X: np.ndarray, XD: np.ndarray, INP: np.ndarray, fng: np.ndarray,
                   truth: dict[str, np.ndarray], params: SourceParams, layout: SensorLayout) -> dict[str, np.ndarray]:
    """Noise-free sensor values ("Sensor model"): specific force (non-gravitational force / mass)
    at body-fixed points, gyros, steer, wheel speeds; in ``SENSOR_NAMES`` order."""
    p, q, r = X[:, 3], X[:, 4], X[:, 5]
    pd, qd, rd = XD[:, 3], XD[:, 4], XD[:, 5]
    omega = np.stack([p, q, r], axis=1)
    omdot = np.stack([pd, qd, rd], axis=1)
    clean: dict[str, np.ndarray] = {}
    for pair, axle_x, rc_nom, dx, y, dz in (
            ('front', col['b'], params.h_rc_f, layout.front_dx, layout.front_y, layout.front_dz),
            ('rear', -col['c'], params.h_rc_r, layout.rear_dx, layout.rear_y, layout.rear_dz)):
        rP = np.stack([axle_x + dx, np.full_like(axle_x, y), (rc_nom + dz) - col['h_cg']], axis=1)
        f = fng + np.cross(omdot, rP) + np.cross(omega, np.cross(omega, rP))
        clean[f'ax_{pair}'] = f[:, 0]
        clean[f'ay_{pair}'] = f[:, 1]
    clean['roll_rate'] = p.copy()
    clean['yaw_rate'] = r.copy()
    clean['steer'] = INP[:, 0].copy()
    for wname in M.WHEELS:
        clean[f'wheel_speed_{wname}'] = truth[f'wheel_speed_{wname}'].copy()
    return {k: clean[k] for k in SENSOR_NAMES}


def _noisy_sensors(clean: dict[str, np.ndarray], noise: NoiseConfig, seed: int, sc: Scenario,
                   n: int) -> dict[str, np.ndarray]:
    """The sensors with white Gaussian noise (paper eq. (11)) of ``noise``'s standard deviations;
    every channel draws its samples, so the streams stay aligned."""
    rng_noise = np.random.default_rng(_seed_sequence(seed, sc, 2))
    std = noise.std()
    noisy = {}
    for k in SENSOR_NAMES:
        e = rng_noise.standard_normal(n)
        noisy[k] = clean[k] + std[k] * e
    return noisy


__all__ = ['DEFAULT_DT', 'INPUT_DT', 'SimResult', 'SimulationError', 'load_npz', 'simulate', 'specific_force_at',
           'trim_straight']
