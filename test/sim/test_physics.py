"""Physics of the source vehicle: each test compares against an independent prediction."""
from __future__ import annotations

import math

import numpy as np
import pytest

import vehicle_source_sim as vs
from vehicle_source_sim import model as M
from vehicle_source_sim.scenarios import constant_scenario

from .conftest import WHEELS, steady_turn

G = 9.81


def _last(res, name, seconds=0.5):
    """Mean of a truth channel over the last ``seconds``."""
    n = max(1, int(round(seconds / res.T)))
    return float(np.mean(res.truth[name][-n:]))


# --- static loads ---------------------------------------------------------------------------------
@pytest.mark.parametrize('b', [1.1, 0.9, 1.6])
@pytest.mark.parametrize('camber', [0.0, None])
def test_static_wheel_loads_sum_to_weight_and_split_by_b_c(b, camber):
    kw = {} if camber is None else {'camber_static_f': camber, 'camber_static_r': camber}
    p = vs.SourceParams(b=b, c=2.5 - b, **kw)
    res = vs.simulate(constant_scenario('rest', 2.0, 0.0, drive_torque=0.0), params=p, noise=vs.NoiseConfig.zero())
    Fz = {w: res.truth[f'Fz_{w}'][-1] for w in WHEELS}
    W = p.m * p.g
    assert sum(Fz.values()) == pytest.approx(W, rel=1e-9)
    # moments about the CoG: front axle carries W c / L, rear W b / L, split equally left/right.
    # Exact without static camber; with it, the inward camber thrusts jack the body up a little
    # and the contact patches move along their side-view paths (0.03 % here).
    rel = 1e-9 if camber == 0.0 else 1e-3
    assert Fz['fl'] + Fz['fr'] == pytest.approx(W * p.c / p.wheelbase, rel=rel)
    assert Fz['rl'] + Fz['rr'] == pytest.approx(W * p.b / p.wheelbase, rel=rel)
    assert Fz['fl'] == pytest.approx(Fz['fr'], rel=1e-12)
    # at rest the vehicle stays at rest in its static position
    for k in ('roll', 'u', 'v', 'p', 'r'):
        assert np.max(np.abs(res.truth[k])) < 1e-9, k
    if camber == 0.0:
        for k in ('heave', 'pitch'):
            assert np.max(np.abs(res.truth[k])) < 1e-9, k


def test_wheel_loads_in_straight_running_balance_weight_and_pitch_moment():
    """At 30 m/s: vertical equilibrium, and the pitch-moment balance about the ground point
    below the CoG (drag at h_aero, rolling-resistance couples, the inertia of the slowly
    changing speed and of the wheels' spin) fixes the front/rear split."""
    res = vs.simulate(constant_scenario('cruise', 3.0, 30.0), noise=vs.NoiseConfig.zero())
    p, tr = res.params, res.truth
    Fz = {w: tr[f'Fz_{w}'] for w in WHEELS}
    assert np.allclose(sum(Fz.values()), p.m * p.g, rtol=1e-9)
    k = -1
    moment = (-tr['drag_x'][k] * p.h_aero * -1.0                  # drag backward, h_aero up: nose up
              - sum(tr[f'rolling_resistance_{w}'][k] for w in WHEELS)
              - p.m * tr['udot'][k] * p.h_cg
              - sum((p.Iw_f if w[0] == 'f' else p.Iw_r) * tr[f'omegadot_{w}'][k] for w in WHEELS))
    # lever arms: contact patches relative to the CoG, horizontal (the body is pitched a little)
    th = tr['pitch'][k]
    xh = {w: math.cos(th) * tr[f'cp_x_{w}'][k] + math.sin(th) * tr[f'cp_z_{w}'][k] for w in WHEELS}
    xf, xr = xh['fl'], xh['rl']
    # Fz_F xf + Fz_R xr = moment, Fz_F + Fz_R = m g
    front = (moment - p.m * p.g * xr) / (xf - xr)
    static = p.m * p.g * p.c / p.wheelbase
    shift = Fz['fl'][k] + Fz['fr'][k] - static
    assert shift == pytest.approx(front - static, rel=0.01)
    assert xf == pytest.approx(p.b, abs=2e-3) and xr == pytest.approx(-p.c, abs=2e-3)
    # drag (above the ground) and the other terms unload the front axle: by > 50 N at 30 m/s
    assert shift < -50.0


