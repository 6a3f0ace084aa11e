"""The observer model (eqs. (2)-(10)) as compiled scalar code: the one implementation.

Everything else calls these functions: ``observer.evaluate_sae`` and ``ObserverSystem`` run
them over batches, the compiled filter step (``filters/compiled.py``) calls them directly.
They are written for numba (``@njit(cache=True)``), take real or complex arguments (the
complex step of the Jacobians), and contain no ``abs``/``max`` or branch on a state value that
would break the complex step (the one branch, in the load smoothing, chooses between two
forms of the same analytic function). Equations and sign conventions: see ``observer.py`` and
``docs/observer_model.md``; inside, axes are SAE (x forward, y right, z down).
"""
from __future__ import annotations

import numpy as np

from .._numba_cache import njit

# option vector (ModelOptions.vector())
(OPT_G, OPT_UMIN, OPT_FZEPS, OPT_FZITER, OPT_ROLL_COG, OPT_FXYAW, OPT_SLIP, OPT_PAPER_ACC, OPT_HFIXED,
 OPT_DRIVE, OPT_PITCH, OPT_OPEN_DIFF) = range(12)
# OPT_SLIP: the body point whose lateral velocity the tyres take in (8)
SLIP_ROLL_AXIS, SLIP_ROLL_CENTRES, SLIP_COG = 0.0, 1.0, 2.0
# OPT_DRIVE: the driven axle, whose wheels' speed is the input w
DRIVE_FRONT, DRIVE_REAR = 0.0, 1.0
# the wheel-speed inputs, ``w`` (N_W,): the driven axle's wheels' speed, the free axle's (where not
# given: the driven one's) and whether it is given (1) or its slip is inferred from the brakes (0)
W_DRIVEN, W_FREE, W_FREE_GIVEN = range(3)
N_W = 3
# a batch's input rows: the steer, then the wheel-speed inputs
N_INPUTS = 1 + N_W
N_OPT = 12
# sensor table columns (SensorSet.table())
S_KIND, S_AXLE, S_X, S_Y, S_Z, S_SIGN = range(6)
K_ACCEL_X, K_ACCEL_Y, K_GYRO_X, K_GYRO_Z, K_SPEED = range(5)
A_FRONT, A_REAR, A_COG = range(3)

(IXX, IZZ, IXZ, M, B, C, H, H0, HF, HR, TF, TR, KF, KR, BF, BR,
 PB, PC, PD, PE, CA, KX, MU, CAF, CAR, CALS, RSF, RSR, GMF, GMR, GGF, GGR, CTH, CALK, MUL, KXL,
 CDA, RHO, CLA, ABAL, FRR, BRS, BAX, BAY, BGX, BGZ) = range(46)
N_PARAM = 46
STATE_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0])


# Elementary functions for the complex step. The imaginary part of every complex number in this
# module is a complex-step perturbation (~1e-20 times a derivative), so f(a + ib) = f(a) + ib f'(a)
# holds to the last bit; these first-order forms are exact for that use, accept real arguments
# unchanged, and cost a real evaluation instead of a general complex one. They are not general
# complex functions.
@njit(cache=True, inline='always')
def _atan(x):
    a = x.real
    return np.arctan(a) + (x - a) / (1.0 + a * a)


@njit(cache=True, inline='always')
def _sin(x):
    a = x.real
    return np.sin(a) + (x - a) * np.cos(a)


@njit(cache=True, inline='always')
def _cos(x):
    a = x.real
    return np.cos(a) - (x - a) * np.sin(a)


@njit(cache=True, inline='always')
def _sqrt(x):
    a = x.real
    r = np.sqrt(a)
    return r + (x - a) / (2.0 * r)


@njit(cache=True)
def magic_formula_ratio(s, Bp, Cp, Dp, Ep):
    """Omega(s)/s of the normalised magic formula (7), smooth through s = 0."""
    Bs = Bp * s
    return Dp * _sin(Cp * _atan(Bs - Ep * (Bs - _atan(Bs)))) / s


