"""The observer parameters: the 23 of Table 1, the per-axle cornering stiffnesses, their load
sensitivity, roll steer, camber, the friction's load sensitivity, the road load, the rear brakes'
share, the downforce and the sensors' offsets, with their units, defaults and physical bounds.

Parameter vectors are plain ``numpy`` arrays in the order of :data:`PARAM_NAMES`, so that the
model can be evaluated on a batch of perturbed parameter vectors (complex-step Jacobians of the
parameter states, Sec. 3.3) without dictionaries in the hot path.
"""
from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .errors import ParameterValueError, UnknownParameterError


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: float
    unit: str
    description: str
    lower: float
    upper: float


#: Table 1 of the paper. Bounds are physical limits used to keep adapted parameters sane;
#: they are wide on purpose (Sec. 4.6 starts m, Ixx, Izz at 100).
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('Ixx', 600.0, 'kg m^2', 'roll moment of inertia about the CoG', 1.0, 1e5),
    ParameterSpec('Izz', 1300.0, 'kg m^2', 'yaw moment of inertia about the CoG', 1.0, 1e5),
    ParameterSpec('Ixz', 80.0, 'kg m^2', 'roll/yaw product of inertia', -1e4, 1e4),
    ParameterSpec('m', 830.0, 'kg', 'vehicle mass', 1.0, 1e5),
    ParameterSpec('b', 1.1, 'm', 'CoG to front axle, longitudinal', 0.01, 10.0),
    ParameterSpec('c', 1.4, 'm', 'CoG to rear axle, longitudinal', 0.01, 10.0),
    ParameterSpec('h', 0.347, 'm', 'CoG height above the roll axis', 0.0, 3.0),
    ParameterSpec('h0', 0.3, 'm', 'roll axis height above ground below the CoG', -1.0, 3.0),
    ParameterSpec('hf', 0.45, 'm', 'roll axis to x axis (CoG level) vertical distance at front axle', -3.0, 3.0),
    ParameterSpec('hr', 0.25, 'm', 'roll axis to x axis (CoG level) vertical distance at rear axle', -3.0, 3.0),
    ParameterSpec('tf', 1.5, 'm', 'front track', 0.1, 5.0),
    ParameterSpec('tr', 1.5, 'm', 'rear track', 0.1, 5.0),
    ParameterSpec('Kf', 34000.0, 'N m/rad', 'front roll stiffness', 1.0, 1e7),
    ParameterSpec('Kr', 22500.0, 'N m/rad', 'rear roll stiffness', 1.0, 1e7),
    ParameterSpec('Bf', 1700.0, 'N m s/rad', 'front roll damping', 0.0, 1e6),
    ParameterSpec('Br', 1700.0, 'N m s/rad', 'rear roll damping', 0.0, 1e6),
    ParameterSpec('B', 0.714, '-', 'Pacejka stiffness factor (of normalised slip)', 1e-3, 100.0),
    ParameterSpec('C', 1.4, '-', 'Pacejka shape factor', 1e-3, 2.0),
    ParameterSpec('D', 1.0, '-', 'Pacejka peak factor (of mu Fz)', 1e-3, 10.0),
    ParameterSpec('E', -0.2, '-', 'Pacejka curvature factor', -10.0, 1.0),
    ParameterSpec('C_alpha', 35000.0, 'N/rad', 'zero-slip cornering stiffness per tyre, both axles (sets '
                  'C_alpha_f and C_alpha_r; adapted, it scales both)', 1.0, 1e7),
    ParameterSpec('K_x', 35000.0, 'N', 'zero-slip longitudinal slip stiffness per tyre', 1.0, 1e7),
    ParameterSpec('mu', 1.0, '-', 'tyre-road friction coefficient', 0.01, 3.0),
    # not in Table 1: most cars' axles differ (a race car's rear is often 1.5-2x its front)
    ParameterSpec('C_alpha_f', 35000.0, 'N/rad', 'zero-slip cornering stiffness per front tyre', 1.0, 1e7),
    ParameterSpec('C_alpha_r', 35000.0, 'N/rad', 'zero-slip cornering stiffness per rear tyre', 1.0, 1e7),
    # not in Table 1: a real tyre's cornering stiffness grows with its load (degressively), so
    # load transfer costs an axle less grip at small slip than a fixed stiffness says
    ParameterSpec('C_alpha_load', 0.0, '-', 'load sensitivity of the cornering stiffness: C_alpha * (1 + '
                  'C_alpha_load * (Fz / Fz_static - 1)); 0: independent of load (the paper), 1: proportional',
                  0.0, 1.0),
    # not in Table 1: as the body rolls, the suspension steers the wheels
    ParameterSpec('roll_steer_f', 0.0, 'rad/rad', 'front roll steer: road-wheel steer (positive left) per '
                  'body roll (positive right side down)', -1.0, 1.0),
    ParameterSpec('roll_steer_r', 0.0, 'rad/rad', 'rear roll steer: road-wheel steer (positive left) per '
                  'body roll (positive right side down)', -1.0, 1.0),
    # not in Table 1: a leaning tyre pushes toward its lean (camber thrust); with load transfer the
    # static camber of the two wheels of an axle no longer cancels
    ParameterSpec('camber_f', 0.0, 'rad', 'front static camber (ISO: top of the wheel outboard positive)', -0.2, 0.2),
    ParameterSpec('camber_r', 0.0, 'rad', 'rear static camber (ISO: top of the wheel outboard positive)', -0.2, 0.2),
    ParameterSpec('camber_gain_f', 0.0, 'rad/rad', 'front wheels\' lean relative to the road per body roll (1: they '
                  'tilt with the body, 0: they stay upright)', -2.0, 2.0),
    ParameterSpec('camber_gain_r', 0.0, 'rad/rad', 'rear wheels\' lean relative to the road per body roll (1: they '
                  'tilt with the body, 0: they stay upright)', -2.0, 2.0),
    ParameterSpec('camber_thrust', 0.0, 'rad/rad', 'camber stiffness over cornering stiffness (C_gamma / C_alpha): '
                  'the slip angle a tyre leaning by 1 rad is worth; 0: no camber thrust (the paper)', 0.0, 1.0),
    # not in Table 1: a real tyre's stiffness and friction vary with load, not linearly
    ParameterSpec('C_alpha_load_shape', 0.0, '-', "the curvature of the stiffness' load law, Pacejka's 1 / p_Ky2: "
                  'C_alpha_load scales z (1 + k^2) / (1 + k^2 z^2) - 1, z = Fz / Fz_static; 0: linear in the load, '
                  '0.5: a stiffness that peaks at twice the static load', 0.0, 10.0),
    ParameterSpec('mu_load', 0.0, '-', 'load sensitivity of the friction coefficient: mu (1 + mu_load (Fz / '
                  'Fz_static - 1)), Pacejka\'s p_Dy2 / p_Dy1; 0: independent of load (the paper)', -0.9, 0.9),
    ParameterSpec('K_x_load', 0.0, '-', 'load sensitivity of the longitudinal slip stiffness: K_x (1 + K_x_load (Fz / '
                  'Fz_static - 1)); 0: independent of load (the paper), 1: proportional (Pacejka\'s p_Kx1 Fz)', 0.0, 1.0),
    # not in Table 1: the road load, which the driven wheels' slip pays for at a steady speed
    ParameterSpec('CdA', 0.0, 'm^2', 'aerodynamic drag coefficient times frontal area; 0: no drag (the paper)', 0.0, 20.0),
    ParameterSpec('rho_air', 1.2, 'kg/m^3', 'air density (for the drag and the downforce)', 0.0, 2.0),
    # not in Table 1: a race car's wings and floor load its tyres with the square of the speed
    ParameterSpec('ClA', 0.0, 'm^2', 'aerodynamic downforce coefficient times its reference area (downforce '
                  'rho_air ClA u^2 / 2); 0: no downforce (the paper)', 0.0, 50.0),
    ParameterSpec('aero_balance', 0.5, '-', "the front axle's share of the downforce", 0.0, 1.0),
    ParameterSpec('f_rr', 0.0, '-', 'rolling resistance coefficient of the rear (free-rolling) tyres; 0: none (the '
                  'paper)', 0.0, 0.1),
    # not in Table 1: the rear brakes take their share of the braking, and of the rear tyres' grip
    ParameterSpec('brake_share_rear', 0.0, '-', "the rear brakes' torque over the front brakes' ((1 - b) / b for a "
                  'brake balance b to the front): the rear wheels brake with that share of the front wheels\' '
                  'slip (with a rear drive the fronts with its inverse of the rears\'); 0: the free axle rolls '
                  'freely (the paper)', 0.0, 10.0),
    # not in Table 1: a real sensor reads with an offset (a gyro's bias, an accelerometer's
    # mounting or calibration error); adapted, the filter estimates it as a constant
    ParameterSpec('bias_accel_x', 0.0, 'm/s^2', 'offset of every longitudinal accelerometer\'s reading (added to '
                  'what the model says it reads)', -5.0, 5.0),
    ParameterSpec('bias_accel_y', 0.0, 'm/s^2', 'offset of every lateral accelerometer\'s reading (added to '
                  'what the model says it reads)', -5.0, 5.0),
    ParameterSpec('bias_gyro_x', 0.0, 'rad/s', "offset (bias) of the roll-rate gyro's reading", -0.5, 0.5),
    ParameterSpec('bias_gyro_z', 0.0, 'rad/s', "offset (bias) of the yaw-rate gyro's reading", -0.5, 0.5),
)
#: the parameters that ``C_alpha`` stands for
AXLE_STIFFNESS = ('C_alpha_f', 'C_alpha_r')

