"""Equations of motion of the source vehicle and their fixed-step RK4 integration.

The hot path is written as scalar code on flat ``float64`` arrays and compiled with numba
(``@njit(cache=True)``); without numba the same functions run as plain Python (correct, about
two orders of magnitude slower). See ``docs/source_model.md`` for the equations.

State vector (REP-103 body axes at the CoG, SI):

====  ===========  ======================================================================
 idx  name         meaning
====  ===========  ======================================================================
 0-2  u, v, w      body-frame velocity of the CoG
 3-5  p, q, r      body angular velocity (roll, pitch, yaw rate)
 6-8  roll, pitch, yaw   Z-Y-X Euler angles of the body relative to the level road
 9    heave        vertical (world) displacement of the CoG from its static height, up +
 10-11 X, Y        world position of the CoG on the road plane
 12-15 omega_*     wheel spin speeds fl, fr, rl, rr (positive rolling forward)
 16   drive_torque actual total drive torque at the driven wheels (lagged demand)
====  ===========  ======================================================================

Inputs (the table ``U``, columns ``U_*``): road-wheel steer, drive-torque demand, total brake
torque (split by ``brake_balance``), parameter perturbations.
"""
from __future__ import annotations

import math

import numpy as np

from .params import PARAM_NAMES, SourceParams

try:  # pragma: no cover - exercised implicitly
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f


STATE_NAMES: tuple[str, ...] = (
    'u_cg', 'v_cg', 'w', 'p', 'q', 'r', 'roll', 'pitch', 'yaw', 'heave', 'X', 'Y',
    'omega_fl', 'omega_fr', 'omega_rl', 'omega_rr', 'drive_torque')
NX = len(STATE_NAMES)
WHEELS: tuple[str, ...] = ('fl', 'fr', 'rl', 'rr')

# Parameter-vector layout: every SourceParams field in declaration order, then the tyre
# reference loads (nominal static corner loads, fixed during a run).
_PV_ORDER = (
    'm', 'Ixx', 'Iyy', 'Izz', 'Ixz', 'b', 'c', 'tf', 'tr', 'h_cg', 'h_rc_f', 'h_rc_r',
    'sv_slope_f', 'sv_slope_r', 'k_spring_f', 'k_spring_r', 'Kf', 'Kr', 'Bf', 'Br',
    'camber_static_f', 'camber_static_r', 'camber_gain_f', 'camber_gain_r', 'roll_steer_f',
    'roll_steer_r', 'R_f', 'R_r', 'Iw_f', 'Iw_r', 'T_max', 'tau_drive', 'drive_split', 'brake_balance', 'f_rr', 'v_rr',
    'rho_air', 'Cd', 'A_front', 'h_aero', 'Cl', 'aero_balance', 'C_alpha', 'C_alpha_rear_ratio', 'K_x', 'mu',
    'B_y', 'C_y', 'D_y', 'E_y',
    'B_x', 'C_x', 'D_x', 'E_x', 'mu_x_ratio', 'cs_peak_load', 'mu_load_exp', 'camber_thrust',
    'mu_camber', 'g', 'v_reg_long', 'v_reg_lat', 'Fz0_f', 'Fz0_r')
(P_M, P_IXX, P_IYY, P_IZZ, P_IXZ, P_B, P_C, P_TF, P_TR, P_HCG, P_HRCF, P_HRCR,
 P_SVF, P_SVR, P_KSF, P_KSR, P_KF, P_KR, P_BF, P_BR,
 P_CSTF, P_CSTR, P_CGF, P_CGR, P_RSF,
 P_RSR, P_RF, P_RR, P_IWF, P_IWR, P_TMAX, P_TAU, P_DRS, P_BRB, P_FRR, P_VRR,
 P_RHO, P_CD, P_AF, P_HA, P_CL, P_ABAL, P_CA, P_CAR, P_KX, P_MU, P_BY, P_CY, P_DY, P_EY,
 P_BX, P_CX, P_DX, P_EX, P_MUXR, P_CSPK, P_MULE, P_CTH,
 P_MUC, P_G, P_VRL, P_VRLAT, P_FZ0F, P_FZ0R) = range(len(_PV_ORDER))
PV_NAMES: tuple[str, ...] = _PV_ORDER
assert PV_NAMES[:-2] == PARAM_NAMES, 'parameter-vector layout out of step with SourceParams'
PV_INDEX = {n: i for i, n in enumerate(PV_NAMES)}

