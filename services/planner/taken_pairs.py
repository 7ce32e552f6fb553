"""The (state, action) pairs the agent took for real, as the planner sees them happen.

At a fixed control rate the learner's next model takes a few periods to arrive, and until
then the planner's table still counts a pair the agent has just tried as untried: with
explicit exploration the agent would try the same pickup or button again, at its full
cost, every period until the model catches up. Each observation carries the action that
led to it, so two consecutive observations of an episode give the pair at once.
"""

from __future__ import annotations

import numpy as np

from shared.messages import Observation


class TakenPairs:
    """Feed every observation in arrival order; ``observe`` returns the pair that led to
    it, or None (an episode's first step, or an observation missed in between)."""

    def __init__(self) -> None:
        self._last: Observation | None = None

    def observe(self, obs: Observation) -> tuple[np.ndarray, int] | None:
        prev, self._last = self._last, obs
        if prev is None or obs.last_action is None or obs.episode != prev.episode or \
                obs.step != prev.step + 1 or prev.terminated or prev.truncated:
            return None
        return np.asarray(prev.state, dtype=np.float64), int(obs.last_action)
