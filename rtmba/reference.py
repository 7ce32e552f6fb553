"""The reference C++ implementation's figures (``benchmarks/reference/``): its curves, one
run per (env, agent, variant, seed), and its window means, by the settings' names of
:func:`rtmba.runs.run_variant` ("" = the reference's defaults)."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

from rtmba.runs import Run

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "benchmarks" / "reference"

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