# Auxiliary outputs of one right-hand-side evaluation.
A_FNG = 0           # 3: non-gravitational force on the vehicle, body axes (tyres + aero), N
A_WHEEL = 3         # 4 blocks of W_N per wheel
(W_FZ, W_FX, W_FY, W_ALPHA, W_KAPPA, W_CAMBER, W_DELTA, W_DEFL, W_VX, W_JACK,
 W_VY, W_DDOT, W_MRR, W_SUSP, W_CPX, W_CPY, W_CPZ, W_BRAKE) = range(18)
W_N = 18
A_AERO = A_WHEEL + 4 * W_N  # 3: drag force, body axes, N
NAUX = A_AERO + 3


def param_vector(params: SourceParams) -> np.ndarray:
    d = params.as_dict()
    vals = [d[n] for n in PARAM_NAMES] + [params.static_axle_load('f'), params.static_axle_load('r')]
    return np.array(vals, dtype=np.float64)


@njit(cache=True)
def _smooth_abs(v, v0):
    """|v| above v0, the parabola (v^2 + v0^2)/(2 v0) below: C1, never below v0/2."""
    a = abs(v)
    if a >= v0:
        return a
    return (v * v + v0 * v0) / (2.0 * v0)


@njit(cache=True)
def _mf_ratio(s, B, C, D, E):
    """Omega(s)/s of the normalised magic formula Omega(s) = D sin(C atan(Bs - E(Bs - atan Bs)))."""
    if s < 1e-7:
        return B * C * D
    bs = B * s
    return D * math.sin(C * math.atan(bs - E * (bs - math.atan(bs)))) / s


@njit(cache=True)
def tyre_forces(Fz, tan_alpha, kappa, lean, Fz0, pv, rear=False):
    """Combined-slip tyre forces (Fx, Fy) in the wheel frame, N.

    ``lean``: inclination of the wheel plane toward +y (rad, the camber seen along the wheel's
    lateral axis); it adds camber thrust and reduces friction quadratically. ``rear``: a rear
    tyre (cornering stiffness C_alpha * C_alpha_rear_ratio).
    """
    if Fz <= 0.0:
        return 0.0, 0.0
    zeta = Fz / Fz0
    zp = pv[P_CSPK]
    # sin(2 atan(z/zp)) / sin(2 atan(1/zp)), with sin(2 atan x) = 2x / (1 + x^2)
    xz = zeta / zp
    x1 = 1.0 / zp
    Ca = pv[P_CA] * (pv[P_CAR] if rear else 1.0) * (xz / (1.0 + xz * xz)) * ((1.0 + x1 * x1) / x1)
    Kx = pv[P_KX] * zeta
    zs = zeta if zeta > 1e-6 else 1e-6
    fc = 1.0 - pv[P_MUC] * lean * lean
    if fc < 0.05:
        fc = 0.05
    muy = pv[P_MU] * zs ** (-pv[P_MULE]) * fc
    mux = pv[P_MUXR] * muy
    sy = Ca * (tan_alpha + pv[P_CTH] * lean) / (muy * Fz)
    sx = Kx * kappa / (mux * Fz)
    s = math.sqrt(sx * sx + sy * sy)
    Fx = mux * Fz * _mf_ratio(s, pv[P_BX], pv[P_CX], pv[P_DX], pv[P_EX]) * sx
    Fy = muy * Fz * _mf_ratio(s, pv[P_BY], pv[P_CY], pv[P_DY], pv[P_EY]) * sy
    return Fx, Fy


@njit(cache=True)
def _load(F, S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, rear):
    """Residual of the wheel's vertical equilibrium at trial load F, and its tyre forces.

    The massless wheel is in equilibrium when the ground force G (horizontal-frame components
    hx, hy, F) does on the linkage direction n the work of the suspension force S:
    G . n = S, i.e. F = (S - mx hx - my hy) / mz with m = n in the horizontal frame.
    """
    fx, fy = tyre_forces(F, tan_a, kappa, lean, Fz0, pv, rear)
    hx = cd * fx - sd * fy
    hy = sd * fx + cd * fy
    target = (S - mx * hx - my * hy) / mz
    return target - F, fx, fy, hx, hy


# The right-hand side in its subsystems (docs/source_model.md, "Equations"). Helpers that take
# only numbers are inlined by numba (inline='always'); array arguments are passed only to the
# stages that loop over the corners once per evaluation and to the wheel-load solution, because
# every inlined array argument costs a reference-count pair where it is used.
@njit(cache=True, inline='always')
def _corner_layout(i, b, c, tf, tr, hrc_f, hrc_r, sv_f, sv_r):
    """Where corner i (fl, fr, rl, rr) sits and how its linkage moves ("Independent
    suspension"): (side s_i, x_i, y_i, k_i = 2 h_rc / t, e_i)."""
    side = 1.0 if (i % 2) == 0 else -1.0
    if i < 2:
        xi = b
        t = tf
        hrc = hrc_f
        e = sv_f
    else:
        xi = -c
        t = tr
        hrc = hrc_r
        e = -sv_r
    yi = 0.5 * side * t
    klat = 2.0 * hrc / t
    return side, xi, yi, klat, e


