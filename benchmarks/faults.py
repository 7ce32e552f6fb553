"""Fault scenarios on a live run, each with its figures, as one JSON object.

Scenarios: ``kill9-<service>`` for learner, planner, env, router, actor (SIGKILL one
episode into the run), and ``stall-learner`` (SIGSTOP for ``--stall`` seconds, then
SIGCONT). Each runs R-Max on Taxi at ``--rate`` Hz in real-time mode with a 40-step cap
and reports: restarts, the actor's deadline misses and lateness, experiences the env
completed / the actor logged / the learner learned (no loss means all equal), and for a
planner restart the time from its process start to its first policy.

    python benchmarks/faults.py --scenarios all
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO, child_env, metrics  # noqa: E402

SCENARIOS = ["kill9-learner", "kill9-planner", "kill9-env", "kill9-router", "kill9-actor",
             "stall-learner"]


def _episodes(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "episodes.csv"
    if not path.exists():
        return []
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _pids(run_dir: Path) -> dict[str, int]:
    return {s["name"]: s["pid"] for s in json.loads((run_dir / "services.json").read_text())}


def scenario(name: str, workdir: Path, rate: float, episodes: int, stall_s: float) -> dict:
    run_dir = workdir / name
    log = (workdir / f"{name}.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "rtmba", "run", "--env", "taxi", "--agent", "rmax",
         "--episodes", str(episodes), "--max-steps", "40", "--rate", f"{rate:g}", "--seed", "4",
         "--run-dir", str(run_dir), "--timeout", "600", "--quiet"],
        stdout=log, stderr=subprocess.STDOUT, env=child_env(), cwd=REPO, start_new_session=True)
    try:
        while len(_episodes(run_dir)) < 1:
            if proc.poll() is not None:
                raise RuntimeError(f"{name}: run exited early; see {workdir / name}.log")
            time.sleep(0.1)
        kind, victim = name.split("-", 1)
        pid = _pids(run_dir)[victim]
        hit_at = time.monotonic()
        if kind == "kill9":
            os.kill(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(stall_s)
            os.kill(pid, signal.SIGCONT)
        code = proc.wait(timeout=900)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()
    m = metrics(run_dir)
    actor = m["actor"]
    out = {
        "exit_code": code,
        "restarts": m["services"][victim]["restarts"],
        "deadline_misses": actor["deadline_misses"],
        "ticks": actor["ticks"],
        "lateness_ms": {k: actor["lateness_ms"][k] for k in ("p50", "p99", "max")},
        "fallback_actions": actor["fallback_actions"],
        "env_transitions": sum(int(r["steps"]) for r in _episodes(run_dir)),
        "actor_logged": actor.get("experience_log_size"),
        "learner_learned": m["experiences"]["learned"],
        "gap_recovered": m["learner"].get("gap_recovered", 0),
        "seconds_after_fault": round(time.monotonic() - hit_at, 1),
    }
    out["no_loss"] = out["actor_logged"] == out["learner_learned"] and (
        victim == "env" or out["env_transitions"] == out["learner_learned"])
    if victim == "planner":
        out["planner_first_policy_s"] = m["planner"].get("first_policy_s")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="all", help=f"comma list of {SCENARIOS} or all")
    parser.add_argument("--rate", type=float, default=20.0)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--stall", type=float, default=30.0)
    args = parser.parse_args()
    names = SCENARIOS if args.scenarios == "all" else args.scenarios.split(",")
    unknown = set(names) - set(SCENARIOS)
    if unknown:
        parser.error(f"unknown scenarios {sorted(unknown)}; choose from {SCENARIOS}")
    workdir = Path(tempfile.mkdtemp(prefix="rtmba-faults-"))
    episodes = {n: (args.episodes * 5 if n.startswith("stall") else args.episodes) for n in names}
    result = {n: scenario(n, workdir, args.rate, episodes[n], args.stall) for n in names}
    print(json.dumps(result, indent=2))
    return 0 if all(r["exit_code"] == 0 and r["no_loss"] for r in result.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
