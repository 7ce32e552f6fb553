"""Summary statistics of experiments: cumulative reward over the time-constrained lifetime
and over fixed episode windows, mean and 95% Student-t interval across seeds.

Input is runs' episodes (:class:`rtmba.runs.Run`: from run directories or an experiment's
results.csv, see :mod:`rtmba.runs`). Episodes only record their return, so
the cumulative reward over the first L steps counts every episode that ended by step L in
full and the episode that straddles step L in proportion to its steps before L.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rtmba.runs import Run

# The thesis's time-constrained lifetimes L (steps); L < 2 N A for each (Hester 2012).
# Light World's is the reference run's length.
LIFETIMES: dict[str, int] = {
    "taxi": 6_000,
    "fuelworld": 635_376,
    "mountaincar": 60_000,
    "fourrooms": 800,
    "tworooms": 408,
    "puddleworld": 3_200,
    "cartpole": 640_000,
    # Continuing, not in the thesis's list: the steps of the reference's VANIR run.
    "lightworld": 2_000,
}

# Window boundaries of the reference figures (Taxi); longer runs continue doubling.
_BOUNDS = (20, 40, 60, 100, 200, 300, 500, 1000, 2000, 5000, 10000)

# Two-sided 95% Student-t critical values by degrees of freedom; between entries the
# next smaller df is used (a slightly wider, conservative interval).
_T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
        9: 2.262, 10: 2.228, 11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131,
        16: 2.120, 17: 2.110, 18: 2.101, 19: 2.093, 20: 2.086, 21: 2.080, 22: 2.074,
        23: 2.069, 24: 2.064, 25: 2.060, 26: 2.056, 27: 2.052, 28: 2.048, 29: 2.045,
        30: 2.042, 40: 2.021, 60: 2.000, 120: 1.980}


def t_critical(df: int) -> float:
    """Two-sided 95% critical value of Student's t with ``df`` degrees of freedom."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    if df in _T95:
        return _T95[df]
    if df > 120:
        return 1.960
    return _T95[max(k for k in _T95 if k < df)]


@dataclass(frozen=True)
class Stat:
    """Mean and 95% t-interval half-width of per-seed values (half-width None if n < 2)."""

    mean: float
    half: float | None
    n: int

    @property
    def low(self) -> float | None:
        return None if self.half is None else self.mean - self.half

    @property
    def high(self) -> float | None:
        return None if self.half is None else self.mean + self.half

    def fmt(self, digits: int = 1) -> str:
        if self.half is None:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.half:.{digits}f}"

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "ci95": self.half, "low": self.low, "high": self.high,
                "n": self.n}


def mean_ci(values: Sequence[float]) -> Stat:
    """Mean and 95% t-interval of ``values`` (the sample standard deviation, n - 1)."""
    n = len(values)
    if n == 0:
        raise ValueError("no values")
    mean = math.fsum(values) / n
    if n < 2:
        return Stat(mean, None, n)
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return Stat(mean, t_critical(n - 1) * math.sqrt(var / n), n)


def lifetime_reward(rewards: Sequence[float], steps: Sequence[int], lifetime: int) -> float:
    """Cumulative reward over the first ``lifetime`` steps of one run (see the module
    docstring for the straddling episode)."""
    total, done = 0.0, 0
    for r, n in zip(rewards, steps, strict=True):
        if done >= lifetime:
            break
        if done + n <= lifetime:
            total += r
        else:
            total += r * (lifetime - done) / n
        done += n
    return total


def default_windows(episodes: int) -> list[tuple[int, int]]:
    """Episode windows 1-20, 21-40, 41-60, 61-100, 101-200, ... up to ``episodes``; a last
    partial window covers any remainder; fewer than 20 episodes make one window."""
    out: list[tuple[int, int]] = []
    first = 1
    for b in _BOUNDS:
        if b > episodes:
            break
        out.append((first, b))
        first = b + 1
    if first <= episodes:
        out.append((first, episodes))
    return out