@njit(cache=True, inline='always')
def _suspension_kinematics(x, pv, R20, R21, R22, wk):
    """Pass 1, "Independent suspension": at each corner the compression d_i that keeps the
    contact patch on the road, its rate d'_i = -(R (v + w x r_i))_z / (R n_i)_z, the patch
    position r_i and velocity, into ``wk[10 i:10 i + 10]``.

    The contact patch moves relative to the body along n = (e, side*klat, 1) per unit of
    suspension compression d: klat = 2 h_rc / t (front view, line to the roll centre),
    e = +sv_slope_f front / -sv_slope_r rear (side view, line to the pitch centre).
    (R20, R21, R22): the world-vertical row of the body's rotation matrix."""
    u = x[0]
    v = x[1]
    w = x[2]
    p = x[3]
    q = x[4]
    r = x[5]
    heave = x[9]
    hcg = pv[P_HCG]
    b, c, tf, tr = pv[P_B], pv[P_C], pv[P_TF], pv[P_TR]
    hrc_f, hrc_r, sv_f, sv_r = pv[P_HRCF], pv[P_HRCR], pv[P_SVF], pv[P_SVR]
    for i in range(4):
        side, xi, yi, klat, e = _corner_layout(i, b, c, tf, tr, hrc_f, hrc_r, sv_f, sv_r)
        nz = R20 * e + R21 * side * klat + R22       # world-vertical component of n
        # d keeps the contact patch on the road plane
        d = (hcg * (R22 - 1.0) - heave - R20 * xi - R21 * yi) / nz
        rx = xi + e * d
        ry = yi + side * klat * d
        rz = -hcg + d
        V0x = u + q * rz - r * ry
        V0y = v + r * rx - p * rz
        V0z = w + p * ry - q * rx
        dd = -(R20 * V0x + R21 * V0y + R22 * V0z) / nz
        k = 10 * i
        wk[k + 0] = d
        wk[k + 1] = dd
        wk[k + 2] = rx
        wk[k + 3] = ry
        wk[k + 4] = rz
        wk[k + 5] = V0x + e * dd
        wk[k + 6] = V0y + side * klat * dd
        wk[k + 7] = V0z + dd
        wk[k + 8] = klat
        wk[k + 9] = e


@njit(cache=True, inline='always')
def _axle_constants(pv, front, steer, phi, Tdr, Tbr, F0):
    """One axle's data: (track t, static corner load F0, spring rate k_s, damper rate
    c_d = 2B/t^2, anti-roll bar K_arb = K - k_s t^2/2, road-wheel steer delta with roll steer,
    wheel radius, spin inertia, tyre reference load, drive torque per wheel T_d drive_split/2 front,
    T_d (1 - drive_split)/2 rear,
    static camber, camber gain, brake torque per wheel T_b brake_balance/2 front,
    T_b (1 - brake_balance)/2 rear); "Independent suspension", "Tyres", "Wheel spin, driveline,
    road load", "Brakes"."""
    if front:
        t = pv[P_TF]
        ks = pv[P_KSF]
        cdmp = 2.0 * pv[P_BF] / (t * t)
        karb = pv[P_KF] - ks * t * t / 2.0
        delta = steer + pv[P_RSF] * phi
        return (t, F0, ks, cdmp, karb, delta, pv[P_RF], pv[P_IWF], pv[P_FZ0F], 0.5 * Tdr * pv[P_DRS], pv[P_CSTF],
                pv[P_CGF], 0.5 * Tbr * pv[P_BRB])
    t = pv[P_TR]
    ks = pv[P_KSR]
    cdmp = 2.0 * pv[P_BR] / (t * t)
    karb = pv[P_KR] - ks * t * t / 2.0
    delta = pv[P_RSR] * phi
    return (t, F0, ks, cdmp, karb, delta, pv[P_RR], pv[P_IWR], pv[P_FZ0R], 0.5 * Tdr * (1.0 - pv[P_DRS]),
            pv[P_CSTR], pv[P_CGR], 0.5 * Tbr * (1.0 - pv[P_BRB]))


@njit(cache=True, inline='always')
def _suspension_force(d, dd, d_other, side, t, F0, ks, cdmp, karb):
    """S_i = F0_i + k_s d_i + c_d d'_i +- K_arb (d_right - d_left) / t^2 ("Independent
    suspension"): the anti-roll bar's moment K_arb (d_right - d_left)/t as a force couple at the
    wheels."""
    if side > 0.0:
        Farb = -karb * (d_other - d) / (t * t)
    else:
        Farb = karb * (d - d_other) / (t * t)
    return F0 + ks * d + cdmp * dd + Farb


