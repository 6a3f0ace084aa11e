"""Physics checks of the observer model (Sec. 2.2) against independent, analytic results."""
import numpy as np
import pytest

from vehicle_estimator.model import (FOUR_ACCELEROMETERS, ModelOptions, ObserverSystem, Sensor, SensorSet,
                                     UnknownParameterError, default_parameters, param_index, parameter_vector,
                                     wheel_inputs)
from vehicle_estimator.model.observer import evaluate_sae, magic_formula_ratio

G = 9.81


def system(names=FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate'), **kw):
    return ObserverSystem(SensorSet.from_names(names), **kw)


def steady_state(sysm, u, steer, T=0.002, t_end=8.0):
    chi = sysm.initial_state(u)
    inputs = np.array([steer, u])
    for _ in range(int(t_end / T)):
        f = sysm.derivatives(chi, inputs)
        f[0] = 0.0                      # hold the speed (free-rolling fronts would slow it)
        chi = chi + T * f
    return chi


def test_static_loads_sum_to_weight_and_split_by_b_c():
    sysm = system()
    out = sysm.outputs(sysm.initial_state(10.0), np.array([0.0, 10.0]))
    eta = sysm.eta
    m, b, c = eta[param_index('m')], eta[param_index('b')], eta[param_index('c')]
    assert out.Fz.sum() == pytest.approx(m * G, rel=1e-12)
    assert out.Fz[0] == pytest.approx(c * m * G / (2 * (b + c)), rel=1e-12)
    assert out.Fz[2] == pytest.approx(b * m * G / (2 * (b + c)), rel=1e-12)


def test_steady_state_yaw_rate_matches_linear_bicycle_model():
    # Small steer: tyres are linear (slope B C D C_alpha), and in steady state the roll freedom
    # does not change the axle forces, so the classic bicycle-model yaw gain must hold.
    sysm = system()
    u, steer = 15.0, 0.005
    chi = steady_state(sysm, u, steer)
    eta = sysm.eta
    m, b, c = eta[param_index('m')], eta[param_index('b')], eta[param_index('c')]
    Cax = 2 * eta[param_index('C_alpha')] * np.prod(eta[[param_index(k) for k in 'BCD']])
    L = b + c
    K_us = m / L * (c / Cax - b / Cax)
    r_expected = u * steer / (L + K_us * u ** 2)
    assert chi[3] == pytest.approx(r_expected, rel=5e-3)
    # lateral acceleration balance: steady state vdot = pdot = 0, so s_y = u r + g sin(roll)
    f, y = sysm.evaluate(chi, np.array([steer, u]))
    assert np.abs(f[1:4]).max() < 1e-6
    s_y_cog = u * chi[3] + G * np.sin(chi[4])
    # in steady state rdot = pdot = 0, so the front sensor's lever arm adds nothing
    assert y[1] == pytest.approx(s_y_cog, rel=1e-6)


def test_turn_left_rolls_outward_and_loads_outer_wheels():
    sysm = system()
    chi = steady_state(sysm, 18.0, 0.03)
    out = sysm.outputs(chi, np.array([0.03, 18.0]))
    assert chi[3] > 0          # REP-103: positive steer turns left, yaw rate positive
    assert chi[4] > 0          # roll about +x: right side down, i.e. outward in a left turn
    assert out.Fz[1] > out.Fz[0] and out.Fz[3] > out.Fz[2]   # right (outer) wheels carry more
    assert out.Fz.sum() == pytest.approx(830 * G, rel=1e-9)
    assert np.all(out.Fy > 0)  # all tyres push toward the centre of the turn (left)


def test_lateral_force_saturates_at_friction_limit():
    s = np.linspace(1e-6, 50, 2000)
    F = s * magic_formula_ratio(s, 0.714, 1.4, 1.0, -0.2)
    assert F.max() <= 1.0 + 1e-12
    assert F.max() > 0.99
    assert F[0] / s[0] == pytest.approx(0.714 * 1.4 * 1.0, rel=1e-9)
    # whole-vehicle: with huge steer the tyre forces never exceed mu Fz
    sysm = system()
    out = sysm.outputs(np.array([20.0, -3.0, 0.0, 1.0, 0.05]), np.array([0.6, 20.0]))
    assert np.all(np.hypot(out.Fx, out.Fy) <= 1.0 * out.Fz + 1e-6)


def test_load_transfer_fixed_point_has_converged():
    x = np.array([20.0, 1.0, 0.2, -0.4, -0.04])
    eta = default_parameters()
    a = evaluate_sae(x, eta, 0.05, 20.5, ModelOptions(fz_iterations=2))
    b = evaluate_sae(x, eta, 0.05, 20.5, ModelOptions(fz_iterations=30))
    assert np.max(np.abs(a.Fz - b.Fz)) < 1e-3 * 830 * G / 4
    assert np.max(np.abs(a.xdot - b.xdot)) < 1e-3


@pytest.mark.parametrize('u', [-8.0, -0.3, 0.0, 1e-9, 0.2, 3.0])
def test_low_and_zero_speed_are_finite(u):
    sysm = system()
    rng = np.random.default_rng(3)
    for _ in range(50):
        chi = np.array([u, *rng.normal(0, [1.0, 0.5, 0.5, 0.1])])
        steer, w = rng.uniform(-0.6, 0.6), u + rng.normal(0, 2.0)
        f, y = sysm.evaluate(chi, np.array([steer, w]))
        assert np.all(np.isfinite(f)) and np.all(np.isfinite(y))


def test_reversing_tyre_forces_oppose_lateral_sliding():
    sysm = system()
    for u in (-5.0, 5.0):
        out = sysm.outputs(np.array([u, 0.5, 0.0, 0.0, 0.0]), np.array([0.0, u]))
        assert np.all(out.Fy < 0)   # sliding left (v > 0, REP-103) -> forces to the right


def test_accelerometer_measures_gravity_of_roll():
    # Standing still (no rates), rolled right side down: the specific force has +g sin(roll) on
    # the left-pointing y axis and nothing on x (the observer has no pitch); the paper's
    # gravity-free form (10) lacks exactly that term. Sensors at O, so lever arms do not enter.
    chi = np.array([0.0, 0.0, 0.0, 0.0, 0.05])
    inputs = np.array([0.0, 0.0])
    at_O = [Sensor('ax', 'accel_x'), Sensor('ay', 'accel_y')]
    _, y_sf = ObserverSystem(SensorSet(at_O)).evaluate(chi, inputs)
    _, y_p = ObserverSystem(SensorSet(at_O, accelerometer_model='paper')).evaluate(chi, inputs)
    assert y_sf - y_p == pytest.approx([0.0, G * np.sin(0.05)], abs=1e-12)


def test_sensor_lever_arm_is_height_above_the_reference_point():
    # 0.3 m above the front roll centre is 0.3 + (h - hf) = 0.197 m above O, b ahead of it:
    # the same point described two ways must read the same.
    chi = np.array([17.0, -0.3, 0.2, 0.25, 0.02])
    inputs = np.array([0.04, 17.2])
    a = SensorSet([Sensor('a', 'accel_y', 'front', z=0.3), Sensor('c', 'accel_x', 'rear', z=0.5)])
    b = SensorSet([Sensor('a', 'accel_y', 'cog', x=1.1, z=0.3 + 0.347 - 0.45),
                   Sensor('c', 'accel_x', 'cog', x=-1.4, z=0.5 + 0.347 - 0.25)])
    _, ya = ObserverSystem(a).evaluate(chi, inputs)
    _, yb = ObserverSystem(b).evaluate(chi, inputs)
    assert ya == pytest.approx(yb, rel=1e-12)


def test_paper_sensor_form_equals_eq_10():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS, accelerometer_model='paper'))
    chi = np.array([17.0, -0.3, 0.1, 0.25, 0.02])
    f, y = sysm.evaluate(chi, np.array([0.04, 17.2]))
    # eq. (10) in SAE: s1 = udot - r (v + hfs p), s2 = vdot + hfs pdot + b rdot + r u
    u, v, p, r = chi[0], -chi[1], chi[2], -chi[3]
    ud, vd, pd, rd = f[0], -f[1], f[2], -f[3]
    b, c = 1.1, 1.4
    s = [ud - r * (v + 0.3 * p), vd + 0.3 * pd + b * rd + r * u, ud - r * (v + 0.5 * p), vd + 0.5 * pd - c * rd + r * u]
    assert y == pytest.approx(np.array([s[0], -s[1], s[2], -s[3]]), rel=1e-12)


