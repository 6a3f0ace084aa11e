"""Property-based checks of the filter under random and adversarial measurement sequences."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vehicle_estimator.filters import EKFOptions, ExtendedKalmanFilter, NoiseMatrices
from vehicle_estimator.model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

SENSORS = FOUR_ACCELEROMETERS + ('yaw_rate',)
SYSTEM = ObserverSystem(SensorSet.from_names(SENSORS), adapted=('h', 'b'))
N_STATES, M = SYSTEM.n, SYSTEM.m
NOISE = NoiseMatrices(SYSTEM.state_names, SENSORS, np.diag([0.3, 0.4, 0.2, 0.3, 0.01, 0.5, 0.5]) ** 2,
                      np.diag([1.6] * 4 + [0.1]) ** 2, np.zeros((N_STATES, M)))

values = st.one_of(
    st.floats(-20.0, 20.0),                                   # plausible
    st.floats(allow_nan=True, allow_infinity=True, width=64),  # anything, NaN and inf included
    st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0]),
)
samples = st.lists(st.tuples(st.lists(values, min_size=M, max_size=M),
                             st.floats(-0.7, 0.7), st.floats(-5.0, 45.0)), min_size=1, max_size=60)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples, st.sampled_from(['full', 'none']), st.sampled_from([None, 0.9999]))
def test_no_nan_out_bounded_parameters_every_sample_accounted(seq, correlation, gate):
    ekf = ExtendedKalmanFilter(SYSTEM, NOISE, SYSTEM.initial_state(15.0, [0.7, 0.2]),
                               np.diag([0.5, 0.2, 0.1, 0.05, 0.02, 0.5, 1.0]) ** 2,
                               EKFOptions(correlation=correlation, gate_probability=gate))
    for y, steer, w in seq:
        r = ekf.step(np.array(y), np.array([steer, w]))
        assert np.all(np.isfinite(r.chi)) and np.all(np.isfinite(r.P)) and np.all(np.isfinite(r.std))
        assert np.isfinite(r.nis)
        assert np.all(r.chi[5:] >= SYSTEM.lower[5:]) and np.all(r.chi[5:] <= SYSTEM.upper[5:])
        assert not np.any(r.used & ~np.isfinite(np.array(y)))
    c = ekf.counters
    # every element is used, rejected by the gate, non-finite, or lost with a reset sample
    accounted = c.measurements_used + c.measurements_rejected + c.measurements_nonfinite
    assert accounted <= len(seq) * M
    assert accounted + c.resets * M >= len(seq) * M
