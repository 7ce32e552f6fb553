"""Absolute-deadline sleeps and the adaptive spin margin."""

from __future__ import annotations

import time

import numpy as np
import pytest

from services.actor.clock import SpinMargin, sleep_until


def test_sleep_until_never_returns_early_and_reports_its_latency() -> None:
    for spin in (0.0, 200e-6):
        deadline = time.monotonic() + 0.005
        overshoot = sleep_until(deadline, spin)
        assert time.monotonic() >= deadline
        assert overshoot is not None and overshoot >= 0.0


def test_sleep_until_a_past_deadline_does_not_sleep() -> None:
    assert sleep_until(time.monotonic() - 1.0, 0.0) is None


@pytest.mark.parametrize("quantile", [0.5, 0.9])
def test_margin_settles_at_the_latency_quantile(quantile: float) -> None:
    rng = np.random.default_rng(0)
    latencies = rng.gamma(4.0, 15e-6, size=40_000)  # mean 60 us, a right tail
    margin = SpinMargin(cap_s=1e-3, quantile=quantile, step_s=2e-6)
    for x in latencies:
        margin.update(float(x))
    late = float(np.mean(latencies[-10_000:] > margin.value))
    assert abs(late - (1 - quantile)) < 0.05
    assert margin.value == pytest.approx(np.quantile(latencies, quantile), rel=0.15)


def test_margin_stays_within_its_bounds_and_ignores_skipped_sleeps() -> None:
    margin = SpinMargin(cap_s=100e-6, quantile=0.5, floor_s=20e-6)
    assert margin.value == 100e-6  # starts on the safe side
    for _ in range(1000):
        margin.update(0.0)
    assert margin.value == 20e-6
    for _ in range(1000):
        margin.update(1.0)
    assert margin.value == 100e-6
    assert margin.update(None) == 100e-6


def test_margin_rejects_a_quantile_outside_zero_one() -> None:
    with pytest.raises(ValueError, match="quantile"):
        SpinMargin(cap_s=1e-4, quantile=1.0)
