"""The RK4 integration: step-halving convergence, energy balance, exact derivatives."""
from __future__ import annotations

import numpy as np
import pytest

import vehicle_source_sim as vs
from vehicle_source_sim.diagnostics import energy_balance, energy_residual

CHANNELS = ('u', 'v', 'p', 'r', 'roll', 'heave', 'pitch', 'Fz_fl', 'Fy_fr', 'omega_fl', 'ay_cg')


@pytest.mark.parametrize('scenario', ['step_steer', 'noise_identification'])
def test_halving_the_step_changes_results_by_less_than_tolerance(scenario):
    """dt = 1 ms (default) against 0.5 ms: every channel within 1e-6 of its range.

    RK4 is fourth order, so the 1 ms error is ~16/15 of this difference; the inputs are the same
    functions of time for both steps (input grid independent of dt).
    """
    kw = dict(noise=vs.NoiseConfig.zero(), duration=5.0)
    a = vs.simulate(scenario, dt=0.001, **kw)
    b = vs.simulate(scenario, dt=0.0005, **kw)
    c = vs.simulate(scenario, dt=0.004, **kw)
    for k in CHANNELS:
        scale = max(np.ptp(b.truth[k]), 1e-3)
        err_1ms = np.max(np.abs(a.truth[k] - b.truth[k])) / scale
        err_4ms = np.max(np.abs(c.truth[k] - b.truth[k])) / scale
        assert err_1ms < 1e-6, (k, err_1ms)
        # and it does converge: the coarse step is clearly worse (not a frozen result)
        assert err_4ms > 4.0 * err_1ms or err_4ms < 1e-9, (k, err_4ms, err_1ms)


def test_energy_balance_closes(step_fine):
    """Total mechanical energy changes exactly by the work of tyres, drag, rolling resistance
    and dampers (no drive torque here): residual < 1e-4 of the energy dissipated."""
    residual, dissipated = energy_residual(step_fine, t0=0.7)      # after the steer ramp
    assert dissipated > 1e4                                         # J: a real test
    assert abs(residual) < 1e-4 * dissipated
    eb = energy_balance(step_fine)
    assert np.all(eb['P_slip'] <= 1e-6) and np.all(eb['P_damping'] <= 0.0) and np.all(eb['P_drag'] <= 0.0)


def test_energy_balance_detects_a_wrong_model(step_fine):
    """The check can fail: leave the dampers out of the power and it no longer closes."""
    eb = energy_balance(step_fine)
    t = step_fine.t
    sel = t >= 0.7
    P_wrong = (eb['P'] - eb['P_damping'])[sel]
    dE = eb['E'][sel][-1] - eb['E'][sel][0]
    assert abs(dE - np.trapezoid(P_wrong, t[sel])) > 10 * abs(dE - np.trapezoid(eb['P'][sel], t[sel]))


def test_reported_derivatives_are_the_time_derivatives(step_fine):
    """udot, vdot, pdot, rdot (from the right-hand side) against a central difference of the
    sampled u, v, p, r at 200 Hz (O(T^2) error)."""
    res = step_fine
    T = res.T
    sel = (res.t > 0.7) & (res.t < 4.9)          # away from the kinks of the steer ramp
    for x in ('u', 'v', 'p', 'r'):
        num = np.gradient(res.truth[x], T)[sel]
        ana = res.truth[x + 'dot'][sel]
        assert np.max(np.abs(num - ana)) < 2e-3 * max(np.max(np.abs(ana)), 1e-2), x
    # Z-Y-X Euler kinematics: roll' = p + (q sin(roll) + r cos(roll)) tan(pitch)
    tr = res.truth
    rate = tr['p'] + (tr['q'] * np.sin(tr['roll']) + tr['r'] * np.cos(tr['roll'])) * np.tan(tr['pitch'])
    np.testing.assert_allclose(np.gradient(tr['roll'], T)[sel], rate[sel], atol=2e-4)
    assert np.max(np.abs(rate - tr['p'])) > 1e-3          # the pitch term matters in this turn
