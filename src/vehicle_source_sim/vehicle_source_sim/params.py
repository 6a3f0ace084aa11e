"""Parameters of the source vehicle model, their units and descriptions, YAML loading.

Every parameter is SI (angles in rad). The defaults are those of the paper's Table 1 where the
table gives one, and documented engineering choices for a small front-wheel-drive car elsewhere;
``config/source_vehicle.yaml`` carries the same values with units and one-line descriptions
(the tests check that the file and these defaults agree).

Derived quantities (static wheel loads, anti-roll-bar stiffness, damper rates, roll-axis
height at the CoG, the observer-equivalent Table-1 parameters) are computed here, so that the
model, the scenarios and the documentation use one set of formulas.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A configuration value or key that cannot be used (the message names it)."""


def _p(default: float, unit: str, description: str, *, lower: float | None = None,
       upper: float | None = None, group: str = '') -> Any:
    return field(default=default, metadata={'unit': unit, 'description': description,
                                            'lower': lower, 'upper': upper, 'group': group})


DEG = math.pi / 180.0


@dataclass(frozen=True)
class SourceParams:
    """Physical and numerical parameters of the source vehicle (REP-103 body axes, SI)."""

    # --- mass and inertia (whole vehicle, about the CoG) -------------------------------------
    m: float = _p(830.0, 'kg', 'total vehicle mass (all of it in the rigid body; wheels massless vertically)',
                  lower=1.0, group='mass')
    Ixx: float = _p(600.0, 'kg m^2', 'roll moment of inertia about the CoG', lower=1.0, group='mass')
    Iyy: float = _p(1100.0, 'kg m^2', 'pitch moment of inertia about the CoG (not in Table 1: m * (1.15 m)^2)',
                    lower=1.0, group='mass')
    Izz: float = _p(1300.0, 'kg m^2', 'yaw moment of inertia about the CoG', lower=1.0, group='mass')
    Ixz: float = _p(80.0, 'kg m^2', "roll/yaw product of inertia, paper's sign: REP-103 tensor [[Ixx,0,Ixz],[0,Iyy,0],[Ixz,0,Izz]]",
                    group='mass')
    # --- geometry ---------------------------------------------------------------------------
    b: float = _p(1.1, 'm', 'CoG to front axle, longitudinal', lower=0.05, group='geometry')
    c: float = _p(1.4, 'm', 'CoG to rear axle, longitudinal', lower=0.05, group='geometry')
    tf: float = _p(1.5, 'm', 'front track', lower=0.1, group='geometry')
    tr: float = _p(1.5, 'm', 'rear track', lower=0.1, group='geometry')
    h_cg: float = _p(0.647, 'm', 'CoG height above ground at static ride height (Table 1: h + h0)',
                     lower=0.05, group='geometry')
    h_rc_f: float = _p(0.197, 'm', 'front force-based roll-centre height above ground (Table 1: h + h0 - hf)',
                       group='geometry')
    h_rc_r: float = _p(0.397, 'm', 'rear force-based roll-centre height above ground (Table 1: h + h0 - hr)',
                       group='geometry')
    sv_slope_f: float = _p(0.05, '-', 'front side-view force-line slope (wheel centre to pitch centre): anti-lift',
                           group='geometry')
    sv_slope_r: float = _p(0.05, '-', 'rear side-view force-line slope (wheel centre to pitch centre): anti-squat',
                           group='geometry')
    # --- suspension -------------------------------------------------------------------------
    k_spring_f: float = _p(18000.0, 'N/m', 'front spring wheel rate per corner (ride frequency ~1.40 Hz)',
                           lower=1.0, group='suspension')
    k_spring_r: float = _p(16000.0, 'N/m', 'rear spring wheel rate per corner (ride frequency ~1.49 Hz)',
                           lower=1.0, group='suspension')
    Kf: float = _p(34000.0, 'N m/rad', 'front total roll stiffness: springs k_spring_f*tf^2/2 + anti-roll bar',
                   lower=0.0, group='suspension')
    Kr: float = _p(22500.0, 'N m/rad', 'rear total roll stiffness: springs k_spring_r*tr^2/2 + anti-roll bar',
                   lower=0.0, group='suspension')
    Bf: float = _p(1700.0, 'N m s/rad', 'front roll damping: damper wheel rate 2*Bf/tf^2 per corner',
                   lower=0.0, group='suspension')
    Br: float = _p(1700.0, 'N m s/rad', 'rear roll damping: damper wheel rate 2*Br/tr^2 per corner',
                   lower=0.0, group='suspension')
    camber_static_f: float = _p(-1.0 * DEG, 'rad', 'front static camber (ISO: positive = top of wheel leaning outboard)',
                                group='suspension')
    camber_static_r: float = _p(-1.5 * DEG, 'rad', 'rear static camber (ISO: positive = top of wheel leaning outboard)',
                                group='suspension')
    camber_gain_f: float = _p(0.7, 'rad/rad', 'front camber change relative to road per body roll (1: wheel tilts with body)',
                              group='suspension')
    camber_gain_r: float = _p(0.5, 'rad/rad', 'rear camber change relative to road per body roll (1: wheel tilts with body)',
                              group='suspension')
    roll_steer_f: float = _p(0.0, 'rad/rad', 'front roll steer: road-wheel steer (positive left) per body roll',
                             group='suspension')
    roll_steer_r: float = _p(0.0, 'rad/rad', 'rear roll steer: road-wheel steer (positive left) per body roll',
                             group='suspension')
    # --- wheels, driveline, road load ---------------------------------------------------------
    R_f: float = _p(0.29, 'm', 'front tyre rolling radius (wheel_speed = omega * R)', lower=0.05, group='driveline')
    R_r: float = _p(0.29, 'm', 'rear tyre rolling radius', lower=0.05, group='driveline')
    Iw_f: float = _p(0.9, 'kg m^2', 'front wheel spin inertia (wheel, tyre, brake disc, half shaft share)',
                     lower=1e-3, group='driveline')
    Iw_r: float = _p(0.7, 'kg m^2', 'rear wheel spin inertia', lower=1e-3, group='driveline')
    T_max: float = _p(600.0, 'N m', 'total drive torque at the driven wheels at full throttle (open differentials)',
                      lower=0.0, group='driveline')
    tau_drive: float = _p(0.1, 's', 'first-order lag of the drive torque behind its demand', lower=1e-3,
                          group='driveline')
    drive_split: float = _p(1.0, '-', "share of the drive torque on the front axle (1: front drive, 0: rear "
                            "drive), left/right equal", lower=0.0, upper=1.0, group='driveline')
    brake_balance: float = _p(0.8, '-', 'share of the brake torque on the front axle, left/right equal (front locks first)',
                              lower=0.0, upper=1.0, group='driveline')
    f_rr: float = _p(0.015, '-', 'rolling resistance coefficient (moment f_rr * Fz * R on each wheel)', lower=0.0,
                     group='driveline')
    v_rr: float = _p(0.5, 'm/s', 'speed scale of the tanh regularisation of rolling resistance at standstill',
                     lower=1e-3, group='driveline')
    rho_air: float = _p(1.2, 'kg/m^3', 'air density', lower=0.0, group='aero')
    Cd: float = _p(0.36, '-', 'aerodynamic drag coefficient', lower=0.0, group='aero')
    A_front: float = _p(1.9, 'm^2', 'frontal area', lower=0.0, group='aero')
    h_aero: float = _p(0.5, 'm', 'height above ground of the line of action of the drag force', group='aero')
    Cl: float = _p(0.0, '-', 'aerodynamic downforce coefficient (on A_front; positive pressing the car down, 0: no '
                   'downforce)', group='aero')
    aero_balance: float = _p(0.5, '-', "the front axle's share of the downforce", lower=0.0, upper=1.0, group='aero')
    # --- tyres ------------------------------------------------------------------------------
    C_alpha: float = _p(35000.0, 'N/rad', 'cornering stiffness of each tyre at its static load (slope B*C*D*C_alpha); '
                        'the rear tyres: C_alpha_rear_ratio times it', lower=1.0, group='tyre')
    C_alpha_rear_ratio: float = _p(1.0, '-', "rear tyres' cornering stiffness over the front tyres'", lower=0.05,
                                   group='tyre')
    K_x: float = _p(35000.0, 'N', 'longitudinal slip stiffness of each tyre at its static load (proportional to Fz)',
                    lower=1.0, group='tyre')
    mu: float = _p(1.0, '-', 'peak lateral friction coefficient at static load and zero camber', lower=0.01,
                   group='tyre')
    B_y: float = _p(0.714, '-', 'lateral magic-formula stiffness factor of the normalised slip', lower=1e-3,
                    group='tyre')
    C_y: float = _p(1.4, '-', 'lateral magic-formula shape factor', lower=1e-3, upper=2.0, group='tyre')
    D_y: float = _p(1.0, '-', 'lateral magic-formula peak factor (of mu Fz)', lower=1e-3, group='tyre')
    E_y: float = _p(-0.2, '-', 'lateral magic-formula curvature factor', upper=1.0, group='tyre')
    B_x: float = _p(0.606, '-', 'longitudinal magic-formula stiffness factor (B_x*C_x*D_x = 1)', lower=1e-3,
                    group='tyre')
    C_x: float = _p(1.65, '-', 'longitudinal magic-formula shape factor', lower=1e-3, upper=2.0, group='tyre')
    D_x: float = _p(1.0, '-', 'longitudinal magic-formula peak factor (of mu_x Fz)', lower=1e-3, group='tyre')
    E_x: float = _p(-0.3, '-', 'longitudinal magic-formula curvature factor', upper=1.0, group='tyre')
    mu_x_ratio: float = _p(1.05, '-', 'longitudinal / lateral friction (axes of the friction ellipse)', lower=0.1,
                           group='tyre')
    cs_peak_load: float = _p(2.0, '-', 'load Fz/Fz0 at which cornering stiffness peaks: C_alpha*sin(2 atan(z/zp))/sin(2 atan(1/zp))',
                             lower=0.1, group='tyre')
    mu_load_exp: float = _p(0.1, '-', 'load sensitivity of friction: mu(Fz) = mu * (Fz/Fz0)^(-mu_load_exp)',
                            lower=0.0, upper=0.9, group='tyre')
    camber_thrust: float = _p(0.08, 'rad/rad', 'camber thrust: equivalent slip angle per rad of wheel lean (C_gamma/C_alpha)',
                              group='tyre')
    mu_camber: float = _p(4.0, '1/rad^2', 'camber friction loss: mu * (1 - mu_camber * camber^2)', lower=0.0,
                          group='tyre')
    # --- environment and numerics ------------------------------------------------------------
    g: float = _p(9.81, 'm/s^2', 'gravitational acceleration', lower=0.0, group='numerics')
    v_reg_long: float = _p(5.0, 'm/s', 'slip-ratio denominator regularisation: |Vx| above it, (Vx^2+v^2)/(2v) below',
                           lower=0.01, group='numerics')
    v_reg_lat: float = _p(1.0, 'm/s', 'slip-angle denominator regularisation: |Vx| above it, (Vx^2+v^2)/(2v) below',
                          lower=0.01, group='numerics')

    # ------------------------------------------------------------------------------------------
    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ConfigError(f'parameter {f.name!r} must be a number, got {value!r}')
            if not math.isfinite(float(value)):
                raise ConfigError(f'parameter {f.name!r} must be finite, got {value!r}')
            lo, hi = f.metadata['lower'], f.metadata['upper']
            if lo is not None and value < lo:
                raise ConfigError(f'parameter {f.name!r} = {value} is below its lower bound {lo} {f.metadata["unit"]}')
            if hi is not None and value > hi:
                raise ConfigError(f'parameter {f.name!r} = {value} is above its upper bound {hi} {f.metadata["unit"]}')
        for axle in ('f', 'r'):
            if self.arb_stiffness(axle) < 0.0:
                K = getattr(self, 'K' + axle)
                springs = self.spring_roll_stiffness(axle)
                raise ConfigError(
                    f'parameter {"K" + axle!r} = {K} N m/rad is below the roll stiffness of the springs alone '
                    f'({springs:.0f} N m/rad = k_spring_{axle} * t{axle}^2 / 2); lower k_spring_{axle} or raise {"K" + axle}')

    # --- derived quantities ---------------------------------------------------------------------
    @property
    def wheelbase(self) -> float:
        return self.b + self.c

    def static_axle_load(self, axle: str) -> float:
        """Static load of one wheel of the axle (N): m g c / (2 L) front, m g b / (2 L) rear."""
        arm = self.c if axle == 'f' else self.b
        return self.m * self.g * arm / (2.0 * self.wheelbase)

    def spring_roll_stiffness(self, axle: str) -> float:
        k = self.k_spring_f if axle == 'f' else self.k_spring_r
        t = self.tf if axle == 'f' else self.tr
        return k * t * t / 2.0

    def arb_stiffness(self, axle: str) -> float:
        """Anti-roll-bar roll stiffness (N m/rad) that makes the axle total equal Kf / Kr."""
        K = self.Kf if axle == 'f' else self.Kr
        return K - self.spring_roll_stiffness(axle)

    def damper_rate(self, axle: str) -> float:
        """Damper wheel rate per corner (N s/m) giving roll damping Bf / Br: c = 2 B / t^2."""
        B = self.Bf if axle == 'f' else self.Br
        t = self.tf if axle == 'f' else self.tr
        return 2.0 * B / (t * t)

    def ride_frequency(self, axle: str) -> float:
        """Undamped ride frequency of the corner (Hz) on its static share of the mass."""
        k = self.k_spring_f if axle == 'f' else self.k_spring_r
        return math.sqrt(k * self.g / self.static_axle_load(axle)) / (2.0 * math.pi)

    @property
    def roll_axis_height(self) -> float:
        """Height above ground of the roll axis (line through both roll centres) at the CoG."""
        return self.h_rc_f + (self.h_rc_r - self.h_rc_f) * self.b / self.wheelbase

    def observer_equivalent(self, h0: float | None = None) -> dict[str, float]:
        """The observer parameters (Table 1's and the per-axle C_alpha) of this source vehicle. With
        ``h0``: for an observer whose roll-axis height below the CoG is fixed at ``h0`` (as an
        estimator's configuration fixes it), so that h is the CoG height above ground less
        ``h0``, the quantity such an observer adapts."""
        eq = {k: float(v) for k, v in observer_equivalent_arrays(self.as_dict()).items()}
        if h0 is not None:
            eq['h'], eq['h0'] = self.h_cg - float(h0), float(h0)
        return eq

    @classmethod
    def like_observer(cls, eq: Mapping[str, float], ride_frequency: tuple[float, float] = (1.4, 1.5)) -> SourceParams:
        """A source vehicle whose observer equivalent is ``eq`` (observer parameter name ->
        value, e.g. an estimator configuration's vehicle): mass, inertias, geometry, roll
        stiffness and damping, tyres as given; what the observer has no parameter for by rules:
        the springs from ``ride_frequency`` (Hz, front, rear; lowered where the axle's roll
        stiffness leaves no room for an anti-roll bar), the pitch inertia 0.85 Izz (the
        defaults' ratio), the drive torque in proportion to the mass, the camber eq's where it
        has camber thrust, the tyre's load laws eq's where it has them (a stiffness law with
        C_alpha_load 1 and a shape, a friction falling with load), the drag, downforce, rolling
        resistance and brake balance eq's where it has them, the rest the defaults
        (camber, load-sensitive tyres, aerodynamics: the model error a real car has)."""
        d = cls()
        m, b, c = float(eq['m']), float(eq['b']), float(eq['c'])
        h_cg = float(eq['h']) + float(eq['h0'])
        kw: dict[str, float] = {'m': m, 'Ixx': eq['Ixx'], 'Izz': eq['Izz'], 'Ixz': eq['Ixz'], 'b': b, 'c': c,
                                'tf': eq['tf'], 'tr': eq['tr'], 'h_cg': h_cg, 'h_rc_f': h_cg - float(eq['hf']),
                                'h_rc_r': h_cg - float(eq['hr']), 'Kf': eq['Kf'], 'Kr': eq['Kr'], 'Bf': eq['Bf'],
                                'Br': eq['Br'], 'C_alpha': eq['C_alpha_f'],
                                'C_alpha_rear_ratio': float(eq['C_alpha_r']) / float(eq['C_alpha_f']),
                                'K_x': eq['K_x'], 'mu': eq['mu'], 'B_y': eq['B'], 'C_y': eq['C'], 'D_y': eq['D'],
                                'E_y': eq['E'], 'Iyy': 0.85 * float(eq['Izz']), 'T_max': d.T_max * m / d.m}
        for axle in ('f', 'r'):
            kw[f'roll_steer_{axle}'] = eq.get(f'roll_steer_{axle}', 0.0)
        if float(eq.get('C_alpha_load', 0.0)) == 1.0 and float(eq.get('C_alpha_load_shape', 0.0)) > 0.0:
            kw['cs_peak_load'] = 1.0 / float(eq['C_alpha_load_shape'])       # else the defaults' tyre laws
        if float(eq.get('mu_load', 0.0)) < 0.0:
            kw['mu_load_exp'] = -float(eq['mu_load'])
        if float(eq.get('CdA', 0.0)) > 0.0:                     # else the defaults' road load
            kw.update(Cd=float(eq['CdA']) / d.A_front, rho_air=float(eq.get('rho_air', d.rho_air)))
        if float(eq.get('ClA', 0.0)) > 0.0:                     # else none, as the defaults
            kw.update(Cl=float(eq['ClA']) / d.A_front, aero_balance=float(eq.get('aero_balance', d.aero_balance)),
                      rho_air=float(eq.get('rho_air', d.rho_air)))
        if float(eq.get('f_rr', 0.0)) > 0.0:
            kw['f_rr'] = float(eq['f_rr'])
        if float(eq.get('brake_share_rear', 0.0)) > 0.0:
            kw['brake_balance'] = 1.0 / (1.0 + float(eq['brake_share_rear']))
        if float(eq.get('camber_thrust', 0.0)) > 0.0:           # else the defaults' camber
            kw['camber_thrust'] = eq['camber_thrust']
            for axle in ('f', 'r'):
                kw[f'camber_static_{axle}'] = eq[f'camber_{axle}']
                kw[f'camber_gain_{axle}'] = eq[f'camber_gain_{axle}']
        for axle, f_ride, arm, t, K in (('f', ride_frequency[0], c, eq['tf'], eq['Kf']),
                                        ('r', ride_frequency[1], b, eq['tr'], eq['Kr'])):
            corner_mass = m * arm / (2.0 * (b + c))
            k = corner_mass * (2.0 * math.pi * f_ride) ** 2
            kw[f'k_spring_{axle}'] = min(k, 0.9 * 2.0 * float(K) / float(t) ** 2)
        return cls(**{k: float(v) for k, v in kw.items()})

    # --- conversion -------------------------------------------------------------------------------
    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    def replace(self, **changes: float) -> SourceParams:
        bad = sorted(set(changes) - set(PARAM_NAMES))
        if bad:
            raise ConfigError(f'unknown parameter(s) {", ".join(map(repr, bad))}; valid keys: {", ".join(PARAM_NAMES)}')
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, where: str = 'vehicle') -> SourceParams:
        """Defaults overridden by ``values``; each value a number or ``{value: x, unit: ..., ...}``."""
        if not isinstance(values, Mapping):
            raise ConfigError(f'{where}: expected a mapping of parameter names to values, got {type(values).__name__}')
        kw: dict[str, float] = {}
        for key, entry in values.items():
            if key not in PARAM_NAMES:
                raise ConfigError(f'{where}: unknown parameter {key!r}; valid keys: {", ".join(PARAM_NAMES)}')
            kw[key] = _entry_value(entry, key, PARAM_META[key]['unit'], where)
        return cls(**kw)

    @classmethod
    def from_yaml(cls, path: str | Path) -> SourceParams:
        return load_config(path)[0]


PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in fields(SourceParams))
PARAM_META: dict[str, dict[str, Any]] = {f.name: dict(f.metadata) for f in fields(SourceParams)}


def _entry_value(entry: Any, key: str, unit: str, where: str) -> float:
    if isinstance(entry, Mapping):
        allowed = {'value', 'unit', 'description'}
        bad = sorted(set(entry) - allowed)
        if bad:
            raise ConfigError(f'{where}.{key}: unknown field(s) {", ".join(bad)}; valid fields: value, unit, description')
        if 'value' not in entry:
            raise ConfigError(f'{where}.{key}: missing field value')
        if 'unit' in entry and str(entry['unit']) != unit:
            raise ConfigError(f'{where}.{key}: unit {entry["unit"]!r} given, the parameter is in {unit!r}')
        entry = entry['value']
    if isinstance(entry, bool) or not isinstance(entry, (int, float)):
        raise ConfigError(f'{where}.{key}: value must be a number, got {entry!r}')
    return float(entry)


# ------------------------------------------------------------------------------------------------
# Observer-equivalent parameters (Table 1), as arrays so that they follow perturbed parameters.
OBSERVER_PARAMETER_NAMES: tuple[str, ...] = (
    'Ixx', 'Izz', 'Ixz', 'm', 'b', 'c', 'h', 'h0', 'hf', 'hr', 'tf', 'tr',
    'Kf', 'Kr', 'Bf', 'Br', 'B', 'C', 'D', 'E', 'C_alpha', 'K_x', 'mu', 'C_alpha_f', 'C_alpha_r',
    'roll_steer_f', 'roll_steer_r', 'camber_f', 'camber_r', 'camber_gain_f', 'camber_gain_r', 'camber_thrust',
    'C_alpha_load', 'C_alpha_load_shape', 'mu_load', 'K_x_load', 'CdA', 'rho_air', 'ClA', 'aero_balance', 'f_rr',
    'brake_share_rear')


