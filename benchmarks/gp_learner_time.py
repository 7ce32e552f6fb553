"""GP-RMAX's learner: the time of one update at 100, 300 and 1,000 experiences.

Random-policy transitions of the real env (``services.env.registry.make_env``) go one by
one to ``GPModelLearner``: with its default options, and once more with ``max_points``
raised and the skip rule off (``skip_error`` 0), so that every experience is really held
(the default keeps at most 300 points per action and skips what it already predicts).
Every ``absorb([t])`` is timed, the way the learner service calls it for one experience:
the processes' update and the predictions written out on the grid for that action. Each
call falls in one class, told apart by the learner's counters: a refit (the hyperparameters
chosen again), an add (the data grows by a block, hyperparameters kept) or a skip (the
processes already predicted the experience; nothing is added). Per checkpoint: the next
``--updates`` calls by class, the refits on the way there from the last checkpoint (a
window of 20 rarely holds one), the points held, and the msgpack size of ``snapshot()``
(``shared.codec``); per run the grid's size. Prints one JSON object.

    python benchmarks/gp_learner_time.py --envs mountaincar,bicycle --at 100,300,1000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

# Before numpy loads OpenBLAS: one BLAS thread, as every rtmba process runs.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.env.registry import make_env  # noqa: E402
from services.learner.gp_learner import GPModelLearner, GPOptions  # noqa: E402
from shared.codec import encode  # noqa: E402
from shared.transition import Transition  # noqa: E402


def random_transitions(env_name: str, count: int, seed: int) -> list[Transition]:
    """``count`` transitions of a uniformly random policy, episodes restarted at their end
    (the task's or the env's own time limit)."""
    env = make_env(env_name, None, seed)
    rng = np.random.default_rng(seed)
    out: list[Transition] = []
    s, _ = env.reset(seed=seed)
    while len(out) < count:
        a = int(rng.integers(env.spec.num_actions))
        s2, r, terminated, truncated, _ = env.step(a)
        out.append(Transition(np.asarray(s, dtype=np.float64), a, float(r),
                              np.asarray(s2, dtype=np.float64), bool(terminated),
                              bool(truncated)))
        s = s2
        if terminated or truncated:
            s, _ = env.reset()
    return out


def summary(times_s: list[float]) -> dict[str, Any]:
    """Count, median, p90 and max in milliseconds (None when there are no times)."""
    if not times_s:
        return {"count": 0, "median_ms": None, "p90_ms": None, "max_ms": None}
    ms = np.array(times_s) * 1e3
    return {"count": len(ms), "median_ms": round(float(np.median(ms)), 2),
            "p90_ms": round(float(np.percentile(ms, 90)), 2),
            "max_ms": round(float(np.max(ms)), 2)}


def timed_absorbs(learner: GPModelLearner, batch: list[Transition]
                  ) -> list[tuple[str, float]]:
    """``absorb([t])`` for each transition: (its class by the learner's counters, seconds)."""
    out: list[tuple[str, float]] = []
    for t in batch:
        refits, skipped = learner.refits, learner.skipped
        started = time.perf_counter()
        learner.absorb([t])
        took = time.perf_counter() - started
        out.append(("refit" if learner.refits > refits
                    else "skip" if learner.skipped > skipped else "add", took))
    return out


def timed_updates(learner: GPModelLearner, batch: list[Transition]) -> dict[str, Any]:
    """The time of each ``absorb([t])``, all together and per class."""
    times = timed_absorbs(learner, batch)
    return {"all": summary([took for _, took in times]),
            **{kind: summary([took for k, took in times if k == kind])
               for kind in ("refit", "add", "skip")}}


def measure(env_name: str, checkpoints: list[int], updates: int, max_points: int | None,
            seed: int = 0) -> dict[str, Any]:
    """One learner fed the env's random transitions one at a time; a row per checkpoint,
    with the refits on the way there (a window of ``updates`` rarely holds one)."""
    data = random_transitions(env_name, max(checkpoints) + updates, seed)
    spec = make_env(env_name, None, seed).spec
    options = (GPOptions() if max_points is None
               else GPOptions(max_points=max_points, skip_error=0.0))
    learner = GPModelLearner(spec, options, seed=seed)
    rows: list[dict[str, Any]] = []
    fed = 0
    for checkpoint in sorted(checkpoints):
        on_the_way = timed_absorbs(learner, data[fed:checkpoint])
        fed = max(fed, checkpoint)
        held = [len(points) for points in learner.inputs]
        started = time.perf_counter()
        size = len(encode(learner.snapshot()))
        snapshot_ms = (time.perf_counter() - started) * 1e3
        row: dict[str, Any] = {
            "experiences": checkpoint, "points_held": sum(held), "points_per_action": held,
            "snapshot_bytes": size, "snapshot_encode_ms": round(snapshot_ms, 2),
            "refits_before": summary([took for kind, took in on_the_way if kind == "refit"])}
        row.update(timed_updates(learner, data[fed:fed + updates]))
        fed += updates
        rows.append(row)
        print(json.dumps({"env": env_name, "max_points": options.max_points,
                          "skip_error": options.skip_error, **row}),
              file=sys.stderr, flush=True)
    return {"env": env_name, "dim": spec.dim, "actions": spec.num_actions,
            "max_points": options.max_points, "skip_error": options.skip_error,
            "grid_nodes": learner.grid.size, "grid": [int(n) for n in learner.grid.counts],
            "checkpoints": rows}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="mountaincar,bicycle")
    parser.add_argument("--at", default="100,300,1000", help="experiences at each checkpoint")
    parser.add_argument("--updates", type=int, default=20, help="updates timed per checkpoint")
    parser.add_argument("--max-points", type=int, default=1000,
                        help="the second run's max_points, every experience held "
                             "(0: only the default run)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    checkpoints = [int(n) for n in args.at.split(",")]
    variants: list[int | None] = [None] + ([args.max_points] if args.max_points else [])
    runs = [measure(env, checkpoints, args.updates, points, args.seed)
            for env in args.envs.split(",") for points in variants]
    print(json.dumps({"updates_per_checkpoint": args.updates, "seed": args.seed,
                      "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
                      "load_average": [round(v, 2) for v in os.getloadavg()],
                      "runs": runs}, indent=1))


if __name__ == "__main__":
    main()