@njit(cache=True, inline='always')
def _contact_slip(Vx, Vy, Vz, delta, om, R, sphi, cphi, sth, cth, v_reg_long, v_reg_lat):
    """Slip at the contact patch ("Tyres"): its velocity on the road plane, then in the wheel
    frame (V_cx, V_cy); kappa = (omega R - V_cx) / a_x(V_cx), tan alpha = -V_cy / a_y(V_cx).
    Returns (cos delta, sin delta, V_cx, V_cy, kappa, tan alpha)."""
    Hx = cth * Vx + sth * (sphi * Vy + cphi * Vz)
    Hy = cphi * Vy - sphi * Vz
    cd = math.cos(delta)
    sd = math.sin(delta)
    Vcx = cd * Hx + sd * Hy
    Vcy = -sd * Hx + cd * Hy
    kappa = (om * R - Vcx) / _smooth_abs(Vcx, v_reg_long)
    tan_a = -Vcy / _smooth_abs(Vcx, v_reg_lat)
    return cd, sd, Vcx, Vcy, kappa, tan_a


@njit(cache=True, inline='always')
def _linkage_direction(side, klat, e, sphi, cphi, sth, cth):
    """m_i = R_y(theta) R_x(phi) n_i: the linkage direction in the horizontal frame ("Vertical
    tyre loads and jacking")."""
    sk = side * klat
    n2 = sphi * sk + cphi
    mx = cth * e + sth * n2
    my = cphi * sk - sphi
    mz = -sth * e + cth * n2
    return mx, my, mz


@njit(cache=True, inline='always')
def _vertical_load(S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, rear):
    """F_z,i = (S_i - m_x h_x - m_y h_y) / m_z ("Vertical tyre loads and jacking"), solved by a
    Newton step (tyre forces taken as proportional to load), then secant steps on the
    equilibrium residual until it is below 1e-8 Fz0 (smooth, monotonic in F); F_z >= 0.
    Returns (Fz, fx, fy, hx, hy): the load, the tyre forces in the wheel frame and in the
    horizontal frame."""
    tol = 1e-8 * Fz0
    Fa = S if S > 0.0 else 0.0
    ga, fx, fy, hx, hy = _load(Fa, S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, rear)
    Fz = Fa
    if abs(ga) > tol:
        slope = -1.0
        if Fa > 0.0:
            slope -= (mx * hx + my * hy) / (mz * Fa)
        if slope > -0.2:
            slope = -0.2
        Fb = Fa - ga / slope
        if Fb < 0.0:
            Fb = 0.0
        gb, fx, fy, hx, hy = _load(Fb, S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, rear)
        Fz = Fb
        for _ in range(12):
            den = gb - ga
            if abs(gb) <= tol or abs(den) < 1e-12:
                break
            Fc = Fb - gb * (Fb - Fa) / den
            if Fc < 0.0:
                Fc = 0.0
            gc, fx, fy, hx, hy = _load(Fc, S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, rear)
            Fa = Fb
            ga = gb
            Fb = Fc
            gb = gc
            Fz = Fc
    return Fz, fx, fy, hx, hy


@njit(cache=True, inline='always')
def _ground_force_on_body(hx, hy, Fz, sphi, cphi, sth, cth):
    """G_i in body axes: the force of the (massless) wheel on the body is the ground force
    ("Rigid body")."""
    a_ = cth * hx - sth * Fz
    c_ = sth * hx + cth * Fz
    gx = a_
    gy = cphi * hy + sphi * c_
    gz = -sphi * hy + cphi * c_
    return gx, gy, gz


@njit(cache=True, inline='always')
def _brake_torque(om, W_free, Tb, mode):
    """Brake friction on a wheel ("Brakes"): a torque of at most Tb >= 0 that opposes the wheel's
    spin and cannot reverse it (Coulomb friction with sticking).
    ``mode``: +1 / -1 the wheel turns forward / backward and the brake gives -mode Tb; 0 the
    brake holds the wheel at omega = 0 with whatever torque keeps it there (-W_free: W_free is the
    wheel's net torque without the brake); NaN: decided from the state, held when omega is 0 and
    |W_free| <= Tb (the small share I_w y.w' of the body's acceleration left out of the check).
    The integrator decides once per step and keeps the mode through the step's stages, so that
    they see a smooth right-hand side. Returns (brake torque, mode)."""
    if math.isnan(mode):
        if om > 0.0:
            mode = 1.0
        elif om < 0.0:
            mode = -1.0
        elif Tb > 0.0 and abs(W_free) <= Tb:
            mode = 0.0
        else:
            mode = 1.0 if W_free >= 0.0 else -1.0
    if mode == 0.0:
        return -W_free, mode
    return -mode * Tb, mode


