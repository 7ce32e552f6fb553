"""Does the actor hold its rate while everything else is busy?

For each rate, runs a whole `rtmba run` (router, env, actor, learner, planner as real
processes) in real-time mode for a fixed number of actor ticks, with ``--hog`` extra
processes spinning on the same cores, and prints one JSON object keyed by rate:

    {"10": {"lateness_ms": {"p50", "p99", "max"}, "deadline_misses", "ticks",
            "actor_cpu_pct", "ticks_per_s", ...}, ...}

``actor_cpu_pct`` is the actor process's CPU time over the measured window, in percent of
one core. Lateness is wake-up time minus the tick's absolute deadline.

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

from benchmarks.common import metrics, rtmba_run  # noqa: E402


def _spin(stop_at: float) -> None:
    x = 0
    while time.time() < stop_at:
        x += 1


def actor_pid(run_dir: Path) -> int | None:
    try:
        for s in json.loads((run_dir / "services.json").read_text()):
            if s["name"] == "actor":
                return int(s["pid"])
    except (OSError, ValueError):
        return None
    return None


def measure(rate: float, ticks: int, agent: str, env: str, hog: int, workdir: Path,
            extra: list[str]) -> dict[str, object]:
    run_dir = workdir / f"rate{rate:g}"
    seconds = ticks / rate
    hogs = [multiprocessing.Process(target=_spin, args=(time.time() + seconds + 60,))
            for _ in range(hog)]
    for h in hogs:
        h.start()
    import threading

    cpu: dict[str, float] = {}

    def sample_cpu() -> None:
        # Measure the actor's CPU over the steady-state window only.
        while actor_pid(run_dir) is None or not (run_dir / "metrics" / "actor.json").exists():
            time.sleep(0.1)
        proc = psutil.Process(actor_pid(run_dir))
        time.sleep(2.0)
        t0, c0 = time.monotonic(), sum(proc.cpu_times()[:2])
        time.sleep(max(1.0, seconds - 4.0))
        t1, c1 = time.monotonic(), sum(proc.cpu_times()[:2])
        cpu["pct"] = 100.0 * (c1 - c0) / (t1 - t0)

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
    m = metrics(run_dir)
    actor = m["actor"]
    wall = m["run"]["wall_s"]
    return {
        "lateness_ms": {k: actor["lateness_ms"][k] for k in ("p50", "p99", "max")},
        "deadline_misses": actor["deadline_misses"],
        "ticks": actor["ticks"],
        "actor_cpu_pct": round(cpu.get("pct", float("nan")), 2),
        "ticks_per_s": round(actor["ticks"] / max(wall - 1.0, 1e-9), 2),
        "tick_work_ms_p99": actor.get("tick_work_ms", {}).get("p99"),
        "fallback_actions": actor["fallback_actions"],
        "policy_age_ms_p50": actor.get("policy_age_ms", {}).get("p50"),
        "experiences": m["experiences"],
        "hog_processes": hog,
        "agent": agent,
        "env": env,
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
    args, extra = parser.parse_known_args()
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="rtmba-rate-"))
    workdir.mkdir(parents=True, exist_ok=True)
    out = {}
    try:
        for text in args.rates.split(","):
            rate = float(text)
            ticks = int(min(args.ticks, rate * args.max_seconds))
            out[f"{rate:g}"] = measure(rate, ticks, args.agent, args.env, args.hog, workdir,
                                       extra)
    finally:
        if not args.keep:
            shutil.rmtree(workdir, ignore_errors=True)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
