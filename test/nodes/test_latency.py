"""ekf_node's latency histogram (the numbers behind ``latency_ms_*`` on /diagnostics)."""
import math

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings('ignore::DeprecationWarning:lark')]


def test_percentiles_are_the_upper_bin_edges_of_the_exact_ones():
    from vehicle_estimator.nodes.ekf_node import LATENCY_BIN_NS, LatencyHistogram

    h = LatencyHistogram()
    assert all(math.isnan(v) for v in h.percentiles_ms((50, 99, 100)))
    rng = np.random.default_rng(3)
    ns = rng.lognormal(np.log(1.2e6), 0.5, 5000).astype(int)           # ~1.2 ms, a tail to ~8 ms
    for x in ns:
        h.add(int(x))
    h.add(-5)                                                          # clocks disagree: not counted
    assert h.n == len(ns)
    for q, got in zip((50, 90, 99), h.percentiles_ms((50, 90, 99))):
        exact = np.sort(ns)[int(math.ceil(q / 100 * len(ns))) - 1]
        assert exact / 1e6 <= got < (exact + LATENCY_BIN_NS) / 1e6 + 1e-12, (q, exact, got)
    assert h.percentiles_ms((100,)) == [ns.max() / 1e6]


def test_beyond_the_last_bin_is_counted_and_the_maximum_exact():
    from vehicle_estimator.nodes.ekf_node import LatencyHistogram

    h = LatencyHistogram(bin_ns=10_000, bins=10)                       # 0 .. 0.1 ms
    for x in (5_000, 15_000, 2_000_000):
        h.add(x)
    assert h.n == 3 and h.counts[-1] == 1
    p50, p99, top = h.percentiles_ms((50, 99, 100))
    assert p50 == pytest.approx(0.02) and p99 == pytest.approx(2.0) and top == pytest.approx(2.0)