@njit(cache=True, inline='always')
def _wheel_spin_torque(fx, Fz, om, R, Tw, Tb, mode, f_rr, v_rr):
    """Rolling resistance M_rr = f_rr F_z R tanh(omega R / v_rr), the brake torque T_b,i
    (``_brake_torque``) and the net spin torque W_i = T_i + T_b,i - R_i F_x,i - M_rr,i of the
    wheel ("Wheel spin, driveline, road load", "Brakes"): (M_rr, T_b,i, mode, W_i)."""
    Mrr = f_rr * Fz * R * math.tanh(om * R / v_rr)
    W_free = Tw - R * fx - Mrr
    Tbk, mode = _brake_torque(om, W_free, Tb, mode)
    return Mrr, Tbk, mode, W_free + Tbk


@njit(cache=True, inline='always')
def _store_wheel_outputs(aux, i, Fz, fx, fy, tan_a, kappa, camber, delta, d, Vcx, S, Vcy, dd, Mrr, rx, ry, rz, Tbk):
    """Wheel i's block of the auxiliary outputs (``W_*``)."""
    ka = A_WHEEL + W_N * i
    aux[ka + W_FZ] = Fz
    aux[ka + W_FX] = fx
    aux[ka + W_FY] = fy
    aux[ka + W_ALPHA] = math.atan(tan_a)
    aux[ka + W_KAPPA] = kappa
    aux[ka + W_CAMBER] = camber
    aux[ka + W_DELTA] = delta
    aux[ka + W_DEFL] = d
    aux[ka + W_VX] = Vcx
    aux[ka + W_JACK] = Fz - S
    aux[ka + W_VY] = Vcy
    aux[ka + W_DDOT] = dd
    aux[ka + W_MRR] = Mrr
    aux[ka + W_SUSP] = S
    aux[ka + W_CPX] = rx
    aux[ka + W_CPY] = ry
    aux[ka + W_CPZ] = rz
    aux[ka + W_BRAKE] = Tbk


@njit(cache=True, inline='always')
def _wheel_loads(x, pv, steer, Tbr, mode, sphi, cphi, sth, cth, wk, aux):
    """Pass 2 over the corners, from pass 1's ``wk`` blocks: suspension force, slip, vertical
    load and tyre forces of each wheel (its outputs into ``aux``, its spin equation's W_i / I_w
    and spin axis y_i = (-sin delta, cos delta) into ``wk[10 i + 7:10 i + 10]``, all 0 for a wheel
    the brake holds; its brake mode into ``mode[i]``), and the sums the body's equations need
    ("Rigid body"): the ground forces Sum G_i, their moments Sum r_i x G_i + Sum (R_i F_x,i - T_i) y_i
    (T_i: drive and brake torque), the wheels' spin momentum Sum I_w omega_i y_i (x, y) and the mass
    matrix J - Sum I_w y_i y_i^T over the wheels that spin (entries 11, 12, 22)."""
    phi = x[6]
    m, g, b, c = pv[P_M], pv[P_G], pv[P_B], pv[P_C]
    L = b + c
    front_axle = _axle_constants(pv, True, steer, phi, x[16], Tbr, m * g * c / (2.0 * L))
    rear_axle = _axle_constants(pv, False, steer, phi, x[16], Tbr, m * g * b / (2.0 * L))
    v_reg_long, v_reg_lat, f_rr, v_rr = pv[P_VRL], pv[P_VRLAT], pv[P_FRR], pv[P_VRR]
    Fbx = Fby = Fbz = Mx = My = Mz = Hwx = Hwy = a12 = 0.0
    a11 = pv[P_IXX]
    a22 = pv[P_IYY]
    for i in range(4):
        front = i < 2
        side = 1.0 if (i % 2) == 0 else -1.0
        t, F0, ks, cdmp, karb, delta, R, Iw, Fz0, Tw, camber_static, camber_gain, Tb = front_axle if front else rear_axle
        lean = side * camber_static - camber_gain * phi
        k = 10 * i
        d, dd, rx, ry, rz, klat, e = wk[k + 0], wk[k + 1], wk[k + 2], wk[k + 3], wk[k + 4], wk[k + 8], wk[k + 9]
        S = _suspension_force(d, dd, wk[10 * (i ^ 1)], side, t, F0, ks, cdmp, karb)  # i ^ 1: the axle's other wheel
        om = x[12 + i]
        cd, sd, Vcx, Vcy, kappa, tan_a = _contact_slip(wk[k + 5], wk[k + 6], wk[k + 7], delta, om, R,
                                                       sphi, cphi, sth, cth, v_reg_long, v_reg_lat)
        mx, my, mz = _linkage_direction(side, klat, e, sphi, cphi, sth, cth)
        Fz, fx, fy, hx, hy = _vertical_load(S, tan_a, kappa, lean, Fz0, pv, cd, sd, mx, my, mz, not front)
        gx, gy, gz = _ground_force_on_body(hx, hy, Fz, sphi, cphi, sth, cth)
        Fbx += gx
        Fby += gy
        Fbz += gz
        Mx += ry * gz - rz * gy
        My += rz * gx - rx * gz
        Mz += rx * gy - ry * gx
        # spin axis; wheel spin (relative to the body) and its reaction on the body
        ayx = -sd
        ayy = cd
        Mrr, Tbk, mode[i], Wi = _wheel_spin_torque(fx, Fz, om, R, Tw, Tb, mode[i], f_rr, v_rr)
        spins = 0.0 if mode[i] == 0.0 else 1.0       # a held wheel turns with the body, as part of J
        wk[k + 9] = spins * Wi / Iw
        wk[k + 8] = spins * ayx
        wk[k + 7] = spins * ayy
        Mx += (R * fx - Tw - Tbk) * ayx
        My += (R * fx - Tw - Tbk) * ayy
        Hwx += Iw * om * ayx
        Hwy += Iw * om * ayy
        a11 -= spins * Iw * ayx * ayx
        a12 -= spins * Iw * ayx * ayy
        a22 -= spins * Iw * ayy * ayy
        _store_wheel_outputs(aux, i, Fz, fx, fy, tan_a, kappa, side * lean, delta, d, Vcx, S, Vcy, dd, Mrr, rx, ry, rz,
                             Tbk)
    return Fbx, Fby, Fbz, Mx, My, Mz, Hwx, Hwy, a11, a12, a22


