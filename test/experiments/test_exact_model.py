"""The discretisation bias of the adapted parameters (issue 17), on data of the observer model
itself: the filter's model is exact there, so a bias is the filter's own."""
import pytest

from vehicle_estimator.experiments.exact_model import parameter_bias
from vehicle_estimator.experiments.reproduce import EXACT_SEEDS
from vehicle_estimator.filters import EKFOptions


@pytest.fixture(scope='module')
def runs():
    # 60 s, the paper's noise on four accelerometers; h, b from [0.7, 0.2]; 16 noise seeds, so
    # that the mean is known to about 2 % of h (the spread of one run is ~8 %)
    new, printed = parameter_bias([EKFOptions(), EKFOptions(discretisation='euler', inputs='held')], EXACT_SEEDS)
    return new, printed


def test_propagation_over_the_sample_identifies_h_and_b_within_5_percent(runs):
    new, _ = runs
    assert new.propagation == 'rk4/interval'
    for k in ('h', 'b'):
        assert abs(new.mean_error(k)) <= 0.05, (k, new.mean_error(k), new.final[k])


def test_the_euler_step_with_held_inputs_biases_h_low(runs):
    # the same data, the paper's (21): h comes out far low (about -64 %), which is what the test above rules out
    _, printed = runs
    assert printed.propagation == 'euler/held'
    assert printed.mean_error('h') < -0.25, printed.final['h']


def test_the_filter_knows_how_well_it_knows_h(runs):
    # the spread of h over the noise seeds is what the filter's own 1 sigma says, within a factor 1.5
    import numpy as np
    new, _ = runs
    spread, own = np.std(new.final['h']), np.mean(new.final_std['h'])
    assert own / 1.5 <= spread <= 1.5 * own, (spread, own)