def test_configuration_errors_name_the_problem():
    with pytest.raises(UnknownParameterError, match='valid names are listed in config/estimator.yaml'):
        parameter_vector({'mass': 800})
    with pytest.raises(ValueError, match='outside its physical range'):
        parameter_vector({'m': -5})
    with pytest.raises(ValueError, match='valid kinds'):
        Sensor('x', 'magnetometer')
    with pytest.raises(ValueError, match='standard sensors'):
        SensorSet.from_names(['ay_middle'])
    with pytest.raises(ValueError, match='unknown key'):
        SensorSet.from_config({'ay_front': {'kind': 'accel_y', 'height': 0.3}})


def test_per_axle_cornering_stiffness():
    """C_alpha gives both axles; C_alpha_f / C_alpha_r the front / rear tyres; an adapted C_alpha
    scales both by its ratio to the configured value, so a front/rear difference is kept."""
    from vehicle_estimator.model import ObserverSystem, SensorSet, parameter_vector, param_index
    from vehicle_estimator.model.kernel import CA, CAF, CAR
    both = parameter_vector({'C_alpha': 40000.0})
    assert both[CAF] == both[CAR] == both[CA] == 40000.0
    race = parameter_vector({'C_alpha_f': 50000.0, 'C_alpha_r': 85000.0})
    assert (race[CAF], race[CAR], race[CA]) == (50000.0, 85000.0, 67500.0)
    mixed = parameter_vector({'C_alpha': 40000.0, 'C_alpha_r': 60000.0})
    assert (mixed[CAF], mixed[CAR], mixed[CA]) == (40000.0, 60000.0, 40000.0)
    sensors = SensorSet.from_names(('ay_front',))
    chi = np.array([18.0, 0.3, 0.0, 0.1, 0.0])
    u = np.array([0.02, 18.0])
    same = ObserverSystem(sensors, eta=parameter_vector({'C_alpha': 50000.0})).outputs(chi, u)
    stiff = ObserverSystem(sensors, eta=race).outputs(chi, u)
    np.testing.assert_allclose(stiff.Fy[:2], same.Fy[:2], rtol=1e-3)          # front: 50 kN/rad in both
    assert abs(stiff.Fy[2:]).sum() > 1.5 * abs(same.Fy[2:]).sum()             # rear 85 against 50 kN/rad
    scaled = ObserverSystem(sensors, ('C_alpha',), race)
    chi_c = np.r_[chi, 1.2 * race[CA]]                                         # both axles 20 % stiffer
    e = scaled.parameters_of(chi_c)
    assert e[CAF] == pytest.approx(1.2 * 50000.0) and e[CAR] == pytest.approx(1.2 * 85000.0)
    pair = ObserverSystem(sensors, ('C_alpha_f', 'C_alpha_r'), race)
    e = pair.parameters_of(np.r_[chi, 45000.0, 90000.0])
    assert (e[CAF], e[CAR]) == (45000.0, 90000.0)
    with pytest.raises(ValueError, match='adapt either the one or the two'):
        ObserverSystem(sensors, ('C_alpha', 'C_alpha_r'), race)
    assert param_index('C_alpha_r') == CAR


