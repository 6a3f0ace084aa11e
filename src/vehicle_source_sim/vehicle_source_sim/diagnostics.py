"""Physical consistency diagnostics of a run: energy balance of the whole vehicle.

The model is a closed mechanical system (rigid body, inertia-less linkages, springs, dampers,
anti-roll bars, spinning wheels) driven by the drive torque and loaded by the brakes, the tyres'
slip forces, rolling resistance and drag. Its total energy

    E = 1/2 m |v|^2 + 1/2 w.J.w + sum Iw omega_i (w . y_i) + 1/2 sum Iw omega_i^2
        + m g heave + sum (F0_i d_i + 1/2 k d_i^2) + sum_axles 1/2 K_arb ((d_r - d_l)/t)^2

must change at the rate

    P = sum (T_i + T_b,i) omega_i + sum [Fx_i (Vcx_i - R omega_i) + Fy_i Vcy_i]
        - sum M_rr,i (omega_i + w . y_i) - sum c_i d_i'^2 + F_drag . (v + w x r_aero).

Valid while no wheel has lifted off, with constant parameters and constant steer (the work
of the steering system on the spinning front wheels is not modelled).
"""
from __future__ import annotations

import numpy as np

from .sim import SimResult

WHEELS = ('fl', 'fr', 'rl', 'rr')


def energy_balance(res: SimResult) -> dict[str, np.ndarray]:
    """Total energy ``E`` (J) and its predicted rate ``P`` (W) at every sample, with parts."""
    p_ = res.params
    tr = res.truth
    u, v, w = tr['u_cg'], tr['v_cg'], tr['w']
    p, q, r = tr['p'], tr['q'], tr['r']
    m, g = p_.m, p_.g
    ke_body = 0.5 * m * (u * u + v * v + w * w) + 0.5 * (
        p_.Ixx * p * p + p_.Iyy * q * q + p_.Izz * r * r + 2.0 * p_.Ixz * p * r)
    ke_wheel = np.zeros_like(u)
    pot = m * g * tr['heave']
    P_drive = np.zeros_like(u)
    P_brake = np.zeros_like(u)
    P_slip = np.zeros_like(u)
    P_rr = np.zeros_like(u)
    P_damp = np.zeros_like(u)
    for wname in WHEELS:
        front = wname[0] == 'f'
        Iw = p_.Iw_f if front else p_.Iw_r
        R = p_.R_f if front else p_.R_r
        ks = p_.k_spring_f if front else p_.k_spring_r
        cdmp = p_.damper_rate('f' if front else 'r')
        F0 = p_.static_axle_load('f' if front else 'r')
        om = tr[f'omega_{wname}']
        delta = tr[f'steer_{wname}']
        wy = -np.sin(delta) * p + np.cos(delta) * q          # body rate about the spin axis
        ke_wheel += Iw * om * wy + 0.5 * Iw * om * om
        d = tr[f'susp_compression_{wname}']
        pot += F0 * d + 0.5 * ks * d * d
        if front:
            P_drive += 0.5 * res.inputs['drive_torque'] * om
        P_brake += tr[f'brake_torque_{wname}'] * om             # <= 0; 0 for a wheel the brake holds
        P_slip += tr[f'Fx_{wname}'] * (tr[f'slip_vx_{wname}'] - R * om) + tr[f'Fy_{wname}'] * tr[f'slip_vy_{wname}']
        P_rr -= tr[f'rolling_resistance_{wname}'] * (om + wy)
        P_damp -= cdmp * tr[f'susp_rate_{wname}'] ** 2
    for axle, t in (('f', p_.tf), ('r', p_.tr)):
        phi_ax = (tr[f'susp_compression_{axle}r'] - tr[f'susp_compression_{axle}l']) / t
        pot += 0.5 * p_.arb_stiffness(axle) * phi_ax ** 2
    za = p_.h_aero - p_.h_cg
    P_drag = tr['drag_x'] * (u + q * za) + tr['drag_y'] * (v - p * za) + tr['drag_z'] * w
    E = ke_body + ke_wheel + pot
    P = P_drive + P_brake + P_slip + P_rr + P_damp + P_drag
    return {'E': E, 'P': P, 'kinetic_body': ke_body, 'kinetic_wheels': ke_wheel, 'potential': pot,
            'P_drive': P_drive, 'P_brake': P_brake, 'P_slip': P_slip, 'P_rolling': P_rr, 'P_damping': P_damp, 'P_drag': P_drag}


def energy_residual(res: SimResult, t0: float = 0.0, t1: float | None = None) -> tuple[float, float]:
    """(E(t1) - E(t0) - integral of P, the energy dissipated over the interval), J."""
    eb = energy_balance(res)
    t = res.t
    t1 = t[-1] if t1 is None else t1
    sel = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    tt, P, E = t[sel], eb['P'][sel], eb['E'][sel]
    # Simpson on an even number of intervals (the samples are equidistant)
    n = len(tt) - 1
    if n % 2:
        tt, P, E, n = tt[:-1], P[:-1], E[:-1], n - 1
    h = tt[1] - tt[0]
    integral = h / 3.0 * (P[0] + P[-1] + 4.0 * P[1:-1:2].sum() + 2.0 * P[2:-1:2].sum())
    dissipated = h / 3.0 * np.abs(P[0] + P[-1] + 4.0 * P[1:-1:2].sum() + 2.0 * P[2:-1:2].sum())
    return float(E[-1] - E[0] - integral), float(dissipated)
