"""Observer model of Sec. 2.2: 3-DOF yaw/sideslip/roll + forward speed, combined-slip tyres.

The equations are written in the paper's vehicle-centred SAE axes (x forward, y right, z down);
everything that leaves this module is in ROS REP-103 axes (x forward, y left, z up). The two
frames differ by a rotation of pi about x, so ``v``, ``r``, lateral forces, lateral
accelerations and the steer angle change sign and ``u``, ``p`` and the roll angle do not.

All functions broadcast over trailing batch dimensions: a state of shape ``(5, N)`` and a
parameter vector of shape ``(23, N)`` evaluate ``N`` models at once, and complex inputs are
propagated analytically, which is what the complex-step Jacobians of the filter rely on.
Nothing here takes ``abs``, ``max`` or a branch on a state value for the same reason: the
low-speed and zero-load regularisations are smooth (see ``docs/observer_model.md``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .parameters import PARAM_NAMES

STATE_NAMES: tuple[str, ...] = ('u', 'v', 'p', 'r', 'roll')
WHEELS: tuple[str, ...] = ('fl', 'fr', 'rl', 'rr')
#: REP-103 <-> SAE sign of each state (the frames differ by a rotation of pi about x).
STATE_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0])

(_IXX, _IZZ, _IXZ, _M, _B, _C, _H, _H0, _HF, _HR, _TF, _TR, _KF, _KR, _BF, _BR,
 _PB, _PC, _PD, _PE, _CA, _KX, _MU) = range(len(PARAM_NAMES))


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
    ``roll_centre_slip``: the tyres' lateral velocity is that of the body's roll centre (its
    kinematic definition), which differs from (8) by (hf - h) p at the front and (hr - h) p at
    the rear. Off by default, as (8) is printed; on the source simulator it halves the yaw
    acceleration model error.
    """

    g: float = 9.81
    u_min: float = 0.5            # m/s, speed regularisation of the slip definitions (8)
    fz_eps: float = 100.0         # N, smoothing of max(Fz, 0) before dividing by mu Fz (7)
    fz_iterations: int = 2
    roll_inertia: Literal['cog', 'roll_axis'] = 'cog'
    fx_yaw_moment: bool = True    # yaw moment of left/right longitudinal force difference
    h_geometry: Literal['fixed_roll_centres', 'paper'] = 'fixed_roll_centres'
    roll_centre_slip: bool = False

    def __post_init__(self) -> None:
        if self.roll_inertia not in ('cog', 'roll_axis'):
            raise ValueError(f"roll_inertia must be 'cog' or 'roll_axis', got {self.roll_inertia!r}")
        if self.h_geometry not in ('fixed_roll_centres', 'paper'):
            raise ValueError(f"h_geometry must be 'fixed_roll_centres' or 'paper', got {self.h_geometry!r}")
        if self.u_min <= 0 or self.fz_eps <= 0 or self.fz_iterations < 0:
            raise ValueError('u_min and fz_eps must be positive and fz_iterations >= 0')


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


def magic_formula_ratio(s, B, C, D, E):
    """Omega(s)/s for the normalised magic formula, smooth through s = 0.

    Omega(s) = D sin(C atan(B s - E (B s - atan(B s)))), applied to the normalised combined
    slip, so that the small-slip slope is B C D (~1 with Table 1): force = C_alpha tan(alpha).
    """
    Bs = B * s
    return D * np.sin(C * np.arctan(Bs - E * (Bs - np.arctan(Bs)))) / s


def _smooth_positive(F, eps):
    """max(F, 0) smoothed over eps: (F + sqrt(F^2 + eps^2)) / 2, in the form without
    cancellation for negative F (both forms are the same analytic function)."""
    root = np.sqrt(F * F + eps * eps)
    with np.errstate(divide='ignore', invalid='ignore'):      # the branch not taken may overflow
        return np.where(np.real(F) >= 0, 0.5 * (F + root), 0.5 * eps * eps / (root - F))