def test_downforce_loads_the_axles_by_its_balance():
    """At 30 m/s a car with downforce carries rho Cl A V^2 / 2 more on its wheels than the same
    car without, aero_balance of it on the front axle (the suspension settled; the two cars'
    drag and rolling-resistance moments are the same but for the small change of pitch)."""
    runs = {}
    for Cl in (0.0, 1.5):
        p = vs.SourceParams(Cl=Cl, aero_balance=0.4)
        runs[Cl] = vs.simulate(constant_scenario('cruise', 4.0, 30.0), params=p, noise=vs.NoiseConfig.zero())
    tr0, tr = runs[0.0].truth, runs[1.5].truth
    p = runs[1.5].params
    V2 = tr['u'][-1] ** 2 + tr['v'][-1] ** 2 + tr['w'][-1] ** 2
    down = 0.5 * p.rho_air * p.Cl * p.A_front * V2
    total = {k: sum(t[f'Fz_{w}'][-1] for w in WHEELS) for k, t in (('with', tr), ('without', tr0))}
    assert total['with'] - total['without'] == pytest.approx(down, rel=1e-3)
    front = sum(tr[f'Fz_{w}'][-1] - tr0[f'Fz_{w}'][-1] for w in ('fl', 'fr'))
    assert front / down == pytest.approx(p.aero_balance, rel=0.01)
    assert down > 0.15 * p.m * p.g


# --- steady-state cornering ---------------------------------------------------------------------------
def test_steady_state_cornering_balance(turn_left):
    """Lateral specific force = u r + g sin(roll) (REP-103: roll right-side-down positive).

    Tolerance 0.03 m/s^2 (about 0.5 %) at ~6 m/s^2: the remainder is vdot + p w, both ~0 in the
    near-steady state that a constant drive torque gives (the speed drifts by < 0.2 m/s^2).
    """
    res = turn_left
    tr = res.truth
    k = -1
    assert abs(tr['vdot'][k]) < 0.05 and abs(tr['rdot'][k]) < 0.01
    u, r, phi = tr['u_cg'][k], tr['r'][k], tr['roll'][k]
    assert tr['ay_cg'][k] == pytest.approx(u * r + G * math.sin(phi), abs=0.03)
    assert tr['ay_cg'][k] > u * r           # the gravity term adds for outward (positive) roll
    # the accelerometers (over the axles, not at the CoG) read the same in a steady turn, up to
    # the centripetal term of their offset from the CoG (-r^2 * y = 0 on the centre line)
    for s in ('ay_front', 'ay_rear'):
        assert res.sensors_clean[s][k] == pytest.approx(tr['ay_cg'][k], abs=0.03)


def test_lateral_acceleration_agrees_with_path_curvature(turn_left):
    """Independent of the body-frame equations: the CoG path in the world frame gives the
    horizontal lateral acceleration; the tyres' horizontal forces must supply m times it."""
    res = turn_left
    tr, dt = res.truth, res.T
    vx, vy = np.gradient(tr['X'], dt), np.gradient(tr['Y'], dt)
    ax, ay = np.gradient(vx, dt), np.gradient(vy, dt)
    a_lat = (vx * ay - vy * ax) / np.hypot(vx, vy)
    k = -10
    phi = tr['roll'][k]
    # specific force in the rolled body = horizontal acceleration * cos(roll) + g sin(roll)
    assert tr['ay_cg'][k] == pytest.approx(a_lat[k] * math.cos(phi) + G * math.sin(phi), abs=5e-3)
    # sum of tyre forces in the horizontal plane, lateral to the body heading
    Fy_h = 0.0
    for w in WHEELS:
        d = tr[f'steer_{w}'][k]
        Fy_h += tr[f'Fy_{w}'][k] * math.cos(d) + tr[f'Fx_{w}'][k] * math.sin(d)
    heading_lat = a_lat[k] * math.cos(tr['sideslip_cog'][k])     # a_lat is normal to the CoG's path
    assert Fy_h == pytest.approx(res.params.m * heading_lat, rel=0.01)


