"""Finding and reading runs: run directories (``rtmba run``, on the bus or ``--local``) and
experiments' ``results.csv``, each run's episodes, and its name by settings.

A run's settings are named as the reference's curves are (:func:`run_variant`: ``bins=10``
is the reference's ``--nstates 10``, ``lag=true`` on the car its brake lag, ``delay=2``
with a history its delay run) and its way of planning beside them (:func:`run_mode`:
``K 300``, ``10 Hz``), so tables and figures never pool runs of different settings
(:attr:`Run.label`). A continuing task's run is read one step an "episode", as the
reference's rows are.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tomllib
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from rtmba.arg_types import positive_int

RESULT_COLUMNS = ["agent", "env", "seed", "episode", "reward", "steps", "wall_s", "variant",
                  "mode"]


@dataclass
class Run:
    """One (agent, env, seed) run's episodes, in order."""

    agent: str
    env: str
    seed: int
    rewards: list[float]
    steps: list[int]
    wall_s: list[float]
    # The run's settings in the reference curves' naming ("" = the reference's defaults;
    # see run_variant), so figures put it beside the matching reference run.
    variant: str = ""
    # How it planned: "10 Hz" (real time), "K 300" (budgeted), "" where unknown.
    mode: str = ""

    @property
    def total_steps(self) -> int:
        return sum(self.steps)

    @property
    def label(self) -> str:
        """The row name in tables and figures: runs of one agent with other settings, or
        planned another way, are other rows (``texplore [nstates10], 10 Hz``)."""
        name = f"{self.agent} [{self.variant}]" if self.variant else self.agent
        return f"{name}, {self.mode}" if self.mode else name


# -- results.csv -------------------------------------------------------------------------


def write_results(path: Path, runs: Iterable[Run]) -> int:
    """Write the tidy results.csv (one row per episode); returns the number of rows."""
    rows = 0
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RESULT_COLUMNS)
        for run in runs:
            for i, (r, n, t) in enumerate(zip(run.rewards, run.steps, run.wall_s, strict=True)):
                w.writerow([run.agent, run.env, run.seed, i + 1, f"{r:.10g}", n, f"{t:.3f}",
                            run.variant, run.mode])
                rows += 1
    tmp.replace(path)
    return rows


def read_results(path: Path) -> list[Run]:
    """Runs from a results.csv, grouped by (agent, env, seed, variant, mode), episodes in
    order. Files written before the ``variant`` and ``mode`` columns read as the default
    settings and an unknown mode."""
    grouped: dict[tuple[str, str, int, str, str], list[tuple[int, float, int, float]]] = \
        defaultdict(list)
    with path.open() as fh:
        for row in csv.DictReader(fh):
            key = (row["agent"], row["env"], int(row["seed"]), row.get("variant") or "",
                   row.get("mode") or "")
            grouped[key].append((int(row["episode"]), float(row["reward"]), int(row["steps"]),
                                 float(row["wall_s"] or 0.0)))
    runs = []
    for (agent, env, seed, variant, mode), eps in grouped.items():
        eps.sort()
        runs.append(Run(agent, env, seed, [e[1] for e in eps], [e[2] for e in eps],
                        [e[3] for e in eps], variant, mode))
    return runs


# -- naming runs by their settings -------------------------------------------------------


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


EXPLORATION_LABELS = {"vanir": "VANIR", "ee": "EE"}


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


# -- the commands that read runs (rtmba plot, rtmba summary) -----------------------------


def add_run_arguments(p: argparse.ArgumentParser, out_help: str, reference_help: str) -> None:
    """The arguments every command reading runs takes: the directories, --out, --episodes
    and --no-reference."""
    p.add_argument("dirs", nargs="+", metavar="DIR",
                   help="run directories, or directories holding them (an experiment's --out)")
    p.add_argument("--out", metavar="DIR", help=f"{out_help} (default: the first DIR)")
    p.add_argument("--episodes", type=positive_int, metavar="N",
                   help="use only the first N episodes")
    p.add_argument("--no-reference", action="store_true", help=reference_help)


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
