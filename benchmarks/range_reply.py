"""What an actor pays to answer a learner's range query: one reply of 2,000 logged
experiences (the most a reply carries), built as validated models and dumped, or built in
its wire form directly (``shared.messages.experience_batch_wire``, what the actor does).

The reply is built on a bus thread of the actor's process, so its time is time the tick
thread may wait for the interpreter. Records are made as the actor's loop makes them
(Taxi-sized states), read back from a real experience log on disk.

Prints one JSON object: per way the median milliseconds over ``--repeats`` and the encoded
bytes, and the ratio of the two medians.

    python benchmarks/range_reply.py
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.codec import encode  # noqa: E402
from shared.experience_log import ExperienceLog  # noqa: E402
from shared.messages import Experience, ExperienceBatch, experience_batch_wire  # noqa: E402


def _log(path: Path, n: int) -> ExperienceLog:
    rng = np.random.default_rng(1)
    log = ExperienceLog(path, memory=n)
    for i in range(n):
        log.append({"seq": i, "episode": i // 50, "step": i % 50,
                    "s": [float(x) for x in rng.integers(0, 5, 7)], "a": int(rng.integers(6)),
                    "r": -1.0, "s2": [float(x) for x in rng.integers(0, 5, 7)],
                    "terminal": False, "truncated": False, "model_version": i, "obs_seq": i + 1})
    return log


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiences", type=int, default=2000)
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args()
    if args.experiences < 1 or args.repeats < 1:
        p.error("--experiences and --repeats must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        log = _log(Path(tmp) / "experiences.log", args.experiences)
        records = log.range(0, args.experiences - 1, limit=args.experiences)
        log.close()

    def as_models() -> bytes:
        return encode(ExperienceBatch(run="r", source="actor0", experiences=[
            Experience(run="r", actor_id="actor0", env_id="env0", **r) for r in records]
        ).model_dump())

    def as_wire() -> bytes:
        return encode(experience_batch_wire("r", "actor0", "actor0", "env0", records))

    out = {}
    for name, build in (("models", as_models), ("wire", as_wire)):
        times = []
        for _ in range(args.repeats):
            started = time.perf_counter()
            payload = build()
            times.append((time.perf_counter() - started) * 1e3)
        out[name] = {"median_ms": round(statistics.median(times), 2), "bytes": len(payload)}
    print(json.dumps({"experiences": args.experiences, **out,
                      "models_over_wire": round(out["models"]["median_ms"]
                                                / out["wire"]["median_ms"], 1)}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