def test_roll_angle_sign_and_gradient(turn_left, turn_right):
    """Left turn (r > 0): the body rolls outward, i.e. right side down = positive roll."""
    L, R = turn_left.truth, turn_right.truth
    assert _last(turn_left, 'r') > 0.1 and _last(turn_left, 'roll') > 0.0
    assert _last(turn_right, 'r') < -0.1 and _last(turn_right, 'roll') < 0.0
    # magnitude: rigid-axle roll gradient m h' / (Kf + Kr - m g h'), h' = CoG above roll axis;
    # the source differs (jacking, camber, compliance of the force line), so 15 %
    p = turn_left.params
    hp = p.h_cg - p.roll_axis_height
    ay = _last(turn_left, 'ay_cg')
    predicted = p.m * ay * hp / (p.Kf + p.Kr - p.m * p.g * hp)
    assert _last(turn_left, 'roll') == pytest.approx(predicted, rel=0.15)
    assert L['roll'][-1] == pytest.approx(-R['roll'][-1], rel=1e-9)


def test_load_transfer_toward_outer_wheels(turn_left, turn_right):
    L, R = turn_left.truth, turn_right.truth
    for axle in ('f', 'r'):
        # left turn: the right (outer) wheels gain load
        assert _last(turn_left, f'Fz_{axle}r') > _last(turn_left, f'Fz_{axle}l') + 500.0
        assert _last(turn_right, f'Fz_{axle}l') > _last(turn_right, f'Fz_{axle}r') + 500.0
        # mirror symmetry of the whole model
        assert L[f'Fz_{axle}r'][-1] == pytest.approx(R[f'Fz_{axle}l'][-1], rel=1e-9)
    # total lateral load transfer, rigid-body estimate: m a h_cg / t plus the outward shift of
    # the CoG as the body rolls about the roll axis, m g (h_cg - h_ra) roll / t. Within 5 %
    # (the contact patches move with suspension travel, camber thrust).
    p = turn_left.params
    dF = sum(_last(turn_left, f'Fz_{a}r') - _last(turn_left, f'Fz_{a}l') for a in 'fr') / 2.0
    phi = _last(turn_left, 'roll')
    ay_h = (_last(turn_left, 'ay_cg') - G * math.sin(phi)) / math.cos(phi)
    h = p.h_cg + _last(turn_left, 'heave')
    predicted = p.m * (ay_h * h + G * (p.h_cg - p.roll_axis_height) * phi) / p.tf
    assert dF == pytest.approx(predicted, rel=0.05)


def test_understeer_and_speed_sensitivity():
    """Yaw-rate gain r/delta grows less than linearly with speed (understeer, loads, roll)."""
    gains = []
    for speed in (10.0, 20.0):
        res = steady_turn(1.0, speed=speed, duration=6.0)
        gains.append(_last(res, 'r') / math.radians(1.0))
    p = vs.SourceParams()
    neutral = [10.0 / p.wheelbase, 20.0 / p.wheelbase]
    assert gains[0] < neutral[0] and gains[1] < neutral[1]
    assert gains[1] / gains[0] < 2.0


# --- coasting -----------------------------------------------------------------------------------
def test_coasting_decelerates_only_by_road_load():
    """Zero drive torque, straight: (m + sum Iw/R^2) du/dt = -(drag + rolling resistance)."""
    res = vs.simulate(constant_scenario('coast', 6.0, 25.0, drive_torque=0.0), noise=vs.NoiseConfig.zero())
    p, tr = res.params, res.truth
    m_eff = p.m + 2 * p.Iw_f / p.R_f ** 2 + 2 * p.Iw_r / p.R_r ** 2
    u = tr['u_cg']
    road_load = 0.5 * p.rho_air * p.Cd * p.A_front * u * u + p.f_rr * p.m * p.g
    # tolerance 0.3 %: tyre slip losses (rolling wheels slip ~1e-3) and pitch are second order
    np.testing.assert_allclose(tr['udot'], -road_load / m_eff, rtol=3e-3)
    # integrated: the speed lost over 6 s, against the same ODE solved independently
    from scipy.integrate import solve_ivp
    ref = solve_ivp(lambda t, y: [-(0.5 * p.rho_air * p.Cd * p.A_front * y[0] ** 2 + p.f_rr * p.m * p.g) / m_eff],
                    (0.0, res.t[-1]), [25.0], rtol=1e-10, atol=1e-10)
    assert u[-1] == pytest.approx(ref.y[0, -1], abs=0.01)
    assert u[-1] < 25.0 - 1.0
    # nothing but road load: no lateral motion, wheels roll freely
    assert np.max(np.abs(tr['v'])) < 1e-9 and np.max(np.abs(tr['r'])) < 1e-9
    np.testing.assert_allclose(tr['wheel_speed_rl'], u, rtol=2e-3)