@njit(cache=True)
def smooth_positive(F, eps):
    """max(F, 0) smoothed over eps, (F + sqrt(F^2 + eps^2))/2, without cancellation for F < 0."""
    root = _sqrt(F * F + eps * eps)
    if F.real >= 0.0:
        return 0.5 * (F + root)
    return 0.5 * eps * eps / (root - F)


# The stages of model_sae take and return numbers only and are inlined by numba
# (inline='always'): an array passed to an inlined function costs a reference-count pair.
@njit(cache=True, inline='always')
def _slips(u, v, p, r, phi, delta, b, c, h, hf, hr, eps_f, eps_r, umin2, slip_point):
    """(8) as tan(alpha) = lateral / longitudinal tyre velocity in the wheel plane, regularised
    at standstill; ``slip_point`` (``SLIP_*``): the body point
    whose lateral velocity the tyres take, O on the roll axis as (8), the roll centres or the
    CoG. The roll steer ``eps_f``, ``eps_r`` (REP-103 steer per roll) adds its steer angle,
    -eps phi in SAE; the tyre forces stay in the frame of ``delta`` (the angle is a few mrad).
    Also the front wheels' ground speed in their plane and the regularised speeds the slips are
    taken against: (alpha_f, alpha_r, ux_f, ux_reg, ureg)."""
    ureg = _sqrt(u * u + umin2)
    vt_f = v + b * r
    vt_r = v - c * r
    # a body point z above O moves sideways at v + z p (SAE): the roll centres h - hf above it
    if slip_point == SLIP_ROLL_CENTRES:
        vt_f = vt_f - (hf - h) * p
        vt_r = vt_r - (hr - h) * p
    elif slip_point == SLIP_COG:
        vt_f = vt_f + h * p
        vt_r = vt_r + h * p
    # the front axle's velocity in the steered wheels' plane: at low speed or full lock the steer
    # is not small, and (8)'s small-angle (u delta - vt_f) / u falls short of the slip by about a
    # third of the cube of the axle's velocity angle, and u of the wheels' ground speed
    dw = delta - eps_f * phi
    cw = _cos(dw)
    sw = _sin(dw)
    ux_f = u * cw + vt_f * sw
    ux_reg = _sqrt(ux_f * ux_f + umin2)
    a_f = (u * sw - vt_f * cw) / ux_reg
    a_r = (-u * eps_r * phi - vt_r) / ureg
    return a_f, a_r, ux_f, ux_reg, ureg


@njit(cache=True, inline='always')
def _longitudinal_slips(w, u, ux_f, ux_reg, ureg, share_rear, rear_drive):
    """(kappa_f, kappa_r): each axle's slip from its wheels' speed (``w``: W_DRIVEN, W_FREE)
    against their own ground speed in their plane (the steered fronts' ``ux_f``; the rears' u:
    their roll steer turns them by a few mrad). Where the free axle's wheels are not given
    (W_FREE_GIVEN 0), its slip while the brakes are on is inferred (``_braking_slip``), by
    ``share_rear``, the rear brakes' torque over the front's, or for a rear drive its inverse
    (smoothed through a share of 0: no rear brakes leave the fronts' braking unknown, rolling).
    The blend by W_FREE_GIVEN is arithmetic, not a branch: between a sample with the free wheels
    and one without, the interval's inputs mix the two."""
    given = w[W_FREE_GIVEN]
    if rear_drive:
        kappa_r = (w[W_DRIVEN] - u) / ureg
        inferred = _braking_slip(kappa_r, share_rear / (share_rear * share_rear + 1e-12))
        return given * ((w[W_FREE] - ux_f) / ux_reg) + (1.0 - given) * inferred, kappa_r
    kappa_f = (w[W_DRIVEN] - ux_f) / ux_reg
    return kappa_f, given * ((w[W_FREE] - u) / ureg) + (1.0 - given) * _braking_slip(kappa_f, share_rear)


