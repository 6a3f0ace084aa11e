"""Forward-mode Jacobians from the recorded kernel (model/tape.py) against the complex step.

These test the tape's interpreter (``interpreted``: the tape without its native code); its
native code is held to the interpreter's bits in test_native.py."""
import numpy as np
import pytest

from vehicle_estimator.filters import compiled
from vehicle_estimator.model import (FOUR_ACCELEROMETERS, ModelOptions, ObserverSystem, SensorSet, parameter_vector,
                                     wheel_inputs)
from vehicle_estimator.model import tape as tp

SENSORS = FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate', 'speed')
STRUCTURES = [
    dict(adapted=()),
    dict(adapted=('h', 'b')),
    dict(adapted=('m', 'Ixx', 'Izz', 'b')),
    dict(adapted=('C_alpha', 'h', 'c', 'mu'), options=ModelOptions(slip_point='roll_centres', fz_iterations=0)),
    dict(adapted=('h', 'hf', 'hr'), options=ModelOptions(h_geometry='paper', roll_inertia='roll_axis')),
    dict(adapted=('b', 'h'), sensors=dict(accelerometer_model='paper')),
    dict(adapted=('Kf', 'tf', 'D'), sensors=dict(offsets=True)),
    dict(adapted=('h', 'b', 'C_alpha_r'), options=ModelOptions(driven_axle='rear', pitch_load_transfer=True)),
    dict(adapted=('ClA', 'K_x', 'h'), options=ModelOptions(differential='open', pitch_load_transfer=True),
         eta=dict(ClA=2.5, aero_balance=0.4, K_x_load=1.0)),
]
OFFSET_SENSORS = {'ax_nose': dict(kind='accel_x', axle='front', x=0.4, y=0.3, z=0.2),
                  'ay_nose': dict(kind='accel_y', axle='front', x=0.4, y=-0.3, z=0.2),
                  'ay_tail': dict(kind='accel_y', axle='rear', x=-0.6, y=0.1, z=0.6),
                  'ay_cog': dict(kind='accel_y', axle='cog', x=0.1, y=0.2, z=-0.1),
                  'gx': dict(kind='gyro_x', axle='cog'), 'gz': dict(kind='gyro_z', axle='cog')}


def sensor_set(kw):
    s = kw.get('sensors', {})
    if s.get('offsets'):
        return SensorSet.from_config(OFFSET_SENSORS)
    return SensorSet.from_names(SENSORS, **{k: v for k, v in s.items() if k != 'offsets'})


def system_of(kw):
    return ObserverSystem(sensor_set(kw), kw['adapted'], parameter_vector(kw.get('eta', {})), options=kw.get('options'))


def random_states(sysm, rng, N):
    for _ in range(N):
        chi = sysm.initial_state(rng.uniform(0.5, 40.0))
        chi[1:5] = rng.normal(0.0, [0.5, 0.3, 0.3, 0.05])
        chi[5:] *= rng.uniform(0.8, 1.2, sysm.n - 5)
        steer, w, free = rng.uniform(-0.3, 0.3), chi[0] * rng.uniform(0.9, 1.1), chi[0] * rng.uniform(0.9, 1.1)
        yield chi, steer, wheel_inputs(w, free if rng.random() < 0.5 else None)     # the free wheels given or not


def interpreted(sysm):
    """The system's tape without native code (``model/native.py``): the interpreter runs."""
    return tp.record(sysm.n, sysm.adapted_index, sysm._opt, sysm._sens, sysm.eta)


def complex_reference(sysm, chi, steer, w):
    return compiled.linearise(chi, steer, w, sysm.eta, sysm.adapted_index, sysm._opt, sysm._sens, compiled.NO_TAPE)


@pytest.mark.parametrize('structure', range(len(STRUCTURES)))
def test_tape_gives_the_complex_step_values_and_jacobians(structure):
    kw = STRUCTURES[structure]
    sysm = system_of(kw)
    rng = np.random.default_rng(structure)
    checked = 0
    tape = interpreted(sysm)
    for chi, steer, w in random_states(sysm, rng, 40):
        *fwd, ok = tp.tape_linearise(*tape.args(), chi, steer, w, sysm.eta)
        ref = complex_reference(sysm, chi, steer, w)
        if not ok:           # a lifted wheel: the guard sends it to the complex step
            continue
        checked += 1
        for i, (a, b) in enumerate(zip(fwd, ref)):
            if i in (0, 1, 4, 6):       # f, y, Fz, alpha: the same operations in the same order
                np.testing.assert_array_equal(a, b)
            else:                       # Jacobians: rounding only
                scale = np.maximum(np.abs(b).max(), 1.0)
                assert np.abs(a - b).max() <= 1e-12 * scale
    assert checked >= 30


