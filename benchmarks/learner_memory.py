"""The learner's memory as its experiences grow: a run's logged experiences replayed into
the learner the learner service builds (the run's own learner config), in batches of 10
with a snapshot every 50 experiences, as the service does when it keeps up.

Prints one JSON object: the resident set (MB) after every ``--every`` experiences, and its
growth from the first checkpoint to the last per 1,000 experiences. The log's records are
read (and turned into transitions) before the learner is built; ``baseline_mb`` is the
process with them and before any experience, so ``rss_mb - baseline_mb`` is the learner's.

    python benchmarks/learner_memory.py RUN_DIR --experiences 12000 --every 2000

RUN_DIR is a finished ``rtmba run`` directory (its config.toml and its actor's
state/actor-*/experiences.log), e.g. one of ``benchmarks/footprint.py --out DIR``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agents import make_learner  # noqa: E402
from services.env.registry import make_env  # noqa: E402
from shared.config import load  # noqa: E402
from shared.experience_log import read_log  # noqa: E402
from shared.validation import experience_to_transition  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status (Linux only)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path, help="a finished rtmba run directory")
    p.add_argument("--experiences", type=int, default=12000, help="experiences to replay")
    p.add_argument("--every", type=int, default=2000, help="measure after this many")
    args = p.parse_args()
    logs = sorted(args.run_dir.glob("state/actor-*/experiences.log"))
    if not logs:
        p.error(f"{args.run_dir} has no state/actor-*/experiences.log: give a finished "
                "rtmba run directory")
    config = load(args.run_dir / "config.toml")
    records = read_log(logs[0])[: args.experiences]
    if len(records) < args.experiences:
        p.error(f"{logs[0]} holds {len(records)} experiences, fewer than --experiences")
    transitions = [experience_to_transition(r) for r in records]
    del records
    spec = make_env(config.env.name, config.env.options, config.env.seed).spec
    learner = make_learner(spec, config.learner)
    baseline = rss_mb()
    points: list[dict[str, Any]] = []
    started = time.monotonic()
    for i in range(0, len(transitions), 10):
        learner.absorb(transitions[i:i + 10])
        done = min(i + 10, len(transitions))
        if done % 50 == 0:
            learner.snapshot()
        if done % args.every == 0:
            points.append({"experiences": done, "rss_mb": round(rss_mb(), 1),
                           "s": round(time.monotonic() - started, 1)})
    first, last = points[0], points[-1]
    per_1000 = (last["rss_mb"] - first["rss_mb"]) / max(
        1, (last["experiences"] - first["experiences"]) / 1000)
    print(json.dumps({"what": f"{config.learner.agent} learner memory, {config.env.name}",
                      "log": str(logs[0]), "baseline_mb": round(baseline, 1),
                      "points": points, "growth_mb_per_1000": round(per_1000, 2)}, indent=1))


if __name__ == "__main__":
    main()