@njit(cache=True, inline='always')
def _braking_slip(kappa_driven, share):
    """The free axle's longitudinal slip while the brakes are on: ``share`` (its brakes' torque
    over the driven axle's) times the driven axle's braking slip, its negative part smoothed
    over 1e-4 (no branch on a state); under drive (kappa_driven > 0) it rolls freely. (+ 0.0: a
    share of 0 gives +0, as the free-rolling axle's 0 did, not -0.)"""
    return share * 0.5 * (kappa_driven - _sqrt(kappa_driven * kappa_driven + 1e-8)) + 0.0


@njit(cache=True, inline='always')
def _load_transfer_terms(m, b, c, h, g, phi, p, h0, hf, hr, Kf, Kr, Bf, Br):
    """(9): the static axle loads per wheel (Fzf0, Fzr0), the CoG's height above each roll
    centre (h_rf, h_rr) and the suspension roll moments (Msf, Msr)."""
    L = b + c
    Fzf0 = c * m * g / (2.0 * L)
    Fzr0 = b * m * g / (2.0 * L)
    h_rf = h0 + h - hf
    h_rr = h0 + h - hr
    Msf = -Kf * phi - Bf * p
    Msr = -Kr * phi - Br * p
    return Fzf0, Fzr0, h_rf, h_rr, Msf, Msr


@njit(cache=True, inline='always')
def _load_factor(fz, fz0, sensitivity, shape):
    """The cornering stiffness at load ``fz`` over the one at the static load ``fz0``: 1 + eps
    (R(z) - 1) with eps = ``C_alpha_load`` and Pacejka's K_y ~ sin(2 atan(z k)) normalised,
    R(z) = z (1 + k^2) / (1 + k^2 z^2), z = fz / fz0, k = ``C_alpha_load_shape`` (1 / p_Ky2): 1
    for a stiffness that does not depend on load (the paper's tyre, eps = 0), z for one
    proportional to it (eps = 1, k = 0)."""
    z = fz / fz0
    k2 = shape * shape
    return 1.0 + sensitivity * (z * (1.0 + k2) / (1.0 + k2 * z * z) - 1.0)


@njit(cache=True, inline='always')
def _lean(i, camber, gain, phi):
    """Wheel i's (fl, fr, rl, rr) inclination toward +y of REP-103 (rad): its static camber
    (ISO: top outboard positive, so toward +y on the left wheels) less the camber gain's share of
    the body roll. Its camber thrust is the slip angle camber_thrust * lean toward +y, -that in SAE."""
    side = 1.0 if i % 2 == 0 else -1.0
    return side * camber - gain * phi


@njit(cache=True, inline='always')
def _friction_circle(sx, sy, muFz, Bp, Cp, Dp, Ep):
    """(7): the tyre forces (longitudinal, lateral) of the normalised slips (sx, sy), their
    resultant through the magic formula."""
    s = _sqrt(sx * sx + sy * sy + 1e-12)
    k = muFz * magic_formula_ratio(s, Bp, Cp, Dp, Ep)
    return k * sx, k * sy


@njit(cache=True, inline='always')
def _road_load(u, umin2, CdA, rho, f_rr, Fz0_free):
    """The longitudinal forces no tyre slip of the model carries: aerodynamic drag
    rho CdA u |u| / 2 and the rolling resistance of the free-rolling wheels, f_rr on their
    load per wheel ``Fz0_free`` without the transfers (the driven wheels' is in their slip, from
    the wheel speed); |u| regularised as the slips are, so that both change sign smoothly when
    reversing."""
    ureg = _sqrt(u * u + umin2)
    return 0.5 * rho * CdA * u * ureg + f_rr * 2.0 * Fz0_free * u / ureg


@njit(cache=True, inline='always')
def _downforce(u, ClA, rho, balance):
    """The downforce per wheel, front and rear: rho ClA u^2 / 2 split between the axles by the
    front's share ``balance`` (not in the paper's (9): its car has none)."""
    down = 0.25 * rho * ClA * u * u
    return balance * down, (1.0 - balance) * down


