"""Does a fleet learn as one actor does, per experience, in less wall time?

Runs ``rtmba run --env ENV --agent AGENT --steps STEPS --actors N`` (real time at the
default 10 Hz per actor, so N actors make N times the experience per second; or budgeted
with ``--rollouts K``, as fast as the machine goes) for each N and seed, or reads the runs
already in ``--out``, and compares the learning curves against the fleet's total
experience: the reward of the episodes finished within each window of ``--window``
experiences (episodes.csv's ``total_steps`` counts the whole fleet's), and the cumulative
reward at each window's end. Writes ``OUT/fleet_curves.csv`` and
``OUT/fleet_curves.png`` (both curves) and prints one JSON object: per N the wall time per
seed and its mean, the ratio to one actor's, the mean reward of each window and the mean
cumulative reward at each window's end, and against the first N both curves' differences
with Welch's t-test over seeds and ``level_from``, the experiences from which on no window
is significantly below the first N's. ``--from-csv`` recomputes all but the wall times from
an earlier run's CSV.

    python benchmarks/fleet_curves.py --actors 1,4 --seeds 1,2,3 --steps 3000 --out runs/fleet
    python benchmarks/fleet_curves.py --from-csv runs/fleet/fleet_curves.csv --out runs/again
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
    p.add_argument("--from-csv", type=Path, default=None, metavar="CSV",
                   help="compare the curves of an earlier fleet_curves.csv instead of running "
                        "(its sizes, seeds, windows; no wall times)")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    if args.window < 1 or args.steps < args.window:
        p.error("--window must be 1 to --steps")
    args.out.mkdir(parents=True, exist_ok=True)
    if args.from_csv is not None:
        if not args.from_csv.is_file():
            p.error(f"--from-csv {args.from_csv}: no such file")
        curves, walls = _read_csv(args.from_csv), {}
        first = next(iter(next(iter(curves.values())).values()))
        args.window, args.steps = int(first[0][0]), int(first[-1][0])
    else:
        sizes = [int(x) for x in args.actors.split(",")]
        seeds = [int(x) for x in args.seeds.split(",")]
        ran = _run_all(args, sizes, seeds)
        if ran is None:
            return 1
        curves, walls = ran
    sizes = list(curves)
    seeds = sorted({seed for by_seed in curves.values() for seed in by_seed})
    results: dict[str, Any] = {}
    for n in sizes:
        per_seed = list(curves[n].values())
        r: dict[str, Any] = {
            "window_reward": [round(statistics.fmean(c[i][1] for c in per_seed), 1)
                              for i in range(len(per_seed[0]))],
            "cumulative_reward": [round(statistics.fmean(c[i][2] for c in per_seed), 1)
                                  for i in range(len(per_seed[0]))],
            "final_cumulative_per_seed": [round(c[-1][2], 1) for c in per_seed]}
        if n in walls:
            r["wall_s"] = walls[n]
            r["mean_wall_s"] = round(statistics.fmean(walls[n]), 1)
        results[str(n)] = r
    if walls:
        base = results[str(sizes[0])]["mean_wall_s"]
        for r in results.values():
            r["wall_ratio"] = round(r["mean_wall_s"] / base, 3)
    _compare(results, sizes, curves, args.window)
    with (args.out / "fleet_curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["actors", "seed", "experiences", "window_reward", "cumulative_reward"])
        for n in sizes:
            for seed, c in curves[n].items():
                w.writerows([n, seed, *point] for point in c)
    _plot(args, sizes, results)
    print(json.dumps({"env": args.env, "agent": args.agent, "steps": args.steps,
                      "mode": "from " + str(args.from_csv) if args.from_csv else
                      f"budgeted K {args.rollouts}" if args.rollouts else "10 Hz",
                      "window": args.window, "seeds": seeds, "by_actors": results}, indent=2))
    return 0


Curve = list[tuple[int, float, float]]  # (experiences at the window's end, window, cumulative)


def _run_all(args: argparse.Namespace, sizes: list[int], seeds: list[int]
             ) -> tuple[dict[int, dict[int, Curve]], dict[int, list[float]]] | None:
    """Each size and seed's curve, running ``rtmba run`` where ``--out`` has no run yet."""
    curves: dict[int, dict[int, Curve]] = {}
    walls: dict[int, list[float]] = {}
    for n in sizes:
        curves[n], walls[n] = {}, []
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
                    return None
            metrics = json.loads((run_dir / "metrics.json").read_text())
            walls[n].append(float(metrics["run"]["wall_s"]))
            per_window, cumulative = curve(run_dir, args.steps, args.window)
            curves[n][seed] = [((i + 1) * args.window, w, c)
                               for i, (w, c) in enumerate(zip(per_window, cumulative,
                                                              strict=True))]
    return curves, walls


