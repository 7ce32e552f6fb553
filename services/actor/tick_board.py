"""Two tickers, one tick each: a backup on another CPU takes the ticks the first one misses.

On a virtual machine the hypervisor now and then stops one virtual CPU for several
milliseconds (steal time: measured here as 5-12 ms stalls of a single-threaded SCHED_FIFO
process, one CPU at a time, almost never both at once; ``benchmarks/clock_probe.py``). No
priority inside the guest helps a thread whose CPU is not running. So the actor runs a
second, cheap ticker thread pinned to another CPU that wakes ``backup_after`` past each
deadline and, if the primary has not taken that tick yet, takes it itself.

``TickBoard`` is the shared record of which ticks are taken; whoever claims a tick acts
for it, the other skips it.
"""

from __future__ import annotations

import os
import threading


class TickBoard:
    """Tick n is due at ``start + n * period``; each tick is claimed once."""

    def __init__(self, start: float, period: float) -> None:
        if period <= 0:
            raise ValueError(f"period must be positive, not {period}")
        self.start = start
        self.period = period
        self.claimed = 0  # the newest tick someone acted for
        self._lock = threading.Lock()

    def deadline(self, tick: int) -> float:
        return self.start + tick * self.period

    def next_tick(self, after: int) -> int:
        """The first tick after ``after`` that nobody has claimed yet."""
        return max(after, self.claimed) + 1

    def claim(self, tick: int, now: float) -> tuple[int | None, int]:
        """Claim ``tick`` at time ``now``, or the newest tick already due if we woke so
        late that whole periods passed. Returns (the tick claimed, how many ticks nobody
        acted for), or (None, 0) when the other ticker already took ``tick``."""
        with self._lock:
            if self.claimed >= tick:
                return None, 0
            due = max(tick, int((now - self.start) / self.period))
            self.claimed = due
            return due, due - tick


def ticker_cpus(primary: int | None, backup: bool) -> tuple[int | None, int | None]:
    """The CPUs for the primary and the backup ticker (None: not pinned / no backup).

    With a backup, both are pinned, to different CPUs, so that a stall of one CPU never
    holds both; without two usable CPUs there is no backup.
    """
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return primary, None
    if not backup or len(allowed) < 2:
        return primary, None
    first = primary if primary in allowed else allowed[0]
    second = next(c for c in allowed if c != first)
    return first, second


def pin_this_thread(cpu: int | None) -> bool:
    """Pin the calling thread (only it) to ``cpu``; False if the OS refused."""
    if cpu is None:
        return False
    try:
        os.sched_setaffinity(0, {cpu})  # 0 on Linux: the calling thread
    except (AttributeError, OSError):
        return False
    return True
