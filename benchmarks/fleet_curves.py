"""Does a fleet learn as one actor does, per experience, in less wall time?

Runs ``rtmba run --env ENV --agent AGENT --steps STEPS --actors N`` (real time at the
default 10 Hz per actor, so N actors make N times the experience per second; or budgeted
with ``--rollouts K``, as fast as the machine goes) for each N and seed, or reads the runs
already in ``--out``, and compares the learning curves against the fleet's total
experience: the reward of the episodes finished within each window of ``--window``
experiences (episodes.csv's ``total_steps`` counts the whole fleet's), and the cumulative
reward at each window's end. Writes ``OUT/fleet_curves.csv`` and
``OUT/fleet_curves.png`` and prints one JSON object: per N the wall time per seed and its
mean, the ratio to one actor's, and the mean cumulative reward at each window.

    python benchmarks/fleet_curves.py --actors 1,4 --seeds 1,2,3 --steps 3000 --out runs/fleet
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import rtmba_run  # noqa: E402


def curve(run_dir: Path, steps: int, window: int) -> tuple[list[float], list[float]]:
    """Reward per window of experience and the cumulative reward at each window's end."""
    with (run_dir / "episodes.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("total_steps")]
    per_window = [0.0] * (steps // window)
    for r in rows:
        end = int(r["total_steps"])
        if end <= steps:
            per_window[min((end - 1) // window, len(per_window) - 1)] += float(r["reward"])
    cumulative, total = [], 0.0
    for w in per_window:
        total += w
        cumulative.append(total)
    return per_window, cumulative


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--actors", default="1,4")
    p.add_argument("--seeds", default="1,2,3")
    p.add_argument("--env", default="taxi")
    p.add_argument("--agent", default="texplore")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--window", type=int, default=500)
    p.add_argument("--rollouts", type=int, default=None,
                   help="budgeted mode with K rollouts (default: real time at 10 Hz)")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    sizes = [int(x) for x in args.actors.split(",")]
    seeds = [int(x) for x in args.seeds.split(",")]
    if args.window < 1 or args.steps < args.window:
        p.error("--window must be 1 to --steps")
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    cumulatives_by_size: dict[int, list[list[float]]] = {}
    lines = []
    for n in sizes:
        walls, cumulatives = [], []
        for seed in seeds:
            run_dir = args.out / f"n{n}-s{seed}"
            if not (run_dir / "metrics.json").exists():
                code = rtmba_run(["--env", args.env, "--agent", args.agent, "--steps",
                                  str(args.steps), "--seed", str(seed), "--actors", str(n),
                                  "--quiet", "--run-dir", str(run_dir),
                                  *(["--rollouts", str(args.rollouts)] if args.rollouts
                                    else [])],
                                 args.out / f"n{n}-s{seed}.log")
                if code != 0:
                    print(f"rtmba run failed for N={n} seed {seed}; see "
                          f"{args.out / f'n{n}-s{seed}.log'}", file=sys.stderr)
                    return 1
            metrics = json.loads((run_dir / "metrics.json").read_text())
            walls.append(float(metrics["run"]["wall_s"]))
            per_window, cumulative = curve(run_dir, args.steps, args.window)
            cumulatives.append(cumulative)
            for i, (w, c) in enumerate(zip(per_window, cumulative, strict=True)):
                lines.append([n, seed, (i + 1) * args.window, w, c])
        cumulatives_by_size[n] = cumulatives
        mean_cum = [statistics.fmean(c[i] for c in cumulatives)
                    for i in range(len(cumulatives[0]))]
        results[str(n)] = {"wall_s": walls, "mean_wall_s": round(statistics.fmean(walls), 1),
                           "cumulative_reward": [round(x, 1) for x in mean_cum],
                           "final_cumulative_per_seed": [round(c[-1], 1) for c in cumulatives]}
    base = results[str(sizes[0])]["mean_wall_s"]
    for r in results.values():
        r["wall_ratio"] = round(r["mean_wall_s"] / base, 3)
    _compare(results, sizes, cumulatives_by_size)
    with (args.out / "fleet_curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["actors", "seed", "experiences", "window_reward", "cumulative_reward"])
        w.writerows(lines)
    _plot(args, sizes, results)
    print(json.dumps({"env": args.env, "agent": args.agent, "steps": args.steps,
                      "mode": f"budgeted K {args.rollouts}" if args.rollouts else "10 Hz",
                      "window": args.window, "seeds": seeds, "by_actors": results}, indent=2))
    return 0


def _compare(results: dict[str, Any], sizes: list[int],
             cumulatives: dict[int, list[list[float]]]) -> None:
    """Each fleet against the first size, window by window: the difference of the mean
    cumulative rewards and Welch's t-test over seeds (``p_vs_first``; needs 2 seeds each)."""
    from scipy.stats import ttest_ind

    first = cumulatives[sizes[0]]
    for n in sizes[1:]:
        other = cumulatives[n]
        diffs, ps = [], []
        for i in range(len(first[0])):
            a, b = [c[i] for c in first], [c[i] for c in other]
            diffs.append(round(statistics.fmean(b) - statistics.fmean(a), 1))
            ps.append(round(float(ttest_ind(b, a, equal_var=False).pvalue), 3)
                      if len(a) > 1 and len(b) > 1 else None)
        results[str(n)]["difference_vs_first"] = diffs
        results[str(n)]["p_vs_first"] = ps


def _plot(args: argparse.Namespace, sizes: list[int], results: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    xs = [(i + 1) * args.window for i in range(args.steps // args.window)]
    for n in sizes:
        r = results[str(n)]
        ax.plot(xs, r["cumulative_reward"], marker="o",
                label=f"{n} actor{'s' if n > 1 else ''} ({r['mean_wall_s']:.0f} s)")
    ax.set_xlabel("experiences, whole fleet")
    ax.set_ylabel("cumulative reward (mean over seeds)")
    ax.set_title(f"{args.agent} on {args.env}: a fleet against one actor")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fleet_curves.png", dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
