from __future__ import annotations

import numpy as np

from shared.metrics import Histogram, Metrics, nest


def test_histogram_percentiles_close_to_exact() -> None:
    rng = np.random.default_rng(0)
    values = rng.exponential(2.0, 20_000)
    h = Histogram()
    for v in values:
        h.add(float(v))
    for p in (50, 99):
        exact = float(np.percentile(values, p))
        assert abs(h.percentile(p) - exact) / exact < 0.03
    assert h.max == float(values.max())


def test_metrics_state_restores_counts_and_histograms() -> None:
    m = Metrics()
    m.inc("ticks", 5)
    for v in (1.0, 2.0, 3.0):
        m.observe("lateness_ms", v)
    again = Metrics()
    again.restore(m.state())
    again.inc("ticks")
    snap = again.snapshot()
    assert snap["ticks"] == 6
    assert snap["lateness_ms"]["n"] == 3 and snap["lateness_ms"]["max"] == 3.0


def test_nest() -> None:
    assert nest({"a.b": 1, "a.c": 2, "d": 3}) == {"a": {"b": 1, "c": 2}, "d": 3}
