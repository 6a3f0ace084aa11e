"""Observer model of Sec. 2.2: 3-DOF yaw/sideslip/roll + forward speed, combined-slip tyres.

The equations are written in the paper's vehicle-centred SAE axes (x forward, y right, z down);
everything that leaves this module is in ROS REP-103 axes (x forward, y left, z up). The two
frames differ by a rotation of pi about x, so ``v``, ``r``, lateral forces, lateral
accelerations and the steer angle change sign and ``u``, ``p`` and the roll angle do not.

The equations themselves are in ``kernel.py`` (compiled with numba, one implementation for
every caller); this module holds the options and the batch entry point. Batches: a state of
shape ``(5, N)`` and a parameter vector of shape ``(N_PARAM, N)`` evaluate ``N`` models at once, and
complex inputs are propagated analytically, which is what the complex-step Jacobians rely on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import kernel
from .parameters import PARAM_NAMES

STATE_NAMES: tuple[str, ...] = ('u', 'v', 'p', 'r', 'roll')
#: the vehicle states before the adapted parameters in every state vector (chi[N_BASE_STATES:] = eta_a)
N_BASE_STATES = len(STATE_NAMES)
WHEELS: tuple[str, ...] = ('fl', 'fr', 'rl', 'rr')
#: REP-103 <-> SAE sign of each state (the frames differ by a rotation of pi about x).
STATE_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0])

assert len(PARAM_NAMES) == kernel.N_PARAM


_SLIP_POINTS = {'roll_axis': kernel.SLIP_ROLL_AXIS, 'roll_centres': kernel.SLIP_ROLL_CENTRES, 'cog': kernel.SLIP_COG}
#: the driven axle, whose wheels' speed is the input w
DRIVEN_AXLES = {'front': kernel.DRIVE_FRONT, 'rear': kernel.DRIVE_REAR}


@dataclass(frozen=True)
class ModelOptions:
    """Modelling choices that are not vehicle parameters.

    ``roll_inertia``: ``'cog'`` reads ``Ixx`` as the roll inertia about the CoG and uses
    ``Ixx + m h^2`` about the roll axis in eq. (5) (first principles, and the value a source
    model or a measurement gives); ``'roll_axis'`` uses ``Ixx`` in eq. (5) as printed.
    ``fz_iterations``: fixed-point passes of eq. (9), whose geometric load transfer depends on
    the axle lateral force, which depends on the loads.
    ``h_geometry``: what an adapted CoG height h moves. ``'fixed_roll_centres'``: the CoG moves
    and the suspension (the roll centres' heights above ground) stays, so h_f and h_r, measured
    from the CoG level, move with h; ``'paper'``: h_f, h_r stay, i.e. the roll axis moves with the
    CoG and the roll moment of the lateral forces hardly depends on h.
    ``slip_point``: the body point whose lateral velocity the tyres take in (8). ``'roll_axis'``
    (default, as (8) is printed): O, below the CoG on the roll axis; ``'roll_centres'``: each
    axle's roll centre (its kinematic definition), (hf - h) p from O at the front and (hr - h) p
    at the rear (on the source simulator it halves the yaw-acceleration model error);
    ``'cog'``: the CoG, h p from O, as models that take the tyres' slip from the sprung mass's
    velocity have it (CommonRoad's multi-body model).
    ``driven_axle``: the axle whose wheels' speed is the input w and whose slip carries the drive
    force (``'front'``, the paper's); the other axle rolls freely but for its brakes' share
    (``brake_share_rear``).
    ``pitch_load_transfer``: the loads move between the axles with the longitudinal
    acceleration, m a_x (h0 + h) / L (not in the paper's (9), off by default).
    ``differential``: how the two wheels of an axle share its slip's force. ``'locked'`` (the
    paper's): both at the axle's slip, each with the force of its own load (a locked or limited-
    slip differential); ``'open'``: the same longitudinal force on both (an open differential,
    brakes that take both wheels alike), the lighter wheel slipping more.
    """

    g: float = 9.81
    u_min: float = 0.5            # m/s, speed regularisation of the slip definitions (8)
    fz_eps: float = 100.0         # N, smoothing of max(Fz, 0) before dividing by mu Fz (7)
    fz_iterations: int = 2
    roll_inertia: Literal['cog', 'roll_axis'] = 'cog'
    fx_yaw_moment: bool = True    # yaw moment of left/right longitudinal force difference
    h_geometry: Literal['fixed_roll_centres', 'paper'] = 'fixed_roll_centres'
    slip_point: Literal['roll_axis', 'roll_centres', 'cog'] = 'roll_axis'
    driven_axle: Literal['front', 'rear'] = 'front'
    pitch_load_transfer: bool = False
    differential: Literal['locked', 'open'] = 'locked'

    def __post_init__(self) -> None:
        if self.roll_inertia not in ('cog', 'roll_axis'):
            raise ValueError(f"roll_inertia must be 'cog' or 'roll_axis', got {self.roll_inertia!r}")
        if self.slip_point not in _SLIP_POINTS:
            raise ValueError(f"slip_point must be one of {', '.join(_SLIP_POINTS)}, got {self.slip_point!r}")
        if self.driven_axle not in DRIVEN_AXLES:
            raise ValueError(f"driven_axle must be one of {', '.join(DRIVEN_AXLES)}, got {self.driven_axle!r}")
        if self.differential not in ('locked', 'open'):
            raise ValueError(f"differential must be 'locked' or 'open', got {self.differential!r}")
        if self.h_geometry not in ('fixed_roll_centres', 'paper'):
            raise ValueError(f"h_geometry must be 'fixed_roll_centres' or 'paper', got {self.h_geometry!r}")
        if self.u_min <= 0 or self.fz_eps <= 0 or self.fz_iterations < 0:
            raise ValueError('u_min and fz_eps must be positive and fz_iterations >= 0')

    def vector(self, paper_accelerometers: bool = False) -> np.ndarray:
        """The options as the compiled kernel reads them (``kernel.OPT_*``)."""
        v = np.zeros(kernel.N_OPT)
        v[kernel.OPT_G] = self.g
        v[kernel.OPT_UMIN] = self.u_min
        v[kernel.OPT_FZEPS] = self.fz_eps
        v[kernel.OPT_FZITER] = self.fz_iterations
        v[kernel.OPT_ROLL_COG] = self.roll_inertia == 'cog'
        v[kernel.OPT_FXYAW] = self.fx_yaw_moment
        v[kernel.OPT_SLIP] = _SLIP_POINTS[self.slip_point]
        v[kernel.OPT_PAPER_ACC] = paper_accelerometers
        v[kernel.OPT_HFIXED] = self.h_geometry == 'fixed_roll_centres'
        v[kernel.OPT_DRIVE] = DRIVEN_AXLES[self.driven_axle]
        v[kernel.OPT_PITCH] = self.pitch_load_transfer
        v[kernel.OPT_OPEN_DIFF] = self.differential == 'open'
        return v


@dataclass
class ModelEvaluation:
    """Derivatives and intermediate variables, SAE axes, wheels ordered fl, fr, rl, rr."""

    xdot: np.ndarray      # (5, ...)  [udot, vdot, pdot, rdot, roll rate]
    Fz: np.ndarray        # (4, ...)  vertical loads, N
    alpha: np.ndarray     # (4, ...)  slip (tan of slip angle), SAE sign
    kappa: np.ndarray     # (4, ...)  longitudinal slip ratio
    Ftx: np.ndarray       # (4, ...)  tyre-frame forces, N
    Fty: np.ndarray
    Fx: np.ndarray        # (4, ...)  body-frame forces, eq. (6)
    Fy: np.ndarray


def wheel_inputs(w, w_free=None) -> np.ndarray:
    """The kernel's wheel-speed inputs (``kernel.N_W``, ...) from the driven axle's wheels' speed
    ``w`` and the free axle's ``w_free`` (m/s; None or NaN where not given: its slip is then
    inferred from the brakes, and its entry holds ``w``, a finite value for the interpolation)."""
    if isinstance(w, float) and (w_free is None or isinstance(w_free, float)):     # one sample: the node's step
        given = w_free is not None and math.isfinite(w_free)
        return np.array([w, w_free if given else w, 1.0 if given else 0.0])
    w = np.asarray(w)
    w = w if w.dtype.kind in 'fc' else w.astype(float)
    free = np.full(w.shape, np.nan) if w_free is None else np.broadcast_to(np.asarray(w_free, dtype=float), w.shape)
    given = np.isfinite(free)
    return np.stack([w, np.where(given, free, w), given.astype(w.dtype)])


def evaluate_sae(x, eta, delta, w, opt: ModelOptions = ModelOptions(), w_free=None) -> ModelEvaluation:
    """Eqs. (2)-(9) in SAE axes: state derivatives and tyre quantities (``kernel.model_sae``).

    ``x`` = [u, v, p, r, phi] (SAE), shape (5,) or (5, N); ``eta`` (N_PARAM,) or (N_PARAM, N);
    ``delta`` front road-wheel steer (SAE, positive right); ``w`` the driven wheels' speed (m/s),
    ``w_free`` the free axle's (``wheel_inputs``).
    """
    x = np.asarray(x)
    single = x.ndim == 1
    X = x.reshape(5, -1)
    N = X.shape[1]
    dt = np.result_type(X, np.asarray(eta), np.asarray(delta), np.asarray(w), np.float64)
    X = X.astype(dt)
    E = np.broadcast_to(np.asarray(eta, dtype=dt).reshape(kernel.N_PARAM, -1), (kernel.N_PARAM, N)).copy()
    D = np.broadcast_to(np.asarray(delta, dtype=dt), (N,)).copy()
    W = np.ascontiguousarray(wheel_inputs(np.broadcast_to(np.asarray(w, dtype=float), (N,)),
                                          None if w_free is None else np.broadcast_to(w_free, (N,))), dtype=dt)
    out = kernel.model_sae_batch(X, E, D, W, opt.vector())
    if single:
        out = tuple(o[:, 0] for o in out)
    return ModelEvaluation(*out)


magic_formula_ratio = kernel.magic_formula_ratio


def to_sae(x_rep):
    """REP-103 state [u, v, p, r, roll] (shape (5, ...)) to SAE axes (an involution)."""
    return x_rep * STATE_SIGN.reshape((5,) + (1,) * (np.ndim(x_rep) - 1))


to_rep = to_sae
