"""Learning curves of R-Max (or TEXPLORE) on gymnasium envs through the adapter and the
whole system (``rtmba run --env gym:<ID>``: router + four service processes).

Per env it prints, in one JSON object, the episodes and environment steps used, the wall
time, the mean return of the first and last ``--window`` episodes and of each tenth of the
run; it writes ``<out>/gym_curves.csv`` (env, episode, reward, steps, terminal,
total_steps) and ``<out>/gym_curves.png`` (return against environment steps).

    python benchmarks/gym_curves.py --out runs/bench-gym
    python benchmarks/gym_curves.py --envs Taxi-v4 --episodes 40

Settings per env (``SETTINGS``): Taxi-v4's observation decoded into its four variables
(deterministic, so R-Max's known count m = 1); MountainCar-v0 in 15 x 15 bins (binning makes
it non-Markov, so m = 40 averages over the aliased states); CartPole-v1 with ranges for its
unbounded velocities (and the angle and position narrowed to where episodes live), 6 bins
per dimension, m = 5. gymnasium's own time limits (Taxi and MountainCar 200 steps,
CartPole 500) end episodes as non-terminal truncations, under the run's 1000-step cap.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import episodes, metrics, rtmba_run  # noqa: E402

SETTINGS: dict[str, dict[str, Any]] = {
    "Taxi-v4": {"flags": ["--decode", "taxi"], "known_count": 1, "episodes": 60},
    "MountainCar-v0": {"flags": ["--bins", "15"], "known_count": 40, "episodes": 250},
    "CartPole-v1": {
        "flags": ["--range", "cart_position=-2.4,2.4", "--range", "cart_velocity=-2,2",
                  "--range", "pole_angle=-0.21,0.21", "--range", "pole_angular_velocity=-2.5,2.5",
                  "--bins", "6"],
        "known_count": 5, "episodes": 150,
    },
}


def mean(values: list[float]) -> float | None:
    return round(sum(values) / len(values), 1) if values else None


def tenths(rewards: list[float]) -> list[float | None]:
    n = len(rewards)
    return [mean(rewards[i * n // 10:(i + 1) * n // 10]) for i in range(10)] if n >= 10 else []


def plot(curves: dict[str, list[dict[str, str]]], agent: str, path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, len(curves), figsize=(5.2 * len(curves), 4.2), squeeze=False)
    for ax, (env_id, rows) in zip(axes[0], curves.items(), strict=True):
        x = [int(r["total_steps"]) for r in rows]
        y = [float(r["reward"]) for r in rows]
        k = max(1, min(10, len(y) // 5))
        smooth = [sum(y[max(0, i - k + 1):i + 1]) / len(y[max(0, i - k + 1):i + 1])
                  for i in range(len(y))]
        ax.plot(x, y, ".", alpha=0.35, markersize=3, label="episode return")
        ax.plot(x, smooth, "-", linewidth=2, label=f"mean of last {k}")
        ax.set_title(f"{env_id}: {len(rows)} episodes, {x[-1] if x else 0} steps")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("return")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"rtmba {agent} on gymnasium envs through the adapter (rtmba run, budgeted)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(SETTINGS),
                        help=f"comma-separated, from {', '.join(SETTINGS)}")
    parser.add_argument("--agent", choices=["rmax", "texplore"], default="rmax")
    parser.add_argument("--episodes", type=int, help="episodes per env (default: per env)")
    parser.add_argument("--rollouts", type=int, default=1, help="budgeted mode K")
    parser.add_argument("--max-steps", type=int, default=1000, help="the run's step cap")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--window", type=int, default=10, help="episodes in early/late means")
    parser.add_argument("--out", default="runs/bench-gym")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"agent": args.agent, "rollouts": args.rollouts,
                              "max_steps": args.max_steps, "seed": args.seed, "envs": {}}
    curves: dict[str, list[dict[str, str]]] = {}
    for env_id in [e.strip() for e in args.envs.split(",") if e.strip()]:
        if env_id not in SETTINGS:
            print(f"unknown env {env_id}; choose from {', '.join(SETTINGS)}", file=sys.stderr)
            return 2
        s = SETTINGS[env_id]
        n_episodes = args.episodes or s["episodes"]
        config = out / f"{env_id}.toml"
        config.write_text(f"[learner.options]\nknown_count = {s['known_count']}\n")
        run_dir = out / env_id
        cmd = ["--config", str(config), "--env", f"gym:{env_id}", *s["flags"],
               "--agent", args.agent, "--episodes", str(n_episodes),
               "--rollouts", str(args.rollouts), "--max-steps", str(args.max_steps),
               "--seed", str(args.seed), "--run-dir", str(run_dir), "--quiet"]
        code = rtmba_run(cmd, out / f"{env_id}.log")
        if code != 0:
            print(f"{env_id}: rtmba run exited {code}; see {out / (env_id + '.log')}",
                  file=sys.stderr)
            return 1
        rows = [r for r in episodes(run_dir) if r.get("total_steps")]
        curves[env_id] = rows
        rewards = [float(r["reward"]) for r in rows]
        m = metrics(run_dir)
        w = args.window
        result["envs"][env_id] = {
            "command": "rtmba run " + " ".join(c.replace(str(out), "OUT") for c in cmd),
            "known_count": s["known_count"] if args.agent == "rmax" else None,
            "episodes": len(rows),
            "steps": int(rows[-1]["total_steps"]) if rows else 0,
            "wall_s": m["run"]["wall_s"],
            f"mean_first_{w}": mean(rewards[:w]),
            f"mean_last_{w}": mean(rewards[-w:]),
            "mean_by_tenth": tenths(rewards),
            "best": max(rewards) if rewards else None,
            "terminal_episodes": sum(r["terminal"] == "1" for r in rows),
            "experiences": m["experiences"],
        }
    with (out / "gym_curves.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["env", "episode", "reward", "steps", "terminal", "total_steps"])
        for env_id, rows in curves.items():
            writer.writerows([env_id, r["episode"], r["reward"], r["steps"], r["terminal"],
                              r["total_steps"]] for r in rows)
    result["csv"] = str(out / "gym_curves.csv")
    if plot(curves, args.agent, out / "gym_curves.png"):
        result["png"] = str(out / "gym_curves.png")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