# --- tyre: stiffness, load and camber dependence, friction limit ----------------------------------------
def _tyre(Fz, alpha=0.0, kappa=0.0, lean=0.0, params=None, axle='f'):
    params = params or vs.SourceParams()
    pv = M.param_vector(params)
    Fz0 = params.static_axle_load(axle)
    return M.tyre_forces(float(Fz), math.tan(alpha), float(kappa), float(lean), Fz0, pv)


def test_tyre_stiffness_at_static_load():
    p = vs.SourceParams()
    for axle in ('f', 'r'):
        Fz0 = p.static_axle_load(axle)
        a = 1e-4
        Fy = _tyre(Fz0, alpha=a, axle=axle)[1]
        assert Fy / a == pytest.approx(p.B_y * p.C_y * p.D_y * p.C_alpha, rel=1e-5)
        Fx = _tyre(Fz0, kappa=1e-5, axle=axle)[0]
        assert Fx / 1e-5 == pytest.approx(p.K_x * p.B_x * p.C_x * p.D_x, rel=1e-5)


def test_tyre_load_dependence_is_nonlinear():
    p = vs.SourceParams()
    Fz0 = p.static_axle_load('f')
    stiff = [_tyre(z * Fz0, alpha=1e-4)[1] / 1e-4 for z in (0.5, 1.0, 1.5, 2.0)]
    # degressive: doubling the load does not double cornering stiffness; peak at cs_peak_load
    assert stiff[0] < stiff[1] < stiff[2] < stiff[3]
    assert stiff[3] / stiff[1] < 1.5
    zp = p.cs_peak_load
    assert stiff[2] / stiff[1] == pytest.approx(math.sin(2 * math.atan(1.5 / zp)) / math.sin(2 * math.atan(1 / zp)),
                                                rel=1e-6)
    # friction coefficient falls with load: peak force per unit load is lower at high load
    peak = [max(abs(_tyre(z * Fz0, alpha=a)[1]) for a in np.radians(np.linspace(1, 25, 200))) / (z * Fz0)
            for z in (0.5, 1.0, 2.0)]
    assert peak[0] > peak[1] > peak[2]
    assert peak[1] == pytest.approx(p.mu * p.D_y * (1 - p.mu_camber * 0.0), rel=2e-3)


def test_camber_reduces_friction_and_adds_thrust():
    p = vs.SourceParams()
    Fz0 = p.static_axle_load('f')
    alphas = np.radians(np.linspace(1, 25, 200))
    peak0 = max(_tyre(Fz0, alpha=a)[1] for a in alphas)
    peak5 = max(_tyre(Fz0, alpha=a, lean=-math.radians(5))[1] for a in alphas)
    assert peak5 < peak0 * (1 - 0.5 * p.mu_camber * math.radians(5) ** 2)
    # leaning toward +y pushes toward +y at zero slip angle (camber thrust)
    assert _tyre(Fz0, lean=math.radians(2))[1] > 50.0
    assert _tyre(Fz0, lean=-math.radians(2))[1] < -50.0