@njit(cache=True, inline='always')
def _yaw_moment(b, c, Fy_f, Fy_r, fx_yaw, tf, tr, Fx0, Fx1, Fx2, Fx3):
    """(4): the yaw moment of the lateral forces, with ``fx_yaw`` that of the longitudinal ones."""
    Mz = b * Fy_f - c * Fy_r
    if fx_yaw:
        Mz = Mz + 0.5 * tf * (Fx0 - Fx1) + 0.5 * tr * (Fx2 - Fx3)
    return Mz


@njit(cache=True, inline='always')
def _body_accelerations(u, v, p, r, phi, m, g, h, hf, hr, Kf, Kr, Bf, Br, Ixx, Izz, Ixz, roll_about_cog,
                        sum_Fx, sum_Fy, Fy_f, Fy_r, Mz):
    """(2)-(5): the right-hand side of the roll equation (5) and the mass-matrix system (2),
    (4), (5) in closed form (see docs/observer_model.md), then (3): (udot, vdot, pdot, rdot)."""
    M_roll = (-m * h * u * r - (Bf + Br) * p                     # (5), right-hand side
              + (m * g * h - Kf - Kr) * phi
              + (h - hf) * Fy_f + (h - hr) * Fy_r)
    Ixx_cg = Ixx if roll_about_cog else Ixx - m * h * h
    F1 = sum_Fy - m * u * r
    R3 = M_roll - h * F1
    det = Ixx_cg * Izz - Ixz * Ixz
    pdot = (Izz * R3 + Ixz * Mz) / det
    rdot = (Ixz * R3 + Ixx_cg * Mz) / det
    return sum_Fx / m + r * v + h * r * p, F1 / m - h * pdot, pdot, rdot          # (3)


@njit(cache=True, inline='always')
def _slip_stiffness(e, fz, fz0, Fz_other, eps, open_diff):
    """K_x of a wheel at load ``fz`` (static ``fz0``; the other wheel of its axle at ``Fz_other``,
    not yet smoothed): K_x (1 + K_x_load (F_z / F_z0 - 1)) at the common slip of a locked
    differential; with an open one (and brakes that take both wheels alike) both carry the same
    force and the lighter slips more, so that the stiffness of the axle's mean slip is the
    harmonic mean of the two wheels'."""
    k = 1.0 + e[KXL] * (fz / fz0 - 1.0)
    if open_diff:
        k_other = 1.0 + e[KXL] * (smooth_positive(Fz_other, eps) / fz0 - 1.0)
        k = 2.0 * k * k_other / (k + k_other)
    return e[KX] * k


@njit(cache=True, inline='always')
def _tyre_forces(e, Fz, Fzf0, Fzr0, a_f, a_r, kappa_f, kappa_r, phi, cd, sd, eps, open_diff, Ftx, Fty, Fx, Fy):
    """(6), (7) at the loads ``Fz`` of one pass of (9): writes each wheel's tyre forces and their
    body components, returns the axles' lateral forces (Fy_f, Fy_r). With ``open_diff`` the two
    wheels of an axle carry the mean of their longitudinal tyre forces (the same torque)."""
    for i in range(4):
        fz = smooth_positive(Fz[i], eps)
        fz0 = Fzf0 if i < 2 else Fzr0                 # the friction's load sensitivity (p_Dy2)
        muFz = e[MU] * (1.0 + e[MUL] * (fz / fz0 - 1.0)) * fz
        kx = _slip_stiffness(e, fz, fz0, Fz[i ^ 1], eps, open_diff)
        # (7) normalised slips: the cornering stiffness at this load, the slip with the camber thrust
        if i < 2:
            a_t = a_f - e[CTH] * _lean(i, e[GMF], e[GGF], phi)
            sy = e[CAF] * _load_factor(fz, Fzf0, e[CALS], e[CALK]) * a_t / muFz
            sx = kx * kappa_f / muFz
        else:
            a_t = a_r - e[CTH] * _lean(i, e[GMR], e[GGR], phi)
            sy = e[CAR] * _load_factor(fz, Fzr0, e[CALS], e[CALK]) * a_t / muFz
            sx = kx * kappa_r / muFz
        Ftx[i], Fty[i] = _friction_circle(sx, sy, muFz, e[PB], e[PC], e[PD], e[PE])
    if open_diff:
        for i in (0, 2):
            mean = 0.5 * (Ftx[i] + Ftx[i + 1])
            Ftx[i] = mean
            Ftx[i + 1] = mean
    Fy_f = 0.0 * a_f
    Fy_r = 0.0 * a_f
    for i in range(4):
        if i < 2:
            # (6), with the rotation of the steered tyre forces (printed sign corrected)
            Fx[i] = Ftx[i] * cd - Fty[i] * sd
            Fy[i] = Ftx[i] * sd + Fty[i] * cd
            Fy_f = Fy_f + Fy[i]
        else:
            Fx[i] = Ftx[i]
            Fy[i] = Fty[i]
            Fy_r = Fy_r + Fy[i]
    return Fy_f, Fy_r


