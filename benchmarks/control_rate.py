"""Does the actor hold its rate while everything else is busy?

For each rate, runs a whole `rtmba run` (router, env, actor, learner, planner as real
processes) in real-time mode for a fixed number of actor ticks, with ``--hog`` extra
processes spinning on the same cores, and prints one JSON object keyed by rate:

    {"10": {"lateness_ms": {"p50", "p99", "max"}, "deadline_misses", "ticks",
            "actor_cpu_pct", "ticks_per_s", ...}, ...}

``actor_cpu_pct`` is the actor process's CPU time over the measured window, in percent of
one core. Lateness is wake-up time minus the tick's absolute deadline.

With ``--probe`` (the default) a zenoh-free single-threaded process ticks at the same rate
with the same clock code and priority over the same window (``benchmarks/clock_probe.py``);
``probe`` gives its figures; ``actor_stalls`` lists the actor's latest ticks that ended a
quarter period late or more, ``stalls_seen_by_probe`` how many of them the probe saw too
(its own wake-up that late at about the same moment): those are the machine's, not the
actor's; ``misses_not_seen_by_probe`` counts the actor's recorded misses the probe did not
share. ``steal_ms`` is the CPU time the hypervisor took from the machine over the window.

    python benchmarks/control_rate.py --rates 10,50,100 --ticks 10000 --hog 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import shutil
import sys
import tempfile
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.clock_probe import coincident, probe, steal_ms  # noqa: E402
from benchmarks.common import metrics, rtmba_run  # noqa: E402


def _probe_into(queue: multiprocessing.Queue, rate: float, seconds: float) -> None:
    queue.put(probe(rate, seconds))


def _spin(stop_at: float) -> None:
    x = 0
    while time.time() < stop_at:
        x += 1


def _ticks_written(run_dir: Path) -> tuple[float, float] | None:
    """(ticks, the time the actor wrote that count) from its metrics file."""
    try:
        m = json.loads((run_dir / "metrics" / "actor.json").read_text())
        return float(m["ticks"]), float(m["_written"])
    except (OSError, ValueError, KeyError):
        return None


def actor_pid(run_dir: Path) -> int | None:
    try:
        for s in json.loads((run_dir / "services.json").read_text()):
            if s["name"] == "actor":
                return int(s["pid"])
    except (OSError, ValueError):
        return None
    return None


def measure(rate: float, ticks: int, agent: str, env: str, hog: int, workdir: Path,
            extra: list[str], with_probe: bool = True) -> dict[str, object]:
    run_dir = workdir / f"rate{rate:g}"
    seconds = ticks / rate
    hogs = [multiprocessing.Process(target=_spin, args=(time.time() + seconds + 60,))
            for _ in range(hog)]
    for h in hogs:
        h.start()
    import threading

    cpu: dict[str, float] = {}
    probe_results: multiprocessing.Queue = multiprocessing.Queue()
    probe_proc = (multiprocessing.Process(target=_probe_into,
                                          args=(probe_results, rate, max(1.0, seconds - 4.0)))
                  if with_probe else None)

    def sample_cpu() -> None:
        # Measure the actor's CPU over the steady-state window only.
        while actor_pid(run_dir) is None or not (run_dir / "metrics" / "actor.json").exists():
            time.sleep(0.1)
        proc = psutil.Process(actor_pid(run_dir))
        time.sleep(2.0)
        if probe_proc is not None:
            probe_proc.start()
        t0, c0, s0 = time.monotonic(), sum(proc.cpu_times()[:2]), steal_ms()
        k0 = _ticks_written(run_dir)
        time.sleep(max(1.0, seconds - 4.0))
        t1, c1, s1 = time.monotonic(), sum(proc.cpu_times()[:2]), steal_ms()
        k1 = _ticks_written(run_dir)
        cpu["pct"] = 100.0 * (c1 - c0) / (t1 - t0)
        if k0 and k1 and k1[1] > k0[1]:
            cpu["ticks_per_s"] = (k1[0] - k0[0]) / (k1[1] - k0[1])
        if s0 is not None and s1 is not None:
            cpu["steal_ms"] = s1 - s0

    sampler = threading.Thread(target=sample_cpu, daemon=True)
    sampler.start()
    try:
        rtmba_run(["--env", env, "--agent", agent, "--rate", f"{rate:g}", "--episodes",
                   "1000000", "--run-dir", str(run_dir), "--quiet", *extra],
                  workdir / f"rate{rate:g}.log", stop_after_s=seconds + 3.0)
    finally:
        for h in hogs:
            h.terminate()
            h.join()
    sampler.join(timeout=5)
    probe_result = None
    if probe_proc is not None and probe_proc.pid is not None:
        probe_result = probe_results.get(timeout=30)
        probe_proc.join()
    m = metrics(run_dir)
    actor = m["actor"]
    wall = m["run"]["wall_s"]
    extra_figures: dict[str, object] = {}
    if probe_result is not None:
        recorded = actor.get("recent_stalls", [])
        period_ms = 1e3 / rate
        missed = [m for m in recorded if m["late_ms"] + m["work_ms"] >= period_ms]
        extra_figures = {
            "probe": {"stalls": len(probe_result["stalls"]),
                      **{k: probe_result[k] for k in ("lateness_ms", "deadline_misses", "ticks")}},
            "actor_stalls": recorded,
            "stalls_seen_by_probe": coincident(recorded, probe_result["stalls"], 2.0 / rate),
            # Of the actor's recorded misses, those the zenoh-free probe did not share.
            "misses_not_seen_by_probe": len(missed) - coincident(
                missed, probe_result["stalls"], 2.0 / rate),
        }
    return {
        "lateness_ms": {k: actor["lateness_ms"][k] for k in ("p50", "p99", "max")},
        "deadline_misses": actor["deadline_misses"],
        "ticks": actor["ticks"],
        "actor_cpu_pct": round(cpu.get("pct", float("nan")), 2),
        "steal_ms": cpu.get("steal_ms"),  # CPU time the hypervisor took, both CPUs
        # Over the steady window, from the actor's own reports (its ticks and their times).
        "ticks_per_s": round(cpu.get("ticks_per_s", actor["ticks"] / max(wall - 1.0, 1e-9)),
                             2),
        "tick_work_ms_p99": actor.get("tick_work_ms", {}).get("p99"),
        "fallback_actions": actor["fallback_actions"],
        "policy_age_ms_p50": actor.get("policy_age_ms", {}).get("p50"),
        "experiences": m["experiences"],
        "hog_processes": hog,
        "agent": agent,
        "env": env,
        **extra_figures,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", default="10,50,100")
    parser.add_argument("--ticks", type=int, default=10_000, help="ticks per rate")
    parser.add_argument("--max-seconds", type=float, default=120.0,
                        help="cap on each rate's duration (ticks shrink to fit)")
    parser.add_argument("--agent", default="rmax")
    parser.add_argument("--env", default="taxi")
    parser.add_argument("--hog", type=int, default=2, help="CPU-spinning processes")
    parser.add_argument("--keep", help="keep the run directories here")
    parser.add_argument("--no-probe", action="store_true",
                        help="no zenoh-free clock probe beside the actor")
    args, extra = parser.parse_known_args()
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="rtmba-rate-"))
    workdir.mkdir(parents=True, exist_ok=True)
    out = {}
    try:
        for text in args.rates.split(","):
            rate = float(text)
            ticks = int(min(args.ticks, rate * args.max_seconds))
            out[f"{rate:g}"] = measure(rate, ticks, args.agent, args.env, args.hog, workdir,
                                       extra, with_probe=not args.no_probe)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