def observer_equivalent_arrays(p: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Observer parameters from source parameters (scalars or equally long arrays).

    h0 is the roll-axis height at the CoG (line through the two roll centres), h the CoG height
    above it, hf/hr the roll-centre depths below the CoG, B..E the lateral shape factors.
    """
    b = np.asarray(p['b'], dtype=float)
    c = np.asarray(p['c'], dtype=float)
    L = b + c
    h0 = p['h_rc_f'] + (np.asarray(p['h_rc_r']) - p['h_rc_f']) * b / L
    out = {
        'Ixx': p['Ixx'], 'Izz': p['Izz'], 'Ixz': p['Ixz'], 'm': p['m'], 'b': b, 'c': c,
        'h': np.asarray(p['h_cg']) - h0, 'h0': h0,
        'hf': np.asarray(p['h_cg']) - p['h_rc_f'], 'hr': np.asarray(p['h_cg']) - p['h_rc_r'],
        'tf': p['tf'], 'tr': p['tr'], 'Kf': p['Kf'], 'Kr': p['Kr'], 'Bf': p['Bf'], 'Br': p['Br'],
        'B': p['B_y'], 'C': p['C_y'], 'D': p['D_y'], 'E': p['E_y'],
        'K_x': p['K_x'], 'mu': p['mu'],
        'C_alpha_f': p['C_alpha'], 'C_alpha_r': np.asarray(p['C_alpha']) * p['C_alpha_rear_ratio'],
    }
    out['C_alpha'] = 0.5 * (out['C_alpha_f'] + out['C_alpha_r'])     # the observer's reference for both
    for axle in ('f', 'r'):                 # the same suspension and tyre terms (the observer's lean)
        out[f'roll_steer_{axle}'] = p[f'roll_steer_{axle}']
        out[f'camber_{axle}'] = p[f'camber_static_{axle}']
        out[f'camber_gain_{axle}'] = p[f'camber_gain_{axle}']
    out['camber_thrust'] = p['camber_thrust']
    # the tyre's stiffness law, sin(2 atan(z / zp)), is the observer's with k = 1 / zp; its
    # friction z^-mu_load_exp the observer's linear law with that slope at the static load
    out['C_alpha_load'] = np.ones_like(b)
    out['C_alpha_load_shape'] = 1.0 / np.asarray(p['cs_peak_load'], dtype=float)
    out['mu_load'] = -np.asarray(p['mu_load_exp'], dtype=float)
    out['K_x_load'] = np.ones_like(b)                                 # its slip stiffness: K_x Fz / Fz0
    out['CdA'] = np.asarray(p['Cd'], dtype=float) * p['A_front']      # the road load (rear rolling resistance)
    out['rho_air'] = p['rho_air']
    out['ClA'] = np.asarray(p['Cl'], dtype=float) * p['A_front']      # the downforce and its split
    out['aero_balance'] = p['aero_balance']
    out['f_rr'] = p['f_rr']
    bb = np.asarray(p['brake_balance'], dtype=float)
    out['brake_share_rear'] = (1.0 - bb) / np.maximum(bb, 1e-3)    # beyond 10 the configuration refuses it
    return {k: np.asarray(out[k], dtype=float) for k in OBSERVER_PARAMETER_NAMES}


#: How a perturbation of an observer parameter moves the source parameters: a list of
#: (source parameter, factor) so that d(source) = factor * eps(observer parameter).
PERTURBATION_MAP: dict[str, tuple[tuple[str, float], ...]] = {
    'Ixx': (('Ixx', 1.0),), 'Izz': (('Izz', 1.0),), 'Ixz': (('Ixz', 1.0),), 'm': (('m', 1.0),),
    'b': (('b', 1.0), ('c', -1.0)),          # CoG moves, wheelbase fixed
    'c': (('c', 1.0), ('b', -1.0)),
    'h': (('h_cg', 1.0),),                   # CoG height above ground (and roll axis) changes
    'h0': (('h_rc_f', 1.0), ('h_rc_r', 1.0)),  # roll axis moves up, CoG stays
    'hf': (('h_rc_f', -1.0),), 'hr': (('h_rc_r', -1.0),),
    'tf': (('tf', 1.0),), 'tr': (('tr', 1.0),),
    'Kf': (('Kf', 1.0),), 'Kr': (('Kr', 1.0),),   # through the anti-roll bar
    'Bf': (('Bf', 1.0),), 'Br': (('Br', 1.0),),   # through the damper rate
    'B': (('B_y', 1.0),), 'C': (('C_y', 1.0),), 'D': (('D_y', 1.0),), 'E': (('E_y', 1.0),),
    'C_alpha': (('C_alpha', 1.0),), 'K_x': (('K_x', 1.0),), 'mu': (('mu', 1.0),),
}


# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SensorLayout:
    """Positions of the accelerometer pairs (each pair: one longitudinal, one lateral).

    Each pair sits ``dx`` ahead of its axle, ``y`` to the left of the centre line and ``dz``
    above that axle's roll centre; the sensors are fixed to the body structure.
    """

    front_dx: float = 0.0
    front_y: float = 0.0
    front_dz: float = 0.3
    rear_dx: float = 0.0
    rear_y: float = 0.0
    rear_dz: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f'sensors.{f.name}: must be a finite number (m), got {v!r}')

    def positions(self, params: SourceParams) -> dict[str, tuple[float, float, float]]:
        """(x, y, z) of each accelerometer relative to the CoG, REP-103 body axes, m."""
        front = (params.b + self.front_dx, self.front_y, params.h_rc_f + self.front_dz - params.h_cg)
        rear = (-params.c + self.rear_dx, self.rear_y, params.h_rc_r + self.rear_dz - params.h_cg)
        return {'ax_front': front, 'ay_front': front, 'ax_rear': rear, 'ay_rear': rear}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> SensorLayout:
        return cls(**_checked(values, cls, 'sensors'))


SENSOR_NAMES: tuple[str, ...] = (
    'ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate', 'steer',
    'wheel_speed_fl', 'wheel_speed_fr', 'wheel_speed_rl', 'wheel_speed_rr')


@dataclass(frozen=True)
class NoiseConfig:
    """Standard deviation of the independent Gaussian noise on each sensor (its own unit).

    Paper eq. (11): 8 * rho with rho = 0.2 on the accelerometers (1.6 m/s^2); gyros 0.1 rad/s
    (20 % of a large 0.5 rad/s rate); steer and wheel speeds noise-free by default.
    """

    ax_front: float = 1.6
    ay_front: float = 1.6
    ax_rear: float = 1.6
    ay_rear: float = 1.6
    roll_rate: float = 0.1
    yaw_rate: float = 0.1
    steer: float = 0.0
    wheel_speed_fl: float = 0.0
    wheel_speed_fr: float = 0.0
    wheel_speed_rl: float = 0.0
    wheel_speed_rr: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f'noise.{f.name}: standard deviation must be a finite number >= 0, got {v!r}')

    @classmethod
    def from_rho(cls, rho: float = 0.2, gyro: float = 0.1, steer: float = 0.0, wheel_speed: float = 0.0) -> NoiseConfig:
        a = 8.0 * rho
        return cls(a, a, a, a, gyro, gyro, steer, wheel_speed, wheel_speed, wheel_speed, wheel_speed)

    @classmethod
    def zero(cls) -> NoiseConfig:
        return cls(**{f.name: 0.0 for f in fields(cls)})

    def std(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> NoiseConfig:
        if not isinstance(values, Mapping):
            raise ConfigError(f'noise: expected a mapping, got {type(values).__name__}')
        values = dict(values)
        rho = values.pop('rho', None)
        base = cls.from_rho(_entry_value(rho, 'rho', '-', 'noise')) if rho is not None else cls()
        return replace(base, **_checked(values, cls, 'noise'))


NOISE_UNITS: dict[str, str] = {
    'ax_front': 'm/s^2', 'ay_front': 'm/s^2', 'ax_rear': 'm/s^2', 'ay_rear': 'm/s^2',
    'roll_rate': 'rad/s', 'yaw_rate': 'rad/s', 'steer': 'rad',
    'wheel_speed_fl': 'm/s', 'wheel_speed_fr': 'm/s', 'wheel_speed_rl': 'm/s', 'wheel_speed_rr': 'm/s'}


def _checked(values: Mapping[str, Any], cls: type, where: str) -> dict[str, float]:
    if not isinstance(values, Mapping):
        raise ConfigError(f'{where}: expected a mapping, got {type(values).__name__}')
    names = [f.name for f in fields(cls)]
    extra = ['rho'] if cls is NoiseConfig else []
    out = {}
    for key, entry in values.items():
        if key not in names:
            raise ConfigError(f'{where}: unknown key {key!r}; valid keys: {", ".join(names + extra)}')
        unit = NOISE_UNITS[key] if cls is NoiseConfig else 'm'
        out[key] = _entry_value(entry, key, unit, where)
    return out


# ------------------------------------------------------------------------------------------------
def default_config_path() -> Path | None:
    """``config/source_vehicle.yaml`` of the source tree, when the package runs from it."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / 'config' / 'source_vehicle.yaml'
        if cand.is_file():
            return cand
    return None


#: the largest source-vehicle file read (bytes); the shipped one is a few KiB
MAX_FILE_BYTES = 1 << 20
_LOADER: list[Any] = []


def _yaml_loader() -> Any:
    """A ``yaml.SafeLoader`` that refuses anchors and aliases (a few lines of them expand to
    billions of nodes, "billion laughs"), nesting deeper than 32, integers beyond int64 and numbers
    that overflow to infinity, and reads ``1e9``-style literals as numbers (YAML 1.1 makes them
    strings). The estimator's ``vehicle_estimator.yamlio.Loader`` does the same; this package
    keeps its own so that its library does not import the estimator."""
    if _LOADER:
        return _LOADER[0]
    import re

    import yaml
    from yaml.composer import ComposerError
    from yaml.constructor import ConstructorError

    class Loader(yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent, index):
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent) or getattr(event, 'anchor', None) is not None:
                raise ComposerError(None, None, 'anchors and aliases (&name, *name) are not allowed',
                                    event.start_mark)
            if self.depth >= 32:
                raise ComposerError(None, None, 'nested deeper than 32 levels', event.start_mark)
            self.depth += 1
            try:
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

        def construct_yaml_int(self, node):
            if len(str(node.value)) > 70 or abs(value := super().construct_yaml_int(node)) > 2 ** 63 - 1:
                raise ConstructorError(None, None, 'integer out of range (beyond int64)', node.start_mark)
            return value

        def construct_yaml_float(self, node):
            value = super().construct_yaml_float(node)
            if math.isinf(value) and str(node.value).lower().lstrip('+-') != '.inf':
                raise ConstructorError(None, None, 'number overflows to infinity', node.start_mark)
            return value

    Loader.add_implicit_resolver('tag:yaml.org,2002:float', re.compile(
        r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'), list('-+0123456789.'))
    Loader.add_constructor('tag:yaml.org,2002:int', Loader.construct_yaml_int)
    Loader.add_constructor('tag:yaml.org,2002:float', Loader.construct_yaml_float)
    _LOADER.append(Loader)
    return Loader


def _read_yaml(path: Path) -> Any:
    import yaml
    try:
        with open(path, 'rb') as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read: {exc.strerror}') from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(f'{path}: larger than {MAX_FILE_BYTES} bytes; not a source-vehicle file')
    try:
        return yaml.load(raw.decode('utf-8'), Loader=_yaml_loader())     # noqa: S506 -- a SafeLoader
    except UnicodeDecodeError:
        raise ConfigError(f'{path}: not UTF-8 text') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        what = ': '.join(p for p in (getattr(exc, 'context', None), getattr(exc, 'problem', None)) if p)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark is not None else ''
        raise ConfigError(f'{path}: not valid YAML: {" ".join((what or str(exc)).split())[:200]}{where}') from None
    except RecursionError:
        raise ConfigError(f'{path}: not valid YAML: nested too deeply') from None


def load_config(path: str | Path) -> tuple[SourceParams, SensorLayout, NoiseConfig]:
    """Read a source-vehicle YAML file: sections ``vehicle``, ``sensors``, ``noise``."""
    path = Path(path)
    data = _read_yaml(path) or {}
    if not isinstance(data, Mapping):
        raise ConfigError(f'{path}: top level must be a mapping with sections vehicle, sensors, noise')
    sections = ('vehicle', 'sensors', 'noise')
    bad = sorted(set(data) - set(sections))
    if bad:
        raise ConfigError(f'{path}: unknown section(s) {", ".join(map(repr, bad))}; valid keys: {", ".join(sections)}')
    try:
        params = SourceParams.from_dict(data.get('vehicle') or {})
        layout = SensorLayout.from_dict(data.get('sensors') or {})
        noise = NoiseConfig.from_dict(data.get('noise') or {})
    except ConfigError as exc:
        raise ConfigError(f'{path}: {exc}') from None
    return params, layout, noise