@njit(cache=True)
def model_sae(x, e, delta, w, opt, xdot, Fz, alpha, kappa, Ftx, Fty, Fx, Fy):
    """Eqs. (2)-(9): writes the state derivatives and the tyre quantities (wheels fl, fr, rl, rr);
    ``w`` the wheel-speed inputs (N_W,)."""
    u, v, p, r, phi = x[0], x[1], x[2], x[3], x[4]
    m, b, c, h = e[M], e[B], e[C], e[H]
    g = opt[OPT_G]
    umin2 = opt[OPT_UMIN] * opt[OPT_UMIN]
    a_f, a_r, ux_f, ux_reg, ureg = _slips(u, v, p, r, phi, delta, b, c, h, e[HF], e[HR], e[RSF], e[RSR], umin2,
                                          opt[OPT_SLIP])
    rear_drive = opt[OPT_DRIVE] == DRIVE_REAR
    kappa_f, kappa_r = _longitudinal_slips(w, u, ux_f, ux_reg, ureg, e[BRS], rear_drive)
    # (9) static, geometric (roll-centre) and suspension load transfer; fixed-point passes
    Fzf0, Fzr0, h_rf, h_rr, Msf, Msr = _load_transfer_terms(m, b, c, h, g, phi, p, e[H0], e[HF], e[HR],
                                                            e[KF], e[KR], e[BF], e[BR])
    cd = _cos(delta)
    sd = _sin(delta)
    eps = opt[OPT_FZEPS]
    Fy_f = 0.0 * u
    Fy_r = 0.0 * u
    n_iter = int(opt[OPT_FZITER])
    pitch = opt[OPT_PITCH] != 0.0
    aero_f, aero_r = _downforce(u, e[CLA], e[RHO], e[ABAL])
    road = _road_load(u, umin2, e[CDA], e[RHO], e[FRR], Fzf0 + aero_f if rear_drive else Fzr0 + aero_r)
    Fx_sum = 0.0 * u
    for _ in range(n_iter + 1):
        dFzf = (Fy_f * h_rf + Msf) / e[TF]
        dFzr = (Fy_r * h_rr + Msr) / e[TR]
        Fzf = Fzf0 + aero_f
        Fzr = Fzr0 + aero_r
        if pitch:
            # the longitudinal load transfer per wheel, m a_x (h0 + h) / (2 L) with m a_x the forces'
            # sum of the previous pass (not in the paper's (9))
            dFzx = (Fx_sum - road) * (e[H0] + h) / (2.0 * (b + c))
            Fzf = Fzf - dFzx
            Fzr = Fzr + dFzx
        Fz[0] = Fzf + dFzf
        Fz[1] = Fzf - dFzf
        Fz[2] = Fzr + dFzr
        Fz[3] = Fzr - dFzr
        Fy_f, Fy_r = _tyre_forces(e, Fz, Fzf0, Fzr0, a_f, a_r, kappa_f, kappa_r, phi, cd, sd, eps,
                                  opt[OPT_OPEN_DIFF] != 0.0, Ftx, Fty, Fx, Fy)
        if pitch:
            Fx_sum = Fx[0] + Fx[1] + Fx[2] + Fx[3]
    alpha[0] = a_f
    alpha[1] = a_f
    alpha[2] = a_r
    alpha[3] = a_r
    kappa[0] = kappa_f
    kappa[1] = kappa_f
    kappa[2] = kappa_r
    kappa[3] = kappa_r
    sum_Fx = Fx[0] + Fx[1] + Fx[2] + Fx[3] - road
    sum_Fy = Fy_f + Fy_r
    Mz = _yaw_moment(b, c, Fy_f, Fy_r, opt[OPT_FXYAW] != 0.0, e[TF], e[TR], Fx[0], Fx[1], Fx[2], Fx[3])
    xdot[0], xdot[1], xdot[2], xdot[3] = _body_accelerations(
        u, v, p, r, phi, m, g, h, e[HF], e[HR], e[KF], e[KR], e[BF], e[BR], e[IXX], e[IZZ], e[IXZ],
        opt[OPT_ROLL_COG] != 0.0, sum_Fx, sum_Fy, Fy_f, Fy_r, Mz)
    xdot[4] = p