@njit(cache=True, inline='always')
def _angular_accelerations(p, q, r, Mx, My, Mz, Hwx, Hwy, a11, a12, a22, Ixx, Iyy, Izz, Ixz):
    """Euler's equations ("Rigid body"): H = J w + Sum I_w omega_i y_i (J: whole vehicle, wheels
    as if locked), (J - Sum I_w y_i y_i^T) w' = M - Sum W_i y_i - w x H, with the symmetric
    matrix [[a11, a12, Ixz], [a12, a22, 0], [Ixz, 0, Izz]] solved by cofactors: (p', q', r')."""
    Hx_ = Ixx * p + Ixz * r + Hwx
    Hy_ = Iyy * q + Hwy
    Hz_ = Ixz * p + Izz * r
    bx = Mx - (q * Hz_ - r * Hy_)
    by = My - (r * Hx_ - p * Hz_)
    bz = Mz - (p * Hy_ - q * Hx_)
    a13 = Ixz
    a33 = Izz
    c11 = a22 * a33
    c12 = -a12 * a33
    c13 = -a22 * a13
    c22 = a11 * a33 - a13 * a13
    c23 = a12 * a13
    c33 = a11 * a22 - a12 * a12
    det = a11 * c11 + a12 * c12 + a13 * c13
    pd = (c11 * bx + c12 * by + c13 * bz) / det
    qd = (c12 * bx + c22 * by + c23 * bz) / det
    rd = (c13 * bx + c23 * by + c33 * bz) / det
    return pd, qd, rd


@njit(cache=True, inline='always')
def _attitude_and_position_rates(u, v, w, p, q, r, psi, sphi, cphi, sth, cth):
    """Z-Y-X Euler-angle rates, the heave rate and the world velocity of the CoG ("Rigid
    body"): (roll', pitch', yaw', heave', X', Y')."""
    spsi = math.sin(psi)
    cpsi = math.cos(psi)
    return (p + (q * sphi + r * cphi) * sth / cth,
            q * cphi - r * sphi,
            (q * sphi + r * cphi) / cth,
            -sth * u + cth * sphi * v + cth * cphi * w,
            cpsi * cth * u + (cpsi * sth * sphi - spsi * cphi) * v + (cpsi * sth * cphi + spsi * sphi) * w,
            spsi * cth * u + (spsi * sth * sphi + cpsi * cphi) * v + (spsi * sth * cphi - cpsi * sphi) * w)