def test_roll_steer_is_a_steer_angle_per_roll():
    """roll_steer_f adds eps phi to the front road-wheel steer and roll_steer_r steers the rear
    axle by eps phi (REP-103: positive left), as a steer angle in (8) would."""
    sensors = SensorSet.from_names(('ay_front',))
    chi = np.array([18.0, 0.2, 0.05, 0.15, 0.04])             # rolled 0.04 rad, right side down
    u = np.array([0.03, 18.0])
    base = ObserverSystem(sensors).outputs(chi, u)
    steered = ObserverSystem(sensors, eta=parameter_vector({'roll_steer_f': 0.1, 'roll_steer_r': -0.05})).outputs(chi, u)
    front = ObserverSystem(sensors).outputs(chi, np.array([0.03 + 0.1 * 0.04, 18.0]))
    np.testing.assert_allclose(steered.alpha[:2], front.alpha[:2], rtol=1e-12)
    ureg = np.hypot(18.0, ModelOptions().u_min)
    np.testing.assert_allclose(steered.alpha[2:], base.alpha[2:] - 0.05 * 0.04 * 18.0 / ureg, rtol=1e-12)


def test_slip_point_takes_the_lateral_velocity_of_that_body_point():
    """slip_point: the tyres' slip with the CoG's lateral velocity (v - h p in REP-103) or each
    roll centre's (v - (h - h_f) p at the front) equals the roll axis' slip of a body moving
    sideways at that velocity; without roll rate the three agree."""
    sensors = SensorSet.from_names(('ay_front',))
    eta = default_parameters()
    h, hf, hr = (eta[param_index(k)] for k in ('h', 'hf', 'hr'))
    chi = np.array([18.0, 0.2, 0.3, 0.15, 0.04])              # rolling at 0.3 rad/s
    u = np.array([0.03, 18.0])

    def alpha(point, v):
        return ObserverSystem(sensors, options=ModelOptions(slip_point=point)).outputs(
            np.r_[chi[0], v, chi[2:]], u).alpha

    np.testing.assert_allclose(alpha('cog', chi[1]), alpha('roll_axis', chi[1] - h * chi[2]), rtol=1e-12)
    centres = alpha('roll_centres', chi[1])
    np.testing.assert_allclose(centres[:2], alpha('roll_axis', chi[1] - (h - hf) * chi[2])[:2], rtol=1e-12)
    np.testing.assert_allclose(centres[2:], alpha('roll_axis', chi[1] - (h - hr) * chi[2])[2:], rtol=1e-12)
    assert not np.allclose(alpha('cog', chi[1]), alpha('roll_axis', chi[1]), rtol=1e-3)
    still = np.array([18.0, 0.2, 0.0, 0.15, 0.04])
    outs = [ObserverSystem(sensors, options=ModelOptions(slip_point=pt)).outputs(still, u).alpha
            for pt in ('roll_axis', 'roll_centres', 'cog')]
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(outs[0], outs[2])
    with pytest.raises(ValueError, match='slip_point'):
        ModelOptions(slip_point='wheel')


