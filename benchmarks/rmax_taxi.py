"""R-Max on stochastic Taxi through the whole system, several seeds, beside the reference.

Prints one JSON object: per seed and on average, the mean reward of the episode windows
1-20, 21-40, 41-60, 61-100, 101-200 (the reference's windows), and writes
``<out>/rmax_taxi.csv`` (seed, episode, reward, steps) and ``<out>/rmax_taxi.png``.

    python benchmarks/rmax_taxi.py --seeds 1,2,3 --episodes 200 --out runs/bench-rmax
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import episodes, metrics, rtmba_run  # noqa: E402

REFERENCE = {"1-20": -1411, "21-40": -517, "41-60": -310, "61-100": -69, "101-200": 4.4}
WINDOWS = [(1, 20), (21, 40), (41, 60), (61, 100), (101, 200)]


def window_means(rewards: list[float]) -> dict[str, float]:
    out = {}
    for first, last in WINDOWS:
        chunk = rewards[first - 1:last]
        if len(chunk) == last - first + 1:
            out[f"{first}-{last}"] = round(sum(chunk) / len(chunk), 1)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--rollouts", type=int, default=1)
    parser.add_argument("--out", default="runs/bench-rmax-taxi")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    result: dict[str, object] = {"reference": REFERENCE, "seeds": {}}
    curves: dict[int, list[float]] = {}
    for seed in seeds:
        run_dir = out / f"seed{seed}"
        code = rtmba_run(["--env", "taxi", "--agent", "rmax", "--episodes", str(args.episodes),
                          "--rollouts", str(args.rollouts), "--seed", str(seed),
                          "--run-dir", str(run_dir), "--quiet"], out / f"seed{seed}.log")
        if code != 0:
            print(f"seed {seed}: rtmba run exited {code}; see {out}/seed{seed}.log",
                  file=sys.stderr)
            return 1
        rewards = [float(r["reward"]) for r in episodes(run_dir)]
        curves[seed] = rewards
        m = metrics(run_dir)
        result["seeds"][str(seed)] = {  # type: ignore[index]
            "windows": window_means(rewards), "wall_s": m["run"]["wall_s"],
            "steps": sum(int(r["steps"]) for r in episodes(run_dir)),
            "peak_rss_mb": m["run"]["peak_rss_mb"],
        }
    per_seed = [v["windows"] for v in result["seeds"].values()]  # type: ignore[union-attr]
    result["mean"] = {k: round(sum(w[k] for w in per_seed) / len(per_seed), 1)
                      for k in per_seed[0]}
    with (out / "rmax_taxi.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["seed", "episode", "reward"])
        for seed, rewards in curves.items():
            writer.writerows([seed, i + 1, r] for i, r in enumerate(rewards))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        for seed, rewards in curves.items():
            ax.plot(range(1, len(rewards) + 1), rewards, alpha=0.6, label=f"rtmba rmax seed {seed}")
        centers = [(a + b) / 2 for a, b in WINDOWS]
        ax.plot(centers, list(REFERENCE.values()), "ko--", label="reference (window means)")
        ax.set_xlabel("episode")
        ax.set_ylabel("return")
        ax.set_ylim(-3000, 50)
        ax.set_title("R-Max on stochastic Taxi")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "rmax_taxi.png", dpi=100)
        result["plot"] = str(out / "rmax_taxi.png")
    except ImportError:
        pass
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