@njit(cache=True, inline='always')
def _bias(kind, e):
    """The reading's offset (REP-103) of a sensor of ``kind``: bias_accel_x, ... (0 for speed)."""
    if kind == K_ACCEL_X:
        return e[BAX]
    if kind == K_ACCEL_Y:
        return e[BAY]
    if kind == K_GYRO_X:
        return e[BGX]
    if kind == K_GYRO_Z:
        return e[BGZ]
    return 0.0 * e[BAX]


@njit(cache=True)
def sensors_sae(x, xdot, e, opt, sens, y):
    """Eq. (10) generalised (see ``sensors.py``): REP-103 sensor values into ``y``."""
    u, v, p, r, phi = x[0], x[1], x[2], x[3], x[4]
    udot, vdot, pdot, rdot = xdot[0], xdot[1], xdot[2], xdot[3]
    paper = opt[OPT_PAPER_ACC] != 0.0
    g = opt[OPT_G]
    for j in range(sens.shape[0]):
        kind = int(sens[j, S_KIND])
        if kind == K_GYRO_X:
            val = p
        elif kind == K_GYRO_Z:
            val = r
        elif kind == K_SPEED:
            val = u
        else:
            axle = int(sens[j, S_AXLE])
            if axle == A_FRONT:
                px = sens[j, S_X] + e[B]
                z_axle = e[H] - e[HF]
            elif axle == A_REAR:
                px = sens[j, S_X] - e[C]
                z_axle = e[H] - e[HR]
            else:
                px = sens[j, S_X] + 0.0 * e[B]
                z_axle = 0.0 * e[H]
            py = -sens[j, S_Y]
            # lever arm from O: height above O (rigid body), or above the roll axis (paper)
            pz = -sens[j, S_Z] if paper else -(sens[j, S_Z] + z_axle)
            if kind == K_ACCEL_X:
                val = udot - r * v - rdot * py + r * p * pz
                if not paper:
                    val = val - r * r * px
            else:
                val = vdot + r * u + rdot * px - pdot * pz
                if not paper:
                    val = val - (r * r + p * p) * py - g * _sin(phi)
        y[j] = sens[j, S_SIGN] * val + _bias(kind, e)


@njit(cache=True)
def full_parameters(chi, eta_base, adapted, opt):
    """Parameter vector with the adapted entries from ``chi`` (ModelOptions.h_geometry; an
    adapted C_alpha scales both axles' stiffness by its ratio to the configured C_alpha)."""
    eta = eta_base.astype(chi.dtype)
    for i in range(adapted.size):
        eta[adapted[i]] = chi[5 + i]
        if adapted[i] == H and opt[OPT_HFIXED] != 0.0:
            dh = chi[5 + i] - eta_base[H]
            eta[HF] = eta_base[HF] + dh
            eta[HR] = eta_base[HR] + dh
        if adapted[i] == CA:
            scale = chi[5 + i] / eta_base[CA]
            eta[CAF] = eta_base[CAF] * scale
            eta[CAR] = eta_base[CAR] * scale
    return eta