def test_camber_gain_is_a_roll_steer_of_minus_camber_thrust_times_gain():
    """Both wheels of an axle lean by the camber gain's share of the roll and push toward their
    lean like a slip angle of camber_thrust times it: the same tyre forces as a roll steer of
    -camber_thrust * gain (up to the front's kappa, which the steer changes; at the front the
    steer enters (8) through the wheel plane's sine and cosine, equal to first order in its 2.8
    mrad: 3e-5 here), while a static camber alone cancels between the wheels of an unloaded,
    symmetric axle."""
    sensors = SensorSet.from_names(('ay_front',))
    chi = np.array([18.0, 0.2, 0.05, 0.15, 0.04])
    u = np.array([0.03, 18.0])
    leaning = ObserverSystem(sensors, eta=parameter_vector(
        {'camber_thrust': 0.1, 'camber_gain_f': 0.7, 'camber_gain_r': 0.5})).outputs(chi, u)
    k = np.hypot(18.0, ModelOptions().u_min) / 18.0          # a steer enters (8) as u delta / u_reg
    steered = ObserverSystem(sensors, eta=parameter_vector(
        {'roll_steer_f': -0.07 * k, 'roll_steer_r': -0.05 * k})).outputs(chi, u)
    np.testing.assert_allclose(leaning.Fy[:2], steered.Fy[:2], rtol=1e-4)
    np.testing.assert_allclose(leaning.Fy[2:], steered.Fy[2:], rtol=1e-5)
    assert not np.allclose(leaning.Fy, ObserverSystem(sensors).outputs(chi, u).Fy, rtol=1e-2)
    upright = np.array([18.0, 0.0, 0.0, 0.0, 0.0])
    straight = np.array([0.0, 18.0])
    cambered = ObserverSystem(sensors, eta=parameter_vector(
        {'camber_thrust': 0.1, 'camber_f': -0.02, 'camber_r': -0.03})).outputs(upright, straight)
    assert cambered.Fy[0] == pytest.approx(-cambered.Fy[1], rel=1e-12) and cambered.Fy[0] != 0.0
    assert cambered.xdot[1] == pytest.approx(0.0, abs=1e-12)


