"""Choosing an action from a row of action values: greedy with random tie-breaks,
epsilon-greedy, Boltzmann.

The one place this is written: the actor (rows a planner or a model-free learner
published), the model-free learners (acting in-process), value iteration and UCT all
choose through it, so they agree on what a tie is and draw from their generator the same
way (one ``rng.integers`` for a tie, one ``rng.random`` for an epsilon or Boltzmann
choice), which keeps seeded runs reproducible.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Kind = Literal["greedy", "epsilon", "boltzmann"]
KINDS: tuple[str, ...] = ("greedy", "epsilon", "boltzmann")

# Values this close to the best count as ties: within TIE_TOLERANCE * max(1, |best|).
# Rows are float64 computed by different paths (value-iteration sweeps, UCT's running
# means, a learner's table, a row rebuilt from a snapshot), so two actions equal in exact
# arithmetic often differ by rounding: a few ulps, ~1e-16 relative, more after many
# additions in a different order. Exact equality would then not break such ties at
# random (whichever rounding came out higher always wins), and an absolute 1e-12 is one ulp of
# values near 1e4 (a return of rewards around 100 discounted at 0.99). 1e-9 relative is far
# above any rounding and far below any difference a policy should act on; the floor of 1
# makes it absolute near zero, where a relative tolerance would shrink to nothing.
TIE_TOLERANCE = 1e-9


def best_actions(q_row: np.ndarray) -> np.ndarray:
    """Indices of the entries of ``q_row`` tied (within :data:`TIE_TOLERANCE`) for the
    largest, in increasing order."""
    q_row = np.asarray(q_row, dtype=np.float64)
    top = q_row.max()
    if not np.isfinite(top):  # an infinite best: only equal entries tie (inf - inf is nan)
        return np.flatnonzero(q_row == top)
    return np.flatnonzero(q_row >= top - TIE_TOLERANCE * max(1.0, abs(float(top))))


def greedy(q_row: np.ndarray, rng: np.random.Generator) -> int:
    """Index of a largest entry; ties (see :func:`best_actions`) broken uniformly at
    random with one ``rng.integers`` draw (none when there is no tie)."""
    best = best_actions(q_row)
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

    ``greedy``: :func:`greedy`. ``epsilon``: a uniform action with probability
    ``epsilon`` (no draw at all when ``epsilon`` is 0), else greedy. ``boltzmann``: P(a)
    proportional to exp(Q(a) / tau) (the thesis compares tau = 0.2).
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
        return min(int(np.searchsorted(np.cumsum(p), rng.random(), side="right")),
                   q_row.size - 1)
    raise ValueError(f"unknown exploration {kind!r}; expected one of {', '.join(KINDS)}")