@njit(cache=True)
def rhs(x, pv, steer, Tdem, Tbr, mode, xd, aux, wk):
    """State derivative ``xd`` and auxiliary outputs ``aux`` (``wk``: scratch, >= 40) at road-wheel
    steer ``steer``, drive-torque demand ``Tdem`` and total brake torque ``Tbr`` >= 0; ``mode``:
    the four wheels' brake modes (``_brake_torque``; NaN entries are decided here and written back).

    docs/source_model.md, "Equations": pass 1, the suspension kinematics at each corner; pass 2,
    suspension forces, tyres, vertical loads and the loads on the body; drag and downforce; then
    the rigid body (Newton, Euler, kinematics), wheel spin and the drive-torque lag."""
    u = x[0]
    v = x[1]
    w = x[2]
    p = x[3]
    q = x[4]
    r = x[5]
    m = pv[P_M]
    g = pv[P_G]
    sphi = math.sin(x[6])
    cphi = math.cos(x[6])
    sth = math.sin(x[7])
    cth = math.cos(x[7])
    _suspension_kinematics(x, pv, -sth, cth * sphi, cth * cphi, wk)
    Fbx, Fby, Fbz, Mx, My, Mz, Hwx, Hwy, a11, a12, a22 = _wheel_loads(x, pv, steer, Tbr, mode, sphi, cphi, sth, cth,
                                                                      wk, aux)
    # aerodynamic drag, opposite to the velocity of the CoG through still air, acting at the
    # point h_aero above the ground below the CoG ("Wheel spin, driveline, road load")
    kd = -0.5 * pv[P_RHO] * pv[P_CD] * pv[P_AF] * math.sqrt(u * u + v * v + w * w)
    Dx = kd * u
    Dy = kd * v
    Dz = kd * w
    za = pv[P_HA] - pv[P_HCG]
    # downforce, normal to the body's x-y plane, split between the axles by aero_balance: the
    # front's share at the front axle and the rest at the rear, a pitch moment about the CoG
    Lz = 0.5 * pv[P_RHO] * pv[P_CL] * pv[P_AF] * (u * u + v * v + w * w)
    xa = pv[P_ABAL] * pv[P_B] - (1.0 - pv[P_ABAL]) * pv[P_C]
    Fbx += Dx
    Fby += Dy
    Fbz += Dz - Lz
    Mx -= za * Dy
    My += za * Dx + xa * Lz
    aux[A_FNG + 0] = Fbx
    aux[A_FNG + 1] = Fby
    aux[A_FNG + 2] = Fbz
    aux[A_AERO + 0] = Dx
    aux[A_AERO + 1] = Dy
    aux[A_AERO + 2] = Dz
    # Newton, gravity in body axes ("Rigid body")
    xd[0] = Fbx / m + g * sth - (q * w - r * v)
    xd[1] = Fby / m - g * cth * sphi - (r * u - p * w)
    xd[2] = Fbz / m - g * cth * cphi - (p * v - q * u)
    pd, qd, rd = _angular_accelerations(p, q, r, Mx, My, Mz, Hwx, Hwy, a11, a12, a22,
                                        pv[P_IXX], pv[P_IYY], pv[P_IZZ], pv[P_IXZ])
    xd[3] = pd
    xd[4] = qd
    xd[5] = rd
    # wheel spin: Iw omega_i' = W_i - Iw y_i . w'
    for i in range(4):
        k = 10 * i
        xd[12 + i] = wk[k + 9] - (wk[k + 8] * pd + wk[k + 7] * qd)
    xd[6], xd[7], xd[8], xd[9], xd[10], xd[11] = _attitude_and_position_rates(u, v, w, p, q, r, x[8],
                                                                            sphi, cphi, sth, cth)
    xd[16] = (Tdem - x[16]) / pv[P_TAU]


#: Columns of the input table ``U``: steer (rad), drive-torque demand (N m), total brake torque
#: (N m), then the parameter perturbations.
U_STEER, U_DRIVE, U_BRAKE, U_PARAMS = 0, 1, 2, 3


@njit(cache=True)
def _inputs_at(t, U, dt_in, pidx, pv_base, pv):
    """Linear interpolation of the input table: (steer, drive-torque demand, brake torque);
    writes perturbed parameters into ``pv``."""
    n = U.shape[0]
    s = t / dt_in
    if s <= 0.0:
        i = 0
        f = 0.0
    else:
        i = int(s)
        f = s - i
        if i >= n - 1:
            i = n - 2
            f = 1.0
    steer = U[i, U_STEER] + f * (U[i + 1, U_STEER] - U[i, U_STEER])
    Tdem = U[i, U_DRIVE] + f * (U[i + 1, U_DRIVE] - U[i, U_DRIVE])
    Tbr = U[i, U_BRAKE] + f * (U[i + 1, U_BRAKE] - U[i, U_BRAKE])
    for j in range(pidx.shape[0]):
        col = U_PARAMS + j
        pv[pidx[j]] = pv_base[pidx[j]] + U[i, col] + f * (U[i + 1, col] - U[i, col])
    return steer, Tdem, Tbr