def evaluate_sae(x, eta, delta, w, opt: ModelOptions = ModelOptions()) -> ModelEvaluation:
    """Eqs. (2)-(9) in SAE axes: state derivatives and tyre quantities.

    ``x`` = [u, v, p, r, phi] (SAE), ``delta`` front road-wheel steer (SAE, positive right),
    ``w`` front wheel speed (wheel angular speed times rolling radius, m/s).
    """
    u, v, p, r, phi = x
    e = eta
    m, b, c, h = e[_M], e[_B], e[_C], e[_H]
    g = opt.g

    # Slips (8), written as tan(alpha) = lateral / longitudinal velocity of the tyre. The
    # denominator sqrt(u^2 + u_min^2) keeps them finite at standstill, and the form
    # (u delta - v_t)/|u| keeps the tyre force opposing lateral sliding when reversing.
    ureg = np.sqrt(u * u + opt.u_min ** 2)
    vt_f = v + b * r
    vt_r = v - c * r
    if opt.roll_centre_slip:
        # The contact patches move laterally with the body's roll centre (its kinematic
        # definition), which lies hf - h (front) and hr - h (rear) below O.
        vt_f = vt_f - (e[_HF] - h) * p
        vt_r = vt_r - (e[_HR] - h) * p
    a_f = (u * delta - vt_f) / ureg
    a_r = -vt_r / ureg
    ux_f = u / np.sqrt(1.0 + a_f * a_f)                    # u cos(alpha)
    kappa_f = (w - ux_f) / np.sqrt(ux_f * ux_f + opt.u_min ** 2)
    zero = 0.0 * u

    # (9): static load, roll-centre (geometric) and suspension (elastic + damping) transfer.
    # The printed equation lacks the division by the track; the roll-centre heights above
    # ground follow from Table 1 as h_rf = h0 + h - hf and h_rr = h0 + h - hr.
    L = b + c
    Fzf0 = c * m * g / (2.0 * L)
    Fzr0 = b * m * g / (2.0 * L)
    h_rf = e[_H0] + h - e[_HF]
    h_rr = e[_H0] + h - e[_HR]
    Msf = -e[_KF] * phi - e[_BF] * p
    Msr = -e[_KR] * phi - e[_BR] * p
    cd, sd = np.cos(delta), np.sin(delta)
    Kx, Ca = e[_KX], e[_CA]
    PB, PC, PD, PE, mu = e[_PB], e[_PC], e[_PD], e[_PE], e[_MU]

    Fy_f = zero
    Fy_r = zero
    for _ in range(opt.fz_iterations + 1):
        dFzf = (Fy_f * h_rf + Msf) / e[_TF]
        dFzr = (Fy_r * h_rr + Msr) / e[_TR]
        Fz = np.stack(np.broadcast_arrays(Fzf0 + dFzf, Fzf0 - dFzf, Fzr0 + dFzr, Fzr0 - dFzr))
        muFz = mu * _smooth_positive(Fz, opt.fz_eps)
        # (7): normalised slips, combined on the friction circle.
        sy_f = Ca * a_f / muFz[:2]
        sx_f = Kx * kappa_f / muFz[:2]
        sy_r = Ca * a_r / muFz[2:]
        s_f = np.sqrt(sx_f * sx_f + sy_f * sy_f + 1e-12)
        s_r = np.sqrt(sy_r * sy_r + 1e-12)
        k_f = muFz[:2] * magic_formula_ratio(s_f, PB, PC, PD, PE)
        k_r = muFz[2:] * magic_formula_ratio(s_r, PB, PC, PD, PE)
        Ftx_f, Fty_f = k_f * sx_f, k_f * sy_f
        Fty_r = k_r * sy_r
        # (6) with the rotation of the steered tyre forces (the printed sign of the Ftx sin
        # term in F_y is a misprint: a driving force on a wheel steered right pushes right).
        Fx_f = Ftx_f * cd - Fty_f * sd
        Fyb_f = Ftx_f * sd + Fty_f * cd
        Fy_f = Fyb_f[0] + Fyb_f[1]
        Fy_r = Fty_r[0] + Fty_r[1]

    Ftx = np.concatenate([Ftx_f, np.zeros_like(Fty_r)])
    Fty = np.concatenate([Fty_f, Fty_r])
    Fx = np.concatenate([Fx_f, np.zeros_like(Fty_r)])
    Fy = np.concatenate([Fyb_f, Fty_r])

    sum_Fx = Fx[0] + Fx[1] + Fx[2] + Fx[3]
    sum_Fy = Fy_f + Fy_r
    Mz = b * Fy_f - c * Fy_r                                     # (4)
    if opt.fx_yaw_moment:
        Mz = Mz + 0.5 * e[_TF] * (Fx[0] - Fx[1]) + 0.5 * e[_TR] * (Fx[2] - Fx[3])
    M_roll = (-m * h * u * r - (e[_BF] + e[_BR]) * p                 # (5), right-hand side
              + (m * g * h - e[_KF] - e[_KR]) * phi
              + (h - e[_HF]) * Fy_f + (h - e[_HR]) * Fy_r)

    # Mass-matrix system (2), (4), (5) solved in closed form: eliminating vdot from (5) with
    # (2) leaves a 2x2 system in pdot, rdot whose roll inertia is the one about the CoG.
    Ixz, Izz = e[_IXZ], e[_IZZ]
    Ixx_cg = e[_IXX] if opt.roll_inertia == 'cog' else e[_IXX] - m * h * h
    F1 = sum_Fy - m * u * r
    R3 = M_roll - h * F1
    det = Ixx_cg * Izz - Ixz * Ixz
    pdot = (Izz * R3 + Ixz * Mz) / det
    rdot = (Ixz * R3 + Ixx_cg * Mz) / det
    vdot = F1 / m - h * pdot
    udot = sum_Fx / m + r * v + h * r * p                          # (3)
    xdot = np.stack(np.broadcast_arrays(udot, vdot, pdot, rdot, p))
    alpha = np.stack(np.broadcast_arrays(a_f, a_f, a_r, a_r))
    kappa = np.stack(np.broadcast_arrays(kappa_f, kappa_f, zero, zero))
    return ModelEvaluation(xdot=xdot, Fz=Fz, alpha=alpha, kappa=kappa,
                           Ftx=Ftx, Fty=Fty, Fx=Fx, Fy=Fy)


def to_sae(x_rep):
    """REP-103 state [u, v, p, r, roll] (shape (5, ...)) to SAE axes (an involution)."""
    return x_rep * STATE_SIGN.reshape((5,) + (1,) * (np.ndim(x_rep) - 1))


to_rep = to_sae
