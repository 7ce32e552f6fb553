"""Taxi's haystack: where a run's -10 pickups and putdowns went, and when each was found.

Reads run directories: the actor's experience log of an ``rtmba run --run-dir DIR`` (on the
bus or ``--local``; an older directory's ``result.json`` too), and prints one JSON object per
run, then their sum. Every illegal action in the first ``--steps`` steps falls in one class:

- ``pickup_passenger_aboard``: pickup with the passenger already in the taxi;
- ``pickup_elsewhere``: pickup away from the passenger's landmark, on a cell where pickup
  had never been tried with that passenger position (the search itself);
- ``pickup_elsewhere_cell_tried``: the same, but the cell had been tried for that
  passenger position with another destination (the destination does not matter to pickup,
  the exact-state count does not know it);
- ``putdown_no_passenger``: putdown with the passenger not aboard;
- ``putdown_elsewhere``: putdown with the passenger aboard, away from the destination.

``repeats`` counts illegal tries of a (state, action) tried before. ``found`` gives the step
at which each pickup landmark and each destination first worked.

    python benchmarks/taxi_haystack.py runs/taxi-vi/seed1 runs/taxi-vi/seed2
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.env.taxi import DELIVER_REWARD, LANDMARKS, PICKUP, PUTDOWN  # noqa: E402
from shared.experience_log import read_log  # noqa: E402

ILLEGAL = -10.0
IN_TAXI = 4
CLASSES = ("pickup_passenger_aboard", "pickup_elsewhere", "pickup_elsewhere_cell_tried",
           "putdown_no_passenger", "putdown_elsewhere")


def load_steps(run_dir: Path) -> list[tuple[tuple[int, ...], int, float]]:
    """(state, action, reward) of every step of a run, in order."""
    result = run_dir / "result.json"
    if result.exists():
        data = json.loads(result.read_text())
        if "states" not in data:
            raise ValueError(f"{result} has no states: rerun it (older runs kept rewards only)")
        return [(tuple(int(v) for v in s), int(a), float(r))
                for s, a, r in zip(data["states"], data["actions"], data["rewards"], strict=True)]
    logs = sorted(run_dir.glob("state/actor-*/experiences.log"))
    if not logs:
        raise ValueError(f"{run_dir}: neither result.json nor state/actor-*/experiences.log")
    return [(tuple(int(v) for v in rec["s"]), int(rec["a"]), float(rec["r"]))
            for rec in read_log(logs[0])]


def classify(steps: list[tuple[tuple[int, ...], int, float]]) -> dict:
    classes: Counter[str] = Counter()
    tried_pairs: set[tuple[tuple[int, ...], int]] = set()
    tried_pickup_cells: set[tuple[int, int, int]] = set()
    found: dict[str, int] = {}
    repeats = 0
    for t, (state, action, reward) in enumerate(steps):
        row, col, passenger, dest = state
        if action == PICKUP and reward != ILLEGAL:
            found.setdefault(f"pickup_at_landmark_{passenger}", t)
        if action == PUTDOWN and reward == DELIVER_REWARD:
            found.setdefault(f"delivery_to_landmark_{dest}", t)
        if reward != ILLEGAL or action not in (PICKUP, PUTDOWN):
            continue
        if (state, action) in tried_pairs:
            repeats += 1
        tried_pairs.add((state, action))
        if action == PICKUP:
            if passenger == IN_TAXI:
                classes["pickup_passenger_aboard"] += 1
            else:
                cell = (row, col, passenger)
                classes["pickup_elsewhere_cell_tried" if cell in tried_pickup_cells
                        else "pickup_elsewhere"] += 1
                tried_pickup_cells.add(cell)
        elif passenger != IN_TAXI:
            classes["putdown_no_passenger"] += 1
        else:
            classes["putdown_elsewhere"] += 1
    rewards = [r for _, _, r in steps]
    windows = range(0, len(steps), 500)
    return {
        "steps": len(steps), "cumulative": sum(rewards),
        "illegal": sum(classes.values()), "classes": {c: classes[c] for c in CLASSES},
        "repeats": repeats,
        "deliveries": sum(1 for r in rewards if r == DELIVER_REWARD),
        "illegal_per_500_steps": [sum(1 for r in rewards[i:i + 500] if r == ILLEGAL)
                                  for i in windows],
        "found": dict(sorted(found.items(), key=lambda kv: kv[1])),
        "all_found_by": max(found.values()) if len(found) == 2 * len(LANDMARKS) else None,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR")
    p.add_argument("--steps", type=int, default=6000, help="the first N steps of each run")
    args = p.parse_args(argv)
    if args.steps < 1:
        p.error("--steps must be positive")
    total: Counter[str] = Counter()
    for run_dir in args.runs:
        try:
            report = classify(load_steps(run_dir)[: args.steps])
        except (OSError, ValueError, KeyError) as exc:
            print(f"taxi_haystack: {run_dir}: {exc}", file=sys.stderr)
            return 2
        total.update(report["classes"])
        print(json.dumps({"run": str(run_dir), **report}), flush=True)
    print(json.dumps({"runs": len(args.runs), "classes": dict(total),
                      "illegal": sum(total.values())}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