def _read_csv(path: Path) -> dict[int, dict[int, Curve]]:
    curves: dict[int, dict[int, Curve]] = {}
    with path.open() as fh:
        for row in csv.DictReader(fh):
            curves.setdefault(int(row["actors"]), {}).setdefault(int(row["seed"]), []).append(
                (int(row["experiences"]), float(row["window_reward"]),
                 float(row["cumulative_reward"])))
    if not curves:
        raise SystemExit(f"{path}: no rows")
    return curves


def _compare(results: dict[str, Any], sizes: list[int],
             curves: dict[int, dict[int, Curve]], window: int) -> None:
    """Each fleet against the first size, window by window, on both curves: the difference
    of the means over seeds and Welch's t-test (``p_vs_first`` on the cumulative reward,
    ``window_p_vs_first`` on each window's own; needs 2 seeds each). ``level_from``: the
    experiences from which on no window of the fleet is below the first size's with
    p < 0.05 (the fleet's learning curve has reached the first's)."""
    from scipy.stats import ttest_ind

    def welch(a: list[float], b: list[float]) -> float | None:
        if len(a) < 2 or len(b) < 2:
            return None
        return round(float(ttest_ind(b, a, equal_var=False).pvalue), 3)

    first = list(curves[sizes[0]].values())
    for n in sizes[1:]:
        other = list(curves[n].values())
        out = results[str(n)]
        for column, diff_key, p_key in ((2, "difference_vs_first", "p_vs_first"),
                                        (1, "window_difference_vs_first",
                                         "window_p_vs_first")):
            diffs, ps = [], []
            for i in range(len(first[0])):
                a, b = [c[i][column] for c in first], [c[i][column] for c in other]
                diffs.append(round(statistics.fmean(b) - statistics.fmean(a), 1))
                ps.append(welch(a, b))
            out[diff_key], out[p_key] = diffs, ps
        below = [d < 0 and p is not None and p < 0.05
                 for d, p in zip(out["window_difference_vs_first"], out["window_p_vs_first"],
                                 strict=True)]
        last_below = max((i for i, b in enumerate(below) if b), default=-1)
        out["level_from"] = last_below * window + window if last_below >= 0 else 0


def _plot(args: argparse.Namespace, sizes: list[int], results: dict[str, Any]) -> None:
    """Two panels: the learning curve (each window's reward) and the cumulative reward."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (by_window, total) = plt.subplots(1, 2, figsize=(11, 4.2))
    xs = [(i + 1) * args.window for i in range(args.steps // args.window)]
    for n in sizes:
        r = results[str(n)]
        label = f"{n} actor{'s' if n > 1 else ''}"
        if "mean_wall_s" in r:
            label += f" ({r['mean_wall_s']:.0f} s)"
        by_window.plot(xs, r["window_reward"], marker="o", label=label)
        total.plot(xs, r["cumulative_reward"], marker="o", label=label)
    by_window.set_ylabel(f"reward of the episodes ended in each {args.window} experiences")
    total.set_ylabel("cumulative reward")
    for ax in (by_window, total):
        ax.set_xlabel("experiences, whole fleet (mean over seeds)")
        ax.legend()
    fig.suptitle(f"{args.agent} on {args.env}: a fleet against one actor")
    fig.tight_layout()
    fig.savefig(args.out / "fleet_curves.png", dpi=120)


if __name__ == "__main__":
    raise SystemExit(main())