PARAM_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
PARAM_INDEX: dict[str, int] = {name: i for i, name in enumerate(PARAM_NAMES)}
SPECS: dict[str, ParameterSpec] = {p.name: p for p in PARAMETERS}

#: where every name is listed (the template's comment), for an error that cannot list them all
NAMES_LISTED_IN = 'config/estimator.yaml'


def valid_names_hint(name: object) -> str:
    """What an unknown parameter's one-line error offers: the closest valid names and where all
    of them are listed (there are too many to read in one line)."""
    close = difflib.get_close_matches(str(name)[:100], PARAM_NAMES, n=3, cutoff=0.6)
    where = f'the {len(PARAM_NAMES)} valid names are listed in {NAMES_LISTED_IN}'
    return f'did you mean {" or ".join(close)}? ({where})' if close else where


def param_index(name: str) -> int:
    """Index of parameter ``name`` in a parameter vector; clear error for unknown names."""
    try:
        return PARAM_INDEX[name]
    except KeyError:
        raise UnknownParameterError(name, PARAM_NAMES, valid_names_hint(name)) from None


def default_parameters() -> np.ndarray:
    """Table 1 defaults as a parameter vector."""
    return np.array([p.default for p in PARAMETERS], dtype=float)


def parameter_vector(values: Mapping[str, float] | None = None, base: np.ndarray | None = None) -> np.ndarray:
    """Parameter vector from Table 1 defaults (or ``base``) with ``values`` overriding by name.

    ``C_alpha`` gives both axles' stiffness where ``C_alpha_f`` / ``C_alpha_r`` are not given;
    given either of those (and no ``C_alpha``), ``C_alpha`` is their mean, the reference an
    adapted ``C_alpha`` scales both axles from."""
    values = dict(values or {})
    eta = default_parameters() if base is None else np.array(base, dtype=float)
    if 'C_alpha' in values:
        for name in AXLE_STIFFNESS:
            values.setdefault(name, values['C_alpha'])
    for name, value in values.items():
        i = param_index(name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ParameterValueError(f'parameter {name!r} must be a number, got {value!r}')
        spec = PARAMETERS[i]
        if not (spec.lower <= float(value) <= spec.upper):
            raise ParameterValueError(
                f'parameter {name!r} = {value} is outside its physical range [{spec.lower}, {spec.upper}] {spec.unit}')
        eta[i] = float(value)
    if 'C_alpha' not in values and any(n in values for n in AXLE_STIFFNESS):
        eta[PARAM_INDEX['C_alpha']] = float(np.mean([eta[PARAM_INDEX[n]] for n in AXLE_STIFFNESS]))
    return eta


def as_dict(eta: np.ndarray) -> dict[str, float]:
    return {name: float(eta[i]) for i, name in enumerate(PARAM_NAMES)}
