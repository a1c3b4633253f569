import numpy as np
import pytest

from dvsa_common.diagnostics import WARN, status, values_of

from dvsa_sim.latency import LatencyHistogram


def test_histogram_percentiles_match_numpy_to_one_bin():
    rng = np.random.default_rng(0)
    x = rng.lognormal(np.log(4e-4), 0.5, 20000)
    h = LatencyHistogram(resolution=1e-5, limit=0.05)
    for v in x:
        h.add(float(v))
    for q in (50, 99):
        assert h.percentile(q) == pytest.approx(np.percentile(x, q), abs=1.5e-5)
    assert h.maximum == x.max() and h.total == x.size


def test_histogram_is_bounded_and_keeps_outliers_in_the_last_bin():
    h = LatencyHistogram(resolution=1e-3, limit=0.01)
    size = h.counts.size
    for v in (0.5, 2.0, -1.0):
        h.add(v)
    assert h.counts.size == size and h.counts[-1] == 2 and h.counts[0] == 1
    assert h.percentile(99) == 2.0  # capped at the true maximum
    assert np.isnan(LatencyHistogram().percentile(50))


def test_status_carries_level_and_text_values():
    st = status("/dvsa/plant", WARN, "watchdog tripped", {"step": 3, "latency": 0.000123456, "ok": False})
    assert st.level == WARN and st.hardware_id
    assert values_of(st) == {"step": "3", "latency": "0.000123456", "ok": "False"}
