"""A root-parallel planner that hangs in a budgeted run: how many steps the actor still makes.

Runs ``rtmba run --env taxi --agent texplore --planner uct --planners 2 --rollouts 40``
(budgeted: each planner searches 20 of the 40 rollouts per step), freezes ``planner1``
with SIGSTOP after ``--before`` seconds (a hung process or a host cut off: alive to the
supervisor, silent on the bus), counts the actor's actions over the next ``--window``
seconds, then lets it go and stops the run.

Prints one JSON object: the actions before the freeze and within the window, the actor's
``budget_timeouts`` (steps that waited out ``actor.budget_timeout_s``, 5 s) and
``budget_of_planners_heard`` (steps that acted on the remaining planner's share).

    python benchmarks/root_parallel_fault.py
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO, child_env, wait_for_file  # noqa: E402


def _actor(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "metrics" / "actor.json"
    return json.loads(path.read_text()) if path.exists() else {}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--before", type=float, default=10.0, help="seconds before the freeze")
    p.add_argument("--window", type=float, default=30.0, help="seconds counted after it")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    if args.before <= 0 or args.window <= 0:
        p.error("--before and --window must be positive")
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        proc = subprocess.Popen(
            [sys.executable, "-m", "rtmba", "run", "--env", "taxi", "--agent", "texplore",
             "--planner", "uct", "--planners", "2", "--rollouts", "40", "--steps", "100000",
             "--seed", str(args.seed), "--quiet", "--run-dir", str(run_dir)],
            cwd=REPO, env=child_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)
        frozen = None
        try:
            if not wait_for_file(run_dir / "services.json", 60):
                raise SystemExit("the run did not start")
            time.sleep(args.before)
            services = json.loads((run_dir / "services.json").read_text())
            frozen = next(s["pid"] for s in services if s["name"] == "planner1")
            before = _actor(run_dir)
            os.kill(frozen, signal.SIGSTOP)
            time.sleep(args.window)
            after = _actor(run_dir)
        finally:
            if frozen is not None:
                os.kill(frozen, signal.SIGCONT)
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    print(json.dumps({
        "window_s": args.window,
        "actions_before_freeze": before.get("actions", 0),
        "actions_in_window": after.get("actions", 0) - before.get("actions", 0),
        "budget_timeouts": after.get("budget_timeouts", 0),
        "budget_of_planners_heard": after.get("budget_of_planners_heard", 0),
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