@njit(cache=True)
def _stop_braked_wheels(x, mode, Tbr, pv):
    """After a step ("Brakes"): a braked wheel whose spin crossed zero in it stops at zero. The
    step kept the brake torque's sign of its start, which past zero would have driven the wheel
    backwards; from zero the next step holds it, or lets it go where a larger torque turns it."""
    for i in range(4):
        share = pv[P_BRB] if i < 2 else 1.0 - pv[P_BRB]
        if Tbr * share > 0.0 and mode[i] * x[12 + i] < 0.0:
            x[12 + i] = 0.0


@njit(cache=True)
def integrate(x0, pv_base, pidx, U, dt_in, dt, n_samples, sub, max_angle):
    """Classical RK4 with step ``dt``; the state is stored every ``sub`` steps.

    Each step decides the wheels' brake modes at its start and keeps them through its stages
    (``_brake_torque``), then stops a braked wheel that crossed zero (``_stop_braked_wheels``).
    Returns the samples and how many of them are valid: integration stops early at a
    non-finite state or when |roll| or |pitch| exceeds ``max_angle`` (a roll-over).
    """
    nx = x0.shape[0]
    X = np.empty((n_samples, nx))
    x = x0.copy()
    X[0, :] = x
    pv = pv_base.copy()
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xt = np.empty(nx)
    aux = np.empty(NAUX)
    wk = np.empty(40)
    mode = np.empty(4)
    step = 0
    for kk in range(1, n_samples):
        for _ in range(sub):
            t = step * dt
            st, Td, Tb = _inputs_at(t, U, dt_in, pidx, pv_base, pv)
            mode[:] = np.nan
            rhs(x, pv, st, Td, Tb, mode, k1, aux, wk)
            for j in range(nx):
                xt[j] = x[j] + 0.5 * dt * k1[j]
            st, Td, Tb_mid = _inputs_at(t + 0.5 * dt, U, dt_in, pidx, pv_base, pv)
            rhs(xt, pv, st, Td, Tb_mid, mode, k2, aux, wk)
            for j in range(nx):
                xt[j] = x[j] + 0.5 * dt * k2[j]
            rhs(xt, pv, st, Td, Tb_mid, mode, k3, aux, wk)
            for j in range(nx):
                xt[j] = x[j] + dt * k3[j]
            st, Td, Tb_end = _inputs_at(t + dt, U, dt_in, pidx, pv_base, pv)
            rhs(xt, pv, st, Td, Tb_end, mode, k4, aux, wk)
            for j in range(nx):
                x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            _stop_braked_wheels(x, mode, max(Tb, Tb_mid, Tb_end), pv)
            step += 1
        X[kk, :] = x
        ok = abs(x[6]) <= max_angle and abs(x[7]) <= max_angle
        for j in range(nx):
            if not math.isfinite(x[j]):
                ok = False
        if not ok:
            for k2 in range(kk + 1, n_samples):
                X[k2, :] = x
            return X, kk + 1
    return X, n_samples


@njit(cache=True)
def evaluate(X, times, pv_base, pidx, U, dt_in):
    """Derivatives, auxiliary outputs, inputs (steer, drive-torque demand, brake torque) and
    parameters at each stored sample."""
    n = X.shape[0]
    nx = X.shape[1]
    XD = np.empty((n, nx))
    AUX = np.empty((n, NAUX))
    INP = np.empty((n, 3))
    PV = np.empty((n, pv_base.shape[0]))
    pv = pv_base.copy()
    xd = np.empty(nx)
    aux = np.empty(NAUX)
    wk = np.empty(40)
    mode = np.empty(4)
    for k in range(n):
        st, Td, Tb = _inputs_at(times[k], U, dt_in, pidx, pv_base, pv)
        mode[:] = np.nan
        rhs(X[k], pv, st, Td, Tb, mode, xd, aux, wk)
        XD[k, :] = xd
        AUX[k, :] = aux
        INP[k, 0] = st
        INP[k, 1] = Td
        INP[k, 2] = Tb
        PV[k, :] = pv
    return XD, AUX, INP, PV


@njit(cache=True)
def rhs_once(x, pv, steer, Tdem, Tbr=0.0):
    xd = np.zeros(x.shape[0])
    aux = np.empty(NAUX)
    wk = np.empty(40)
    mode = np.full(4, np.nan)
    rhs(x, pv, steer, Tdem, Tbr, mode, xd, aux, wk)
    return xd, aux