def test_the_rear_brakes_take_their_share_of_the_front_slip():
    """brake_share_rear: while braking the rear wheels slip by that share of the front's (its
    negative part smoothed over 1e-4), under drive they roll freely; 0 (the paper) leaves them
    free."""
    sensors = SensorSet.from_names(('ax_front',))
    chi = np.array([20.0, 0.0, 0.0, 0.0, 0.0])
    braked = np.array([0.0, 19.9])                  # the front wheels 0.5 % slower: small slip, linear tyres
    shared = ObserverSystem(sensors, eta=parameter_vector({'brake_share_rear': 0.25}))
    out = shared.outputs(chi, braked)
    kappa_f = (19.9 - 20.0) / np.hypot(20.0, ModelOptions().u_min)
    Fx_front = out.Fx[:2].sum()
    assert out.Fx[2:].sum() == pytest.approx(0.25 * Fx_front, rel=5e-3) and Fx_front < 0   # the MF's curvature
    assert shared.outputs(chi, np.array([0.0, 22.0])).Fx[2:].sum() == pytest.approx(0.0, abs=1e-3)
    free = ObserverSystem(sensors).outputs(chi, braked)
    assert np.all(free.Fx[2:] == 0.0) and free.Fx[:2].sum() == pytest.approx(Fx_front, rel=1e-12)
    assert kappa_f < -0.004


def test_a_rear_drive_takes_its_slip_from_the_rear_wheels():
    """model.driven_axle: rear: w is the rear wheels' speed, their slip carries the drive force,
    the fronts roll freely under drive and brake by the inverse of brake_share_rear (the front
    brakes' torque over the rear's); the road load's rolling resistance is then the fronts'."""
    sensors = SensorSet.from_names(('ax_front',))
    chi = np.array([20.0, 0.0, 0.0, 0.0, 0.0])
    rear = ModelOptions(driven_axle='rear')
    eta = parameter_vector({'brake_share_rear': 0.25})
    driving = ObserverSystem(sensors, eta=eta, options=rear).outputs(chi, np.array([0.0, 20.1]))
    kappa_r = (20.1 - 20.0) / np.hypot(20.0, rear.u_min)
    kappa = evaluate_sae(chi, eta, 0.0, 20.1, rear).kappa
    assert kappa[2:] == pytest.approx([kappa_r, kappa_r], rel=1e-12) and np.all(np.abs(kappa[:2]) < 1e-5)
    assert np.all(driving.Fx[2:] > 0) and np.all(np.abs(driving.Fx[:2]) < 1e-3 * driving.Fx[2])
    braking = ObserverSystem(sensors, eta=eta, options=rear).outputs(chi, np.array([0.0, 19.98]))
    Fx_rear = braking.Fx[2:].sum()
    assert Fx_rear < 0 and braking.Fx[:2].sum() == pytest.approx(4.0 * Fx_rear, rel=5e-3)    # the MF's curvature
    no_rear_brakes = ObserverSystem(sensors, options=rear).outputs(chi, np.array([0.0, 19.98]))
    assert np.all(np.abs(no_rear_brakes.Fx[:2]) < 1e-6)
    front = ObserverSystem(sensors, eta=eta).outputs(chi, np.array([0.0, 20.1]))       # the same slip, in front
    assert front.Fx[:2].sum() == pytest.approx(driving.Fx[2:].sum(), rel=1e-2)
    rolling = parameter_vector({'f_rr': 0.015})
    idle = {axle: ObserverSystem(sensors, eta=rolling, options=ModelOptions(driven_axle=axle)).outputs(
        chi, np.array([0.0, 20.0])) for axle in ('front', 'rear')}
    m, b, c = (rolling[param_index(k)] for k in ('m', 'b', 'c'))
    free_load = {'front': b, 'rear': c}          # the free axle's static load is m g (other arm) / L
    for axle, out in idle.items():
        udot = 0.015 * m * 9.81 * free_load[axle] / (b + c) / m
        assert out.xdot[0] == pytest.approx(-udot * 20.0 / np.hypot(20.0, 0.5), rel=1e-9)