@pytest.mark.parametrize('kappa', [0.0, 0.03, 0.1, -0.2])
def test_tyre_forces_stay_inside_the_friction_ellipse(kappa):
    p = vs.SourceParams()
    Fz0 = p.static_axle_load('f')
    for z in (0.3, 1.0, 1.8):
        Fz = z * Fz0
        mu_y = p.mu * z ** (-p.mu_load_exp)
        mu_x = p.mu_x_ratio * mu_y
        for a in np.radians(np.linspace(-40, 40, 81)):
            Fx, Fy = _tyre(Fz, alpha=a, kappa=kappa)
            assert (Fx / (mu_x * Fz)) ** 2 + (Fy / (mu_y * Fz)) ** 2 <= 1.0 + 1e-9
        # pure lateral slip: the force saturates at the friction limit mu(Fz) Fz
        Fy_max = max(abs(_tyre(Fz, alpha=a)[1]) for a in np.radians(np.linspace(0.5, 40, 400)))
        assert Fy_max == pytest.approx(mu_y * p.D_y * Fz, rel=1e-3)
        assert abs(_tyre(Fz, alpha=math.radians(40))[1]) < Fy_max     # falls past the peak


def test_vehicle_lateral_force_saturates_at_friction_limit():
    """A slow steer ramp to 10 deg at 20 m/s: lateral acceleration levels off below mu g and
    every tyre stays within mu(Fz) Fz, while the front slip angles keep growing."""
    def ramp(rng, t, params):
        return {'steer': np.radians(10.0) * np.clip((t - 0.5) / 6.0, 0, 1),
                'drive_torque': np.full_like(t, 150.0)}
    res = vs.simulate(vs.Scenario('ramp', 7.0, 20.0, ramp), noise=vs.NoiseConfig.zero(), T=0.01)
    tr, p = res.truth, res.params
    for w in WHEELS:
        Fz = tr[f'Fz_{w}']
        axle = 'f' if w[0] == 'f' else 'r'
        z = np.maximum(Fz / p.static_axle_load(axle), 1e-6)
        limit = p.mu * z ** (-p.mu_load_exp) * p.D_y * Fz
        assert np.all(np.abs(tr[f'Fy_{w}']) <= limit * (1 + 1e-6) + 1e-6)
    ay = tr['ay_cg'] - G * np.sin(tr['roll'])
    assert ay.max() < 1.02 * p.mu * G
    late = res.t > 5.0
    assert np.ptp(ay[late]) < 0.05 * ay[late].mean()                         # levelled off
    alpha_f = np.degrees(tr['alpha_fr'])
    assert alpha_f[late][-1] > alpha_f[late][0] + 0.5                         # while the slip grows


# --- trim, low speed, standstill -----------------------------------------------------------------------
def test_scenarios_start_in_steady_straight_running(step_fine):
    tr = step_fine.truth
    pre = step_fine.t < 0.49
    # no lateral motion at all (symmetry), and no start-up transient in pitch and heave: what
    # remains is the slow drift of the trim as the coasting vehicle loses speed
    for k in ('v', 'p', 'r', 'roll', 'pdot', 'rdot', 'vdot'):
        assert np.max(np.abs(tr[k][pre])) < 1e-9, k
    assert np.max(np.abs(tr['q'][pre])) < 1e-4          # rad/s (a transient would be ~1e-2)
    assert np.max(np.abs(tr['w'][pre] - tr['u_cg'][pre] * np.tan(tr['pitch'][pre]))) < 1e-5   # level path
    assert np.ptp(tr['heave'][pre]) < 1e-5               # m
    for k in ('pitch', 'kappa_fl', 'kappa_rl', 'Fz_fl', 'Fz_rr'):
        assert np.ptp(tr[k][pre]) < 0.02 * np.max(np.abs(tr[k][pre])), k
    # the wheels roll at the vehicle speed from the first sample
    np.testing.assert_allclose(tr['wheel_speed_rr'][pre], tr['u_cg'][pre], rtol=2e-3)


