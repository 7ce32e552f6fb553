"""Root-parallel planning: P planner processes searching the same root, values merged.

A TEXPLORE model of Taxi is learned from ``--experiences`` random steps. For each of
``--roots`` states the agent met, P worker processes (each a UCT planner, the planner
service's own core, with its own seed) search from the root at once, and their action
values are merged by the actor's own policy table (services/actor/policy_table.py:
rollout-weighted). Two ways to spend the planners:

- ``split``: the actor's budget of K rollouts shared, K/P each (what ``rtmba run
  --planners P --rollouts K`` does): the same search, sooner;
- ``each``: K rollouts each: P times the search in the same wall time.

For each P it reports the rollouts per second over the roots (wall time from the first
worker's start to the last one's answer, so the cost of parallelism is counted), the CPUs
the planners had on average (their CPU time over the wall time: on a machine busy with
other work, fewer than P), and the
action quality: how often the merged greedy action is among the best actions of one long
search (``--reference-factor`` x K rollouts, another seed) from the same root on the same
model. One JSON object:

    {"cpus": 2, "by_planners": {"1": {"split": {"rollouts_per_s", "agreement"}, "each":
     {...}}, "2": {...}, "4": {...}}, ...}

    python benchmarks/root_parallel.py --planners 1,2,4 --rollouts 1000 --roots 40
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.actor.policy_table import PolicyTable  # noqa: E402
from services.agents import make_learner, make_planner  # noqa: E402
from services.env.registry import make_env  # noqa: E402
from services.learner.agents import absorb  # noqa: E402
from shared.config import LearnerConfig, PlannerConfig  # noqa: E402
from shared.messages import Policy  # noqa: E402
from shared.transition import Transition  # noqa: E402


def learned_model(env_name: str, experiences: int, seed: int
                  ) -> tuple[dict[str, Any], list[np.ndarray]]:
    """A TEXPLORE model from random play, and the distinct non-terminal states met."""
    env = make_env(env_name, {}, seed)
    rng = np.random.default_rng(seed)
    learner = make_learner(env.spec, LearnerConfig(agent="texplore", seed=seed))
    batch, states = [], {}
    s, _ = env.reset(seed=seed)
    episode = 0
    for _ in range(experiences):
        a = int(rng.integers(env.spec.num_actions))
        s2, r, terminated, truncated, _ = env.step(a)
        batch.append(Transition(np.asarray(s, float), a, float(r), np.asarray(s2, float),
                                bool(terminated), bool(truncated)))
        states[np.asarray(s, float).tobytes()] = np.asarray(s, float)
        s = s2
        if terminated or truncated:
            episode += 1
            s, _ = env.reset(seed=seed * 1000 + episode)
    absorb(learner, batch)
    return learner.snapshot(), list(states.values())


def _worker(conn: Connection, env_name: str, model: dict[str, Any]) -> None:
    spec = make_env(env_name, {}, 0).spec
    core = None
    while True:
        cmd = conn.recv()
        if cmd[0] == "stop":
            return
        if cmd[0] == "prepare":  # a fresh search (not timed): seed and budget
            _, seed, budget = cmd
            core = make_planner(spec, PlannerConfig(algorithm="uct", seed=seed),
                                budget_rollouts=budget)
            core.load_model(model)
            conn.send("ready")
        elif cmd[0] == "plan":
            root = cmd[1]
            assert core is not None
            cpu = time.process_time()
            rows = core.step(root, True, True, 1.0)
            conn.send((rows.q[0], rows.rollouts, time.process_time() - cpu))


class Planners:
    """P persistent worker processes, as P planner services would be."""

    def __init__(self, p: int, env_name: str, model: dict[str, Any]) -> None:
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        for _ in range(p):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(theirs, env_name, model), daemon=True)
            proc.start()
            self.conns.append(mine)
            self.procs.append(proc)

    def search(self, root: np.ndarray, seeds: list[int], budget: int
               ) -> tuple[list[tuple[np.ndarray, int]], float, float]:
        """Each planner's (values, rollouts), the wall time of the search, and the CPU
        time the planners got in it, together."""
        for conn, seed in zip(self.conns, seeds, strict=True):
            conn.send(("prepare", seed, budget))
        for conn in self.conns:
            conn.recv()
        started = time.perf_counter()
        for conn in self.conns:
            conn.send(("plan", root))
        answers = [conn.recv() for conn in self.conns]
        return ([(q, n) for q, n, _ in answers], time.perf_counter() - started,
                sum(c for _, _, c in answers))

    def close(self) -> None:
        for conn in self.conns:
            conn.send(("stop",))
        for proc in self.procs:
            proc.join(timeout=10)


def merged_action(root: np.ndarray, parts: list[tuple[np.ndarray, int]], seq: int) -> int:
    table = PolicyTable()
    for i, (q, n) in enumerate(parts):
        table.merge(Policy(run="bench", planner_id=f"planner{i}", version=1, root_seq=seq,
                           root_env="env0", rollouts=int(n), states=root[None, :],
                           q=np.asarray(q)[None, :]))
    row = table.lookup(root)
    assert row is not None
    return int(np.argmax(row.q))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--planners", default="1,2,4")
    p.add_argument("--env", default="taxi")
    p.add_argument("--rollouts", type=int, default=1000, help="K, the actor's budget")
    p.add_argument("--roots", type=int, default=40)
    p.add_argument("--experiences", type=int, default=1500)
    p.add_argument("--reference-factor", type=int, default=20)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    sizes = sorted({int(x) for x in args.planners.split(",")})
    if min(sizes) < 1 or args.rollouts < max(sizes) or args.roots < 1:
        p.error("--planners sizes must be >= 1 and --rollouts at least the largest")
    model, states = learned_model(args.env, args.experiences, args.seed)
    rng = np.random.default_rng(args.seed)
    roots = [states[i] for i in rng.choice(len(states), min(args.roots, len(states)),
                                           replace=False)]
    reference_planner = Planners(1, args.env, model)
    best: list[set[int]] = []
    for i, root in enumerate(roots):
        (parts, _, _) = reference_planner.search(root, [100_000 + i],
                                              args.rollouts * args.reference_factor)
        q = parts[0][0]
        best.append({int(a) for a in np.flatnonzero(q >= q.max() - 1e-9)})
    reference_planner.close()
    out: dict[str, Any] = {}
    for size in sizes:
        planners = Planners(size, args.env, model)
        planners.search(roots[0], list(range(size)), 10)  # compile and warm up, not counted
        result: dict[str, Any] = {}
        for mode, budget in (("split", -(-args.rollouts // size)), ("each", args.rollouts)):
            if mode == "each" and size == 1:
                result[mode] = result["split"]
                continue
            wall, cpu, rollouts, agree = 0.0, 0.0, 0, 0
            for i, root in enumerate(roots):
                seeds = [args.seed * 1000 + i * 16 + j for j in range(size)]
                parts, took, used = planners.search(root, seeds, budget)
                wall += took
                cpu += used
                rollouts += sum(n for _, n in parts)
                agree += merged_action(root, parts, i) in best[i]
            result[mode] = {"rollouts_per_planner": budget, "rollouts": rollouts,
                            "wall_s": round(wall, 3),
                            "rollouts_per_s": round(rollouts / wall, 1),
                            "decision_ms": round(1e3 * wall / len(roots), 2),
                            # CPUs the planners had on average: all P would be P.
                            "cpus_used": round(cpu / wall, 2),
                            "agreement": round(agree / len(roots), 3)}
        planners.close()
        out[str(size)] = result
        print(json.dumps({str(size): result}), file=sys.stderr, flush=True)
    base = out[str(sizes[0])]["split"]["rollouts_per_s"]
    print(json.dumps({
        "env": args.env, "cpus": os.cpu_count(), "rollouts": args.rollouts,
        "roots": len(roots), "reference_rollouts": args.rollouts * args.reference_factor,
        "by_planners": out,
        "speedup_split": {k: round(v["split"]["rollouts_per_s"] / base, 2)
                          for k, v in out.items()},
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
