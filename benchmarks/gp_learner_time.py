"""GP-RMAX's learner: the time of one update at 100, 300 and 1,000 experiences.

Random-policy transitions of the real env (``services.env.registry.make_env``) go one by
one to ``GPModelLearner``: with its default options, and once more with ``max_points``
raised and the skip rule off (``skip_error`` 0), so that every experience is really held
(the default keeps at most 300 points per action and skips what it already predicts).
Every ``absorb([t])`` is timed (wall clock, and the process's CPU time, which other work
on the machine does not inflate), the way the learner service calls it for one
experience: the processes' update, a slice of any refit in hand, and the predictions
written out on the grid for that action. Each call falls in one class, told apart by the
learner's counters: a slice (it did some of a refit's counted work, besides its add or
skip), an add (the data grows by a block, hyperparameters kept) or a skip (the processes
already predicted the experience; nothing is added). Per checkpoint: the next
``--updates`` calls by class, the points held, and the msgpack size of ``snapshot()``
(``shared.codec``). Per run: every call's median, p99 and max, and apart each refit
finished: the calls it was spread over and their summed time, its evaluations and node
chunks; and the grid's size. Prints one JSON object.

    python benchmarks/gp_learner_time.py --envs mountaincar,bicycle --at 100,300,1000
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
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
    """Count, median, p90, p99 and max in milliseconds (None when there are no times)."""
    if not times_s:
        return {"count": 0, "median_ms": None, "p90_ms": None, "p99_ms": None,
                "max_ms": None}
    ms = np.array(times_s) * 1e3
    return {"count": len(ms), "median_ms": round(float(np.median(ms)), 2),
            "p90_ms": round(float(np.percentile(ms, 90)), 2),
            "p99_ms": round(float(np.percentile(ms, 99)), 2),
            "max_ms": round(float(np.max(ms)), 2)}


@dataclass(frozen=True)
class Call:
    """One ``absorb([t])``: its class, wall and CPU seconds, and the refit it sliced (the
    refits finished before it, plus one; 0 when it did no refit work)."""

    kind: str
    wall: float
    cpu: float
    refit: int


KINDS = ("slice", "add", "skip")


def timed_absorbs(learner: GPModelLearner, batch: list[Transition]) -> list[Call]:
    """``absorb([t])`` for each transition, classed by the learner's counters."""
    out: list[Call] = []
    for t in batch:
        skipped, finished = learner.skipped, learner.refits_done
        started, started_cpu = time.perf_counter(), time.process_time()
        learner.absorb([t])
        wall, cpu = time.perf_counter() - started, time.process_time() - started_cpu
        sliced = learner.last_slice_work > 0
        kind = "slice" if sliced else "skip" if learner.skipped > skipped else "add"
        out.append(Call(kind, wall, cpu, finished + 1 if sliced else 0))
    return out


def by_class(calls: list[Call]) -> dict[str, Any]:
    """Wall times all together and per class, and the CPU times all together."""
    return {"all": summary([c.wall for c in calls]),
            "all_cpu": summary([c.cpu for c in calls]),
            **{kind: summary([c.wall for c in calls if c.kind == kind]) for kind in KINDS}}


def timed_updates(learner: GPModelLearner, batch: list[Transition]) -> dict[str, Any]:
    """The time of each ``absorb([t])``, all together and per class."""
    return by_class(timed_absorbs(learner, batch))


def refits_spread(learner: GPModelLearner, calls: list[Call]) -> list[dict[str, Any]]:
    """Each refit finished: its points, the calls it was spread over, their summed and
    largest wall time (what the refit cost the updates, their adds included), and its
    counted work."""
    rows = []
    for record in learner.finished_refits:
        mine = [c for c in calls if c.refit == record.serial]
        rows.append({"action": record.action, "points": record.points,
                     "calls": record.slices, "evaluations": record.evaluations,
                     "chunks": record.chunks, "work": record.work,
                     "total_ms": round(sum(c.wall for c in mine) * 1e3, 1),
                     "total_cpu_ms": round(sum(c.cpu for c in mine) * 1e3, 1),
                     "max_call_ms": round(max((c.wall for c in mine), default=0.0) * 1e3, 2)})
    return rows


def measure(env_name: str, checkpoints: list[int], updates: int, max_points: int | None,
            seed: int = 0, refit_work: int | None = None) -> dict[str, Any]:
    """One learner fed the env's random transitions one at a time; a row per checkpoint,
    with the calls on the way there apart (a window of ``updates`` rarely holds a refit)."""
    data = random_transitions(env_name, max(checkpoints) + updates, seed)
    spec = make_env(env_name, None, seed).spec
    work = {} if refit_work is None else {"refit_work": refit_work}
    options = (GPOptions(**work) if max_points is None  # type: ignore[arg-type]
               else GPOptions(max_points=max_points, skip_error=0.0,
                              **work))  # type: ignore[arg-type]
    learner = GPModelLearner(spec, options, seed=seed)
    rows: list[dict[str, Any]] = []
    every: list[Call] = []
    fed = 0
    for checkpoint in sorted(checkpoints):
        on_the_way = timed_absorbs(learner, data[fed:checkpoint])
        every += on_the_way
        fed = max(fed, checkpoint)
        held = [len(points) for points in learner.inputs]
        started = time.perf_counter()
        size = len(encode(learner.snapshot()))
        snapshot_ms = (time.perf_counter() - started) * 1e3
        row: dict[str, Any] = {
            "experiences": checkpoint, "points_held": sum(held), "points_per_action": held,
            "snapshot_bytes": size, "snapshot_encode_ms": round(snapshot_ms, 2),
            "on_the_way": by_class(on_the_way)}
        window = timed_absorbs(learner, data[fed:fed + updates])
        every += window
        row.update(by_class(window))
        fed += updates
        rows.append(row)
        print(json.dumps({"env": env_name, "max_points": options.max_points,
                          "skip_error": options.skip_error, **row}),
              file=sys.stderr, flush=True)
    learner.close()
    return {"env": env_name, "dim": spec.dim, "actions": spec.num_actions,
            "max_points": options.max_points, "skip_error": options.skip_error,
            "refit_work": options.refit_work, "grid_nodes": learner.grid.size,
            "grid": [int(n) for n in learner.grid.counts],
            "every_call": by_class(every), "refits": refits_spread(learner, every),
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
    parser.add_argument("--refit-work", type=int, default=None,
                        help="the learner's refit_work (default: its own; 0: each refit "
                             "whole in the update that asks for it)")
    args = parser.parse_args(argv)
    checkpoints = [int(n) for n in args.at.split(",")]
    variants: list[int | None] = [None] + ([args.max_points] if args.max_points else [])
    runs = [measure(env, checkpoints, args.updates, points, args.seed, args.refit_work)
            for env in args.envs.split(",") for points in variants]
    print(json.dumps({"updates_per_checkpoint": args.updates, "seed": args.seed,
                      "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
                      "load_average": [round(v, 2) for v in os.getloadavg()],
                      "runs": runs}, indent=1))


if __name__ == "__main__":
    main()
