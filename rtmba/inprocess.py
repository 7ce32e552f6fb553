"""R-Max + value iteration in one process, no bus: the baseline the services must match,
and a quick benchmark."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.env.base import Environment
from services.learner.rmax import RMaxModel
from services.planner.value_iteration import solve
from shared.choice import greedy
from shared.transition import Transition


@dataclass
class InProcessStats:
    """Counters of one run, for benchmarking."""

    steps: int = 0
    solves: int = 0
    sweeps: int = 0


def run_rmax_inprocess(
    env: Environment,
    episodes: int,
    max_steps: int = 1000,
    seed: int | None = None,
    gamma: float = 0.99,
    known_count: int = 5,
    tol: float = 1e-4,
    stats: InProcessStats | None = None,
) -> list[tuple[float, int]]:
    """Run R-Max on ``env`` for ``episodes`` episodes; (undiscounted return, steps) each.

    ``seed`` seeds the env (first reset) and the tie-breaking generator. An episode that
    reaches ``max_steps`` is cut off without being terminal. The model is re-solved only
    when it changed, warm-started from the previous values.
    """
    rng = np.random.default_rng(seed)
    spec = env.spec
    qmax = spec.qmax(gamma)
    model = RMaxModel(spec, known_count=known_count)
    snap = model.snapshot()
    q = np.zeros((0, spec.num_actions))
    unknown_row = np.full(spec.num_actions, qmax)
    stats = stats if stats is not None else InProcessStats()
    results: list[tuple[float, int]] = []

    for episode in range(episodes):
        s, _ = env.reset(seed=seed if episode == 0 else None)
        total, steps = 0.0, 0
        while steps < max_steps:
            i = snap.index_of(s)
            # A state outside the snapshot has no known pair: every action is worth qmax.
            a = greedy(q[i] if i is not None else unknown_row, rng)
            s2, r, terminated, _, _ = env.step(a)
            total += r
            steps += 1
            if model.add(Transition(s, a, r, s2, terminated)):
                snap = model.snapshot()
                q, sweeps = solve(snap, gamma, qmax, tol=tol, q0=q)
                stats.solves += 1
                stats.sweeps += sweeps
            s = s2
            if terminated:
                break
        stats.steps += steps
        results.append((total, steps))
    return results