@njit(cache=True)
def system_eval(chi, steer, w, eta_base, adapted, opt, sens, chidot, y, Fz, alpha, Ftx, Fty):
    """f_chi and h of eqs. (17), (22) at one extended state (REP-103 in and out)."""
    eta = full_parameters(chi, eta_base, adapted, opt)
    x = np.empty(5, chi.dtype)
    for i in range(5):
        x[i] = STATE_SIGN[i] * chi[i]
    xdot = np.empty(5, chi.dtype)
    kappa = np.empty(4, chi.dtype)
    Fx = np.empty(4, chi.dtype)
    Fy = np.empty(4, chi.dtype)
    model_sae(x, eta, -steer, w, opt, xdot, Fz, alpha, kappa, Ftx, Fty, Fx, Fy)
    sensors_sae(x, xdot, eta, opt, sens, y)
    for i in range(5):
        chidot[i] = STATE_SIGN[i] * xdot[i]
    for i in range(5, chi.size):
        chidot[i] = 0.0


@njit(cache=True)
def system_eval_batch(chi, inputs, eta_base, adapted, opt, sens):
    """Columns of ``chi`` (n, N) with inputs (N_INPUTS, N): (chidot (n, N), y (m, N), Fz, alpha, Ftx, Fty (4, N))."""
    n, N = chi.shape
    m = sens.shape[0]
    dt = chi.dtype
    chidot = np.empty((n, N), dt)
    y = np.empty((m, N), dt)
    Fz = np.empty((4, N), dt)
    alpha = np.empty((4, N), dt)
    Ftx = np.empty((4, N), dt)
    Fty = np.empty((4, N), dt)
    c = np.empty(n, dt)
    cd = np.empty(n, dt)
    yk = np.empty(m, dt)
    f4 = np.empty((4, 4), dt)
    for k in range(N):
        for i in range(n):
            c[i] = chi[i, k]
        system_eval(c, inputs[0, k], inputs[1:, k], eta_base, adapted, opt, sens, cd, yk,
                    f4[0], f4[1], f4[2], f4[3])
        for i in range(n):
            chidot[i, k] = cd[i]
        for j in range(m):
            y[j, k] = yk[j]
        for i in range(4):
            Fz[i, k] = f4[0, i]
            alpha[i, k] = f4[1, i]
            Ftx[i, k] = f4[2, i]
            Fty[i, k] = f4[3, i]
    return chidot, y, Fz, alpha, Ftx, Fty


@njit(cache=True)
def model_sae_batch(x, eta, delta, w, opt):
    """``model_sae`` over columns: x (5, N), eta (N_PARAM, N), delta (N,), w (N_W, N) -> (xdot, Fz, alpha, kappa,
    Ftx, Fty, Fx, Fy)."""
    N = x.shape[1]
    dt = x.dtype
    xdot = np.empty((5, N), dt)
    out = np.empty((7, 4, N), dt)
    xk = np.empty(5, dt)
    ek = np.empty(N_PARAM, dt)
    xd = np.empty(5, dt)
    t = np.empty((7, 4), dt)
    for k in range(N):
        for i in range(5):
            xk[i] = x[i, k]
        for i in range(N_PARAM):
            ek[i] = eta[i, k]
        model_sae(xk, ek, delta[k], w[:, k], opt, xd, t[0], t[1], t[2], t[3], t[4], t[5], t[6])
        for i in range(5):
            xdot[i, k] = xd[i]
        for j in range(7):
            for i in range(4):
                out[j, i, k] = t[j, i]
    return xdot, out[0], out[1], out[2], out[3], out[4], out[5], out[6]