@pytest.mark.parametrize('case', [
    dict(speed=0.0, drive_torque=0.0),                 # standstill, nothing happens
    dict(speed=0.0, throttle=1.0),                      # full-throttle launch (wheel spin)
    dict(speed=0.0, throttle=0.6, steer=0.3),           # launch on full lock
    dict(speed=1.0, drive_torque=0.0, steer=0.4),       # rolling to a stop while steering
    dict(speed=3.0, drive_torque=-60.0),                # engine braking through zero speed
])
def test_no_nan_at_low_speed_and_standstill(case):
    speed = case.pop('speed')
    res = vs.simulate(constant_scenario('low', 6.0, speed, **case))
    for group in (res.truth, res.sensors, res.sensors_clean):
        for k, v in group.items():
            assert np.all(np.isfinite(v)), k
    if case.get('throttle') is None and case.get('drive_torque', 0.0) == 0.0:
        assert np.max(np.abs(res.truth['u_cg'])) <= speed + 1e-9


def test_rollover_is_reported_not_returned():
    """Beyond two-wheel lift there is no body-ground contact: a clear error, not garbage."""
    with pytest.raises(vs.SimulationError, match='rolled'):
        vs.simulate(constant_scenario('tip', 8.0, 25.0, steer=0.15, throttle=1.0))


# --- robustness over random constant manoeuvres ---------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(speed=st.floats(0.0, 40.0), steer=st.floats(-0.35, 0.35), throttle=st.floats(0.0, 1.0))
def test_random_constant_manoeuvres_stay_finite(speed, steer, throttle):
    """Any speed, steer and throttle: finite results, or a roll-over reported as such."""
    try:
        res = vs.simulate(constant_scenario('any', 3.0, speed, steer=steer, throttle=throttle),
                          noise=vs.NoiseConfig.zero(), T=0.05)
    except vs.SimulationError as exc:
        assert 'rolled' in str(exc)
        return
    for k, v in res.truth.items():
        assert np.all(np.isfinite(v)), k
    assert np.all(res.truth['Fz_fl'] >= 0.0)


def test_rear_tyres_take_their_own_cornering_stiffness():
    p = vs.SourceParams(C_alpha_rear_ratio=1.7)
    Fz0 = p.static_axle_load('r')
    a = 1e-4
    Fy = M.tyre_forces(float(Fz0), math.tan(a), 0.0, 0.0, Fz0, M.param_vector(p), True)[1]
    assert Fy / a == pytest.approx(p.B_y * p.C_y * p.D_y * 1.7 * p.C_alpha, rel=1e-5)
    eq = p.observer_equivalent()
    assert eq['C_alpha_r'] == pytest.approx(1.7 * eq['C_alpha_f']) and eq['C_alpha'] == pytest.approx(1.35 * p.C_alpha)


def test_a_source_vehicle_like_an_observer_configuration():
    """SourceParams.like_observer: the observer equivalent of the vehicle it derives is the one
    it was given (the parameters both models share), and its springs leave room for a bar."""
    from vehicle_estimator.model import PARAM_NAMES, parameter_vector
    eq = dict(zip(PARAM_NAMES, parameter_vector({'m': 1600.0, 'Izz': 2900.0, 'Ixx': 700.0, 'b': 1.2, 'c': 1.5,
                                                 'h': 0.45, 'h0': 0.1, 'hf': 0.5, 'hr': 0.4, 'Kf': 60000.0,
                                                 'Kr': 40000.0, 'C_alpha_f': 60000.0, 'C_alpha_r': 95000.0})))
    src = vs.SourceParams.like_observer(eq)
    back = src.observer_equivalent(h0=eq['h0'])
    for k in ('m', 'Ixx', 'Izz', 'Ixz', 'b', 'c', 'h', 'hf', 'hr', 'tf', 'tr', 'Kf', 'Kr', 'Bf', 'Br', 'C_alpha_f',
              'C_alpha_r', 'K_x', 'mu', 'B', 'C', 'D', 'E'):
        assert back[k] == pytest.approx(eq[k], rel=1e-12), k
    for axle in ('f', 'r'):
        assert src.arb_stiffness(axle) > 0 and 1.0 < src.ride_frequency(axle) < 1.6
    assert back['camber_thrust'] == vs.SourceParams().camber_thrust > 0.0    # none given: the defaults' camber
    eq.update(roll_steer_r=-0.05, camber_f=-0.02, camber_gain_f=0.6, camber_r=-0.03, camber_gain_r=0.4,
              camber_thrust=0.12, C_alpha_load=1.0, C_alpha_load_shape=0.4, mu_load=-0.15, CdA=0.8, rho_air=1.1,
              ClA=2.4, aero_balance=0.42, f_rr=0.012, brake_share_rear=0.3)
    back = vs.SourceParams.like_observer(eq).observer_equivalent(h0=eq['h0'])
    for k in ('roll_steer_f', 'roll_steer_r', 'camber_f', 'camber_r', 'camber_gain_f', 'camber_gain_r',
              'camber_thrust', 'C_alpha_load', 'C_alpha_load_shape', 'mu_load', 'CdA', 'rho_air', 'ClA',
              'aero_balance', 'f_rr', 'brake_share_rear'):
        assert back[k] == pytest.approx(eq[k], rel=1e-12), k
    vs.simulate('step_steer', params=src, duration=1.0)           # it drives


