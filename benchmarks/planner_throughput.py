"""UCT planner throughput on a fixed, trained TEXPLORE Taxi model, beside the reference.

Trains a TexploreModel in process on ``--train`` transitions of a uniformly random policy
on stochastic Taxi, hands its snapshot to one UCTPlanner (greedy, gamma 0.99, depth 200 by
default), then plans ``--rollouts`` rollouts from each of ``--roots`` states drawn from the
training data (values persist across roots, as in a run). The first root is planned before
timing so numba's compilation is not counted. Prints one JSON object with rollouts and
simulated steps per second and their ratios to the instrumented reference's 6,500 rollouts/s
and 1.32e6 simulated steps/s (which ran on about 65% of one core).

    python benchmarks/planner_throughput.py --roots 200 --rollouts 300
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.learner_update import random_transitions  # noqa: E402
from services.env.registry import make_env  # noqa: E402
from services.learner.texplore import TexploreModel  # noqa: E402
from services.planner.uct import Exploration, UCTPlanner  # noqa: E402

REFERENCE_ROLLOUTS_PER_S = 6500.0
REFERENCE_SIM_STEPS_PER_S = 1.32e6


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", type=int, default=3000, help="random-policy transitions")
    p.add_argument("--roots", type=int, default=200, help="root states planned from")
    p.add_argument("--rollouts", type=int, default=300, help="rollouts per root")
    p.add_argument("--max-depth", type=int, default=200)
    p.add_argument("--ee-visits", type=int, default=0, help="explicit exploration (0: greedy)")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    spec = make_env("taxi", None, args.seed).spec
    data = random_transitions(args.train, args.seed)
    model = TexploreModel(spec, seed=args.seed)
    t0 = time.perf_counter()
    model.add_batch(data)
    train_s = time.perf_counter() - t0
    planner = UCTPlanner(spec, max_depth=args.max_depth, seed=args.seed,
                         exploration=Exploration(ee_visits=args.ee_visits))
    planner.set_model(model.snapshot(), 1)
    rng = np.random.default_rng(args.seed)
    roots = [data[int(i)].s for i in rng.integers(len(data), size=args.roots + 1)]
    planner.plan(roots[0], max_rollouts=args.rollouts)  # compile, fill the first caches
    steps0, done = planner.simulated_steps, 0
    cpu0, t0 = time.process_time(), time.perf_counter()
    for s in roots[1:]:
        done += planner.plan(s, max_rollouts=args.rollouts)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    steps = planner.simulated_steps - steps0
    rps, sps = done / wall, steps / wall
    print(json.dumps({
        "train_transitions": args.train, "train_s": round(train_s, 2),
        "roots": args.roots, "rollouts_per_root": args.rollouts, "max_depth": args.max_depth,
        "rollouts": done, "sim_steps": steps, "mean_depth": round(steps / max(done, 1), 1),
        "wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "states": planner.num_states,
        "rollouts_per_s": round(rps, 1), "sim_steps_per_s": round(sps, 1),
        "rollouts_per_cpu_s": round(done / max(cpu, 1e-9), 1),
        "sim_steps_per_cpu_s": round(steps / max(cpu, 1e-9), 1),
        "reference_rollouts_per_s": REFERENCE_ROLLOUTS_PER_S,
        "reference_sim_steps_per_s": REFERENCE_SIM_STEPS_PER_S,
        "rollouts_ratio": round(rps / REFERENCE_ROLLOUTS_PER_S, 2),
        "sim_steps_ratio": round(sps / REFERENCE_SIM_STEPS_PER_S, 2),
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
