"""Deterministic Taxi: how many steps until TEXPLORE's episodes are optimal?

The figure Littman's tutorial (NIPS 2009) gives for R-Max (flat 4151 steps, factored 1839)
is the number of steps taken before the agent's episodes become optimal. Here an episode
is optimal when its return equals the best return from its start state, found by
breadth-first search on the true deterministic dynamics; "optimal from step N" means the
episode that starts at step N and every later one in the run are optimal (at least
``--tail`` of them).
Runs TEXPLORE in one process (budgeted, K rollouts per action) and prints one JSON
object per seed, then a summary object.

    python benchmarks/taxi_steps_to_optimal.py --seeds 1 2 3 --steps 3000 --ee
    python benchmarks/taxi_steps_to_optimal.py --ee --planner value_iteration --exact-k 1
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import deque
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rtmba.texplore_inprocess import RunConfig, run  # noqa: E402
from services.env.taxi import DELIVER_REWARD, MOVE_REWARD, Taxi  # noqa: E402


def best_return(start: list[float]) -> float:
    """Best episode return from ``start``: the shortest action sequence that delivers."""
    env = Taxi(stochastic=False)
    seen = {tuple(start)}
    frontier = deque([(tuple(start), 0)])
    while frontier:
        state, depth = frontier.popleft()
        for a in range(6):
            env.set_state(state)
            s2, r, terminated, _, _ = env.step(a)
            if terminated:
                # depth moves and pickups at -1 each, then the delivering putdown.
                return depth * MOVE_REWARD + DELIVER_REWARD
            key = tuple(s2.tolist())
            if r == MOVE_REWARD and key not in seen:  # illegal actions never help
                seen.add(key)
                frontier.append((key, depth + 1))
    raise ValueError(f"no delivery possible from {start}")


def steps_to_optimal(returns: list[float], starts: list[list[float]], lengths: list[int],
                     tail: int) -> int | None:
    """Steps before the first episode from which all later finished ones are optimal."""
    optimal = [abs(ret - best_return(s)) < 1e-9 for ret, s in zip(returns, starts, strict=False)]
    first = len(optimal)
    while first > 0 and optimal[first - 1]:
        first -= 1
    if len(optimal) - first < tail:
        return None
    return int(sum(lengths[:first]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--steps", type=int, default=3000, help="steps per run")
    p.add_argument("--rollouts", type=int, default=100, help="K rollouts per action")
    p.add_argument("--tail", type=int, default=10,
                   help="optimal episodes needed at the end of a run to count")
    p.add_argument("--ee", action="store_true",
                   help="explicit exploration (TEXPLORE-EE) instead of greedy")
    p.add_argument("--ee-reward", type=float, default=-0.5)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--planner", default="uct", choices=("uct", "value_iteration"),
                   help="UCT rollouts (K per action) or value iteration on the forest")
    p.add_argument("--exact-k", type=float, default=None,
                   help="plan with experienced rewards and terminations, weight n / (n + k)")
    p.add_argument("--ee-unsure", action="store_true",
                   help="value iteration's EE also raises untried pairs the trees split on")
    args = p.parse_args(argv)
    if args.steps < 1 or args.rollouts < 1 or args.tail < 1:
        p.error("--steps, --rollouts and --tail must be positive")
    try:
        cfg = RunConfig(steps=args.steps, rollouts=args.rollouts, gamma=args.gamma,
                        ee_visits=1 if args.ee else 0,
                        ee_reward=args.ee_reward if args.ee else None,
                        ee_noop=0.5 if args.ee else 0.0, planner=args.planner,
                        exact_k=args.exact_k, ee_unsure=args.ee_unsure)
    except ValueError as exc:
        p.error(str(exc))
    found = []
    for seed in args.seeds:
        res = run(Taxi(stochastic=False, seed=seed), cfg, seed)
        n = steps_to_optimal(res.returns, res.starts, res.lengths, args.tail)
        found.append(n)
        print(json.dumps({"seed": seed, "steps_to_optimal": n, "episodes": len(res.returns),
                          "cumulative": res.cumulative, "seconds": round(res.seconds, 1),
                          "returns": res.returns}), flush=True)
    done = [n for n in found if n is not None]
    print(json.dumps({
        "exploration": "ee" if args.ee else "greedy", "planner": args.planner,
        "rollouts": args.rollouts if args.planner == "uct" else None,
        "exact_k": args.exact_k, "ee_unsure": args.ee_unsure,
        "steps_to_optimal": found,
        "mean": round(sum(done) / len(done), 1) if done else None,
        "reference": {"flat_rmax": 4151, "factored_rmax": 1839},
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
