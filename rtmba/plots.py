"""Learning-curve figures from run directories, beside the reference C++ curves.

One PNG per env, two panels: the return per episode (moving average, mean across seeds
with a 95% t-band per agent) and the cumulative reward against steps (the time-constrained
view; the env's lifetime L is marked). Reference curves and window means
(``benchmarks/reference/``) are drawn dashed in the agent's colour where they exist, for
the same settings: a run directory's env options name its variant (``bins=10`` is the
reference's ``--nstates 10``, ``lag=true`` on the car its brake lag, ``delay=2`` with a
history its delay run), and a run with settings the reference never ran gets no curve.
Runs of one agent with other settings or planned another way (``K 300``, ``10 Hz``) are
curves of their own (:attr:`rtmba.summary.Run.label`).

    rtmba plot runs/exp1 [runs/exp2 | a run dir ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
import tomllib
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rtmba.summary import LIFETIMES, Run, parse_windows, read_results, t_critical

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "benchmarks" / "reference"


# -- reference data ----------------------------------------------------------------------


# windows.csv names its variants by the reference's options; the curve files by suffix.
_WINDOW_VARIANTS = {"nstates=10": "nstates10", "delay=2 history=0": "delay2",
                    "delay=2 history=2": "delay2-hist2", "random_targets": "random",
                    "random_targets lag": "random-lag"}


@dataclass
class Reference:
    """Reference figures by (env, agent, variant); variant "" is the default settings."""

    windows: dict[tuple[str, str, str], dict[str, float]] = field(default_factory=dict)
    curves: dict[tuple[str, str, str], list[Run]] = field(default_factory=dict)

    def optimal(self, env: str) -> float | None:
        return self.windows.get((env, "optimal", ""), {}).get("all")


def load_reference(ref_dir: Path = REFERENCE_DIR) -> Reference:
    ref = Reference()
    wpath = ref_dir / "windows.csv"
    if wpath.exists():
        with wpath.open() as fh:
            for row in csv.DictReader(fh):
                variant = _WINDOW_VARIANTS.get(row["variant"], row["variant"])
                key = (row["domain"], row["agent"], variant)
                ref.windows.setdefault(key, {})[row["window"]] = float(row["mean_reward"])
    for path in sorted((ref_dir / "curves").glob("*.csv")):
        m = re.fullmatch(r"([a-z]+)_([a-z]+)(?:-([a-z0-9-]+))?_(\d+)", path.stem)
        if m is None:
            continue
        agent, env, variant, seed = m.group(1), m.group(2), m.group(3) or "", int(m.group(4))
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
        if not rows or ("episode" not in rows[0] and "step" not in rows[0]):
            continue
        if "episode" in rows[0]:
            # Steps are usable for the cumulative panel only if every episode has them.
            steps = [int(r["steps"]) if r["steps"] and r["steps_estimated"] == "0" else 0
                     for r in rows]
        else:  # a continuing task: one row per step, as our runs of it are read
            steps = [1] * len(rows)
        ref.curves.setdefault((env, agent, variant), []).append(
            Run(agent, env, seed, [float(r["reward"]) for r in rows], steps,
                [float(r["wall_s"] or 0) for r in rows], variant))
    return ref


def reference_table(ref: Reference) -> dict[tuple[str, str, str], dict[str, float]]:
    """Window means by (env, agent, variant), episode windows only (for summary.md)."""
    return {key: {w: v for w, v in d.items() if w != "all"}
            for key, d in ref.windows.items() if any(w != "all" for w in d)}


def _off(value: object) -> bool:
    return str(value).strip().lower() in {"false", "0", "no", "off", ""}


def run_variant(env: str, conf: dict) -> str:
    """A run's settings as a reference-curve suffix ("" = the reference's defaults): bins N
    is ``nstates<N>``, the car is always ``random`` targets (``-lag`` with its brake lag),
    a delay d is ``delay<d>`` (``-hist<k>`` with a k-action history), TEXPLORE-VANIR
    ``v<v>n<n>``. Any other env option is kept in the name, which then matches no
    reference run."""
    opts = {str(k).lower(): v for k, v in conf.get("env", {}).get("options", {}).items()}
    hints = not _off(opts.pop("hints", "true"))  # the reference always gave its hints
    history = int(conf.get("planner", {}).get("options", {}).get("history", 0) or 0)
    parts = ["random"] if env == "carvel" else []
    if not _off(opts.pop("lag", "false")):
        parts.append("lag")
    if "bins" in opts:
        parts.append(f"nstates{opts.pop('bins')}")
        opts.pop("bin_align", None)  # the reference's bins are one of the alignments
    delay = int(opts.pop("delay", 0) or 0)
    if delay:
        parts.append(f"delay{delay}" + (f"-hist{history}" if history else ""))
    parts += [f"{k}{v}" for k, v in sorted(opts.items()) if not _off(v)]
    planner = conf.get("planner", {}).get("options", {})
    if conf.get("run", {}).get("agent") == "texplore" and planner.get("exploration") == "vanir":
        # The reference's VANIR run is named by its weights (its -v and -n flags).
        parts.append(f"v{float(planner.get('variance', 1.0)):g}"
                     f"n{float(planner.get('novelty', 3.0)):g}")
    return "-".join(parts + ([] if hints else ["nohints"]))


def run_mode(conf: dict) -> str:
    """How a run planned, from its config: ``K <n>`` budgeted, ``<rate> Hz`` real time,
    "" if its config does not say; TEXPLORE planning by value iteration is ``VI``
    (budgeted, one solve per action) or ``<rate> Hz, VI``; then TEXPLORE's exploration
    when not greedy (``VANIR``, ``EE``, ``epsilon``) and ``joint`` for a model of joint
    effects, so runs that differ in those are curves of their own."""
    actor = conf.get("actor", {})
    texplore = conf.get("run", {}).get("agent") == "texplore"
    # TEXPLORE solving its forest by value iteration is another planner than its UCT.
    solved = texplore and conf.get("planner", {}).get("algorithm") == "value_iteration"
    if actor.get("rollouts"):
        mode = "VI" if solved else f"K {int(actor['rollouts'])}"
    elif actor.get("rate_hz"):
        mode = f"{float(actor['rate_hz']):g} Hz" + (", VI" if solved else "")
    else:
        return ""
    if texplore:
        kind = str(conf.get("planner", {}).get("options", {}).get("exploration", "greedy"))
        if kind != "greedy":
            mode += ", " + EXPLORATION_LABELS.get(kind, kind)
        if not _off(str(conf.get("learner", {}).get("options", {}).get("joint", "false"))):
            mode += ", joint"
    return mode


EXPLORATION_LABELS = {"vanir": "VANIR", "ee": "EE"}


# -- run directories ---------------------------------------------------------------------


def read_run_dir(path: Path) -> Run | None:
    """A run directory's episodes (finished rows of episodes.csv) and its agent, env and
    seed (from its config.toml); None if either file is missing or unreadable."""
    eps, cfg = path / "episodes.csv", path / "config.toml"
    if not eps.exists() or not cfg.exists():
        return None
    try:
        conf = tomllib.loads(cfg.read_text())
        agent = str(conf["run"]["agent"])
        env = str(conf["env"]["name"])
        seed = int(conf["run"].get("seed", conf["env"].get("seed", 0)))
        variant, mode = run_variant(env, conf), run_mode(conf)
    except (tomllib.TOMLDecodeError, KeyError, ValueError, TypeError):
        return None
    per_step = step_rewards(path) if continuing(env, conf) else None
    if per_step:  # a continuing task's curve is per step, as the reference's rows are
        return Run(agent, env, seed, per_step, [1] * len(per_step), [0.0] * len(per_step),
                   variant, mode)
    rewards, steps, wall = [], [], []
    for row in read_episode_rows(eps):
        rewards.append(row[0])
        steps.append(row[1])
        wall.append(row[2])
    return Run(agent, env, seed, rewards, steps, wall, variant, mode)


def continuing(env: str, conf: dict) -> bool:
    """Whether the run's env is a continuing task (its description says not episodic)."""
    from services.env.registry import make_env

    try:
        spec = make_env(env, conf.get("env", {}).get("options") or None, 0).spec
    except Exception:  # noqa: BLE001 - an env this machine cannot build: treat as episodic
        return False
    return not spec.episodic


