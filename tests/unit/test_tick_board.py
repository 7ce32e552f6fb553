"""The backup ticker: each tick claimed once, a stalled primary covered by the backup."""

from __future__ import annotations

import os
import threading
import time

import pytest

import services.actor.loop as loop_module
from services.actor.experience_sender import ExperienceSender
from services.actor.loop import ActorLoop
from services.actor.tick_board import TickBoard, pin_this_thread, ticker_cpus
from shared.config import ActorConfig
from shared.experience_log import ExperienceLog
from shared.metrics import Metrics


def test_each_tick_is_claimed_once() -> None:
    board = TickBoard(start=100.0, period=0.01)
    assert board.claim(1, 100.0101) == (1, 0)
    assert board.claim(1, 100.0111) == (None, 0)  # the other ticker comes too late
    assert board.next_tick(1) == 2
    assert board.next_tick(0) == 2  # a ticker that fell behind skips what was taken


def test_waking_periods_late_skips_and_counts_the_ticks_nobody_took() -> None:
    board = TickBoard(start=0.0, period=0.01)
    taken, missed = board.claim(3, 0.0655)  # woke 35.5 ms after tick 3's deadline
    assert (taken, missed) == (6, 3)
    assert board.deadline(6) == pytest.approx(0.06)
    assert board.next_tick(3) == 7


def test_board_rejects_a_zero_period() -> None:
    with pytest.raises(ValueError, match="period"):
        TickBoard(0.0, 0.0)


def test_ticker_cpus_are_distinct_when_two_are_allowed() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    primary, backup = ticker_cpus(None, backup=True)
    if len(allowed) < 2:
        assert backup is None
        return
    assert primary in allowed and backup in allowed and primary != backup
    assert ticker_cpus(allowed[-1], backup=True)[0] == allowed[-1]
    assert ticker_cpus(None, backup=False) == (None, None)


def test_pinning_a_thread_leaves_the_others_alone() -> None:
    allowed = os.sched_getaffinity(0)
    seen: dict[str, set[int]] = {}

    def pinned() -> None:
        pin_this_thread(min(allowed))
        seen["thread"] = os.sched_getaffinity(0)

    t = threading.Thread(target=pinned)
    t.start()
    t.join()
    assert seen["thread"] == {min(allowed)}
    assert os.sched_getaffinity(0) == allowed


def _run_with_stalls(tmp_path, backup: bool, stalls: int) -> Metrics:
    """A 50 Hz actor whose primary ticker wakes 65 ms late ``stalls`` times, as when the
    hypervisor stops its CPU (injected into the primary's sleep only)."""
    metrics = Metrics()
    stop = threading.Event()
    cfg = ActorConfig(rate_hz=50.0, backup_ticker=backup, backup_after_ms=2.0)
    loop = ActorLoop(cfg, "run", 2, ExperienceLog(tmp_path / "log.jsonl"), metrics,
                     publish_action=lambda action: None,
                     send_experience=ExperienceSender(lambda batch: None, 0.0), stop=stop)
    primary = threading.current_thread()
    real_sleep = loop_module.sleep_until
    wakes = {"n": 0}

    def stalling_sleep(deadline: float, spin_s: float = 0.0) -> float | None:
        overshoot = real_sleep(deadline, spin_s)
        if threading.current_thread() is primary:
            wakes["n"] += 1
            if wakes["n"] % 15 == 0 and wakes["n"] // 15 <= stalls:
                time.sleep(0.065)
        return overshoot

    loop_module.sleep_until = stalling_sleep
    try:
        threading.Timer(0.3 * (stalls + 2), stop.set).start()
        loop.run_realtime()
    finally:
        loop_module.sleep_until = real_sleep
    return metrics


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the backup needs a second CPU")
def test_the_backup_ticker_takes_the_ticks_a_stalled_primary_misses(tmp_path) -> None:
    stalls = 4
    alone = _run_with_stalls(tmp_path / "alone", backup=False, stalls=stalls)
    # Each 65 ms stall sleeps through 3 deadlines of 20 ms.
    assert alone.get("deadline_misses") >= 2 * stalls
    assert alone.get("backup_ticks") == 0
    covered = _run_with_stalls(tmp_path / "covered", backup=True, stalls=stalls)
    assert covered.get("backup_ticks") >= 2 * stalls
    assert covered.get("deadline_misses") == 0
