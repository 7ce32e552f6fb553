"""Sleeping to absolute deadlines with little jitter and little CPU.

``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` wakes at the deadline itself, so
errors never accumulate; a short final spin absorbs the kernel's wake-up latency, and
``SpinMargin`` keeps that spin as short as this machine's measured latency allows.
Timer slack is cut to 1 us so the kernel does not batch our wake-up with others.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time
from typing import Any

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc: ctypes.CDLL | None
_nanosleep: Any
try:
    _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    _nanosleep = _libc.clock_nanosleep
    _nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
except (OSError, AttributeError):  # not Linux: fall back to relative sleeps
    _libc = None
    _nanosleep = None


def reduce_timer_slack() -> bool:
    if _libc is None:
        return False
    return _libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0


def sleep_until(deadline: float, spin_s: float = 0.0) -> float | None:
    """Return at ``deadline`` (a ``time.monotonic()`` value), not before.

    Sleeps until ``deadline - spin_s``, then spins. Returns how late the sleep itself
    returned (the wake-up latency the spin is there to absorb), or None if there was
    no sleep because the wake-up time had already passed.
    """
    wake = deadline - spin_s
    overshoot = None
    if wake > time.monotonic():
        if _nanosleep is not None:
            ts = _Timespec(int(wake), int((wake - int(wake)) * 1e9))
            # ctypes releases the GIL for the call, so other threads run meanwhile.
            while _nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:
                pass  # EINTR: a signal arrived; sleep on to the same deadline
        else:
            time.sleep(max(0.0, wake - time.monotonic()))
        overshoot = time.monotonic() - wake
    while time.monotonic() < deadline:
        pass
    return overshoot


class SpinMargin:
    """How long before a deadline to stop sleeping and start spinning.

    A fixed margin either wastes CPU (spinning longer than this machine's wake-up
    latency) or comes too late (shorter). This one tracks a high quantile of the
    measured wake-up latency by stochastic approximation: each sleep that returned later
    than the margin raises it by ``quantile * step_s``, each one within it lowers it by
    ``(1 - quantile) * step_s``, so it settles where a fraction ``1 - quantile`` of
    wake-ups are late. Bounded to ``[floor_s, cap_s]``; starts at the cap, the safe side.
    """

    def __init__(self, cap_s: float, quantile: float = 0.5, floor_s: float = 10e-6,
                 step_s: float = 20e-6) -> None:
        if not 0.0 < quantile < 1.0:
            raise ValueError(f"quantile must be in (0, 1), not {quantile}")
        self.cap_s = max(0.0, cap_s)
        self.floor_s = min(max(0.0, floor_s), self.cap_s)
        self.quantile = quantile
        self.step_s = step_s
        self.value = self.cap_s

    def update(self, overshoot_s: float | None) -> float:
        """Account for one sleep's wake-up latency (None: no sleep); return the margin."""
        if overshoot_s is not None:
            if overshoot_s > self.value:
                self.value += self.quantile * self.step_s
            else:
                self.value -= (1.0 - self.quantile) * self.step_s
            self.value = min(self.cap_s, max(self.floor_s, self.value))
        return self.value


def _all_threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def apply_priority(nice: int, cpu: int | None, realtime: int | None = None) -> list[str]:
    """Raise priority and pin to a CPU where the OS allows; returns what was done.

    Called before the bus is opened, so threads created later (zenoh's) inherit the
    policy: a callback thread holding the GIL then cannot be preempted by ordinary
    load while the tick thread waits for it.
    """
    done = []
    if realtime is not None:
        try:
            for tid in _all_threads():
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(realtime))
            done.append(f"SCHED_FIFO {realtime}")
        except (OSError, AttributeError) as exc:
            done.append(f"SCHED_FIFO refused ({getattr(exc, 'strerror', exc)})")
    if nice < 0:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
            done.append(f"nice {nice}")
        except OSError as exc:
            done.append(f"nice {nice} refused ({exc.strerror})")
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            done.append(f"pinned to CPU {cpu}")
        except OSError as exc:
            done.append(f"CPU {cpu} refused ({exc.strerror})")
    if reduce_timer_slack():
        done.append("timer slack 1 us")
    return done
