"""Fuzz every subscriber's parsing path and count what happened.

For each target in tests/unit/fuzz_targets.py (what the env, actor, learner and planner
parse), feeds random bytes, truncated valid payloads and mutated valid messages, and
prints one JSON object: per target the inputs tried, accepted, rejected by reason, and
crashes (any exception other than a counted rejection; the target is 0).

    python benchmarks/fuzz.py --per-target 20000
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.codec import encode  # noqa: E402
from tests.unit.fuzz_targets import TARGETS, deliver, mutate  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-target", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    report: dict[str, dict] = {}
    total = Counter()
    for name, msg_type, check, valid in TARGETS:
        outcomes: Counter[str] = Counter()
        crashes: list[str] = []
        base = encode(valid)
        for i in range(args.per_target):
            kind = i % 3
            if kind == 0:
                payload = rng.bytes(int(rng.integers(0, 300)))
            elif kind == 1:
                payload = base[: int(rng.integers(0, len(base)))]
            else:
                try:
                    payload = encode(mutate(valid, rng))
                except (TypeError, OverflowError, ValueError):
                    outcomes["unencodable"] += 1
                    continue
            try:
                outcomes[deliver(payload, msg_type, check)] += 1
            except Exception:  # noqa: BLE001 - a crash is what we count
                outcomes["crash"] += 1
                if len(crashes) < 3:
                    crashes.append(traceback.format_exc(limit=3))
        rejected = {k.split(":", 1)[1]: v for k, v in outcomes.items() if k.startswith("rejected")}
        report[name] = {
            "tried": args.per_target, "accepted": outcomes["accepted"],
            "rejected": sum(rejected.values()),
            "rejected_by_reason": dict(sorted(rejected.items())),
            "unencodable": outcomes["unencodable"], "crashes": outcomes["crash"],
        }
        if crashes:
            report[name]["crash_samples"] = crashes
        total.update({"tried": args.per_target, "accepted": outcomes["accepted"],
                      "rejected": sum(rejected.values()), "crashes": outcomes["crash"]})
    report["total"] = dict(total)
    print(json.dumps(report, indent=2))
    return 1 if total["crashes"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