@pytest.mark.parametrize('load', [0.3, 1.0, 1.7])
def test_the_observer_stiffness_and_friction_load_laws_are_the_source_s(load):
    """The source tyre's cornering stiffness, C_alpha sin(2 atan(z / zp)) / sin(2 atan(1 / zp)),
    is the observer's load law with C_alpha_load 1 and C_alpha_load_shape 1 / zp; its friction
    mu z^-e the observer's linear law with the slope -e (Taylor's remainder bounds the difference:
    5 % of mu at 0.3 of the static load, 2 % at 1.7)."""
    from vehicle_estimator.model.kernel import _load_factor
    p = vs.SourceParams()
    eq = p.observer_equivalent()
    Fz0 = float(p.static_axle_load('f'))
    ratio = _load_factor(load * Fz0, Fz0, eq['C_alpha_load'], eq['C_alpha_load_shape'])
    a = 1e-5                            # small slip: F_y = B C D C_alpha(F_z) alpha, whatever mu
    Fy, Fy0 = (M.tyre_forces(z * Fz0, math.tan(a), 0.0, 0.0, Fz0, M.param_vector(p), False)[1] for z in (load, 1.0))
    assert ratio == pytest.approx(Fy / Fy0, rel=1e-6)
    e = p.mu_load_exp                   # Taylor's remainder of z^-e about 1 bounds the linear law's error
    bound = 0.5 * e * (e + 1.0) * min(load, 1.0) ** (-e - 2.0) * (load - 1.0) ** 2
    assert abs(1.0 + eq['mu_load'] * (load - 1.0) - load ** -e) <= bound


def _source_states(vehicle, scenario):
    """The source's truth through ``scenario``, the vehicle's observer equivalent (per axle), and
    the observer's states and inputs (w from the front wheels) at the source's own states."""
    from vehicle_estimator.experiments import accuracy
    sim = accuracy.simulate(vehicle, scenario)
    tr = sim.truth
    eq = vehicle.source().observer_equivalent()
    eq.pop('C_alpha')
    chi = np.vstack([tr[k] for k in ('u', 'v', 'p', 'r', 'roll')])
    inputs = np.vstack([sim.inputs['steer'], 0.5 * (tr['wheel_speed_fl'] + tr['wheel_speed_fr'])])
    return tr, eq, chi, inputs