def step_rewards(path: Path) -> list[float] | None:
    """Every step's reward of a run directory: an in-process run's result.json, or the
    actor's experience log of a bus run; None if it has neither."""
    from shared.experience_log import read_log

    result = path / "result.json"
    try:
        if result.exists():
            return [float(r) for r in json.loads(result.read_text())["rewards"]]
        logs = sorted((path / "state").glob("actor-*/experiences.log"))
        return [float(rec["r"]) for rec in read_log(logs[0])] if logs else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def read_episode_rows(path: Path) -> list[tuple[float, int, float]]:
    """(reward, steps, wall_s) of each finished episode; a half-written last line (the
    run is still going) is skipped."""
    out = []
    try:
        with path.open() as fh:
            for row in csv.DictReader(fh):
                try:
                    if not row.get("total_steps"):
                        continue
                    out.append((float(row["reward"]), int(row["steps"]),
                                float(row["wall_s"] or 0.0)))
                except (TypeError, ValueError):
                    continue
    except OSError:
        return []
    return out


def discover(paths: Sequence[Path]) -> list[Run]:
    """Runs under ``paths``: run directories (anywhere below, set-aside ``.partial``
    directories excepted), else an experiment's results.csv."""
    runs: list[Run] = []
    for root in paths:
        found = False
        candidates = [root] if (root / "episodes.csv").exists() else \
            sorted(p.parent for p in root.rglob("episodes.csv"))
        for d in candidates:
            if any(".partial" in part for part in d.relative_to(root).parts):
                continue
            run = read_run_dir(d)
            if run is not None and run.rewards:
                runs.append(run)
                found = True
        if not found and (root / "results.csv").exists():
            runs.extend(read_results(root / "results.csv"))
    return runs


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
    p.add_argument("dirs", nargs="+", metavar="DIR",
                   help="run directories, or directories holding them (an experiment's --out)")
    p.add_argument("--out", metavar="DIR", help="where the PNGs go (default: the first DIR)")
    p.add_argument("--episodes", type=int, metavar="N", help="use only the first N episodes")
    p.add_argument("--smooth", type=int, metavar="W",
                   help="moving-average width in episodes (default: episodes / 30)")
    p.add_argument("--no-reference", action="store_true", help="do not draw reference curves")
    return p


def runs_of_dirs(prog: str, paths: Sequence[Path], episodes: int | None = None
                 ) -> tuple[list[Run], int]:
    """The runs under ``paths`` (the first ``episodes`` of each) for a command named
    ``prog``, and 0; or no runs and its exit code (2: a path is not a directory, 1: no
    finished episodes), the reason printed."""
    missing = [str(p) for p in paths if not p.is_dir()]
    if missing:
        print(f"{prog}: not a directory: {', '.join(missing)}", file=sys.stderr)
        return [], 2
    runs = discover(paths)
    if episodes:
        runs = [replace(r, rewards=r.rewards[:episodes], steps=r.steps[:episodes],
                        wall_s=r.wall_s[:episodes]) for r in runs]
    if not runs:
        print(f"{prog}: no finished episodes under " + ", ".join(map(str, paths)),
              file=sys.stderr)
        return [], 1
    return runs, 0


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
