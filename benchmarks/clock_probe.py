"""What this machine itself does to a periodic real-time thread, with nothing else in it.

A single-threaded process (no bus, no other threads, so no lock to wait for) that
sleeps to absolute deadlines with the actor's own clock code and priority, and records
how late each wake-up was. Run beside the actor over the same window, it separates the
stalls the actor causes itself from the ones the operating system or the hypervisor
imposes on every process: a miss seen by both at the same moment is the machine's.

    python benchmarks/clock_probe.py --rate 100 --seconds 100
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.actor.clock import SpinMargin, apply_priority, sleep_until  # noqa: E402
from shared.metrics import Histogram  # noqa: E402


def probe(rate: float, seconds: float, nice: int = -5, realtime: int | None = 50,
          spin_us: float = 200.0) -> dict[str, object]:
    """Tick at ``rate`` for ``seconds``; lateness figures and the misses' wall times."""
    priority = apply_priority(nice, None, realtime)
    period = 1.0 / rate
    margin = SpinMargin(spin_us * 1e-6)
    spin = margin.value
    lateness = Histogram()
    stalls: list[dict[str, float]] = []  # wake-ups a quarter period late or more
    misses = 0
    start = time.monotonic()
    ticks = int(seconds * rate)
    tick = 0
    while tick < ticks:
        tick += 1
        deadline = start + tick * period
        spin = margin.update(sleep_until(deadline, spin))
        late = time.monotonic() - deadline
        lateness.add(late * 1e3)
        if late >= period / 4 and len(stalls) < 1000:
            stalls.append({"t": round(time.time() - late, 4), "late_ms": round(late * 1e3, 3)})
        if late >= period:
            misses += 1
            tick += int(late // period)
    summary = lateness.summary()
    return {
        "lateness_ms": {k: summary[k] for k in ("p50", "p99", "max")},
        "deadline_misses": misses,
        "ticks": ticks,
        "stalls": stalls,
        "priority": priority,
    }


def coincident(actor_stalls: list[dict[str, float]], probe_stalls: list[dict[str, float]],
               window_s: float) -> int:
    """How many of the actor's stalls the probe also saw: a probe stall whose deadline lies
    within ``window_s`` plus the actor stall's own lateness of the actor's deadline."""
    times = [m["t"] for m in probe_stalls]
    return sum(any(abs(m["t"] - t) <= window_s + m["late_ms"] / 1e3 for t in times)
               for m in actor_stalls)


def steal_ms() -> float | None:
    """CPU time the hypervisor took from this machine's CPUs so far (all CPUs, ms)."""
    try:
        fields = open("/proc/stat").readline().split()
    except OSError:
        return None
    if fields[0] != "cpu" or len(fields) < 9:
        return None
    return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=100.0, help="ticks per second")
    parser.add_argument("--seconds", type=float, default=100.0, help="how long to tick")
    parser.add_argument("--realtime", type=int, default=50,
                        help="SCHED_FIFO priority where allowed (0: none)")
    args = parser.parse_args()
    if args.rate <= 0 or args.seconds <= 0:
        parser.error("--rate and --seconds must be positive")
    result = probe(args.rate, args.seconds, realtime=args.realtime or None)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
