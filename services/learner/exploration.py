"""Action selection from a row of action values: greedy, epsilon-greedy, Boltzmann.

Shared by the model-free agents (which act in-process) and usable by the actor, which holds
rows of Q published by a planner or by a model-free learner.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Kind = Literal["greedy", "epsilon", "boltzmann"]
KINDS: tuple[str, ...] = ("greedy", "epsilon", "boltzmann")


def greedy(q_row: np.ndarray, rng: np.random.Generator) -> int:
    """Index of a largest entry; exact ties broken uniformly at random."""
    best = np.flatnonzero(q_row == q_row.max())
    if best.size == 1:
        return int(best[0])
    return int(best[rng.integers(best.size)])


def boltzmann_probs(q_row: np.ndarray, tau: float) -> np.ndarray:
    """Softmax of ``q_row / tau`` (shifted by the max so large values cannot overflow)."""
    if not tau > 0:
        raise ValueError(f"tau must be > 0, got {tau}")
    z = (np.asarray(q_row, dtype=np.float64) - np.max(q_row)) / tau
    p = np.exp(z)
    return p / p.sum()


def explore(q_row: np.ndarray, rng: np.random.Generator, kind: str = "epsilon",
            epsilon: float = 0.1, tau: float = 0.2) -> int:
    """An action for values ``q_row`` under exploration ``kind``.

    ``greedy``: argmax (random ties). ``epsilon``: a uniform action with probability
    ``epsilon``, else greedy. ``boltzmann``: P(a) proportional to exp(Q(a) / tau)
    (the thesis compares tau = 0.2).
    """
    q_row = np.asarray(q_row, dtype=np.float64)
    if q_row.ndim != 1 or q_row.size == 0:
        raise ValueError(f"q_row must be a non-empty 1-D array, got shape {q_row.shape}")
    if kind == "greedy":
        return greedy(q_row, rng)
    if kind == "epsilon":
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        if epsilon > 0 and rng.random() < epsilon:
            return int(rng.integers(q_row.size))
        return greedy(q_row, rng)
    if kind == "boltzmann":
        p = boltzmann_probs(q_row, tau)
        # Inverse-CDF sampling: one uniform draw, same cost as epsilon-greedy.
        return int(min(np.searchsorted(np.cumsum(p), rng.random(), side="right"),
                       q_row.size - 1))
    raise ValueError(f"unknown exploration {kind!r}; expected one of {', '.join(KINDS)}")
