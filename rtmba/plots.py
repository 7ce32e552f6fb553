"""Learning-curve figures from run directories, beside the reference C++ curves.

One PNG per env, two panels: the return per episode (moving average, mean across seeds
with a 95% t-band per agent) and the cumulative reward against steps (the time-constrained
view; the env's lifetime L is marked). Reference curves and window means
(``benchmarks/reference/``) are drawn dashed in the agent's colour where they exist, for
the same settings (:func:`rtmba.runs.run_variant`); a run with settings the reference
never ran gets no curve. Runs of one agent with other settings or planned another way
(``K 300``, ``10 Hz``) are curves of their own (:attr:`rtmba.runs.Run.label`).

    rtmba plot runs/exp1 [runs/exp2 | a run dir ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import math
import re
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rtmba.reference import Reference, load_reference
from rtmba.runs import Run, add_run_arguments, runs_of_dirs
from rtmba.summary import LIFETIMES, parse_windows, t_critical

# -- curves ------------------------------------------------------------------------------


def smooth(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving average over ``w`` points; the window shrinks at the ends."""
    if w <= 1 or x.size == 0:
        return x.astype(np.float64)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    i = np.arange(x.size)
    lo = np.maximum(0, i - w // 2)
    hi = np.minimum(x.size, i + (w - w // 2))
    return (c[hi] - c[lo]) / (hi - lo)


def mean_band(curves: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
    """Mean over curves (cut to the shortest) and the 95% t half-width (None if one)."""
    n = min(len(c) for c in curves)
    m = np.vstack([c[:n] for c in curves])
    mean = m.mean(axis=0)
    if m.shape[0] < 2:
        return mean, None
    half = t_critical(m.shape[0] - 1) * m.std(axis=0, ddof=1) / math.sqrt(m.shape[0])
    return mean, half


def default_smoothing(episodes: int) -> int:
    return max(1, int(round(episodes / 30)))


def _cumulative_on_grid(run: Run, grid: np.ndarray) -> np.ndarray:
    x = np.concatenate([[0], np.cumsum(run.steps)])
    y = np.concatenate([[0.0], np.cumsum(run.rewards)])
    return np.interp(grid, x, y)


def file_name(env: str) -> str:
    return "curves_" + re.sub(r"[^A-Za-z0-9_.\-]", "-", env) + ".png"


def plot_env(env: str, runs: Sequence[Run], out_path: Path, reference: Reference | None = None,
             smoothing: int | None = None, lifetime: int | None = None) -> Path:
    """Draw one env's figure (see the module docstring) to ``out_path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # One curve per agent and settings (Run.label): runs planned another way or with
    # other env options are never averaged together, and each meets its own reference.
    by_agent: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        by_agent[r.label].append(r)
    episodes = min(len(r.rewards) for r in runs)
    w = smoothing if smoothing is not None else default_smoothing(episodes)
    lifetime = LIFETIMES.get(env) if lifetime is None else lifetime
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn: set[tuple[str, str]] = set()
    for k, label in enumerate(sorted(by_agent)):
        rs = by_agent[label]
        agent, variant = rs[0].agent, rs[0].variant
        color = colors[k % len(colors)]
        mean, half = mean_band([smooth(np.asarray(r.rewards), w) for r in rs])
        x = np.arange(1, mean.size + 1)
        ax1.plot(x, mean, color=color, label=f"{label} ({len(rs)} seeds)")
        if half is not None:
            ax1.fill_between(x, mean - half, mean + half, color=color, alpha=0.2, lw=0)
        shortest = min(r.total_steps for r in rs)
        grid = np.linspace(0, shortest, 200)
        cm, ch = mean_band([_cumulative_on_grid(r, grid) for r in rs])
        ax2.plot(grid, cm, color=color, label=label)
        if ch is not None:
            ax2.fill_between(grid, cm - ch, cm + ch, color=color, alpha=0.2, lw=0)
        # A reference run is drawn once, beside the first of our curves that shares its
        # settings (a 10 Hz and a budgeted curve of the same settings share one).
        if reference is None or (agent, variant) in drawn:
            continue
        drawn.add((agent, variant))
        refs = reference.curves.get((env, agent, variant), [])
        for j, ref in enumerate(refs):
            y = smooth(np.asarray(ref.rewards[:mean.size]), w)
            seeds = ", ".join(str(r.seed) for r in refs)
            what = f"{variant}, seed {seeds}" if variant else f"seed {seeds}"
            ax1.plot(np.arange(1, y.size + 1), y, color=color, ls="--", lw=1, alpha=0.8,
                     label=f"{agent} reference C++ ({what})" if j == 0 else None)
            if all(ref.steps):
                rgrid = np.linspace(0, min(sum(ref.steps), max(shortest, 1)), 200)
                ax2.plot(rgrid, _cumulative_on_grid(ref, rgrid), color=color, ls="--", lw=1)
        for window, value in reference.windows.get((env, agent, variant), {}).items():
            if window == "all":
                continue
            first, last = parse_windows(window)[0]
            if first > mean.size:
                continue
            ax1.hlines(value, first, min(last, mean.size), color=color, lw=3, alpha=0.5)
    if reference is not None and reference.optimal(env) is not None:
        ax1.axhline(reference.optimal(env), color="k", ls=":", lw=1,
                    label="optimal policy (reference)")
    if lifetime is not None and lifetime <= ax2.get_xlim()[1]:
        ax2.axvline(lifetime, color="k", ls=":", lw=1)
        ax2.annotate(f"lifetime {lifetime:,}", (lifetime, 0.02), xycoords=("data", "axes fraction"),
                     rotation=90, ha="right", va="bottom", fontsize=8)
    ax1.set_xlabel("episode")
    ax1.set_ylabel("return" + (f" (moving average over {w} episodes)" if w > 1 else ""))
    ax1.set_title(f"{env}: return per episode (mean, 95% band; dashed and bars: reference)",
                  fontsize=10)
    ax1.legend(fontsize=8)
    ax2.set_xlabel("steps")
    ax2.set_ylabel("cumulative reward")
    ax2.set_title(f"{env}: cumulative reward against steps", fontsize=10)
    ax2.legend(fontsize=8)
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path


def plot_all(runs: Sequence[Run], out_dir: Path, reference: Reference | None = None,
             smoothing: int | None = None) -> list[Path]:
    """One figure per env in ``runs``; returns the paths written."""
    by_env: dict[str, list[Run]] = defaultdict(list)
    for r in runs:
        if r.rewards:
            by_env[r.env].append(r)
    return [plot_env(env, rs, out_dir / file_name(env), reference, smoothing)
            for env, rs in sorted(by_env.items())]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rtmba plot", description=__doc__.splitlines()[0])
    add_run_arguments(p, out_help="where the PNGs go",
                      reference_help="do not draw reference curves")
    p.add_argument("--smooth", type=int, metavar="W",
                   help="moving-average width in episodes (default: episodes / 30)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    paths = [Path(d) for d in args.dirs]
    runs, code = runs_of_dirs("rtmba plot", paths, args.episodes)
    if code:
        return code
    ref = None if args.no_reference else load_reference()
    for path in plot_all(runs, Path(args.out) if args.out else paths[0], ref, args.smooth):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