def test_a_lifted_wheel_leaves_the_recorded_branch_and_falls_back_to_the_complex_step():
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b'))
    chi = sysm.initial_state(20.0)
    chi[1:5] = [0.0, 0.0, 0.0, 0.6]            # 0.6 rad of roll unloads one side completely
    for tape in (interpreted(sysm), sysm.tape):
        *_, ok = tp.tape_linearise(*tape.args(), chi, 0.0, wheel_inputs(20.0), sysm.eta)
        assert not ok
    f, y, F, H, Fz, JFz, alpha = compiled.linearise(chi, 0.0, wheel_inputs(20.0), sysm.eta, sysm.adapted_index,
                                                    sysm._opt, sysm._sens, sysm.tape.args())
    assert Fz.min() < 0.0
    ref = complex_reference(sysm, chi, 0.0, wheel_inputs(20.0))
    for a, b in zip((f, y, F, H, Fz, JFz, alpha), ref):
        assert np.array_equal(a, b)


def filter_problem(seed):
    """A 7-state filter (h, b adapted) and 300 samples of the model's own data."""
    from vehicle_estimator.filters import NoiseMatrices
    from .helpers import self_generated
    sysm = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS), ('h', 'b'))
    nm = NoiseMatrices(sysm.state_names, FOUR_ACCELEROMETERS, np.eye(7) * 1e-3, np.eye(4), np.zeros((7, 4)), 0.02)
    _, Y, U = self_generated(ObserverSystem(sysm.sensors), NoiseMatrices(
        sysm.state_names[:5], FOUR_ACCELEROMETERS, np.eye(5) * 0.01, np.eye(4), np.zeros((5, 4)), 0.02), 300, 0.02,
        seed=seed)
    return sysm, nm, Y, U


def test_the_filter_gives_the_same_estimates_with_either_jacobian():
    from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, run_filter
    sysm, nm, Y, U = filter_problem(5)
    runs = [run_filter(ExtendedKalmanFilter(sysm, nm, sysm.initial_state(18.0), np.eye(7) * 0.01,
                                            EKFOptions(jacobian=j, backend=b)), Y, U)
            for j, b in (('forward', 'auto'), ('complex_step', 'auto'), ('forward', 'reference'))]
    for other in runs[1:]:
        assert np.allclose(runs[0].chi, other.chi, rtol=1e-10, atol=1e-12)
        assert np.allclose(runs[0].std, other.std, rtol=1e-10, atol=1e-14)


def test_recording_refuses_a_transcendental_function_of_a_value_with_a_tangent():
    rec = tp._Recorder()
    k = rec.emit(tp.OP_CHI, a=0, owns=True)
    x = tp._Node(rec, k, k, 0.3)
    with pytest.raises(tp.TapeError, match='x.real'):
        np.sin(x)
    assert float(np.sin(x.real).v) == pytest.approx(np.sin(0.3))
    with pytest.raises(tp.TapeError):
        bool(x)


def test_the_work_space_keeps_zeros_beyond_each_rows_width_across_samples_and_fallbacks():
    sysm = ObserverSystem(SensorSet.from_names(SENSORS), ('m', 'Ixx', 'Izz', 'b'))
    tape = interpreted(sysm)
    rng = np.random.default_rng(3)
    lifted = sysm.initial_state(20.0)
    lifted[4] = 0.6
    oks = [tp.tape_linearise(*tape.args(), chi, steer, w, sysm.eta)[-1]
           for chi, steer, w in [*random_states(sysm, rng, 5), (lifted, 0.0, wheel_inputs(20.0)),
                                 *random_states(sysm, rng, 5)]]
    assert not oks[5]                       # the lifted wheel left the replay half-way
    rows = tape.code[:, 5] >= 0
    width = np.zeros(tape.D.shape[0], np.int64)
    width[tape.code[rows, 5]] = tape.code[rows, 6]
    beyond = np.arange(sysm.n)[None, :] >= width[:, None]
    assert np.count_nonzero(tape.D[beyond]) == 0
    assert width.max() == sysm.n and width.mean() < sysm.n       # the order does shorten rows
    assert sorted(tape.cols) == list(range(sysm.n))


def test_recording_reuses_an_equal_instruction_and_drops_exact_identities():
    rec = tp._Recorder()
    a, b = (tp._Node(rec, k, k, v) for k, v in ((rec.emit(tp.OP_CHI, a=0, owns=True), 0.3),
                                                (rec.emit(tp.OP_CHI, a=1, owns=True), 0.7)))
    assert (a * b).i == (b * a).i == (a * b).i
    assert (a - b).i != (b - a).i
    assert (a * 1.0) is a and (a + 0.0) is a and (a / 1.0) is a
    assert (1.0 / a).i != a.i and (0.0 - a).i != a.i