def parse_windows(text: str) -> list[tuple[int, int]]:
    """``"1-10,11-20"`` -> [(1, 10), (11, 20)]."""
    out = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("-")
        if not sep:
            raise ValueError(f"window {part!r} is not FIRST-LAST")
        first, last = int(a), int(b)
        if not 1 <= first <= last:
            raise ValueError(f"window {part!r} must have 1 <= first <= last")
        out.append((first, last))
    return out


def window_label(w: tuple[int, int]) -> str:
    return f"{w[0]}-{w[1]}"


# -- the summary -------------------------------------------------------------------------


def summarize(runs: Sequence[Run], lifetimes: dict[str, int] | None = None,
              windows: Sequence[tuple[int, int]] | None = None) -> dict[str, Any]:
    """Per env and agent (with its settings: :attr:`Run.label`): lifetime and window
    statistics across seeds.

    Per env the lifetime used is ``min(L, the shortest run's steps)`` so every seed and
    agent is measured over the same steps. Windows default to :func:`default_windows`
    of the fewest episodes any run of the env has; a window counts the seeds that have
    all its episodes.
    """
    lifetimes = LIFETIMES if lifetimes is None else lifetimes
    by_env: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        by_env[run.env][run.label].append(run)
    out: dict[str, Any] = {}
    for env, agents in by_env.items():
        all_runs = [r for rs in agents.values() for r in rs]
        nominal = lifetimes.get(env)
        shortest = min(r.total_steps for r in all_runs)
        life = None if nominal is None else min(nominal, shortest)
        fewest = min(len(r.rewards) for r in all_runs)
        wins = list(windows) if windows is not None else default_windows(fewest)
        # A continuing task's runs are read one step an "episode" (rtmba.runs).
        per_step = all(set(r.steps) == {1} for r in all_runs)
        env_out: dict[str, Any] = {"lifetime": life, "lifetime_nominal": nominal,
                                   "shortest_run_steps": shortest,
                                   "window_unit": "steps" if per_step else "episodes",
                                   "windows": [window_label(w) for w in wins], "agents": {}}
        for agent, rs in agents.items():
            rs = sorted(rs, key=lambda r: r.seed)
            a: dict[str, Any] = {"agent": rs[0].agent, "variant": rs[0].variant,
                                 "mode": rs[0].mode,
                                 "seeds": [r.seed for r in rs],
                                 "episodes": min(len(r.rewards) for r in rs), "windows": {}}
            if life is not None and life > 0:
                vals = [lifetime_reward(r.rewards, r.steps, life) for r in rs]
                a["lifetime"] = {**mean_ci(vals).to_dict(), "values": vals}
            for w in wins:
                have = [r for r in rs if len(r.rewards) >= w[1]]
                if not have:
                    continue
                sums = [math.fsum(r.rewards[w[0] - 1:w[1]]) for r in have]
                length = w[1] - w[0] + 1
                a["windows"][window_label(w)] = {
                    **mean_ci(sums).to_dict(), "values": sums,
                    "per_episode": mean_ci([s / length for s in sums]).to_dict(),
                }
            env_out["agents"][agent] = a
        out[env] = env_out
    return out


def _stat(d: dict[str, Any]) -> Stat:
    return Stat(d["mean"], d["ci95"], d["n"])


def reference_windows(runs: Sequence[Run], ref: dict[str, float]) -> dict[str, Stat | None]:
    """Our mean return per episode in each of the reference's windows (None where no run
    has the window's episodes)."""
    out: dict[str, Stat | None] = {}
    for label in ref:
        first, last = parse_windows(label)[0]
        vals = [math.fsum(r.rewards[first - 1:last]) / (last - first + 1)
                for r in runs if len(r.rewards) >= last]
        out[label] = mean_ci(vals) if vals else None
    return out


