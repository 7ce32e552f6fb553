"""Cumulative reward over the first L steps of runs, exactly, from the actors' logs.

episodes.csv has per-episode returns only; the actor's experience log has every step's
reward, so a run stopped mid-episode (e.g. a real-time run cut at a wall-time budget)
still gives its exact figure. Prints one JSON object per run directory.

    python benchmarks/lifetime_reward.py runs/texplore-ee-10hz-seed1 --steps 6000
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.experience_log import ExperienceLog  # noqa: E402


def lifetime(run_dir: Path, steps: int) -> dict[str, object]:
    logs = sorted((run_dir / "state").glob("actor-*/experiences.log"))
    if not logs:
        raise SystemExit(f"{run_dir}: no actor experience log under state/")
    log = ExperienceLog(logs[0], memory=100)
    records = log.range(0, steps - 1, limit=steps)
    log.close()
    rewards = [float(r["r"]) for r in records]
    half = len(rewards) // 2
    return {
        "run": str(run_dir), "steps": len(rewards),
        "cumulative_reward": round(sum(rewards), 2),
        "first_half": round(sum(rewards[:half]), 2),
        "second_half": round(sum(rewards[half:]), 2),
        "deliveries_or_goals": sum(1 for r in records if r["terminal"]),
        "complete": len(rewards) == steps,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--steps", type=int, default=6000, help="the lifetime L")
    args = parser.parse_args()
    print(json.dumps([lifetime(d, args.steps) for d in args.run_dirs], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
