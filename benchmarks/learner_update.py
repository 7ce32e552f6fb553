"""TEXPLORE learner update latency on Taxi: an experience's arrival to its snapshot's bytes.

Per update it does what the learner service does for one new experience: the agent
absorbs it (C4.5 forests, incremental rebuilds), builds the flat snapshot, ``to_dict``, wraps
it in a ``ModelSnapshot`` message and msgpack-encodes it (``shared.codec``), i.e. everything
before ``Publisher.put`` hands the bytes to zenoh. The model is first trained on N
transitions of a random policy; the median (and p90) over ``--updates`` further single
updates is reported at N = 1,000 and 5,000. Prints one JSON object.

    python benchmarks/learner_update.py --updates 200
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agents import make_learner  # noqa: E402
from services.env.registry import make_env  # noqa: E402
from shared.codec import encode  # noqa: E402
from shared.config import LearnerConfig  # noqa: E402
from shared.messages import ModelSnapshot  # noqa: E402
from shared.transition import Transition  # noqa: E402

TARGET_MS_AT_5000 = 100.0


def random_transitions(n: int, seed: int) -> list[Transition]:
    """``n`` transitions of a uniformly random policy on stochastic Taxi (1000-step cap)."""
    env = make_env("taxi", None, seed)
    rng = np.random.default_rng(seed)
    out: list[Transition] = []
    s, _ = env.reset(seed=seed)
    steps = 0
    while len(out) < n:
        a = int(rng.integers(env.spec.num_actions))
        s2, r, terminated, _, _ = env.step(a)
        out.append(Transition(s, a, float(r), s2, bool(terminated)))
        steps += 1
        s = s2
        if terminated or steps >= 1000:
            s, _ = env.reset()
            steps = 0
    return out


def one_update(agent: Any, t: Transition, version: int) -> tuple[float, dict]:
    started = time.perf_counter()
    agent.absorb([t])
    t1 = time.perf_counter()
    snap = agent.model.snapshot()
    t2 = time.perf_counter()
    d = snap.to_dict()
    msg = ModelSnapshot(run="bench", learner_id="learner0", agent="texplore", version=version,
                        experience_seq=version, learned=agent.model.num_experiences, model=d,
                        t=time.time())
    payload = encode(msg.model_dump())
    t3 = time.perf_counter()
    return (t3 - started) * 1e3, {"absorb": (t1 - started) * 1e3, "snapshot": (t2 - t1) * 1e3,
                                  "to_dict_encode": (t3 - t2) * 1e3, "bytes": len(payload)}


def measure(at: int, updates: int, seed: int) -> dict:
    data = random_transitions(at + updates, seed)
    agent = make_learner(make_env("taxi", None, seed).spec,
                         LearnerConfig(agent="texplore", seed=seed))
    agent.absorb(data[:at])
    agent.model.snapshot()  # warm the flat-tree cache, as a running learner has it
    totals, parts = [], []
    for k, t in enumerate(data[at:at + updates]):
        ms, part = one_update(agent, t, k + 1)
        totals.append(ms)
        parts.append(part)
    med = {k: round(float(np.median([p[k] for p in parts])), 3) for k in parts[0]}
    return {"median_ms": round(float(np.median(totals)), 3),
            "p90_ms": round(float(np.percentile(totals, 90)), 3),
            "max_ms": round(float(np.max(totals)), 3), "median_parts_ms": med}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=200, help="updates timed at each size")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    # Compile the jitted code first so it is not timed.
    warm = make_learner(make_env("taxi", None, 0).spec, LearnerConfig(agent="texplore"))
    for t in random_transitions(50, 0):
        one_update(warm, t, 1)
    r1 = measure(1000, args.updates, args.seed)
    r5 = measure(5000, args.updates, args.seed)
    print(json.dumps({
        "what": "absorb + snapshot + to_dict + ModelSnapshot msgpack encode, one experience",
        "updates": args.updates,
        "latency_ms_at_1000": r1["median_ms"], "latency_ms_at_5000": r5["median_ms"],
        "target_ms_at_5000": TARGET_MS_AT_5000,
        "meets_target": r5["median_ms"] < TARGET_MS_AT_5000,
        "at_1000": r1, "at_5000": r5,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
