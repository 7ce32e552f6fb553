"""Where did the agent go? A PNG heat map of visits, from a run's experience log.

    rtmba heatmap RUN_DIR [--x col] [--y row] [--steps N] [--out visits.png]

Counts the states the actor acted in (``s`` of every logged experience), per pair of
integer features, and draws them on a log colour scale. Environments that know their
landmarks (``landmarks()``: name -> list of (x feature value, y feature value) by feature
name) get them marked, e.g. Fuel World's fuel stations and goal. Also writes the counts
as CSV beside the PNG, and a JSON of the visits on each kind of landmark (how many, on
how many of its cells, the busiest cells), so "which fuel stations did it try" is a number.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from services.env.registry import make_env
from shared.experience_log import ExperienceLog


def visit_counts(run_dir: Path, x: str, y: str, steps: int | None = None
                 ) -> tuple[np.ndarray, dict[str, object]]:
    """Visits per (y, x) cell and what the picture needs to know about the env."""
    config = tomllib.loads((run_dir / "config.toml").read_text())
    env_cfg = config.get("env", {})
    env = make_env(env_cfg.get("name", "taxi"), env_cfg.get("options") or None, 0)
    names = [f.name for f in env.spec.features]
    for feature in (x, y):
        if feature not in names:
            raise ValueError(f"{feature!r} is not a feature of {env.spec.name} "
                             f"(features: {', '.join(names)})")
    fx, fy = env.spec.features[names.index(x)], env.spec.features[names.index(y)]
    if not (fx.discrete and fy.discrete):
        raise ValueError(f"{x} and {y} must be integer features for a visit grid")
    logs = sorted((run_dir / "state").glob("actor-*/experiences.log"))
    if not logs:
        raise ValueError(f"{run_dir}: no actor experience log under state/")
    counts = np.zeros((int(fy.max - fy.min) + 1, int(fx.max - fx.min) + 1), dtype=np.int64)
    ix, iy = names.index(x), names.index(y)
    for path in logs:
        log = ExperienceLog(path, memory=100)
        last = log.next_seq - 1 if steps is None else min(log.next_seq, steps) - 1
        for rec in log.range(0, last, limit=last + 1):
            counts[int(rec["s"][iy] - fy.min), int(rec["s"][ix] - fx.min)] += 1
        log.close()
    landmarks = env.landmarks() if hasattr(env, "landmarks") else {}
    return counts, {"env": env.spec.name, "x_min": fx.min, "y_min": fy.min,
                    "landmarks": landmarks}


def draw(counts: np.ndarray, info: dict[str, object], x: str, y: str, out: Path,
         title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, ax = plt.subplots(figsize=(max(5.0, counts.shape[1] * 0.28),
                                    max(3.5, counts.shape[0] * 0.28)))
    shown = np.ma.masked_equal(counts, 0)
    x0, y0 = float(info["x_min"]), float(info["y_min"])  # type: ignore[arg-type]
    extent = (x0 - 0.5, x0 + counts.shape[1] - 0.5, y0 - 0.5, y0 + counts.shape[0] - 0.5)
    image = ax.imshow(shown, origin="lower", cmap="viridis", extent=extent,
                      norm=LogNorm(vmin=1, vmax=max(2, int(counts.max()))))
    fig.colorbar(image, ax=ax, label="visits (log scale)")
    markers = iter(["s", "*", "^", "o", "D"])
    for name, cells in dict(info["landmarks"]).items():  # type: ignore[call-overload]
        if cells:
            xs, ys = zip(*cells, strict=True)
            ax.scatter(xs, ys, marker=next(markers, "o"), facecolors="none",
                       edgecolors="red", s=18 if len(cells) > 20 else 60,
                       linewidths=0.8 if len(cells) > 20 else 1.2, label=name)
    if info["landmarks"]:
        ax.legend(loc="upper left", bbox_to_anchor=(0, -0.12), ncol=3, fontsize=8)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def write_csv(counts: np.ndarray, info: dict[str, object], x: str, y: str, out: Path) -> None:
    x0, y0 = int(info["x_min"]), int(info["y_min"])  # type: ignore[call-overload]
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([y, x, "visits"])
        for (r, c), n in np.ndenumerate(counts):
            if n:
                writer.writerow([r + y0, c + x0, int(n)])


def landmark_visits(counts: np.ndarray, info: dict[str, object], top: int = 5
                    ) -> dict[str, dict[str, object]]:
    """Per kind of landmark: its cells, how many were visited, the visits on them, and
    the ``top`` busiest as [x, y, visits]."""
    x0, y0 = int(info["x_min"]), int(info["y_min"])  # type: ignore[call-overload]
    out: dict[str, dict[str, object]] = {}
    for name, cells in dict(info["landmarks"]).items():  # type: ignore[call-overload]
        inside = [(int(cx), int(cy)) for cx, cy in cells
                  if 0 <= cy - y0 < counts.shape[0] and 0 <= cx - x0 < counts.shape[1]]
        seen = sorted(((int(counts[cy - y0, cx - x0]), cx, cy) for cx, cy in inside),
                      key=lambda t: (-t[0], t[1], t[2]))
        out[name] = {"cells": len(inside), "cells_visited": sum(n > 0 for n, _, _ in seen),
                     "visits": sum(n for n, _, _ in seen),
                     "top": [[cx, cy, n] for n, cx, cy in seen[:top] if n > 0]}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="rtmba heatmap", description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a run directory (rtmba run --run-dir)")
    p.add_argument("--x", default="col", help="feature across (default col)")
    p.add_argument("--y", default="row", help="feature up (default row)")
    p.add_argument("--steps", type=int, help="only the first N steps")
    p.add_argument("--out", help="PNG path (default RUN_DIR/visits.png)")
    args = p.parse_args(argv)
    run_dir = Path(args.run_dir)
    if not (run_dir / "config.toml").is_file():
        print(f"rtmba heatmap: {run_dir} is not a run directory (no config.toml)",
              file=sys.stderr)
        return 2
    if args.steps is not None and args.steps < 1:
        p.error("--steps must be positive")
    try:
        counts, info = visit_counts(run_dir, args.x, args.y, args.steps)
    except ValueError as exc:
        print(f"rtmba heatmap: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else run_dir / "visits.png"
    title = f"{info['env']}: {int(counts.sum()):,} visits, {run_dir.name}"
    draw(counts, info, args.x, args.y, out, title)
    write_csv(counts, info, args.x, args.y, out.with_suffix(".csv"))
    marks = landmark_visits(counts, info)
    out.with_suffix(".json").write_text(json.dumps(
        {"env": info["env"], "x": args.x, "y": args.y, "visits": int(counts.sum()),
         "cells_visited": int((counts > 0).sum()), "landmarks": marks}, indent=1) + "\n")
    print(f"{out} ({int(counts.sum())} visits in {int((counts > 0).sum())} cells)")
    for name, m in marks.items():
        busiest = ", ".join(f"({x}, {y}) {n}" for x, y, n in m["top"])  # type: ignore[attr-defined]
        print(f"  {name}: {m['visits']} visits on {m['cells_visited']} of {m['cells']} cells"
              + (f"; busiest ({args.x}, {args.y}): {busiest}" if busiest else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