def render_markdown(summary: dict[str, Any], runs: Sequence[Run],
                    reference: dict[tuple[str, str, str], dict[str, float]] | None = None,
                    title: str = "Experiment summary", preamble: Sequence[str] = ()) -> str:
    """summary.md: per env, a table of cumulative rewards (lifetime and windows), then the
    per-episode means in the reference's windows beside the reference where it has any.

    ``reference`` maps (env, agent, variant) to {window label: mean return per episode}:
    each row is compared with the reference run of its own settings only.
    """
    lines = [f"# {title}", ""]
    lines += list(preamble)
    lines += ["Values: mean ± half-width of the 95% Student-t interval across seeds (no "
              "interval with one seed). Cumulative reward over the first L steps counts the "
              "episode that straddles step L in proportion to its steps before L.", ""]
    for env in sorted(summary):
        e = summary[env]
        lines += [f"## {env}", ""]
        life, nominal = e["lifetime"], e["lifetime_nominal"]
        if nominal is None:
            lines += ["No time-constrained lifetime is defined for this env.", ""]
        elif life < nominal:
            lines += [f"Time-constrained lifetime {nominal:,} steps; the shortest run has "
                      f"{e['shortest_run_steps']:,} steps, so the lifetime column covers the "
                      f"first {life:,} steps of every run.", ""]
        else:
            lines += [f"Time-constrained lifetime {nominal:,} steps.", ""]
        head = ["agent", "seeds"]
        if life:
            head.append(f"cumulative reward, steps 1-{life:,}")
        unit = e.get("window_unit", "episodes")
        head += [f"cumulative reward, {unit} {w}" for w in e["windows"]]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for agent in sorted(e["agents"]):
            a = e["agents"][agent]
            row = [agent, str(len(a["seeds"]))]
            if life:
                row.append(_stat(a["lifetime"]).fmt() if "lifetime" in a else "-")
            row += [_stat(a["windows"][w]).fmt() if w in a["windows"] else "-"
                    for w in e["windows"]]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        keys = {label: (env, a["agent"], a["variant"]) for label, a in e["agents"].items()}
        refs = {label: reference[key] for label, key in keys.items()
                if reference and key in reference}
        mine_by_agent = {label: reference_windows(
            [r for r in runs if r.env == env and r.label == label], ref)
            for label, ref in refs.items()}
        # Only agents with at least one of the reference's windows are worth a table.
        refs = {a: ref for a, ref in refs.items()
                if any(m is not None for m in mine_by_agent[a].values())}
        if refs:
            lines += ["Mean return per episode, in the reference's windows, beside the "
                      "reference C++ implementation (benchmarks/reference/):", ""]
            for agent, ref in sorted(refs.items()):
                labels = list(ref)
                lines += ["| " + " | ".join(["", *labels]) + " |", "|" + "---|" * (len(labels) + 1)]
                ours = [m.fmt() if m is not None else "-"
                        for m in mine_by_agent[agent].values()]
                lines.append("| " + " | ".join([f"{agent} (rtmba)", *ours]) + " |")
                # The reference row is named by its settings alone: it planned its own way.
                a = e["agents"][agent]
                name = f"{a['agent']} [{a['variant']}]" if a["variant"] else a["agent"]
                lines.append("| " + " | ".join([f"{name} (reference)",
                                                *[f"{ref[k]:g}" for k in labels]]) + " |")
                lines.append("")
    return "\n".join(lines) + "\n"


def write_summary(path_md: Path, runs: Sequence[Run], lifetimes: dict[str, int] | None = None,
                  windows: Sequence[tuple[int, int]] | None = None,
                  reference: dict[tuple[str, str, str], dict[str, float]] | None = None,
                  preamble: Sequence[str] = (), title: str = "Experiment summary",
                  ) -> dict[str, Any]:
    """Write summary.md and, beside it, summary.json (the same numbers, unrounded)."""
    summary = summarize(runs, lifetimes, windows)
    text = render_markdown(summary, runs, reference, title=title, preamble=preamble)
    path_md.write_text(text)
    path_md.with_suffix(".json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
