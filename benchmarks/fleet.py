"""How many actors can one learner keep up with?

For each fleet size N, runs ``rtmba run --actors N --rate HZ`` (N env+actor pairs in real
time, one learner, one planner, all real processes on one router) for ``--seconds``
after every actor has begun, and samples the services' metrics files once a second: the
experiences the actors have sent, the ones the learner has learned, and their difference,
the learner's backlog. The learner holds N actors when its backlog at the end of the window
is no more than ``--slack-s`` seconds of the fleet's experience and has not grown over the
window's second half by more than that either; ``--bisect K`` tries up to K sizes between
the largest that held and the smallest that did not. Prints one JSON object:

    {"max_actors_held": N, "by_actors": {"4": {"absorbed_per_s", "offered_per_s",
     "backlog_end", "backlog_growth", "held", "deadline_misses", "ticks", ...}, ...}, ...}

    python benchmarks/fleet.py --actors 1,4,16 --rate 10 --seconds 60
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO, child_env  # noqa: E402
from deploy.supervisor import instance_ids  # noqa: E402
from shared.metrics import metrics_file_name  # noqa: E402


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _sample(run_dir: Path, actors: list[str], learners: list[str]
            ) -> tuple[float, int, int, int] | None:
    """(time, sent by all actors, learned by the slowest learner shard, actors reporting)
    from the metrics files."""
    metrics = run_dir / "metrics"
    sent, reporting = 0, 0
    for actor in actors:
        values = _read(metrics / metrics_file_name("actor", actor))
        if "experiences_sent" in values:
            sent += int(values["experiences_sent"])
            reporting += 1
    learned = []
    for learner_id in learners:
        values = _read(metrics / metrics_file_name("learner", learner_id))
        if not values:
            return None
        learned.append(int(values.get("learned", 0)) - int(values.get("seed_experiences", 0)))
    return time.monotonic(), sent, min(learned), reporting


def measure(n: int, args: argparse.Namespace, root: Path) -> dict[str, Any]:
    run_dir = root / f"actors-{n}"
    actors = instance_ids("actor0", n)
    learners = instance_ids("learner0", args.learner_shards)
    cmd = [sys.executable, "-m", "rtmba", "run", "--env", args.env, "--agent", args.agent,
           "--actors", str(n), "--rate", str(args.rate), "--seed", "1", "--quiet",
           "--episodes", "1000000",  # the window ends the run, not an episode count
           "--learner-shards", str(args.learner_shards), "--run-dir", str(run_dir)]
    log = (root / f"actors-{n}.log").open("wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=child_env(),
                            cwd=REPO, start_new_session=True)
    samples: list[tuple[float, int, int, int]] = []
    started = time.monotonic()
    try:
        # The window opens once every actor is acting (start-up is not the learner's load).
        while time.monotonic() - started < args.startup_s and proc.poll() is None:
            s = _sample(run_dir, actors, learners)
            if s is not None and s[3] == n and s[1] > 0:
                break
            time.sleep(0.5)
        window_start = time.monotonic()
        while time.monotonic() - window_start < args.seconds and proc.poll() is None:
            s = _sample(run_dir, actors, learners)
            if s is not None:
                samples.append(s)
            time.sleep(1.0)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()
    final = _read(run_dir / "metrics.json")
    out: dict[str, Any] = {"actors": n, "samples": len(samples)}
    if len(samples) < 4:
        out["error"] = f"too few samples; see {root / f'actors-{n}.log'}"
        out["held"] = False
        return out
    (t0, sent0, learned0, _), (t1, sent1, learned1, _) = samples[0], samples[-1]
    mid = samples[len(samples) // 2]
    backlog_mid = mid[1] - mid[2]
    backlog_end = sent1 - learned1
    slack = args.slack_s * n * args.rate
    by_actor = final.get("actors") or {"actor0": final.get("actor", {})}
    misses = sum(int(a.get("deadline_misses", 0)) for a in by_actor.values())
    ticks = sum(int(a.get("ticks", 0)) for a in by_actor.values())
    out.update({
        "window_s": round(t1 - t0, 2),
        "offered_per_s": round((sent1 - sent0) / (t1 - t0), 2),
        "absorbed_per_s": round((learned1 - learned0) / (t1 - t0), 2),
        "backlog_end": backlog_end,
        "backlog_growth": backlog_end - backlog_mid,
        "slack_experiences": slack,
        "held": backlog_end <= slack and backlog_end - backlog_mid <= slack,
        "deadline_misses": misses,
        "ticks": ticks,
        "deadline_miss_rate": round(misses / ticks, 5) if ticks else None,
        "learner_update_ms": final.get("learner", {}).get("update_ms"),
        "peak_rss_mb": final.get("run", {}).get("peak_rss_mb"),
    })
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--actors", default="1,4,16", help="fleet sizes, comma-separated")
    p.add_argument("--env", default="taxi")
    p.add_argument("--agent", default="texplore")
    p.add_argument("--rate", type=float, default=10.0, help="each actor's control rate (Hz)")
    p.add_argument("--seconds", type=float, default=60.0, help="measured window per size")
    p.add_argument("--startup-s", type=float, default=120.0,
                   help="longest wait for every actor to start acting")
    p.add_argument("--slack-s", type=float, default=2.0,
                   help="backlog allowed, in seconds of the fleet's experience")
    p.add_argument("--learner-shards", type=int, default=1,
                   help="learner processes sharing the model's outputs (rtmba run's)")
    p.add_argument("--bisect", type=int, default=0, metavar="K",
                   help="up to K more sizes between the largest held and the smallest not")
    p.add_argument("--keep", action="store_true", help="keep the run directories")
    args = p.parse_args()
    try:
        sizes = sorted({int(x) for x in args.actors.split(",") if x.strip()})
    except ValueError:
        p.error(f"--actors {args.actors!r}: expected sizes like 1,4,16")
    if not sizes or min(sizes) < 1 or max(sizes) > 64:
        p.error("--actors: each size must be 1 to 64")
    root = Path(tempfile.mkdtemp(prefix="rtmba-fleet-"))
    results = {}
    try:
        for n in sizes:
            results[str(n)] = measure(n, args, root)
            print(json.dumps(results[str(n)]), file=sys.stderr, flush=True)
        for _ in range(args.bisect):
            held_sizes = [m for m in sizes if results[str(m)].get("held")]
            low = max(held_sizes, default=0)
            failed = [m for m in sizes if m > low and not results[str(m)].get("held")]
            if not failed or min(failed) - low <= 1:
                break
            n = (low + min(failed)) // 2
            sizes = sorted({*sizes, n})
            results[str(n)] = measure(n, args, root)
            print(json.dumps(results[str(n)]), file=sys.stderr, flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    held = [n for n in sizes if results[str(n)].get("held")]
    print(json.dumps({
        "env": args.env, "agent": args.agent, "rate_hz": args.rate,
        "learner_shards": args.learner_shards,
        "window_s": args.seconds, "slack_s": args.slack_s,
        "max_actors_held": max(held) if held else 0,
        "by_actors": results,
        "run_dirs": str(root) if args.keep else None,
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