@pytest.mark.parametrize('driven', ['front', 'rear'])
def test_the_free_axles_wheel_speed_gives_its_slip_instead_of_the_brakes_share(driven):
    """w_free given (``wheel_inputs``): the free axle's slip is its wheels' against their ground
    speed, whatever the brakes' share says (an ABS releasing one axle, not the other); not
    given (NaN), the share's inference."""
    sensors = SensorSet.from_names(('ax_front',))
    chi = np.array([20.0, 0.0, 0.0, 0.0, 0.0])
    opt = ModelOptions(driven_axle=driven)
    sysm = ObserverSystem(sensors, eta=parameter_vector({'brake_share_rear': 0.5}), options=opt)
    free = slice(2, 4) if driven == 'front' else slice(0, 2)
    ux = np.hypot(20.0, opt.u_min)              # the free wheels' regularised ground speed, straight ahead
    released = evaluate_sae(chi, sysm.eta, 0.0, 20.0, opt, w_free=19.0).kappa      # driven rolling, free braking
    assert released[free] == pytest.approx([(19.0 - 20.0) / ux] * 2, rel=1e-12)
    assert np.all(np.abs(np.delete(released, np.r_[free])) < 1e-9)
    both = sysm.outputs(chi, np.r_[0.0, wheel_inputs(19.9, 19.0)])
    assert both.Fx[free].sum() < 3.0 * both.Fx[np.delete(np.arange(4), np.r_[free])].sum() < 0.0
    inferred = sysm.outputs(chi, np.r_[0.0, wheel_inputs(19.9, np.nan)]).Fx
    driven_Fx = inferred[np.delete(np.arange(4), np.r_[free])].sum()
    share = 0.5 if driven == 'front' else 1.0 / 0.5          # the free axle's brakes over the driven one's
    assert inferred[free].sum() == pytest.approx(share * driven_Fx, rel=5e-3) and driven_Fx < 0.0   # MF curvature


def test_the_pitch_load_transfer_moves_load_to_the_rear_under_drive():
    """model.pitch_load_transfer: m a_x (h0 + h) / L leaves the front axle for the rear one
    (the fixed point of the load passes); off, the paper's (9) has none."""
    sensors = SensorSet.from_names(('ax_front',))
    chi = np.array([20.0, 0.0, 0.0, 0.0, 0.0])
    w = np.array([0.0, 20.3])
    flat = ObserverSystem(sensors).outputs(chi, w)
    pitched = ObserverSystem(sensors, options=ModelOptions(pitch_load_transfer=True, fz_iterations=30)).outputs(chi, w)
    eta = parameter_vector({})
    m, b, c, h, h0 = (eta[param_index(k)] for k in ('m', 'b', 'c', 'h', 'h0'))
    transfer = m * pitched.xdot[0] * (h0 + h) / (b + c)
    assert transfer > 200.0
    assert pitched.Fz[2:].sum() - flat.Fz[2:].sum() == pytest.approx(transfer, rel=1e-6)
    assert pitched.Fz.sum() == pytest.approx(flat.Fz.sum(), rel=1e-12)


