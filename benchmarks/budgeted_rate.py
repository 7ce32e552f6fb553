"""Budgeted steps per second, on the bus and in one process, through ``rtmba run``.

Each agent runs the same budgeted configuration twice, ``rtmba run`` (five processes over
zenoh on loopback) and ``rtmba run --local``, with the same seed. The rate is the steps of
the episodes divided by the time the env spent in them (``episodes.csv``'s ``wall_s``), so
start-up and numba compilation are left out. Prints one JSON object: per agent the steps,
both rates, their ratio, and whether the two runs' episodes were identical (they must be).

    python benchmarks/budgeted_rate.py --agents rmax,texplore --episodes 10 --rollouts 100
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def episodes(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "episodes.csv").open() as fh:
        return [r for r in csv.DictReader(fh) if r.get("total_steps")]


def measure(agent: str, args: argparse.Namespace, root: Path) -> dict:
    out: dict = {}
    rows = {}
    for mode in ("bus", "local"):
        run_dir = root / f"{agent}-{mode}"
        cmd = [sys.executable, "-m", "rtmba", "run", "--env", args.env, "--agent", agent,
               "--episodes", str(args.episodes), "--rollouts", str(args.rollouts),
               "--max-steps", str(args.max_steps), "--seed", str(args.seed), "--quiet",
               "--run-dir", str(run_dir), *(["--local"] if mode == "local" else []),
               *args.run_arg]
        subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        rows[mode] = episodes(run_dir)
        steps = sum(int(r["steps"]) for r in rows[mode])
        seconds = sum(float(r["wall_s"]) for r in rows[mode])
        out[f"{mode}_steps_per_s"] = round(steps / seconds, 1) if seconds > 0 else None
        out["steps"] = steps
    out["local_over_bus"] = round(out["local_steps_per_s"] / out["bus_steps_per_s"], 2)
    out["identical"] = [(r["reward"], r["steps"]) for r in rows["bus"]] == \
        [(r["reward"], r["steps"]) for r in rows["local"]]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default="rmax,texplore")
    p.add_argument("--env", default="taxi")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--max-steps", type=int, default=300)
    p.add_argument("--rollouts", type=int, default=100)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--run-arg", action="append", default=[], metavar="ARG",
                   help="extra rtmba run argument for both runs (repeatable)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        result = {"env": args.env, "rollouts": args.rollouts, "episodes": args.episodes,
                  "max_steps": args.max_steps, "seed": args.seed,
                  "agents": {a: measure(a, args, Path(tmp)) for a in args.agents.split(",")}}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