def test_the_observer_tyre_and_suspension_terms_are_the_source_s():
    """The observer's roll steer, camber and tyre load laws with the source's values (and its open
    differential): at the source's own states (the accuracy suite's small car, random steer) its
    lateral, roll and yaw accelerations err less than the paper's model's (0.036 against 0.219
    m/s^2, 0.063 against 0.196 rad/s^2, 0.053 against 0.060 rad/s^2). (Not so for the lateral
    acceleration on the race car, 0.066 against 0.047, though its yaw acceleration improves:
    docs/accuracy.md.)"""
    from vehicle_estimator.experiments import accuracy
    from vehicle_estimator.model import ModelOptions, ObserverSystem, SensorSet, parameter_vector
    vehicle = accuracy.VEHICLES['small_car']
    tr, eq, chi, inputs = _source_states(vehicle, 'random_steer')
    paper = {**eq, **dict.fromkeys(('roll_steer_f', 'roll_steer_r', 'camber_thrust', 'C_alpha_load',
                                    'C_alpha_load_shape', 'mu_load', 'K_x_load'), 0.0)}
    err = []
    for values, diff in ((eq, 'open'), (paper, 'locked')):        # the source's differential, the paper's
        d = ObserverSystem(SensorSet.from_names(('ay_front',)), eta=parameter_vector(values),
                           options=ModelOptions(differential=diff)).derivatives(chi, inputs)
        err.append([np.sqrt(np.mean((d[i, 100:] - tr[k][100:]) ** 2)) for i, k in ((1, 'vdot'), (2, 'pdot'), (3, 'rdot'))])
    assert eq['camber_thrust'] > 0.0 and eq['camber_gain_f'] > 0.0 and eq['C_alpha_load'] == 1.0
    assert err[0][0] < 0.4 * err[1][0] and err[0][1] < 0.5 * err[1][1] and err[0][2] <= err[1][2], err


def test_the_observer_road_load_is_the_source_s():
    """At a steady speed the driven wheels' slip pays for the drag and the rear wheels' rolling
    resistance; without them in the observer its forward acceleration at the source's own states
    (the race car's random steer at 25 m/s) is 0.77 m/s^2 too high on average, with them 0.05."""
    from vehicle_estimator.experiments import accuracy
    from vehicle_estimator.model import ObserverSystem, SensorSet, parameter_vector
    vehicle = accuracy.VEHICLES['race_car']
    tr, eq, chi, inputs = _source_states(vehicle, 'random_steer')
    bias = []
    for values in (eq, {**eq, 'CdA': 0.0, 'f_rr': 0.0}):
        d = ObserverSystem(SensorSet.from_names(('ax_front',)), eta=parameter_vector(values)).derivatives(chi, inputs)
        bias.append(float(np.mean(d[0, 100:] - tr['udot'][100:])))
    assert eq['CdA'] > 0.0 and eq['f_rr'] > 0.0
    assert abs(bias[0]) < 0.1 * abs(bias[1]), bias


def test_the_observer_downforce_and_slip_stiffness_load_law_are_the_source_s():
    """The race car with wings (ClA 3 m^2) in random steer at 45 m/s, where the downforce is half
    its weight: at the source's own states, with the downforce in the observer its lateral, roll
    and yaw accelerations err far less than without (0.035 against 0.47 m/s^2, 0.11 against 0.39
    rad/s^2, 0.065 against 0.19 rad/s^2); and the forward acceleration, which the driven wheels'
    slip gives, wants the slip stiffness in proportion to the load as the source's is (K_x_load
    1: 0.12 against 0.57 m/s^2 with a fixed K_x). Its open differential drives both front wheels
    with the same torque (model.differential: open)."""
    from vehicle_estimator.experiments import accuracy
    from vehicle_estimator.model import ModelOptions, ObserverSystem, SensorSet, parameter_vector
    vehicle = accuracy.AERO_RACE_CAR
    tr, eq, chi, inputs = _source_states(vehicle, 'fast_random_steer')
    err = []
    for values in (eq, {**eq, 'ClA': 0.0}, {**eq, 'K_x_load': 0.0}):
        d = ObserverSystem(SensorSet.from_names(('ay_front',)), eta=parameter_vector(values),
                           options=ModelOptions(pitch_load_transfer=True, differential='open')).derivatives(chi, inputs)
        err.append([np.sqrt(np.mean((d[i, 100:] - tr[k][100:]) ** 2)) for i, k in enumerate(('udot', 'vdot', 'pdot', 'rdot'))])
    assert eq['ClA'] == pytest.approx(3.0) and eq['K_x_load'] == 1.0
    down = 0.5 * 1.2 * eq['ClA'] * tr['u'][100:] ** 2
    assert np.mean(down) > 0.4 * eq['m'] * G
    withdown, nodown, fixed_kx = err
    assert withdown[1] < 0.2 * nodown[1] and withdown[2] < 0.5 * nodown[2] and withdown[3] < 0.5 * nodown[3], err
    assert withdown[0] < 0.4 * fixed_kx[0], err