def test_downforce_loads_the_axles_by_its_balance_and_stiffens_the_tyres():
    """ClA: rho ClA u^2 / 2 more on the wheels, aero_balance of it on the front axle; with load-
    sensitive tyres (C_alpha_load 1) an axle's small-slip force grows with its load, so the same
    slip gives more lateral force at speed."""
    sensors = SensorSet.from_names(('ay_front',))
    chi = np.array([40.0, 0.12, 0.0, 0.05, 0.0])
    w = np.array([0.0, 40.0])
    base = {'C_alpha_load': 1.0}
    flat = ObserverSystem(sensors, eta=parameter_vector(base)).outputs(chi, w)
    aero = ObserverSystem(sensors, eta=parameter_vector({**base, 'ClA': 2.5, 'aero_balance': 0.4})).outputs(chi, w)
    down = 0.5 * 1.2 * 2.5 * 40.0 ** 2
    assert aero.Fz.sum() - flat.Fz.sum() == pytest.approx(down, rel=1e-9)
    assert aero.Fz[:2].sum() - flat.Fz[:2].sum() == pytest.approx(0.4 * down, rel=1e-9)
    ratio_f = aero.Fy[:2].sum() / flat.Fy[:2].sum()
    assert ratio_f == pytest.approx(aero.Fz[:2].sum() / flat.Fz[:2].sum(), rel=0.02)      # in the linear range
    same = ObserverSystem(sensors, eta=parameter_vector({**base, 'aero_balance': 0.4})).outputs(chi, w)
    np.testing.assert_array_equal(same.Fz, flat.Fz)                          # no ClA, no downforce


def test_an_open_differential_gives_both_wheels_of_an_axle_the_same_force():
    """model.differential: braking at the axles' slip with the body rolled (the load moved to one
    side), the slip stiffness proportional to the load (K_x_load 1). ``open``: both wheels of each
    axle carry the same tyre-frame longitudinal force, at small slip K_x times the harmonic mean of
    the two wheels' load ratios times the slip; ``locked``: each wheel K_x times its own load ratio
    (the loaded wheel brakes harder)."""
    x = np.array([20.0, 0.0, 0.0, 0.0, 0.05])              # rolled: one side loaded, no lateral slip
    kappa = -0.002                                          # both axles (w_free given) in the linear range
    eta = parameter_vector({'K_x_load': 1.0})
    K_x, m, b, c = (eta[param_index(k)] for k in ('K_x', 'm', 'b', 'c'))
    out = {d: evaluate_sae(x, eta, 0.0, 20.0 * (1.0 + kappa), ModelOptions(differential=d), w_free=20.0 * (1.0 + kappa))
           for d in ('open', 'locked')}
    Fz0 = np.repeat([c, b], 2) * m * G / (2.0 * (b + c))
    open_, locked = out['open'], out['locked']
    z = locked.Fz / Fz0
    assert abs(z[1] - z[0]) > 0.1 and abs(z[3] - z[2]) > 0.1
    for axle in (slice(0, 2), slice(2, 4)):
        zl, zr = z[axle]
        slip = open_.kappa[axle][0]
        assert slip == pytest.approx(kappa / (1.0 + kappa), rel=0.05)
        assert open_.Ftx[axle][0] == pytest.approx(open_.Ftx[axle][1], rel=1e-12)
        assert open_.Ftx[axle].sum() == pytest.approx(2.0 * K_x * 2.0 * zl * zr / (zl + zr) * slip, rel=1e-2)
        np.testing.assert_allclose(locked.Ftx[axle], K_x * z[axle] * locked.kappa[axle], rtol=1e-2)
