"""The clock probe beside the actor: its own ticks, and which actor stalls it shared."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.clock_probe import coincident, probe, steal_ms


def test_coincident_counts_actor_stalls_near_a_probe_stall() -> None:
    actor = [{"t": 100.0, "late_ms": 30.0}, {"t": 200.0, "late_ms": 5.0}]
    probe_stalls = [{"t": 100.025, "late_ms": 12.0}, {"t": 250.0, "late_ms": 8.0}]
    # The first is within 20 ms plus its own 30 ms lateness; the second has none near it.
    assert coincident(actor, probe_stalls, window_s=0.02) == 1
    assert coincident(actor, probe_stalls, window_s=0.0) == 1
    assert coincident(actor, [], window_s=1.0) == 0


def test_probe_ticks_for_the_time_asked() -> None:
    out = probe(rate=200.0, seconds=0.3, nice=0, realtime=None)
    assert out["ticks"] == 60
    assert out["deadline_misses"] <= len(out["stalls"])
    assert 0.0 <= out["lateness_ms"]["p50"] <= out["lateness_ms"]["max"]


@pytest.mark.skipif(not Path("/proc/stat").exists(), reason="no /proc/stat")
def test_steal_time_is_read_from_proc_stat() -> None:
    first = steal_ms()
    assert first is not None and first >= 0.0
    assert steal_ms() >= first  # a counter: it never goes back
